"""Compile CasADi functions to C and call them without copies.

CasADi's virtual machine evaluates the PRBM equilibrium in ~15 us (planar) to ~140 us
(spatial) per load case, and converting NumPy arrays to ``DM`` costs ~70 ns per number: both
dwarf the arithmetic. So the hot functions are code-generated, compiled once with the system C
compiler into a cache directory, and evaluated on NumPy arrays in place: the statics through
their C entry points (:class:`NativeCall`), other functions through ``Function.buffer``
(:class:`BufferCall`).

The cache is a directory of shared libraries named by a key: a hash of the generated code, the
compiler, its flags, the CPU and CasADi's version, so a changed function never loads a stale
library. A library is compiled to a temporary file in the cache and renamed into place, so a
reader sees a whole library or none; processes that race to build the same key write the same
bytes, and the last rename wins. Each library carries its key as a string constant, checked
before it is loaded, with the length its ELF header states: an entry that was truncated,
overwritten or replaced by another one is rebuilt, not loaded.

Without a working C compiler, or with ``CATHETER_PRBM_COMPILE=0``, the same functions run in the
virtual machine (same results, slower); a warning says so once.

Threads: a compiled function is shared, its call buffers are not. :class:`ThreadBuffers` hands
each thread its own caller (arrays and work memory) of one shared function, as Pinocchio hands
out a ``Data`` per ``Model``. Compiled C is called on its entry point through ctypes
(:class:`NativeCall`), which releases the GIL, so threads solve in parallel. CasADi's virtual
machine and IPOPT (with MUMPS, which keeps global state) are not safe to enter from several
threads at once: every such call holds :data:`CASADI_LOCK`.
"""

from __future__ import annotations

import ctypes
import functools
import hashlib
import logging
import os
import platform
import shutil
import signal
import subprocess
import tempfile
import threading
import time
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any, Literal

import casadi as ca
import numpy as np

logger = logging.getLogger("catheter_prbm")

# Compiler flags of the statics. -O3 -march=native vectorises the generated code for this CPU
# (measured: the rotation-vector Newton pass ~12 % faster than -O2). Strict IEEE arithmetic:
# no -ffast-math (NaN and infinity tests keep their meaning) and no contraction into fused
# multiply-adds (-ffp-contract=off), so every CPU computes the same bits as -O2 does and the
# identification, which amplifies last-bit differences, gives the same parameters everywhere.
# The cache key includes the CPU's signature, so a cache shared between machines (a cluster's
# home directory) never loads a library built for another CPU; $CATHETER_PRBM_CFLAGS replaces
# the optimisation flags (e.g. "-O2" for portable builds).
_PORTABLE_FLAGS = ("-O2", "-fPIC", "-shared")
_NATIVE_FLAGS = ("-O3", "-march=native", "-ffp-contract=off", "-fPIC", "-shared")


def _flags() -> tuple[str, ...]:
    custom = os.environ.get("CATHETER_PRBM_CFLAGS")
    if custom:
        return (*custom.split(), "-fPIC", "-shared")
    return _NATIVE_FLAGS


@functools.lru_cache(maxsize=1)
def _cpu_signature() -> str:
    """The CPU's model and instruction-set flags (Linux), else the platform's processor."""
    try:
        lines = Path("/proc/cpuinfo").read_text().splitlines()
        wanted = [line for line in lines if line.startswith(("model name", "flags", "Features"))]
        return "\n".join(dict.fromkeys(wanted))
    except OSError:
        return f"{platform.machine()} {platform.processor()}"


# The fallbacks already announced (one warning each per process): the statics' and NLPs'
# (CasADi's virtual machine).
_warned: set[str] = set()
_warned_lock = threading.Lock()
# What runs instead when a library cannot be compiled (the ``fallback`` of _cached_library).
VIRTUAL_MACHINE = "running in CasADi's virtual machine"
# Held around every CasADi virtual-machine evaluation and IPOPT solve (see the module).
CASADI_LOCK = threading.RLock()
# The libraries loaded through ctypes, by path (loaded once, kept for the process).
_LOADED: dict[str, ctypes.CDLL] = {}
_LOADED_LOCK = threading.Lock()
# A temporary file of the cache older than this was left by a compile that did not finish (its
# process was killed): the next compile in that directory removes it. Compiles take seconds.
STALE_AFTER = 3600.0  # [s]


