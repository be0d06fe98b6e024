"""The PRBM equilibrium loop in C: the direct Newton solve, its acceptance and the load
continuation of :class:`~catheter_prbm.prbm.statics.PrbmStatics`, case by case, compiled into the
same library as the CasADi ``equilibrium`` function it calls.

In Python, a batch advanced all its continued cases together, one padded compiled map per
round, with NumPy bookkeeping between rounds; a single continued case paid that per round. Here
every case runs its own loop in C, with no padding and nothing between steps, and the rules are
the same, line for line (``statics.PrbmStatics._continuation`` documents them). One thing stays
in Python: when a tangent is not symmetric and its symmetric part is not positive definite, the
stability test needs eigenvalues; the driver stops that case with status ``DEFER`` and Python
solves it the earlier way.

Thread safety: the compiled function is shared; each thread calls it with work arrays of its own
(:class:`Driver` keeps them per thread, as :class:`~._compile.ThreadBuffers` does).
"""

from __future__ import annotations

import ctypes
import threading
from typing import Any

import casadi as ca
import numpy as np

# Status per case (out[:, 0]).
FAILED, CONVERGED, DEFER = 0.0, 1.0, 2.0
# The batch's per-case outputs (``Driver.solve``'s ``out`` columns, as ``prbm_drive`` writes
# them): status, |rho|_inf, stability margin, continued (0/1), continuation steps, load fraction.
BATCH_STATUS, BATCH_RESIDUAL, BATCH_MARGIN, BATCH_CONTINUED, BATCH_STEPS, BATCH_FRACTION = range(6)
OUT_WIDTH = 6
# One case's output (``Driver.solve_pose``, as ``prbm_solve_pose`` writes it): status,
# |rho|_inf, stability margin, symmetric tangent (0/1), stable (0/1), continued (0/1),
# continuation steps, load fraction, the continuation's last margin; then from POSE_ANGLES the
# angles (n_dofs), the points' positions (3 n_points) and rotations (9 n_points, column-major
# blocks): see pose_slices.
(
    POSE_STATUS,
    POSE_RESIDUAL,
    POSE_MARGIN,
    POSE_SYMMETRIC,
    POSE_STABLE,
    POSE_CONTINUED,
    POSE_STEPS,
    POSE_FRACTION,
    POSE_PATH_MARGIN,
    POSE_ANGLES,
) = range(10)


def pose_slices(n_dofs: int, n_points: int) -> tuple[slice, slice, slice]:
    """Where one case's angles, positions and rotations lie in ``Driver.solve_pose``'s output."""
    positions = POSE_ANGLES + n_dofs
    rotations = positions + 3 * n_points
    return (
        slice(POSE_ANGLES, positions),
        slice(positions, rotations),
        slice(rotations, rotations + 9 * n_points),
    )


