"""The rod's compiled kernels: ``_native.c``, built into the extension ``_rodlib`` when the
package is installed (-O3 with strict IEEE arithmetic, no fused multiply-adds, so every CPU
gives the same bits) and loaded with ctypes. Calls release the GIL and keep no state: threads
may call concurrently.

State vector ``y`` (18,), all in the world frame:

    y[0:3]   p   position of the centreline [m]
    y[3:12]  R   rotation of the cross-section frame, row-major, R[i, j] = y[3 + 3 i + j]
    y[12:15] n   internal force: exerted by the distal part (s+) on the proximal part [N]
    y[15:18] m   internal moment, same convention [N m]

Equilibrium (Antman, *Nonlinear Problems of Elasticity*, 2nd ed., ch. 8; Rucker & Webster,
IEEE T-RO 27(6), 2011, eq. (1)-(4)) with a world-fixed distributed force f per unit length
(the tube's weight, rho A g; zero without it) and no distributed moment:

    p' = R v,  R' = R u^,  n' = -f,  m' = -p' x n
    u = B^-1 R^T m,  B = diag(E I, E I, G J)
    v = e3 (Kirchhoff)  or  v = e3 + C^-1 R^T n,  C = diag(k G A, k G A, E A) (Cosserat)

A point load (F, M) at s_i (world components, plus body components turned by R(s_i)) makes the
internal wrench jump: n(s_i+) = n(s_i-) - F, m(s_i+) = m(s_i-) - M.

Tangents ``T`` (18, nd) are carried through the same RK4 steps, so that they are the exact
derivatives of the discrete flow (explicit RK commutes with linearisation).
"""

from __future__ import annotations

import ctypes
import importlib.util
import sys
import threading
from pathlib import Path
from types import ModuleType
from typing import Any

import numpy as np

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

_lock = threading.Lock()
_state: dict[str, Any] = {}
# The extension module the build compiles _native.c into (plain C: loaded with ctypes, never
# imported).
_LIBRARY = "catheter_prbm.rod._rodlib"


def _load() -> ctypes.CDLL:
    """The installed kernels' library, with the argument types of every entry point."""
    spec = importlib.util.find_spec(_LIBRARY)
    if spec is None or not spec.origin or not Path(spec.origin).is_file():
        raise ImportError(
            f"the rod's compiled kernels ({_LIBRARY}) are not installed: install catheter-prbm "
            "with pip (pip install . or pip install -e . builds them; a C compiler is needed "
            "at install time only)"
        )
    library = ctypes.CDLL(spec.origin)
    for name, (argtypes, restype) in _SIGNATURES.items():
        function = getattr(library, name)
        function.argtypes = argtypes
        function.restype = restype
    return library


def library() -> ctypes.CDLL:
    """The compiled kernels' library (loaded once per process)."""
    with _lock:
        if "library" not in _state:
            _state["library"] = _load()
        return _state["library"]


def backend() -> ModuleType:
    """The kernels the rod solves with: this module (its library loaded)."""
    library()
    return sys.modules[__name__]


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
    """Integrate from the clamped base with base wrench ``w`` = (n(0), m(0)) to the tip.

    Parameters
    ----------
    w : ndarray, shape (6,)
        Internal force [N] and moment [N m] at s = 0 (world frame).
    nodes : ndarray, shape (N+1,)
        Step nodes, increasing from 0 to L [m]; every load point is a node.
    load_index : ndarray of int64, shape (N+1,)
        Row of the load arrays acting at each node, -1 for none. The last node is the tip.
    Fw, Mw, Fb, Mb, Db : ndarray, shape (n_loads, 3)
        World force [N], world moment [N m], body force [N], body moment [N m], magnetic dipole
        in the cross-section frame [A m^2] of each load.
    Bf : ndarray, shape (3,)
        Uniform magnetic field, world frame [T].
    fd : ndarray, shape (3,)
        Distributed force per unit length, world frame [N/m] (world-fixed: no tangent).
    binv, cinv : ndarray, shape (3,)
        Inverse bending/torsion stiffnesses [1/(N m^2)] and inverse shear/axial stiffnesses [1/N].
    cosserat : bool
        Include extension and shear.
    res : ndarray, shape (6,)
        Out: tip residual n(L-) - F_tip, m(L-) - M_tip [N, N m].
    jac : ndarray, shape (6, 6)
        Out: d res / d w.
    traj : ndarray, shape (N+1, 18) or (0, 18)
        Out, if not empty: the state at each node, after the jump of a load there.
    """
    lib = library()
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
    """Undamped Newton iterations on the base wrench ``w`` (updated in place).

    The residual is scaled component-wise by ``scale`` (6,) before its norm is taken. ``traj``
    ((N+1, 18) or empty) receives the node states of the last evaluation, the converged one.

    Returns
    -------
    status : int
        0 converged, 1 iteration limit, 2 singular Jacobian, 3 non-finite residual.
    iterations : int
    residual : float
        Scaled residual norm at return.
    """
    lib = library()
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
    """Jacobi fields of the equilibrium, integrated from the free tip to the base.

    Three fields start at the tip with a rotation variation dphi(L) = e_j (world frame) and the
    natural boundary condition of the free end (the variation of the tip wrench equals the
    variation of the applied tip load, zero for world-fixed loads); loads are linearised as they
    act (world-fixed: no variation; body-fixed: turned with dR). Along the way each field's
    rotation part y = vee(dR R^T) and its conjugate z = dm + m x y / 2 are recorded (see
    ``docs/rod.md``, stability).

    Parameters
    ----------
    y_tip : ndarray, shape (18,)
        State at the tip (before the tip load is applied, i.e. n(L-), m(L-)).
    ys, zs : ndarray, shape (N+1, 3, 3)
        Out: y and z at each node (node index as in ``nodes``), column j for field j.

    Returns
    -------
    status : int
        0, or 1 if the fields overflowed (no test to read).
    """
    lib = library()
    arrays, problem = _problem(nodes, load_index, Fw, Mw, Fb, Mb, Db, Bf, fd, binv, cinv, cosserat)
    y_tip = _vector(y_tip, 18, "y_tip")
    for array, name in ((ys, "ys"), (zs, "zs")):
        if _output(array, name).shape != (len(arrays[0]), 3, 3):
            raise ValueError(f"{name}: shape (N+1, 3, 3) expected")
    return int(lib.rod_jacobi_fields(_address(y_tip), *problem, _address(ys), _address(zs)))