def cache_directory() -> Path:
    """Where compiled functions are kept: ``$CATHETER_PRBM_CACHE`` or the user cache dir.

    The directory holds one library per compiled set of functions (~50-500 kB each: one per
    chain structure and load layout, and per identification NLP); it may be deleted at any time
    (what is needed is compiled again).
    """
    explicit = os.environ.get("CATHETER_PRBM_CACHE")
    if explicit:
        return Path(explicit)
    base = os.environ.get("XDG_CACHE_HOME") or str(Path.home() / ".cache")
    return Path(base) / "catheter-prbm"


def _compiler() -> str | None:
    if os.environ.get("CATHETER_PRBM_COMPILE", "1") == "0":
        return None
    for name in (os.environ.get("CC"), "cc", "gcc", "clang"):
        if name and shutil.which(name):
            return name
    return None


def _warn_once(message: str, fallback: str = VIRTUAL_MACHINE) -> None:
    """Log ``message`` unless a warning about the same ``fallback`` was logged already."""
    with _warned_lock:
        if fallback in _warned:
            return
        _warned.add(fallback)
    logger.warning(message)


# Every cached library carries its own cache key as a string constant (``_key_marker``), so an
# entry is loaded only if it is the library its name promises.
_KEY_SYMBOL = "catheter_prbm_cache_key"


def _key_marker(key: str) -> bytes:
    """The bytes that a library compiled for cache key ``key`` contains."""
    return f"{_KEY_SYMBOL}={key};".encode()


def _keyed_source(source: Path, key: str) -> Path:
    """A copy of ``source`` (next to it) that also defines the key's string constant."""
    keyed = source.with_name(f"{source.stem}_{key}{source.suffix}")
    marker = _key_marker(key).decode()
    keyed.write_text(
        source.read_text() + f'\n__attribute__((used)) const char {_KEY_SYMBOL}[] = "{marker}";\n'
    )
    return keyed


def _elf_is_whole(content: bytes) -> bool:
    """Whether an ELF file's section header table, which linkers write last, lies within
    ``content`` (a truncated library fails; a file in another format passes: the key check
    alone judges it)."""
    if content[:4] != b"\x7fELF" or len(content) < 64:
        return content[:4] != b"\x7fELF"
    if content[4] != 2:  # 32-bit ELF: header fields at other offsets
        return True
    order: Literal["little", "big"] = "little" if content[5] == 1 else "big"
    offset = int.from_bytes(content[0x28:0x30], order)
    size = int.from_bytes(content[0x3A:0x3C], order) * int.from_bytes(content[0x3C:0x3E], order)
    return offset + size <= len(content)


def _valid_entry(library: Path) -> bool:
    """A cached library is used only if it is a regular file that carries the cache key of its
    name and is whole (a truncated, overwritten or replaced entry is rebuilt)."""
    key = library.stem.rpartition("_")[2]
    try:
        if not library.is_file() or library.is_symlink():
            return False
        content = library.read_bytes()
    except OSError:
        return False
    return _key_marker(key) in content and _elf_is_whole(content)


def _cached_library(
    name: str,
    source: Path,
    compiler: str,
    flags: Sequence[str],
    fallback: str = VIRTUAL_MACHINE,
) -> Path | None:
    """The shared library built from ``source`` (generated C), from the cache or compiled into
    it (see the module); None (after one warning, naming ``fallback``, what runs instead) if
    compilation fails.
    """
    code = source.read_text()
    key = hashlib.sha256(
        "\n".join([ca.CasadiMeta.version(), compiler, *flags, _cpu_signature(), code]).encode()
    ).hexdigest()[:20]
    directory = cache_directory()
    library = directory / f"{name}_{key}.so"
    if _valid_entry(library):
        return library
    try:
        directory.mkdir(parents=True, exist_ok=True)
        _build(library, _keyed_source(source, key), compiler, flags, directory)
    except (OSError, subprocess.CalledProcessError) as error:
        detail = getattr(error, "stderr", "") or str(error)
        _warn_once(
            f"compiling {name} with {compiler} failed ({detail.strip()[:200]}); {fallback}",
            fallback,
        )
        return None
    return library


# Libraries this process has compiled (not loaded from the cache): the evidence, for tests and
# benchmarks, of what a run compiled.
_BUILDS: list[str] = []