_TEMPLATE = r"""
/* ---- catheter-prbm: equilibrium loop (prbm/_driver.py) ---- */
#include <math.h>
#define PRBM_ND @nd@
#define PRBM_NPTS @n_points@
#define PRBM_NP @n_parameters@
#define PRBM_NL @n_loads@
#define PRBM_SZ_ARG @sz_arg@
#define PRBM_SZ_RES @sz_res@
#define PRBM_TOL @tolerance@
#define PRBM_MARGIN @margin@
#define PRBM_TRUST @trust@
#define PRBM_MAX_STEP @max_step@
#define PRBM_MIN_STEP @min_step@
#define PRBM_MAX_ROUNDS @max_rounds@

typedef int (*prbm_equilibrium_t)(const casadi_real**, casadi_real**, casadi_int*, casadi_real*,
                                  int);

/* One Newton solve from q0 with parameters p (equilibrium, or equilibrium_poses when positions
   is not NULL: then the points' positions and rotations are written too). Returns 1 (a
   result) or 2 (defer: a non-symmetric tangent whose symmetric part is not positive definite,
   where eigenvalues decide). Sets q, the residual, stable, the margin, symmetric and on_path as
   the Python batch path does. */
static int prbm_newton(prbm_equilibrium_t f, const casadi_real* q0, const casadi_real* p,
                       casadi_real* q, casadi_real* residual, int* stable, casadi_real* margin,
                       int* symmetric, int* on_path, casadi_real* positions,
                       casadi_real* rotations, casadi_int* iw, casadi_real* w, int mem) {
  const casadi_real* arg[PRBM_SZ_ARG];
  casadi_real* res[PRBM_SZ_RES];
  casadi_real rho[PRBM_ND], tangent[PRBM_ND * PRBM_ND], pivots[PRBM_ND], asym[1], summary[5];
  int i, definite = 1, finite_pivots = 1, finite_tangent = 1;
  casadi_real smallest = INFINITY, size, moved;
  for (i = 0; i < PRBM_SZ_ARG; ++i) arg[i] = 0;
  for (i = 0; i < PRBM_SZ_RES; ++i) res[i] = 0;
  arg[0] = q0; arg[1] = p;
  res[0] = q; res[1] = rho; res[2] = tangent; res[3] = pivots; res[4] = asym; res[5] = summary;
  res[6] = positions; res[7] = rotations;
  f(arg, res, iw, w, mem);
  *residual = 0.0;
  for (i = 0; i < PRBM_ND; ++i) {
    casadi_real a = fabs(rho[i]);
    if (!(a <= *residual)) *residual = a; /* NaN propagates */
  }
  if (!isfinite(*residual)) *residual = INFINITY;
  size = 0.0;
  for (i = 0; i < PRBM_ND * PRBM_ND; ++i) {
    if (!isfinite(tangent[i])) finite_tangent = 0;
    else if (fabs(tangent[i]) > size) size = fabs(tangent[i]);
  }
  for (i = 0; i < PRBM_ND; ++i) {
    if (!(pivots[i] > PRBM_MARGIN)) definite = 0;
    if (!isfinite(pivots[i])) finite_pivots = 0;
    else if (pivots[i] < smallest) smallest = pivots[i];
  }
  *margin = finite_pivots ? smallest : -INFINITY;
  *stable = definite;
  *symmetric = asym[0] <= 1e-10 * (size > 1.0 ? size : 1.0);
  if (!definite && !*symmetric && finite_tangent) return 2;
  moved = 0.0;
  for (i = 0; i < PRBM_ND; ++i) {
    casadi_real d = fabs(q[i] - q0[i]);
    if (!(d <= moved)) moved = d;
  }
  *on_path = (summary[4] > 0.0) || (moved <= 1e-12);
  return 1;
}

static casadi_real prbm_jump(const casadi_real* a, const casadi_real* b) {
  casadi_real jump = 0.0;
  int i;
  for (i = 0; i < PRBM_ND; ++i) {
    casadi_real d = fabs(a[i] - b[i]);
    if (!(d <= jump)) jump = d; /* NaN propagates */
  }
  return jump;
}

/* Load continuation of one case from the unloaded state (PrbmStatics._continuation's rules).
   Returns 1 (reached the full load: q holds the angles), 0 (failed) or 2 (defer). */
static int prbm_continue(prbm_equilibrium_t f, const casadi_real* pc, casadi_real* q,
                         casadi_real* residual_out, casadi_real* margin_out, int* steps_out,
                         casadi_real* factor_out, casadi_int* iw, casadi_real* w, int mem) {
  casadi_real previous[PRBM_ND], guess[PRBM_ND], angles[PRBM_ND], ps[PRBM_NP + PRBM_NL];
  casadi_real residual, margin, factor = 0.0, step = 0.25, previous_step = 0.25;
  int stable, symmetric, on_path, have_previous = 0, steps = 0, i, r;
  *residual_out = 0.0;
  *margin_out = INFINITY;
  for (i = 0; i < PRBM_ND; ++i) { q[i] = 0.0; previous[i] = 0.0; }
  for (i = 0; i < PRBM_NP; ++i) ps[i] = pc[i];
  for (r = 0; r < PRBM_MAX_ROUNDS; ++r) {
    casadi_real target = factor + step < 1.0 ? factor + step : 1.0;
    casadi_real h = target - factor;
    casadi_real ratio = have_previous ? h / previous_step : 0.0;
    int ok;
    for (i = 0; i < PRBM_ND; ++i) guess[i] = q[i] + (q[i] - previous[i]) * ratio;
    for (i = 0; i < PRBM_NL; ++i) ps[PRBM_NP + i] = target * pc[PRBM_NP + i];
    if (prbm_newton(f, guess, ps, angles, &residual, &stable, &margin, &symmetric, &on_path, 0,
                    0, iw, w, mem) == 2) return 2;
    ok = residual <= PRBM_TOL && stable && prbm_jump(angles, guess) <= PRBM_MAX_STEP && on_path;
    ++steps;
    if (ok) {
      for (i = 0; i < PRBM_ND; ++i) { previous[i] = q[i]; q[i] = angles[i]; }
      have_previous = 1;
      factor = target; previous_step = h;
      *residual_out = residual; *margin_out = margin;
      step = 2.0 * h < 0.5 ? 2.0 * h : 0.5;
      if (factor >= 1.0) break;
    } else {
      step = 0.5 * h;
      if (step < PRBM_MIN_STEP) break;
    }
  }
  *steps_out = steps;
  *factor_out = factor;
  return factor >= 1.0;
}

/* count cases: warm starts q0 (count, ND), parameters and combined loads p (count, NP + NL).
   direct: try Newton from q0 first. Writes q_out (count, ND) and out (count, 6): status,
   residual, margin, continued, steps, load fraction. */
CASADI_SYMBOL_EXPORT int prbm_drive(void* function, casadi_int count, casadi_int direct,
                                    const casadi_real* q0, const casadi_real* p,
                                    casadi_real* q_out, casadi_real* out, casadi_int* iw,
                                    casadi_real* w, int mem) {
  prbm_equilibrium_t f = (prbm_equilibrium_t)function;
  casadi_int c;
  int i;
  for (c = 0; c < count; ++c) {
    const casadi_real* qc = q0 + c * PRBM_ND;
    const casadi_real* pc = p + c * (PRBM_NP + PRBM_NL);
    casadi_real* qo = q_out + c * PRBM_ND;
    casadi_real* oc = out + c * 6;
    casadi_real angles[PRBM_ND], residual, margin, factor = 0.0;
    int stable, symmetric, on_path, steps = 0, status;
    if (direct) {
      status = prbm_newton(f, qc, pc, angles, &residual, &stable, &margin, &symmetric, &on_path,
                           0, 0, iw, w, mem);
      if (status == 2) { oc[0] = 2.0; continue; }
      if (residual <= PRBM_TOL && stable && prbm_jump(angles, qc) <= PRBM_TRUST && on_path) {
        for (i = 0; i < PRBM_ND; ++i) qo[i] = angles[i];
        oc[0] = 1.0; oc[1] = residual; oc[2] = margin; oc[3] = 0.0; oc[4] = 0.0; oc[5] = 1.0;
        continue;
      }
    }
    status = prbm_continue(f, pc, angles, &residual, &margin, &steps, &factor, iw, w, mem);
    if (status == 2) { oc[0] = 2.0; continue; }
    for (i = 0; i < PRBM_ND; ++i) qo[i] = status ? angles[i] : NAN;
    oc[0] = status; oc[1] = status ? residual : INFINITY; oc[2] = margin;
    oc[3] = 1.0; oc[4] = (casadi_real)steps; oc[5] = factor;
  }
  return 0;
}

/* One case with the frame poses (the function is equilibrium_poses). out: status, residual,
   margin, symmetric, stable, continued, steps, load fraction, the continuation's margin, then
   the angles (ND), the points' positions (3 NPTS) and rotations (9 NPTS, as the function
   writes them). A continued root is solved once more from itself for its poses and stability,
   as PrbmStatics.solve does. */
CASADI_SYMBOL_EXPORT int prbm_solve_pose(void* function, const casadi_real* q0,
                                         const casadi_real* p, casadi_real* out, casadi_int* iw,
                                         casadi_real* w, int mem) {
  prbm_equilibrium_t f = (prbm_equilibrium_t)function;
  casadi_real* angles = out + 9;
  casadi_real* positions = angles + PRBM_ND;
  casadi_real* rotations = positions + 3 * PRBM_NPTS;
  casadi_real residual, margin, again, factor = 0.0, q[PRBM_ND], root[PRBM_ND];
  int stable, symmetric, on_path, steps = 0, status, i;
  status = prbm_newton(f, q0, p, angles, &residual, &stable, &margin, &symmetric, &on_path,
                       positions, rotations, iw, w, mem);
  if (status == 2) { out[0] = 2.0; return 0; }
  if (residual <= PRBM_TOL && stable && prbm_jump(angles, q0) <= PRBM_TRUST && on_path) {
    out[0] = 1.0; out[1] = residual; out[2] = margin; out[3] = symmetric; out[4] = stable;
    out[5] = 0.0; out[6] = 0.0; out[7] = 1.0; out[8] = margin;
    return 0;
  }
  status = prbm_continue(f, p, q, &residual, &out[8], &steps, &factor, iw, w, mem);
  out[5] = 1.0; out[6] = (casadi_real)steps; out[7] = factor;
  if (status != 1) { out[0] = status; out[1] = INFINITY; return 0; }
  /* the continued root once more, for its poses and stability (its residual: the path's) */
  if (prbm_newton(f, q, p, root, &again, &stable, &margin, &symmetric, &on_path, positions,
                  rotations, iw, w, mem) == 2) { out[0] = 2.0; return 0; }
  for (i = 0; i < PRBM_ND; ++i) angles[i] = q[i];
  out[0] = 1.0; out[1] = residual; out[2] = margin; out[3] = symmetric; out[4] = stable;
  return 0;
}
"""


