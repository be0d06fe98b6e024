"""The rod's kernels compiled from C (``_native.c``), with the numba kernels' signatures.

A first run used to spend ~15 s on one core compiling the rod's numba kernels before its first
solve. The same kernels in C compile in ~0.4 s, once per machine, into the cache the
PRBM statics use (:func:`catheter_prbm.prbm._compile.cache_directory`, keyed by the code, the
compiler, its flags and the CPU; written whole, one compiler per library across processes).
They follow the numba kernels' operation order under strict IEEE flags (no fused
multiply-adds), so every kernel gives the same bits as its numba version (tested, and fuzzed
on 63,000 cases).

:func:`backend` returns this module, or :mod:`catheter_prbm.rod._kernels` (numba) when there
is no C compiler, ``CATHETER_PRBM_COMPILE=0`` is set or ``CATHETER_PRBM_ROD_KERNELS=numba``
asks for it. Calls release the GIL (ctypes) and keep no state: threads may call concurrently.
"""

from __future__ import annotations

import ctypes
import os
import tempfile
import threading
from pathlib import Path
from types import ModuleType
from typing import Any

import numpy as np

from ..prbm import _compile

_SOURCE = Path(__file__).with_name("_native.c")
_P = ctypes.c_void_p
_I = ctypes.c_int64
_D = ctypes.c_double
_PROBLEM = [_P, _I, _P, _P, _P, _P, _P, _P, _P, _P, _P, _P, _I]  # nodes .. cosserat
_SIGNATURES: dict[str, tuple[list[Any], Any]] = {
    "rod_shoot": ([_P, *_PROBLEM, _P, _P, _P, _I], _I),
    "rod_newton": ([_P, *_PROBLEM, _P, _D, _I, _P, _I, _P], _I),
    "rod_jacobi_fields": ([_P, *_PROBLEM, _P, _P], _I),
    "rod_advance": ([_P, _D, _P, _P, _P, _I, _P], _I),
    "rod_cayley_phase": ([_P, _P, _I, _D, _P], _D),
    "rod_shoot_segments": ([_P, _I, _P, _P, *_PROBLEM, _P, _P, _P, _I], _I),
    "rod_newton_segments": ([_P, _I, _P, _P, *_PROBLEM, _P, _D, _I, _P, _P], _I),
}

# Compiler flags. -O1 compiles in ~0.4 s where -O3 -march=native takes ~1.7 s, for solves
# ~1.4x slower (Table II's 30 rod solves: 76 against 55 ms, measured; -O2 is no faster than
# -O1): the first run of a command waits on the compile, and the rod solves of a command take
# tens of milliseconds. Strict IEEE as the statics' (no fused multiply-adds), so every flag set
# gives the same bits (measured for -O1, -O2, -O3 -march=native, each with
# -ffp-contract=off). $CATHETER_PRBM_CFLAGS replaces the optimisation flags, as for the statics.
# -ffp-contract=off is added to any flags ($CATHETER_PRBM_CFLAGS, the portable fallback): a
# compiler that fuses multiply-adds (clang by default, gcc with -march on FMA CPUs) would give
# other bits than numba (measured with "-O3 -march=native" alone).
_STRICT = "-ffp-contract=off"
_ROD_FLAGS: tuple[str, ...] = ("-O1", _STRICT, "-fPIC", "-shared")

_lock = threading.Lock()
_state: dict[str, Any] = {}
# What the rod runs on when its library cannot be built (the compile warning says so).
_FALLBACK = "the rod runs on its numba kernels (the same equilibria, slower to start)"


def _load() -> ctypes.CDLL | None:
    """The compiled library (built into the cache on first use), or None without a compiler
    or when it fails to build (after one warning)."""
    compiler = _compile._compiler()
    if compiler is None:
        return None
    with tempfile.TemporaryDirectory() as scratch:
        source = Path(scratch) / _SOURCE.name  # the compiler writes next to its source
        source.write_text(_SOURCE.read_text())
        flags = _ROD_FLAGS
        if os.environ.get("CATHETER_PRBM_CFLAGS"):
            flags = (*_compile._flags(), _STRICT)
        path = _compile._cached_library("rod_kernels", source, compiler, flags, _FALLBACK)
        portable = (*_compile._PORTABLE_FLAGS, _STRICT)
        if path is None and flags != portable:
            path = _compile._cached_library("rod_kernels", source, compiler, portable, _FALLBACK)
    if path is None:
        return None
    library = _compile.load_library(path)
    for name, (argtypes, restype) in _SIGNATURES.items():
        function = getattr(library, name)
        function.argtypes = argtypes
        function.restype = restype
    return library


