"""The one place where the package reads and writes user files.

Every failure a user can cause becomes one :class:`~catheter_prbm.errors.ConfigError` line that
names the file and says what was expected:

- reading: only regular files (no FIFOs, devices, directories), at most :data:`MAX_INPUT_BYTES`,
  UTF-8 text; JSON and TOML parse errors, nesting too deep for the parser and integers too long
  to convert are reported, not raised as Python errors;
- writing a file: whole or not at all (a temporary file in the target's directory, then a
  rename), mode 0644 (as umask allows); a symbolic link is written through (its target is
  replaced), a special file (FIFO, device, socket) or a directory is refused;
- writing a directory of outputs: into a new directory, switched into place by renames, so the
  target holds the whole old or the whole new set, never a mix.
"""

from __future__ import annotations

import json
import os
import shutil
import stat
import sys
import tempfile
from collections.abc import Callable, Iterable
from pathlib import Path
from typing import Any

from .errors import ConfigError

if sys.version_info >= (3, 11):
    import tomllib
else:  # pragma: no cover - exercised on Python 3.10 only
    import tomli as tomllib

# Largest input file read [bytes]: configurations, params and URDF files of any size this
# package writes are below 1 MiB; 16 MiB leaves room while keeping /dev/zero-like inputs bounded.
MAX_INPUT_BYTES = 16 * 2**20


def read_text(path: str | Path, what: str) -> str:
    """The UTF-8 text of a regular file (a leading byte-order mark removed).

    Parameters
    ----------
    path : str or Path
        The file.
    what : str
        What it is, for messages (``config file``, ``params file``, ``URDF``).
    """
    label = f"{what} {str(path)!r}"
    try:
        with open(path, "rb") as stream:
            info = os.fstat(stream.fileno())
            if stat.S_ISDIR(info.st_mode):
                raise ConfigError(f"{label}: is a directory, expected a file")
            if not stat.S_ISREG(info.st_mode):
                raise ConfigError(f"{label}: not a regular file (a FIFO or device?)")
            if info.st_size > MAX_INPUT_BYTES:
                raise ConfigError(
                    f"{label}: {info.st_size} bytes, expected at most {MAX_INPUT_BYTES}"
                )
            data = stream.read(MAX_INPUT_BYTES + 1)
    except IsADirectoryError:
        raise ConfigError(f"{label}: is a directory, expected a file") from None
    except OSError as error:
        raise ConfigError(f"{label}: cannot be read ({error.strerror or error})") from None
    if len(data) > MAX_INPUT_BYTES:
        raise ConfigError(f"{label}: larger than {MAX_INPUT_BYTES} bytes")
    try:
        text = data.decode("utf-8")
    except UnicodeDecodeError as error:
        raise ConfigError(
            f"{label}: not UTF-8 text (byte 0x{data[error.start]:02x} at offset {error.start})"
        ) from None
    # a byte-order mark, as a spreadsheet's "CSV UTF-8" or an editor may write, is no content
    return text.removeprefix("\ufeff")


def parse_json(text: str, source: str) -> Any:
    """JSON content, with every parser failure as one :class:`ConfigError`."""
    return _parse(json.loads, json.JSONDecodeError, "JSON", text, source)


def parse_toml(text: str, source: str) -> dict[str, Any]:
    """TOML content, with every parser failure as one :class:`ConfigError`."""
    return _parse(tomllib.loads, tomllib.TOMLDecodeError, "TOML", text, source)


def _parse(
    loads: Callable[[str], Any], syntax: type[ValueError], kind: str, text: str, source: str
) -> Any:
    try:
        return loads(text)
    except syntax as error:
        detail = (
            f"line {error.lineno}: {error.msg}"
            if isinstance(error, json.JSONDecodeError)
            else str(error)
        )
        raise ConfigError(f"{source}: not valid {kind} ({detail})") from None
    except RecursionError:
        raise ConfigError(f"{source}: nested too deeply to be read as {kind}") from None
    except ValueError as error:  # e.g. an integer beyond Python's digit limit
        raise ConfigError(f"{source}: not valid {kind} ({error})") from None


def _writable_target(path: Path, what: str) -> Path:
    """The path to replace for ``path``: itself, or a symbolic link's target; refuses special
    files and directories."""
    label = f"{what} {str(path)!r}"
    target = Path(os.path.realpath(path)) if path.is_symlink() else path
    try:
        info = os.stat(target)
    except FileNotFoundError:
        return target
    except OSError as error:
        raise ConfigError(f"{label}: cannot be written ({error.strerror or error})") from None
    if stat.S_ISDIR(info.st_mode):
        raise ConfigError(f"{label}: is a directory, expected a file name")
    if not stat.S_ISREG(info.st_mode):
        raise ConfigError(f"{label}: is a special file (FIFO, device or socket); not replaced")
    return target


