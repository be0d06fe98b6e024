"""The compile cache: a whole library or none under each key, a compiler stopped with the
process that started it, temporary files of killed compiles removed, long compiles announced."""

from __future__ import annotations

import os
import platform
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

pytestmark = pytest.mark.skipif(
    platform.system() != "Linux" or shutil.which("cc") is None,
    reason="reads compiler processes from /proc; needs a C compiler",
)

# A spatial chain with torsion compiles for several seconds: time to catch the compiler.
_BUILD = (
    "from catheter_prbm import PointLoad, default_config\n"
    "from catheter_prbm.prbm import PrbmModel\n"
    "from catheter_prbm.prbm.joints import RotationVector\n"
    "config = default_config()\n"
    "model = PrbmModel(config, joint=RotationVector(torsion=True))\n"
    "model.solve([PointLoad.at(config, 'tip', force=(1e-3, 0.0, 0.0))])\n"
)


def _compilers(marker: Path) -> list[int]:
    """Processes whose command line mentions ``marker`` (the TMPDIR given to the run, which the
    compiler driver, cc1 and as all name in their arguments)."""
    found = []
    for entry in Path("/proc").iterdir():
        if not entry.name.isdigit():
            continue
        try:
            command = (entry / "cmdline").read_bytes()
            state = (entry / "stat").read_text().rsplit(")", 1)[1].split()[0]
        except OSError:
            continue
        if str(marker).encode() in command and state != "Z":
            found.append(int(entry.name))
    return found


def _wait(condition, seconds: float) -> bool:
    deadline = time.monotonic() + seconds
    while time.monotonic() < deadline:
        if condition():
            return True
        time.sleep(0.02)
    return condition()


def test_an_interrupted_run_leaves_no_compiler_and_no_partial_library(tmp_path):
    """Ctrl-C during a compile: the compiler's whole session stops with the run, and the cache
    holds no partial file."""
    marker = tmp_path / "scratch"
    marker.mkdir()
    environment = {
        **os.environ,
        "TMPDIR": str(marker),
        "CATHETER_PRBM_CACHE": str(tmp_path / "cache"),
        "CATHETER_PRBM_COMPILE": "1",
    }
    run = subprocess.Popen(
        [sys.executable, "-c", _BUILD],
        env=environment,
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
    )
    cache = tmp_path / "cache"
    try:
        # The small pose kernel is built first; kill during the equilibrium kernel's build,
        # which takes seconds (3.5 s on the 2-core machine), so a compiler left running would
        # still be there when the test looks, 1 s later.
        assert _wait(lambda: any(cache.glob("*_poses_*.so")), 300), "no pose kernel built"
        assert _wait(lambda: len(_compilers(marker)) >= 2, 60), "no compiler started"
        time.sleep(0.3)
        assert _compilers(marker), "the compile ended too soon to test"
        run.send_signal(signal.SIGINT)
        run.wait(timeout=60)
        assert _wait(lambda: not _compilers(marker), 1.0), _compilers(marker)
        assert not list(cache.glob(".*")), list(cache.glob(".*"))
    finally:
        if run.poll() is None:
            run.kill()
            run.wait()


_LOGGED_BUILD = (
    "import sys\n"
    "from catheter_prbm.prbm import _compile\n"
    "original = _compile._run_compiler\n"
    "def logged(command):\n"
    "    source = [part for part in command if part.endswith('.c')][0]\n"
    "    with open(sys.argv[1], 'a') as log:\n"
    "        log.write(source.rsplit('/', 1)[-1] + '\\n')\n"
    "    original(command)\n"
    "_compile._run_compiler = logged\n"
    "from catheter_prbm import PointLoad, default_config\n"
    "from catheter_prbm.prbm import PrbmModel\n"
    "config = default_config()\n"
    "model = PrbmModel(config)\n"
    "print(model.solve([PointLoad.at(config, 'tip', force=(1e-3, 0.0, 0.0))]).angles.tolist())\n"
)