def library() -> ctypes.CDLL | None:
    """The compiled kernels' library (loaded once per process), None if unavailable."""
    with _lock:
        if "library" not in _state:
            _state["library"] = _load()
        return _state["library"]


def uses_numba() -> bool:
    """Whether the rod will solve with the numba kernels, as far as is known without building
    the C library: they are asked for, or there is no C compiler."""
    return (
        os.environ.get("CATHETER_PRBM_ROD_KERNELS", "c") == "numba" or _compile._compiler() is None
    )


# The settings the choice of kernels depends on (read on each call, so that a change takes
# effect), and the choice made for each: finding the compiler costs ~25 us (shutil.which),
# ten times a kernel call's own overhead.
_CHOICE_ENVIRONMENT = ("CATHETER_PRBM_ROD_KERNELS", "CATHETER_PRBM_COMPILE", "CC", "PATH")
_choices: dict[tuple[str | None, ...], ModuleType] = {}


def backend() -> ModuleType:
    """The kernels the rod solves with: this module when its C library is available, else the
    numba kernels (``CATHETER_PRBM_ROD_KERNELS=numba`` chooses them)."""
    key = tuple(os.environ.get(name) for name in _CHOICE_ENVIRONMENT)
    choice = _choices.get(key)
    if choice is None:
        if uses_numba() or library() is None:
            from . import _kernels

            choice = _kernels
        else:
            import sys

            choice = sys.modules[__name__]
        _choices[key] = choice
    return choice


def _address(array: np.ndarray) -> int:
    return array.__array_interface__["data"][0]


def _input(array: Any, dtype: type = np.float64) -> np.ndarray:
    return np.ascontiguousarray(array, dtype=dtype)


def _output(array: np.ndarray, name: str) -> np.ndarray:
    if array.dtype != np.float64 or not array.flags.c_contiguous or not array.flags.writeable:
        raise ValueError(f"{name}: a writeable C-contiguous float64 array expected")
    return array


def _vector(array: Any, size: int, name: str) -> np.ndarray:
    """``array`` as C-contiguous float64 of shape (size,), else ValueError."""
    result = _input(array)
    if result.shape != (size,):
        raise ValueError(f"{name}: shape ({size},) expected, got {result.shape}")
    return result


def _trajectory(traj: np.ndarray, nodes: np.ndarray, required: bool = False) -> int:
    """Check ``traj`` (N+1, 18), or (0, 18) if not ``required``: 1 if it is to be filled."""
    _output(traj, "traj")
    store = int(traj.shape[0] > 0) if not required else 1
    if store and traj.shape != (len(nodes), 18):
        expected = "(N+1, 18)" if required else "(N+1, 18) or (0, 18)"
        raise ValueError(f"traj: shape {expected} expected")
    return store


def _problem(
    nodes: Any,
    load_index: Any,
    Fw: Any,
    Mw: Any,
    Fb: Any,
    Mb: Any,
    Db: Any,
    Bf: Any,
    fd: Any,
    binv: Any,
    cinv: Any,
    cosserat: Any,
) -> tuple[list[np.ndarray], list[Any]]:
    """The problem's arrays (kept alive by the caller) and their C arguments."""
    nodes = _input(nodes)
    if nodes.ndim != 1 or len(nodes) < 1:
        raise ValueError("nodes: a 1-D array of at least one node expected")
    if np.asarray(load_index).dtype.kind not in "iu":
        raise ValueError("load_index: integers expected")
    index = _input(load_index, np.int64)
    if index.shape != nodes.shape:
        raise ValueError("load_index: one entry per node expected")
    loads = [_input(a) for a in (Fw, Mw, Fb, Mb, Db)]
    rows = loads[0].shape[0] if loads[0].ndim == 2 else -1
    if any(a.shape != (rows, 3) for a in loads):
        raise ValueError("Fw, Mw, Fb, Mb, Db: the same shape (n_loads, 3) expected")
    if len(index) and (index.min() < -1 or index.max() >= rows):
        raise ValueError(f"load_index: values in [-1, {rows}) expected")
    rest = [
        _vector(a, 3, name)
        for a, name in zip((Bf, fd, binv, cinv), ("Bf", "fd", "binv", "cinv"), strict=True)
    ]
    arrays = [nodes, index, *loads, *rest]
    pointers = [_address(nodes), len(nodes), *(_address(a) for a in arrays[1:])]
    return arrays, [*pointers, int(bool(cosserat))]