def check_output_file(path: str | Path, what: str = "output") -> None:
    """Refuse, before any work, an output path that cannot be written: a directory, a special
    file, or a file in a missing or unwritable directory."""
    target = _writable_target(Path(path), what)
    directory = target.parent if str(target.parent) else Path(".")
    if not directory.is_dir() or not os.access(directory, os.W_OK):
        raise ConfigError(f"{what} {str(path)!r}: its directory does not exist or is not writable")


def write_text_atomic(path: str | Path, text: str, what: str = "output") -> None:
    """Write ``text`` to ``path`` whole or not at all, mode 0644 (less the umask).

    A symbolic link is written through; a special file or a directory is refused.
    """
    write_bytes_atomic(path, text.encode("utf-8"), what)


def write_bytes_atomic(path: str | Path, content: bytes, what: str = "output") -> None:
    """Write ``content`` to ``path`` as :func:`write_text_atomic` does."""
    target = _writable_target(Path(path), what)
    directory = target.parent if str(target.parent) else Path(".")
    label = f"{what} {str(path)!r}"
    try:
        handle, temporary = tempfile.mkstemp(
            dir=directory, prefix=f".{target.name}.", suffix=".tmp"
        )
    except OSError as error:
        raise ConfigError(f"{label}: cannot be written ({error.strerror or error})") from None
    try:
        with os.fdopen(handle, "wb") as stream:
            stream.write(content)
        os.chmod(temporary, 0o644 & ~_umask())
        os.replace(temporary, target)
    except OSError as error:
        Path(temporary).unlink(missing_ok=True)
        raise ConfigError(f"{label}: cannot be written ({error.strerror or error})") from None
    except BaseException:
        Path(temporary).unlink(missing_ok=True)
        raise


def check_output_directory(out: str | Path, owned: Iterable[str]) -> Path:
    """Check that ``out`` can receive a directory of outputs before any work is done.

    ``out`` may be missing, or a directory holding only files named in ``owned`` (the outputs
    of an earlier run, which will be replaced); anything else is refused.
    """
    out = Path(out)
    label = f"--out {str(out)!r}"
    if out.is_symlink():
        raise ConfigError(f"{label}: is a symbolic link; give the directory itself")
    if out.exists():
        if not out.is_dir():
            raise ConfigError(f"{label}: exists and is not a directory")
        known = set(owned)
        try:
            others = sorted(p.name for p in out.iterdir() if p.name not in known)
        except OSError as error:
            raise ConfigError(f"{label}: cannot be read ({error.strerror or error})") from None
        if others:
            raise ConfigError(
                f"{label}: holds files this command does not write ({', '.join(others[:3])}); "
                "give a new or empty directory"
            )
    parent = out.parent if str(out.parent) else Path(".")
    if not parent.exists():
        try:
            parent.mkdir(parents=True)
        except OSError as error:
            raise ConfigError(f"{label}: cannot be created ({error.strerror or error})") from None
    if not os.access(parent, os.W_OK | os.X_OK):
        raise ConfigError(f"{label}: its directory {str(parent)!r} is not writable")
    return out


def write_directory(
    out: str | Path, owned: Iterable[str], fill: Callable[[Path], None]
) -> list[Path]:
    """Write a directory of outputs whole: ``fill(staging)`` writes the files into a new
    directory beside ``out``, which then replaces ``out`` (the old one is renamed aside first
    and removed after). On any failure (an exception, or SIGTERM turned into SystemExit by the
    CLI) ``out`` is left as it was and the staging directory removed.

    Returns the paths written, in ``out``.
    """
    out = check_output_directory(out, owned)
    parent = out.parent if str(out.parent) else Path(".")
    try:
        staging = Path(tempfile.mkdtemp(prefix=f".{out.name}.new.", dir=parent))
    except OSError as error:
        raise ConfigError(f"--out {str(out)!r}: cannot be written ({error.strerror})") from None
    old: Path | None = None
    try:
        fill(staging)
        os.chmod(staging, 0o755 & ~_umask())
        if out.exists():
            old = Path(tempfile.mkdtemp(prefix=f".{out.name}.old.", dir=parent))
            os.replace(out, old / out.name)
        os.replace(staging, out)
    except BaseException:
        if old is not None and (old / out.name).exists() and not out.exists():
            os.replace(old / out.name, out)
        shutil.rmtree(staging, ignore_errors=True)
        raise
    finally:
        if old is not None:
            shutil.rmtree(old, ignore_errors=True)
    return sorted(out.iterdir())


def _umask() -> int:
    """The process umask, read without changing it where Linux shows it (changing it, even
    briefly, would race with other threads creating files)."""
    try:
        for line in Path("/proc/self/status").read_text().splitlines():
            if line.startswith("Umask:"):
                return int(line.split()[1], 8)
    except (OSError, ValueError, IndexError):
        pass
    mask = os.umask(0o022)
    os.umask(mask)
    return mask