def test_processes_sharing_an_empty_cache_leave_one_whole_library_per_key(tmp_path):
    """Two processes started together on an empty cache (a sweep's workers) may both compile a
    library; each renames a whole file into place, so both solve alike, the cache ends with one
    valid library per key and no temporary file, and a third process compiles nothing."""
    from catheter_prbm.prbm import _compile

    environment = {**os.environ, "CATHETER_PRBM_CACHE": str(tmp_path / "cache")}
    log = tmp_path / "compiled.txt"
    processes = [
        subprocess.Popen(
            [sys.executable, "-c", _LOGGED_BUILD, str(log)],
            env=environment,
            stdout=subprocess.PIPE,
            text=True,
        )
        for _ in range(2)
    ]
    outputs = [process.communicate(timeout=300)[0] for process in processes]
    assert all(process.returncode == 0 for process in processes)
    assert outputs[0] == outputs[1]
    compiled = log.read_text().split()
    assert compiled, compiled
    libraries = sorted((tmp_path / "cache").glob("*.so"))
    assert len(libraries) == len(set(compiled)), (libraries, compiled)
    assert all(_compile._valid_entry(library) for library in libraries)
    assert not list((tmp_path / "cache").glob(".*"))
    log.unlink()
    third = subprocess.run(
        [sys.executable, "-c", _LOGGED_BUILD, str(log)],
        env=environment,
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert third.returncode == 0 and third.stdout == outputs[0], third.stderr
    assert not log.exists()  # nothing compiled


def test_a_killed_compiles_temporary_file_is_removed_by_a_later_compile(tmp_path, monkeypatch):
    """A process killed outright leaves its compile's temporary file: the next compile in the
    cache removes it once it is older than STALE_AFTER (a younger one may be another process's
    compile in progress and is kept); such files are never loaded."""
    import casadi as ca

    from catheter_prbm.prbm import _compile

    monkeypatch.setenv("CATHETER_PRBM_CACHE", str(tmp_path))
    old = tmp_path / ".stale_square_0123.so.999.1.partial"
    young = tmp_path / ".young_square_0123.so.998.1.partial"
    for partial in (old, young):
        partial.write_bytes(b"half a library")
    os.utime(old, (time.time() - 2 * _compile.STALE_AFTER,) * 2)
    x = ca.SX.sym("x")
    _compile.compile_buffers("stale_square", [ca.Function("stale_square", [x], [x * x])])
    assert not old.exists() and young.exists()
    assert [p.name.startswith("stale_square_") for p in tmp_path.glob("*.so")] == [True]


def test_a_long_compile_is_announced(tmp_path, monkeypatch):
    """A compile still running after ANNOUNCE_AFTER seconds gets a line; a library from the
    cache, none."""
    import casadi as ca

    from catheter_prbm.prbm import _compile

    monkeypatch.setenv("CATHETER_PRBM_CACHE", str(tmp_path))
    monkeypatch.setattr(_compile, "ANNOUNCE_AFTER", 0.05)
    compiler = _compile._run_compiler

    def slow(command):  # a compile that outlasts ANNOUNCE_AFTER, on any machine
        time.sleep(0.5)
        compiler(command)

    monkeypatch.setattr(_compile, "_run_compiler", slow)
    heard = []
    monkeypatch.setattr(_compile, "_LISTENERS", [])
    _compile.announce_builds(heard.append)
    x = ca.SX.sym("x")
    function = ca.Function("announced_square", [x], [x * x + 0.5])
    _compile.compile_buffers("announced_square", [function])
    assert len(heard) == 1 and "compiling announced_square" in heard[0], heard
    _compile.compile_buffers("announced_square", [function])  # from the cache: silent
    assert len(heard) == 1


def test_a_library_cut_short_after_its_key_is_rebuilt(tmp_path, monkeypatch):
    """A library that lost only its end (the key constant still inside): its ELF header states
    a longer file, so the entry is rebuilt rather than handed to the loader. (Built and checked
    without loading it: a library loaded in this process must not be rewritten in place.)"""
    from catheter_prbm.prbm import _compile

    monkeypatch.setenv("CATHETER_PRBM_CACHE", str(tmp_path / "cache"))
    source = tmp_path / "cut.c"
    source.write_text("double cut_square(double x) { return x * x + 0.25; }\n")
    compiler = _compile._compiler()
    library = _compile._cached_library("cut", source, compiler, _compile._PORTABLE_FLAGS)
    content = library.read_bytes()
    library.write_bytes(content[:-32])
    key = library.stem.rpartition("_")[2]
    assert _compile._key_marker(key) in library.read_bytes()
    assert not _compile._valid_entry(library)
    before = len(_compile.builds())
    again = _compile._cached_library("cut", source, compiler, _compile._PORTABLE_FLAGS)
    assert again == library and len(_compile.builds()) == before + 1
    assert library.read_bytes() == content and _compile._valid_entry(library)
    assert _compile._cached_library("cut", source, compiler, _compile._PORTABLE_FLAGS) == library
    assert len(_compile.builds()) == before + 1  # a whole entry is loaded, not rebuilt