def builds() -> tuple[str, ...]:
    """The names of the libraries this process has compiled so far (cache hits excluded)."""
    return tuple(_BUILDS)


# Who hears of a compile that is still running after ANNOUNCE_AFTER seconds (the command line
# prints a line: no wait of more than a few seconds goes without one; short compiles stay
# silent).
_LISTENERS: list[Callable[[str], None]] = []
ANNOUNCE_AFTER = 3.0  # [s]


def announce_builds(say: Callable[[str], None]) -> None:
    """Call ``say`` with one line for each compile of this process still running after
    :data:`ANNOUNCE_AFTER` seconds (``say`` registered once)."""
    if say not in _LISTENERS:
        _LISTENERS.append(say)


# The suffix of a library being written (never loaded: names of libraries end in ".so").
_PARTIAL = ".partial"


def _remove_stale_partials(directory: Path) -> None:
    """Remove temporary files that compiles killed midway left in ``directory``."""
    now = time.time()
    for partial in directory.glob(f".*{_PARTIAL}"):
        try:
            if now - partial.stat().st_mtime > STALE_AFTER:
                partial.unlink()
        except OSError:
            continue


def _build(
    library: Path, source: Path, compiler: str, flags: Sequence[str], directory: Path
) -> None:
    """Compile ``source`` to a temporary file in the cache and rename it to ``library``."""
    _BUILDS.append(library.name)
    stem = library.name.rsplit("_", 1)[0]
    _remove_stale_partials(directory)

    def announce() -> None:
        for say in list(_LISTENERS):
            say(f"compiling {stem} with {Path(compiler).name} (once: then loaded from {directory})")

    timer = threading.Timer(ANNOUNCE_AFTER, announce)
    timer.daemon = True
    if _LISTENERS:
        timer.start()
    if library.is_dir() and not library.is_symlink():
        shutil.rmtree(library)
    partial = directory / f".{library.name}.{os.getpid()}.{threading.get_ident()}{_PARTIAL}"
    try:
        _run_compiler([compiler, *flags, str(source), "-o", str(partial), "-lm"])
        os.replace(partial, library)
    finally:
        timer.cancel()
        partial.unlink(missing_ok=True)


def _run_compiler(command: list[str]) -> None:
    """Run the C compiler; raise CalledProcessError (with its stderr) if it fails.

    The compiler runs in a session of its own; an exception in this process while it runs
    (Ctrl-C included) kills that whole session (driver, ``cc1``, ``as``, ``ld``) before it
    propagates. A process killed outright (SIGKILL) cannot do that: its compile then runs to
    its end (seconds) and leaves a temporary file, which a later compile removes.
    """
    process = subprocess.Popen(
        command,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        start_new_session=True,
    )
    try:
        stdout, stderr = process.communicate()
    except BaseException:
        try:
            os.killpg(process.pid, signal.SIGKILL)
        except OSError:
            pass
        process.wait()
        raise
    if process.returncode:
        raise subprocess.CalledProcessError(process.returncode, command, stdout, stderr)


def compile_functions(name: str, functions: Sequence[ca.Function]) -> dict[str, ca.Function]:
    """Compiled versions of ``functions`` (by name), or the functions themselves as fallback.

    Parameters
    ----------
    name : str
        Stem of the generated C file.
    functions : sequence of casadi.Function
        Code-generatable functions with distinct names.
    """
    return _compile(name, functions)[0]


def _compile(
    name: str, functions: Sequence[ca.Function], extra_source: str = ""
) -> tuple[dict[str, ca.Function], Path | None]:
    """:func:`compile_functions` and the library they were loaded from (None: not compiled)."""
    compiler = _compiler()
    if compiler is None:
        _warn_once(
            "no C compiler (or CATHETER_PRBM_COMPILE=0): PRBM statics and NLPs run in CasADi's "
            "virtual machine, ~2-10x slower"
        )
        return {f.name(): f for f in functions}, None
    with tempfile.TemporaryDirectory() as scratch:
        source = Path(scratch) / f"{name}.c"
        generator = ca.CodeGenerator(source.name, {"with_header": False})
        for function in functions:
            generator.add(function)
        generator.generate(scratch + os.sep)
        if extra_source:  # hand-written C that calls the generated functions
            with source.open("a") as stream:
                stream.write(extra_source)
        library = _cached_library(name, source, compiler, _flags())
        if library is None and _flags() != _PORTABLE_FLAGS:  # e.g. no -march=native here
            library = _cached_library(name, source, compiler, _PORTABLE_FLAGS)
    if library is None:
        return {f.name(): f for f in functions}, None
    return {f.name(): ca.external(f.name(), str(library)) for f in functions}, library


