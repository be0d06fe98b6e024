"""Compile CasADi functions to C and call them without copies.

CasADi's virtual machine evaluates the PRBM equilibrium in ~15 us (planar) to ~140 us
(spatial) per load case, and converting NumPy arrays to ``DM`` costs ~70 ns per number: both
dwarf the arithmetic. So the hot functions are code-generated, compiled once with the system C
compiler into a cache directory (keyed by a hash of the generated code), loaded with
``casadi.external``, and evaluated through ``Function.buffer`` on NumPy arrays in place.

Without a working C compiler, or with ``CATHETER_PRBM_COMPILE=0``, the same functions run in the
virtual machine (same results, slower); a warning says so once.

Threads: a compiled function is shared, its call buffers are not. :class:`ThreadBuffers` hands
each thread its own :class:`BufferCall` (arrays and CasADi work memory) of one shared function,
as Pinocchio hands out a ``Data`` per ``Model``. The compiled C runs in CasADi's buffer call,
which releases the GIL, so threads solve in parallel. CasADi's virtual machine and IPOPT (with
MUMPS, which keeps global state) are not safe to enter from several threads at once: every
such call holds :data:`CASADI_LOCK`.
"""

from __future__ import annotations

import hashlib
import logging
import os
import shutil
import subprocess
import tempfile
import threading
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import casadi as ca
import numpy as np

logger = logging.getLogger("catheter_prbm")

_FLAGS = ("-O2", "-fPIC", "-shared")
_warned = False
# Held around every CasADi virtual-machine evaluation and IPOPT solve (see the module).
CASADI_LOCK = threading.RLock()


def cache_directory() -> Path:
    """Where compiled functions are kept: ``$CATHETER_PRBM_CACHE`` or the user cache dir."""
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


def _warn_once(message: str) -> None:
    global _warned
    if not _warned:
        logger.warning(message)
        _warned = True


def _cached_library(name: str, source: Path, compiler: str, flags: Sequence[str]) -> Path | None:
    """The shared library built from ``source`` (generated C), from the cache or compiled into
    it; None (after one warning) if compilation fails.

    The cache key hashes the CasADi version, the compiler, the flags and the code, so a changed
    function never loads a stale library. The library is compiled in the scratch directory and
    moved into the cache whole (concurrent processes may race to the same file).
    """
    code = source.read_text()
    key = hashlib.sha256(
        "\n".join([ca.CasadiMeta.version(), compiler, *flags, code]).encode()
    ).hexdigest()[:20]
    directory = cache_directory()
    library = directory / f"{name}_{key}.so"
    if library.exists():
        return library
    try:
        directory.mkdir(parents=True, exist_ok=True)
        partial = source.parent / library.name
        subprocess.run(
            [compiler, *flags, str(source), "-o", str(partial), "-lm"],
            check=True,
            capture_output=True,
            text=True,
        )
        staged = directory / f".{library.name}.{os.getpid()}"
        shutil.copyfile(partial, staged)
        os.replace(staged, library)
    except (OSError, subprocess.CalledProcessError) as error:
        detail = getattr(error, "stderr", "") or str(error)
        _warn_once(
            f"compiling {name} with {compiler} failed ({detail.strip()[:200]}); running in "
            "CasADi's virtual machine"
        )
        return None
    return library


def compile_functions(name: str, functions: Sequence[ca.Function]) -> dict[str, ca.Function]:
    """Compiled versions of ``functions`` (by name), or the functions themselves as fallback.

    Parameters
    ----------
    name : str
        Stem of the generated C file.
    functions : sequence of casadi.Function
        Code-generatable functions with distinct names.
    """
    compiler = _compiler()
    if compiler is None:
        _warn_once(
            "no C compiler (or CATHETER_PRBM_COMPILE=0): PRBM statics and NLPs run in CasADi's "
            "virtual machine, ~2-10x slower"
        )
        return {f.name(): f for f in functions}
    with tempfile.TemporaryDirectory() as scratch:
        source = Path(scratch) / f"{name}.c"
        generator = ca.CodeGenerator(source.name, {"with_header": False})
        for function in functions:
            generator.add(function)
        generator.generate(scratch + os.sep)
        library = _cached_library(name, source, compiler, _FLAGS)
    if library is None:
        return {f.name(): f for f in functions}
    return {f.name(): ca.external(f.name(), str(library)) for f in functions}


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
        self.inputs = [
            np.zeros(function.size2_in(i) * function.size1_in(i)) for i in range(function.n_in())
        ]
        self.outputs = [
            np.zeros(function.size2_out(i) * function.size1_out(i)) for i in range(function.n_out())
        ]
        if any(not function.sparsity_in(i).is_dense() for i in range(function.n_in())) or any(
            not function.sparsity_out(i).is_dense() for i in range(function.n_out())
        ):
            raise ValueError(f"{function.name()}: buffer calls need dense inputs and outputs")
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


class ThreadBuffers:
    """One :class:`BufferCall` of a shared function per thread, made on the thread's first use.

    Parameters
    ----------
    function : casadi.Function
        The function (compiled or not; uncompiled ones are evaluated under
        :data:`CASADI_LOCK`).
    """

    def __init__(self, function: ca.Function) -> None:
        self.function = function
        self._local = threading.local()
        self._virtual = function.class_name() != "External"

    @property
    def call(self) -> BufferCall:
        """This thread's buffers."""
        try:
            return self._local.call
        except AttributeError:
            call = BufferCall(self.function, locked=self._virtual)
            self._local.call = call
            return call