def driver_source(
    function: ca.Function, poses: ca.Function, n_parameters: int, constants: dict[str, float]
) -> str:
    """The C of :data:`_TEMPLATE` for the kernel's ``equilibrium`` and ``equilibrium_poses``
    functions (their sizes) and the statics' constants (``tolerance``, ``margin``, ``trust``,
    ``max_step``, ``min_step``, ``max_rounds``)."""
    values = {
        "nd": function.size1_in(0),
        "n_points": poses.numel_out(6) // 3,
        "n_parameters": n_parameters,
        "n_loads": function.size1_in(1) - n_parameters,
        "sz_arg": max(function.sz_arg(), poses.sz_arg(), 2),
        "sz_res": max(function.sz_res(), poses.sz_res(), 8),
        **constants,
    }
    source = _TEMPLATE
    for name, value in values.items():
        source = source.replace(f"@{name}@", repr(value))
    if "@" in source:
        raise ValueError(
            f"driver_source: unfilled placeholder in {source[source.index('@') :][:40]}"
        )
    return source


class Driver:
    """Caller of ``prbm_drive`` and ``prbm_solve_pose`` in a compiled library, with per-thread
    work arrays and memory slots.

    Parameters
    ----------
    function, poses : casadi.Function
        The compiled (External) ``equilibrium`` and ``equilibrium_poses`` functions of that
        library (sizes).
    library : ctypes.CDLL
        The library, which holds the driver and both functions.
    """

    def __init__(self, function: ca.Function, poses: ca.Function, library: ctypes.CDLL) -> None:
        self.n_dofs = function.size1_in(0)
        self.width = function.size1_in(1)
        self.n_points = poses.numel_out(6) // 3
        self._sizes = (
            max(function.sz_iw(), poses.sz_iw(), 1),
            max(function.sz_w(), poses.sz_w(), 1),
        )
        self._entry = library.prbm_drive
        self._entry.restype = ctypes.c_int
        self._entry.argtypes = [ctypes.c_void_p, ctypes.c_longlong, ctypes.c_longlong]
        self._entry.argtypes += [ctypes.c_void_p] * 6 + [ctypes.c_int]
        self._pose_entry = library.prbm_solve_pose
        self._pose_entry.restype = ctypes.c_int
        self._pose_entry.argtypes = [ctypes.c_void_p] * 6 + [ctypes.c_int]
        self._slots: dict[str, tuple[int, Any, Any]] = {}
        for name in ("equilibrium", "equilibrium_poses"):
            checkout = getattr(library, f"{name}_checkout")
            checkout.restype = ctypes.c_int
            release = getattr(library, f"{name}_release")
            release.argtypes = [ctypes.c_int]
            address = ctypes.cast(getattr(library, name), ctypes.c_void_p).value or 0
            self._slots[name] = (address, checkout, release)
        self._local = threading.local()

    def _work(self, name: str = "equilibrium") -> tuple[int, _Work]:
        """This thread's work arrays and memory slot for function ``name``, and its address
        (made on the thread's first call; looked up as an attribute: this is the hot path)."""
        try:
            return getattr(self._local, name)
        except AttributeError:
            address, checkout, release = self._slots[name]
            size = POSE_ANGLES + self.n_dofs + 12 * self.n_points
            work = _Work(self._sizes, checkout, release, self.n_dofs, self.width, size)
            setattr(self._local, name, (address, work))
            return address, work

    def solve_pose(self, q0: np.ndarray, parameters: np.ndarray, loads: np.ndarray) -> np.ndarray:
        """One case with its frame poses (``prbm_solve_pose``) from ``q0`` (n_dofs,) [rad],
        ``parameters`` [r, k] and combined ``loads``: the output array, shape (9 + n_dofs + 12
        n_points,): status, residual, margin, symmetric, stable, continued, steps, load
        fraction, the continuation's margin, angles [rad], positions [m] (n_points, 3),
        rotations (3 x 3 column-major blocks). A fresh array: views of it may be kept.

        The inputs are copied into this thread's buffers, whose addresses are computed once
        (``ndarray.ctypes`` costs ~2.5 us per access: more than the call's Python rest)."""
        address, work = self._work("equilibrium_poses")
        work.q[:] = q0
        split = len(parameters)
        work.p[:split] = parameters
        work.p[split:] = loads
        self._pose_entry(address, *work.addresses)
        return work.out.copy()

    def solve(
        self, q0: np.ndarray, p: np.ndarray, direct: bool = True
    ) -> tuple[np.ndarray, np.ndarray]:
        """Every case: angles (M, n_dofs) [rad] and outputs (M, OUT_WIDTH) (see module).

        Parameters
        ----------
        q0 : ndarray, shape (M, n_dofs)
            Warm starts [rad] (the direct solve's; continuation starts unloaded).
        p : ndarray, shape (M, n_parameters + n_loads)
            Parameters and combined loads per case.
        direct : bool
            Try Newton from ``q0`` before continuation.
        """
        q0 = np.ascontiguousarray(q0, dtype=float)
        p = np.ascontiguousarray(p, dtype=float)
        count = len(q0)
        angles = np.empty((count, self.n_dofs))
        out = np.zeros((count, OUT_WIDTH))
        address, work = self._work()
        self._entry(
            address,
            count,
            int(direct),
            q0.ctypes.data,
            p.ctypes.data,
            angles.ctypes.data,
            out.ctypes.data,
            *work.addresses[3:],  # iw, w, mem
        )
        return angles, out


class _Work:
    """One thread's work arrays, call buffers and memory slot of a compiled function (released
    with it); ``addresses`` are the single-case call's pointer arguments after the function."""

    def __init__(
        self, sizes: tuple[int, int], checkout: Any, release: Any, nd: int, width: int, out: int
    ) -> None:
        self.iw = np.zeros(sizes[0], dtype=np.int64)
        self.w = np.zeros(sizes[1])
        self.q = np.zeros(nd)
        self.p = np.zeros(width)
        self.out = np.zeros(out)
        self._release = release
        self.mem = checkout()
        self.addresses = (
            self.q.ctypes.data,
            self.p.ctypes.data,
            self.out.ctypes.data,
            self.iw.ctypes.data,
            self.w.ctypes.data,
            self.mem,
        )

    def __del__(self) -> None:
        self._release(self.mem)