def compile_buffers(
    name: str, functions: Sequence[ca.Function], extra_source: str = ""
) -> dict[str, ThreadBuffers]:
    """Per-thread callers of compiled ``functions`` (by name): :class:`NativeCall` on the
    compiled C when a compiler is there, :class:`BufferCall` in the virtual machine otherwise.

    Parameters
    ----------
    name : str
        Stem of the generated C file.
    functions : sequence of casadi.Function
        Code-generatable functions with distinct names and dense inputs and outputs.
    extra_source : str
        C appended to the generated file (it may call the generated functions); part of the
        cache key like the rest of the code. ``ThreadBuffers.library`` gives access to it.
    """
    compiled, path = _compile(name, functions, extra_source)
    library = None if path is None else load_library(path)
    return {key: ThreadBuffers(function, library) for key, function in compiled.items()}


def load_library(path: Path) -> ctypes.CDLL:
    """The compiled library at ``path``, loaded through ctypes once per process."""
    with _LOADED_LOCK:
        library = _LOADED.get(str(path))
        if library is None:
            library = _LOADED[str(path)] = ctypes.CDLL(str(path))
        return library


# The NLP functions an IPOPT solver of CasADi loads from a compiled library.
_NLP_FUNCTIONS = ("nlp_f", "nlp_g", "nlp_grad_f", "nlp_jac_g", "nlp_hess_l", "nlp_grad")


def compile_nlp(name: str, solver: ca.Function, options: dict[str, Any]) -> ca.Function:
    """An IPOPT solver whose NLP functions (objective, constraints, their derivatives and the
    Lagrangian Hessian) are compiled C from ``solver.generate_dependencies``, cached like
    :func:`compile_functions`; ``solver`` itself (virtual machine) without a compiler.

    Parameters
    ----------
    name : str
        Solver and file stem (a C identifier).
    solver : casadi.Function
        The ``nlpsol`` built from symbolic expressions.
    options : dict
        Options for the compiled solver (the same as ``solver``'s).
    """
    compiler = _compiler()
    if compiler is None:
        _warn_once(
            "no C compiler (or CATHETER_PRBM_COMPILE=0): PRBM statics and NLPs run in CasADi's "
            "virtual machine, ~2-10x slower"
        )
        return solver
    # -O1: the 18k-instruction Hessian builds in half the time of -O2 and runs no slower.
    flags = ("-O1", "-fPIC", "-shared")
    with tempfile.TemporaryDirectory() as scratch:
        # What ``solver.generate_dependencies`` writes, without its change of working directory
        # (process-wide, so unsafe beside other threads): the oracle and the NLP functions.
        generator = ca.CodeGenerator(f"{name}.c", {"with_header": False})
        generator.add(solver.oracle())
        for function in _NLP_FUNCTIONS:
            try:
                generator.add(solver.get_function(function))
            except RuntimeError:  # not used with these options
                continue
        generator.generate(scratch + os.sep)
        library = _cached_library(name, Path(scratch) / f"{name}.c", compiler, flags)
    if library is None:
        return solver
    return ca.nlpsol(name, "ipopt", str(library), options)


class BufferCall:
    """Evaluate a CasADi function on preallocated NumPy arrays, without conversion.

    Inputs and outputs are float64 arrays of the function's sizes in CasADi's column-major
    order: a (rows, cols) argument is a C-contiguous NumPy array of shape (cols, rows).

    Parameters
    ----------
    function : casadi.Function
        The function (compiled or not).
    locked : bool
        Evaluate under :data:`CASADI_LOCK` (for functions that run in the virtual machine).

    A BufferCall is not to be shared between threads; see :class:`ThreadBuffers`.
    """

    def __init__(self, function: ca.Function, locked: bool = False) -> None:
        self.function = function
        self._locked = locked
        self.inputs, self.outputs = _dense_arrays(function)
        self._buffer, self._evaluate = function.buffer()
        for i, array in enumerate(self.inputs):
            self._buffer.set_arg(i, memoryview(array))  # type: ignore[arg-type, call-arg]
        for i, array in enumerate(self.outputs):
            self._buffer.set_res(i, memoryview(array))  # type: ignore[arg-type, call-arg]

    def __call__(self) -> None:
        """Evaluate: reads :attr:`inputs`, writes :attr:`outputs` in place."""
        if self._locked:
            with CASADI_LOCK:
                self._evaluate()
        else:
            self._evaluate()