def shoot(w, nodes, load_index, Fw, Mw, Fb, Mb, Db, Bf, fd, binv, cinv, cosserat, res, jac, traj):  # type: ignore[no-untyped-def]
    """As :func:`catheter_prbm.rod._kernels.shoot`."""
    lib = library()
    assert lib is not None
    arrays, problem = _problem(nodes, load_index, Fw, Mw, Fb, Mb, Db, Bf, fd, binv, cinv, cosserat)
    w = _vector(w, 6, "w")
    out = [_output(res, "res"), _output(jac, "jac"), traj]
    if res.shape != (6,) or jac.shape != (6, 6):
        raise ValueError("res, jac: shapes (6,), (6, 6) expected")
    store = _trajectory(traj, arrays[0])
    lib.rod_shoot(_address(w), *problem, *(_address(a) for a in out), store)


def newton(  # type: ignore[no-untyped-def]
    w,
    nodes,
    load_index,
    Fw,
    Mw,
    Fb,
    Mb,
    Db,
    Bf,
    fd,
    binv,
    cinv,
    cosserat,
    scale,
    tol,
    max_iter,
    traj,
):
    """As :func:`catheter_prbm.rod._kernels.newton` (``w`` updated in place)."""
    lib = library()
    assert lib is not None
    arrays, problem = _problem(nodes, load_index, Fw, Mw, Fb, Mb, Db, Bf, fd, binv, cinv, cosserat)
    if _output(w, "w").shape != (6,):
        raise ValueError("w: shape (6,) expected")
    store = _trajectory(traj, arrays[0])
    scale = _vector(scale, 6, "scale")
    out = np.empty(2)
    status = lib.rod_newton(
        _address(w),
        *problem,
        _address(scale),
        float(tol),
        int(max_iter),
        _address(traj),
        store,
        _address(out),
    )
    return int(status), int(out[0]), float(out[1])


def jacobi_fields(  # type: ignore[no-untyped-def]
    y_tip, nodes, load_index, Fw, Mw, Fb, Mb, Db, Bf, fd, binv, cinv, cosserat, ys, zs
):
    """As :func:`catheter_prbm.rod._kernels.jacobi_fields`: 0, or 1 if the fields overflowed."""
    lib = library()
    assert lib is not None
    arrays, problem = _problem(nodes, load_index, Fw, Mw, Fb, Mb, Db, Bf, fd, binv, cinv, cosserat)
    y_tip = _vector(y_tip, 18, "y_tip")
    for array, name in ((ys, "ys"), (zs, "zs")):
        if _output(array, name).shape != (len(arrays[0]), 3, 3):
            raise ValueError(f"{name}: shape (N+1, 3, 3) expected")
    return int(lib.rod_jacobi_fields(_address(y_tip), *problem, _address(ys), _address(zs)))


def advance(y0, h, fd, binv, cinv, cosserat):  # type: ignore[no-untyped-def]
    """As :func:`catheter_prbm.rod._kernels.advance`."""
    lib = library()
    assert lib is not None
    arrays = [_vector(y0, 18, "y0"), *(_vector(a, 3, "fd, binv, cinv") for a in (fd, binv, cinv))]
    y = np.empty(18)
    lib.rod_advance(
        *(_address(a) for a in arrays[:1]),
        float(h),
        *(_address(a) for a in arrays[1:]),
        int(bool(cosserat)),
        _address(y),
    )
    return y