def advance(y0, h, fd, binv, cinv, cosserat):  # type: ignore[no-untyped-def]
    """The state after one RK4 step of size ``h`` [m] from ``y0`` (18,), without tangents."""
    lib = library()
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
    """Winding of arg det Omega, Omega = (Y + iZ)(Y - iZ)^-1, from the tip to each node.

    For real Y, Z, det Omega = d / conj(d) with d = det(Y + i zscale Z), so arg det Omega =
    2 arg d; it is unwrapped node by node from the tip (last node, d = 1).

    Parameters
    ----------
    ys, zs : ndarray, shape (N+1, 3, 3)
        Lagrangian frame at the nodes.
    zscale : float
        Scale making Z dimensionless (L / (E I)) [1/(N m)].

    Returns
    -------
    phase : ndarray, shape (N+1,)
        Unwrapped arg det Omega at each node [rad], 0 at the tip.
    max_step : float
        Largest change of the phase between neighbouring nodes [rad].
    """
    lib = library()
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
    """Residual ``res`` (6 + 9 (S - 1),) and its Jacobian ``jac`` (square) of the multiple
    shooting unknowns, unscaled, in the layout of :func:`newton_segments`: rows per inner
    boundary (rotation, force, moment mismatch), then the tip; columns the base wrench, then
    per further segment (phi, n, m). ``traj`` as in :func:`shoot`.
    """
    lib = library()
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
    """Multiple shooting: undamped Newton on the base wrench and on the state at the start of
    every further segment, for loads whose single shooting map is too ill-conditioned.

    Segment ``i`` runs from node ``bounds[i]`` to node ``bounds[i + 1]``. Its start is the
    clamp for i = 0 (unknown: the base wrench) and otherwise an unknown rotation, internal force
    and internal moment (the position carries over: nothing depends on it). Rotations are
    updated on SO(3), R <- R exp(phi^), with phi the Newton step of the start's body-frame
    rotation. Equations: at every inner boundary, the previous segment's end state (after a
    load's jump there) equals the next start, the rotation by the axial vector of
    R_start^T R_end's skew part; at the tip, the wrench balance of :func:`shoot`. Rows and
    unknowns are scaled like :func:`newton`'s (forces by L^2 / (E I), moments by L / (E I),
    rotations by 1).

    Parameters
    ----------
    bounds : ndarray of int64, shape (S+1,)
        Node index of each segment start, and the last node; increasing, bounds[0] = 0.
    rotations : ndarray, shape (S, 9)
        Start rotations, row-major (row 0 unused: the clamp is I). Updated in place.
    wrenches : ndarray, shape (S, 6)
        Start internal force [N] and moment [N m], world frame; row 0 is the base wrench.
        Updated in place.
    Others
        As :func:`newton`.

    Returns
    -------
    status, iterations, residual
        As :func:`newton`, and 4: a spurious root (two frames at a boundary more than 90 deg
        apart). ``traj`` must not be empty. ``rotations`` and ``wrenches`` are updated in
        place.
    """
    lib = library()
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