class NativeCall:
    """Evaluate a compiled function by calling its C entry point through ctypes.

    The generated C function ``int f(const double** arg, double** res, long long* iw,
    double* w, int mem)`` is called with pointers to this object's own input, output and work
    arrays; ctypes releases the GIL for the call, so threads evaluate in parallel. The
    attributes and layout are those of :class:`BufferCall`.

    Parameters
    ----------
    function : casadi.Function
        The compiled (``External``) function: sizes and work sizes.
    library : ctypes.CDLL
        The shared library it was loaded from.
    """

    def __init__(self, function: ca.Function, library: ctypes.CDLL) -> None:
        name = function.name()
        self.function = function
        self.inputs, self.outputs = _dense_arrays(function)
        entry = getattr(library, name)
        entry.restype = ctypes.c_int
        entry.argtypes = [ctypes.c_void_p] * 4 + [ctypes.c_int]
        self._iw = np.zeros(max(function.sz_iw(), 1), dtype=np.int64)
        self._w = np.zeros(max(function.sz_w(), 1))
        self._arg = (ctypes.c_void_p * max(function.sz_arg(), 1))()
        self._res = (ctypes.c_void_p * max(function.sz_res(), 1))()
        for i, array in enumerate(self.inputs):
            self._arg[i] = array.ctypes.data
        for i, array in enumerate(self.outputs):
            self._res[i] = array.ctypes.data
        checkout = getattr(library, f"{name}_checkout")
        checkout.restype = ctypes.c_int
        self._release = getattr(library, f"{name}_release")
        self._release.argtypes = [ctypes.c_int]
        self._mem = checkout()
        self._entry = entry
        self._call_arguments = (
            ctypes.addressof(self._arg),
            ctypes.addressof(self._res),
            self._iw.ctypes.data,
            self._w.ctypes.data,
            self._mem,
        )

    def __call__(self) -> None:
        """Evaluate: reads :attr:`inputs`, writes :attr:`outputs` in place."""
        self._entry(*self._call_arguments)

    def __del__(self) -> None:
        release = getattr(self, "_release", None)
        if release is not None:
            release(self._mem)


def _dense_arrays(function: ca.Function) -> tuple[list[np.ndarray], list[np.ndarray]]:
    if any(not function.sparsity_in(i).is_dense() for i in range(function.n_in())) or any(
        not function.sparsity_out(i).is_dense() for i in range(function.n_out())
    ):
        raise ValueError(f"{function.name()}: buffer calls need dense inputs and outputs")
    inputs = [np.zeros(function.size2_in(i) * function.size1_in(i)) for i in range(function.n_in())]
    outputs = [
        np.zeros(function.size2_out(i) * function.size1_out(i)) for i in range(function.n_out())
    ]
    return inputs, outputs


class ThreadBuffers:
    """One caller of a shared function per thread, made on the thread's first use.

    Parameters
    ----------
    function : casadi.Function
        The function (compiled or not; uncompiled ones are evaluated under
        :data:`CASADI_LOCK`).
    library : ctypes.CDLL, optional
        The compiled library of ``function``: calls go straight to its C code
        (:class:`NativeCall`, without the GIL); else through CasADi (:class:`BufferCall`).
    """

    def __init__(self, function: ca.Function, library: ctypes.CDLL | None = None) -> None:
        self.function = function
        self.library = library if function.class_name() == "External" else None
        self._local = threading.local()

    @property
    def call(self) -> BufferCall | NativeCall:
        """This thread's caller."""
        try:
            return self._local.call
        except AttributeError:
            call: BufferCall | NativeCall
            if self.library is not None:
                call = NativeCall(self.function, self.library)
            else:
                call = BufferCall(self.function, locked=self.function.class_name() != "External")
            self._local.call = call
            return call