def cayley_phase(ys, zs, zscale):  # type: ignore[no-untyped-def]
    """As :func:`catheter_prbm.rod._kernels.cayley_phase`."""
    lib = library()
    assert lib is not None
    ys = _input(ys)
    zs = _input(zs)
    if ys.shape != zs.shape or ys.ndim != 3 or ys.shape[1:] != (3, 3):
        raise ValueError("ys, zs: the same shape (N+1, 3, 3) expected")
    phase = np.empty(len(ys))
    max_step = lib.rod_cayley_phase(
        _address(ys), _address(zs), len(ys), float(zscale), _address(phase)
    )
    return phase, float(max_step)


def _segments(
    bounds: Any, rotations: np.ndarray, wrenches: np.ndarray, nodes: Any
) -> tuple[np.ndarray, int]:
    if np.asarray(bounds).dtype.kind not in "iu":
        raise ValueError("bounds: integers expected")
    bounds = _input(bounds, np.int64)
    count = len(bounds) - 1
    if (
        bounds.ndim != 1
        or count < 1
        or rotations.shape != (count, 9)
        or wrenches.shape
        != (
            count,
            6,
        )
    ):
        raise ValueError("bounds, rotations, wrenches: shapes (S+1,), (S, 9), (S, 6) expected")
    last = len(np.asarray(nodes)) - 1
    if bounds[0] != 0 or bounds[-1] != last or np.any(np.diff(bounds) <= 0):
        raise ValueError(f"bounds: increasing node indices from 0 to {last} expected")
    return bounds, count


def shoot_segments(  # type: ignore[no-untyped-def]
    bounds,
    rotations,
    wrenches,
    nodes,
    load_index,
    Fw,
    Mw,
    Fb,
    Mb,
    Db,
    Bf,
    fd,
    binv,
    cinv,
    cosserat,
    res,
    jac,
    traj,
):
    """As :func:`catheter_prbm.rod._kernels.shoot_segments`."""
    lib = library()
    assert lib is not None
    rotations = _input(rotations)
    wrenches = _input(wrenches)
    bounds, count = _segments(bounds, rotations, wrenches, nodes)
    arrays, problem = _problem(nodes, load_index, Fw, Mw, Fb, Mb, Db, Bf, fd, binv, cinv, cosserat)
    n = 6 + 9 * (count - 1)
    if _output(res, "res").shape != (n,) or _output(jac, "jac").shape != (n, n):
        raise ValueError(f"res, jac: shapes ({n},), ({n}, {n}) expected")
    store = _trajectory(traj, arrays[0])
    lib.rod_shoot_segments(
        _address(bounds),
        count,
        _address(rotations),
        _address(wrenches),
        *problem,
        _address(res),
        _address(jac),
        _address(traj),
        store,
    )


def newton_segments(  # type: ignore[no-untyped-def]
    bounds,
    rotations,
    wrenches,
    nodes,
    load_index,
    Fw,
    Mw,
    Fb,
    Mb,
    Db,
    Bf,
    fd,
    binv,
    cinv,
    cosserat,
    scale,
    tol,
    max_iter,
    traj,
):
    """As :func:`catheter_prbm.rod._kernels.newton_segments` (``rotations`` and ``wrenches``
    updated in place)."""
    lib = library()
    assert lib is not None
    _output(rotations, "rotations")
    _output(wrenches, "wrenches")
    bounds, count = _segments(bounds, rotations, wrenches, nodes)
    arrays, problem = _problem(nodes, load_index, Fw, Mw, Fb, Mb, Db, Bf, fd, binv, cinv, cosserat)
    _trajectory(traj, arrays[0], required=True)
    scale = _vector(scale, 6, "scale")
    out = np.empty(2)
    status = lib.rod_newton_segments(
        _address(bounds),
        count,
        _address(rotations),
        _address(wrenches),
        *problem,
        _address(scale),
        float(tol),
        int(max_iter),
        _address(traj),
        _address(out),
    )
    if status < 0:
        raise MemoryError("rod multiple shooting: no memory for the Newton matrices")
    return int(status), int(out[0]), float(out[1])
