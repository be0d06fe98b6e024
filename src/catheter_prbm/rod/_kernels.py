"""Compiled numerical kernels of the rod reference (numba, no I/O, no global state).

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

import numpy as np
from numba import njit

# Kernels are compiled with cache=True (on disk, next to the module) and without fastmath: the
# solver relies on IEEE behaviour for its residual checks.


@njit(cache=True, nogil=True)
def _rhs(y, T, nd, fd, binv, cinv, cosserat, dy, dT):  # type: ignore[no-untyped-def]
    """Right-hand side of the state and of ``nd`` tangent directions."""
    # u = B^-1 R^T m ;  v = e3 (+ C^-1 R^T n)
    u0 = (y[3] * y[15] + y[6] * y[16] + y[9] * y[17]) * binv[0]
    u1 = (y[4] * y[15] + y[7] * y[16] + y[10] * y[17]) * binv[1]
    u2 = (y[5] * y[15] + y[8] * y[16] + y[11] * y[17]) * binv[2]
    v0 = 0.0
    v1 = 0.0
    v2 = 1.0
    if cosserat:
        v0 = (y[3] * y[12] + y[6] * y[13] + y[9] * y[14]) * cinv[0]
        v1 = (y[4] * y[12] + y[7] * y[13] + y[10] * y[14]) * cinv[1]
        v2 = 1.0 + (y[5] * y[12] + y[8] * y[13] + y[11] * y[14]) * cinv[2]
    # p' = R v
    for i in range(3):
        r0 = y[3 + 3 * i]
        r1 = y[4 + 3 * i]
        r2 = y[5 + 3 * i]
        dy[i] = r0 * v0 + r1 * v1 + r2 * v2
        # R' = R u^  (row i of R times u^)
        dy[3 + 3 * i] = r1 * u2 - r2 * u1
        dy[4 + 3 * i] = r2 * u0 - r0 * u2
        dy[5 + 3 * i] = r0 * u1 - r1 * u0
    # n' = -f (a world-fixed distributed force per unit length, the tube's weight)
    dy[12] = -fd[0]
    dy[13] = -fd[1]
    dy[14] = -fd[2]
    # m' = -p' x n
    dy[15] = -(dy[1] * y[14] - dy[2] * y[13])
    dy[16] = -(dy[2] * y[12] - dy[0] * y[14])
    dy[17] = -(dy[0] * y[13] - dy[1] * y[12])

    for d in range(nd):
        # du = B^-1 (dR^T m + R^T dm)
        du0 = (
            T[3, d] * y[15]
            + T[6, d] * y[16]
            + T[9, d] * y[17]
            + y[3] * T[15, d]
            + y[6] * T[16, d]
            + y[9] * T[17, d]
        ) * binv[0]
        du1 = (
            T[4, d] * y[15]
            + T[7, d] * y[16]
            + T[10, d] * y[17]
            + y[4] * T[15, d]
            + y[7] * T[16, d]
            + y[10] * T[17, d]
        ) * binv[1]
        du2 = (
            T[5, d] * y[15]
            + T[8, d] * y[16]
            + T[11, d] * y[17]
            + y[5] * T[15, d]
            + y[8] * T[16, d]
            + y[11] * T[17, d]
        ) * binv[2]
        dv0 = 0.0
        dv1 = 0.0
        dv2 = 0.0
        if cosserat:
            dv0 = (
                T[3, d] * y[12]
                + T[6, d] * y[13]
                + T[9, d] * y[14]
                + y[3] * T[12, d]
                + y[6] * T[13, d]
                + y[9] * T[14, d]
            ) * cinv[0]
            dv1 = (
                T[4, d] * y[12]
                + T[7, d] * y[13]
                + T[10, d] * y[14]
                + y[4] * T[12, d]
                + y[7] * T[13, d]
                + y[10] * T[14, d]
            ) * cinv[1]
            dv2 = (
                T[5, d] * y[12]
                + T[8, d] * y[13]
                + T[11, d] * y[14]
                + y[5] * T[12, d]
                + y[8] * T[13, d]
                + y[11] * T[14, d]
            ) * cinv[2]
        for i in range(3):
            r0 = y[3 + 3 * i]
            r1 = y[4 + 3 * i]
            r2 = y[5 + 3 * i]
            t0 = T[3 + 3 * i, d]
            t1 = T[4 + 3 * i, d]
            t2 = T[5 + 3 * i, d]
            # d(p') = dR v + R dv
            dT[i, d] = t0 * v0 + t1 * v1 + t2 * v2 + r0 * dv0 + r1 * dv1 + r2 * dv2
            # d(R') = dR u^ + R du^
            dT[3 + 3 * i, d] = (t1 * u2 - t2 * u1) + (r1 * du2 - r2 * du1)
            dT[4 + 3 * i, d] = (t2 * u0 - t0 * u2) + (r2 * du0 - r0 * du2)
            dT[5 + 3 * i, d] = (t0 * u1 - t1 * u0) + (r0 * du1 - r1 * du0)
        dT[12, d] = 0.0
        dT[13, d] = 0.0
        dT[14, d] = 0.0
        # d(m') = -(d(p') x n + p' x dn)
        a0 = dT[0, d]
        a1 = dT[1, d]
        a2 = dT[2, d]
        dT[15, d] = -((a1 * y[14] - a2 * y[13]) + (dy[1] * T[14, d] - dy[2] * T[13, d]))
        dT[16, d] = -((a2 * y[12] - a0 * y[14]) + (dy[2] * T[12, d] - dy[0] * T[14, d]))
        dT[17, d] = -((a0 * y[13] - a1 * y[12]) + (dy[0] * T[13, d] - dy[1] * T[12, d]))


@njit(cache=True, nogil=True)
def _rk4(y, T, nd, h, fd, binv, cinv, cosserat, work, workT):  # type: ignore[no-untyped-def]
    """One classical RK4 step of size ``h`` [m] (negative: towards the base), in place."""
    k1 = work[0]
    k2 = work[1]
    k3 = work[2]
    k4 = work[3]
    yt = work[4]
    K1 = workT[0]
    K2 = workT[1]
    K3 = workT[2]
    K4 = workT[3]
    Tt = workT[4]
    _rhs(y, T, nd, fd, binv, cinv, cosserat, k1, K1)
    half = 0.5 * h
    for i in range(18):
        yt[i] = y[i] + half * k1[i]
        for d in range(nd):
            Tt[i, d] = T[i, d] + half * K1[i, d]
    _rhs(yt, Tt, nd, fd, binv, cinv, cosserat, k2, K2)
    for i in range(18):
        yt[i] = y[i] + half * k2[i]
        for d in range(nd):
            Tt[i, d] = T[i, d] + half * K2[i, d]
    _rhs(yt, Tt, nd, fd, binv, cinv, cosserat, k3, K3)
    for i in range(18):
        yt[i] = y[i] + h * k3[i]
        for d in range(nd):
            Tt[i, d] = T[i, d] + h * K3[i, d]
    _rhs(yt, Tt, nd, fd, binv, cinv, cosserat, k4, K4)
    sixth = h / 6.0
    for i in range(18):
        y[i] += sixth * (k1[i] + 2.0 * k2[i] + 2.0 * k3[i] + k4[i])
        for d in range(nd):
            T[i, d] += sixth * (K1[i, d] + 2.0 * K2[i, d] + 2.0 * K3[i, d] + K4[i, d])


@njit(cache=True, nogil=True)
def _load_at(y, T, nd, idx, Fw, Mw, Fb, Mb, Db, Bf, F, M, dF, dM):  # type: ignore[no-untyped-def]
    """World components of load ``idx`` at the current state, and their tangents: world-fixed
    (Fw, Mw), body-fixed (Fb, Mb, components in the cross-section frame) and magnetic (dipole Db
    in the cross-section frame, field Bf in the world)."""
    for i in range(3):
        F[i] = Fw[idx, i]
        M[i] = Mw[idx, i]
        for j in range(3):
            F[i] += y[3 + 3 * i + j] * Fb[idx, j]
            M[i] += y[3 + 3 * i + j] * Mb[idx, j]
        for d in range(nd):
            a = 0.0
            b = 0.0
            for j in range(3):
                a += T[3 + 3 * i + j, d] * Fb[idx, j]
                b += T[3 + 3 * i + j, d] * Mb[idx, j]
            dF[i, d] = a
            dM[i, d] = b
    # Magnetic dipole fixed in the cross-section (Db, body frame) in the uniform field Bf
    # (world): torque (R Db) x Bf, and its variation (dR Db) x Bf.
    v = np.zeros(3)
    dv = np.zeros((3, nd))
    for i in range(3):
        for j in range(3):
            v[i] += y[3 + 3 * i + j] * Db[idx, j]
            for d in range(nd):
                dv[i, d] += T[3 + 3 * i + j, d] * Db[idx, j]
    M[0] += v[1] * Bf[2] - v[2] * Bf[1]
    M[1] += v[2] * Bf[0] - v[0] * Bf[2]
    M[2] += v[0] * Bf[1] - v[1] * Bf[0]
    for d in range(nd):
        dM[0, d] += dv[1, d] * Bf[2] - dv[2, d] * Bf[1]
        dM[1, d] += dv[2, d] * Bf[0] - dv[0, d] * Bf[2]
        dM[2, d] += dv[0, d] * Bf[1] - dv[1, d] * Bf[0]


@njit(cache=True, nogil=True)
def _jump(y, T, nd, idx, sign, Fw, Mw, Fb, Mb, Db, Bf, F, M, dF, dM):  # type: ignore[no-untyped-def]
    """Cross load ``idx``: towards the tip (sign=+1) n -= F, m -= M; towards the base, +=."""
    _load_at(y, T, nd, idx, Fw, Mw, Fb, Mb, Db, Bf, F, M, dF, dM)
    for i in range(3):
        y[12 + i] -= sign * F[i]
        y[15 + i] -= sign * M[i]
        for d in range(nd):
            T[12 + i, d] -= sign * dF[i, d]
            T[15 + i, d] -= sign * dM[i, d]


@njit(cache=True, nogil=True)
def _solve_linear(a, b, x):  # type: ignore[no-untyped-def]
    """x = a^-1 b by LU with partial pivoting (LAPACK dgetf2's order: the first largest pivot,
    the column scaled by the pivot's reciprocal, a rank-one update; then the two triangular
    solves); ``a`` and ``b`` are overwritten. False if singular: |det a| < 1e-300, the test
    of ``np.linalg.det`` it replaces. Hand-written because numba's np.linalg.det and solve
    take ~8 s to compile on the first run, for a 6 x 6 (or 6 + 9 (S - 1)) system."""
    n = b.shape[0]
    det = 1.0
    for j in range(n):
        pivot = j
        largest = abs(a[j, j])
        for i in range(j + 1, n):
            if abs(a[i, j]) > largest:
                largest = abs(a[i, j])
                pivot = i
        if pivot != j:
            for c in range(n):
                a[j, c], a[pivot, c] = a[pivot, c], a[j, c]
            b[j], b[pivot] = b[pivot], b[j]
        det *= a[j, j]
        if a[j, j] == 0.0:
            return False
        reciprocal = 1.0 / a[j, j]
        for i in range(j + 1, n):
            a[i, j] *= reciprocal
        for i in range(j + 1, n):
            factor = a[i, j]
            for c in range(j + 1, n):
                a[i, c] -= factor * a[j, c]
    if not abs(det) >= 1e-300:
        return False
    for i in range(n):  # L y = b (unit diagonal)
        value = b[i]
        for c in range(i):
            value -= a[i, c] * x[c]
        x[i] = value
    for i in range(n - 1, -1, -1):  # U x = y
        value = x[i]
        for c in range(i + 1, n):
            value -= a[i, c] * x[c]
        x[i] = value / a[i, i]
    return True


@njit(cache=True, nogil=True)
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
    # nd is read from an array's shape, not written as a constant: a constant would reach the
    # helpers as a literal type and compile each of them once per value (6, 3, 0 and the
    # variable nd of multiple shooting: four times), which cost seconds of a first run.
    T = np.zeros((18, 6))
    nd = T.shape[1]
    y = np.zeros(18)
    y[3] = 1.0
    y[7] = 1.0
    y[11] = 1.0
    for i in range(6):
        y[12 + i] = w[i]
        T[12 + i, i] = 1.0
    work = np.empty((5, 18))
    workT = np.empty((5, 18, nd))
    F = np.empty(3)
    M = np.empty(3)
    dF = np.empty((3, nd))
    dM = np.empty((3, nd))
    store = traj.shape[0] > 0
    last = nodes.shape[0] - 1
    if store:
        traj[0, :] = y
    for k in range(last):
        _rk4(y, T, nd, nodes[k + 1] - nodes[k], fd, binv, cinv, cosserat, work, workT)
        idx = load_index[k + 1]
        if k + 1 < last and idx >= 0:
            _jump(y, T, nd, idx, 1.0, Fw, Mw, Fb, Mb, Db, Bf, F, M, dF, dM)
        if store:
            traj[k + 1, :] = y
    idx = load_index[last]
    if idx >= 0:
        _load_at(y, T, nd, idx, Fw, Mw, Fb, Mb, Db, Bf, F, M, dF, dM)
    else:
        F[:] = 0.0
        M[:] = 0.0
        dF[:, :] = 0.0
        dM[:, :] = 0.0
    for i in range(3):
        res[i] = y[12 + i] - F[i]
        res[3 + i] = y[15 + i] - M[i]
        for d in range(nd):
            jac[i, d] = T[12 + i, d] - dF[i, d]
            jac[3 + i, d] = T[15 + i, d] - dM[i, d]


@njit(cache=True, nogil=True)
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
    res = np.empty(6)
    jac = np.empty((6, 6))
    norm = np.inf
    previous = np.inf
    for it in range(max_iter + 1):
        problem = (nodes, load_index, Fw, Mw, Fb, Mb, Db, Bf, fd, binv, cinv, cosserat)
        shoot(w, *problem, res, jac, traj)
        norm = 0.0
        for i in range(6):
            norm += (res[i] * scale[i]) ** 2
        norm = np.sqrt(norm)
        if not np.isfinite(norm):
            return 3, it, norm
        if norm <= tol:
            return 0, it, norm
        # At the rounding floor: under very large loads (P L^2 / E I ~ 1e2-1e3) the shooting
        # map amplifies rounding by exp(L sqrt(P / E I)) and the residual stalls just above
        # tol; within 100 tol (a tip-wrench mismatch ~1e-12 of E I / L^2) a stalled Newton
        # has converged as far as doubles allow.
        if it > 0 and norm <= 100.0 * tol and norm > 0.5 * previous:
            return 0, it, norm
        previous = norm
        if it == max_iter:
            break
        # Solve in scaled variables for conditioning: J_s = S J S^-1 with S = diag(scale).
        js = np.empty((6, 6))
        rs = np.empty(6)
        for i in range(6):
            rs[i] = -res[i] * scale[i]
            for j in range(6):
                js[i, j] = scale[i] * jac[i, j] / scale[j]
        step = np.empty(6)
        if not _solve_linear(js, rs, step):
            return 2, it, norm
        for i in range(6):
            w[i] += step[i] / scale[i]
    return 1, max_iter, norm


@njit(cache=True, nogil=True)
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
    T = np.zeros((18, 3))
    nd = T.shape[1]  # not a literal (see shoot)
    y = y_tip.copy()
    for j in range(3):
        # dR = e_j^ R
        for c in range(3):
            r0 = y[3 + c]
            r1 = y[6 + c]
            r2 = y[9 + c]
            # (e_j x column c of R)
            if j == 0:
                T[3 + c, j] = 0.0
                T[6 + c, j] = -r2
                T[9 + c, j] = r1
            elif j == 1:
                T[3 + c, j] = r2
                T[6 + c, j] = 0.0
                T[9 + c, j] = -r0
            else:
                T[3 + c, j] = -r1
                T[6 + c, j] = r0
                T[9 + c, j] = 0.0
    work = np.empty((5, 18))
    workT = np.empty((5, 18, nd))
    F = np.empty(3)
    M = np.empty(3)
    dF = np.empty((3, nd))
    dM = np.empty((3, nd))
    last = nodes.shape[0] - 1
    idx = load_index[last]
    if idx >= 0:
        # natural boundary condition of the free end: the tip wrench varies as the tip load
        _load_at(y, T, nd, idx, Fw, Mw, Fb, Mb, Db, Bf, F, M, dF, dM)
        for i in range(3):
            for d in range(nd):
                T[12 + i, d] = dF[i, d]
                T[15 + i, d] = dM[i, d]
    _record(y, T, ys, zs, last)
    zscale = nodes[last] * binv[0]  # L / (E I): z in units of y
    for k in range(last, 0, -1):
        _rk4(y, T, nd, nodes[k - 1] - nodes[k], fd, binv, cinv, cosserat, work, workT)
        idx = load_index[k - 1]
        if k - 1 > 0 and idx >= 0:
            _jump(y, T, nd, idx, -1.0, Fw, Mw, Fb, Mb, Db, Bf, F, M, dF, dM)
        _record(y, T, ys, zs, k - 1)
        if not _orthonormalise(T, ys, zs, k - 1, zscale):
            return 1
    return 0


@njit(cache=True, nogil=True)
def _orthonormalise(T, ys, zs, k, zscale):  # type: ignore[no-untyped-def]
    """Replace the three fields by combinations with orthonormal columns of [y; zscale z].

    Any real basis change T -> T M (here M = R^-1 of a QR with positive diagonal, det M > 0)
    spans the same Lagrangian plane: Omega = (Y + iZ)(Y - iZ)^-1, its conjugate points and
    arg det(Y + iZ) (moved by arg det M = 0) are unchanged. Under tension or large lateral loads
    the fields grow like exp(s sqrt(P / E I)) and align with the growing mode; keeping them
    orthonormal keeps the phase test well conditioned.
    """
    a = np.empty((6, 3))
    for i in range(3):
        for d in range(3):
            a[i, d] = ys[k, i, d]
            a[3 + i, d] = zscale * zs[k, i, d]
    r = np.zeros((3, 3))
    for d in range(3):  # modified Gram-Schmidt: a = Q r
        for e in range(d):
            dot = 0.0
            for i in range(6):
                dot += a[i, e] * a[i, d]
            r[e, d] = dot
            for i in range(6):
                a[i, d] -= dot * a[i, e]
        norm = 0.0
        for i in range(6):
            norm += a[i, d] * a[i, d]
        norm = np.sqrt(norm)
        r[d, d] = norm
        for i in range(6):
            a[i, d] /= norm
    # r^-1 by back substitution (r upper triangular); numba's np.linalg.inv cost ~1.8 s of a
    # first compile. Overflowed fields (r not finite, or a zero diagonal): False.
    for i in range(3):
        for d in range(3):
            if not np.isfinite(r[i, d]):
                return False
    if r[0, 0] == 0.0 or r[1, 1] == 0.0 or r[2, 2] == 0.0:
        return False
    inverse = np.zeros((3, 3))
    for d in range(3):  # column d of r^-1: r x = e_d
        inverse[d, d] = 1.0 / r[d, d]
        for i in range(d - 1, -1, -1):
            total = 0.0
            for c in range(i + 1, d + 1):
                total += r[i, c] * inverse[c, d]
            inverse[i, d] = -total / r[i, i]
    rows = T.shape[0]
    scratch = np.empty(3)
    for i in range(rows):
        for d in range(3):
            total = 0.0
            for e in range(3):
                total += T[i, e] * inverse[e, d]
            scratch[d] = total
        for d in range(3):
            T[i, d] = scratch[d]
    for i in range(3):
        for d in range(3):
            ys[k, i, d] = a[i, d]
            zs[k, i, d] = a[3 + i, d] / zscale
    return True


@njit(cache=True, nogil=True)
def _rotation_variation(y, T, d):  # type: ignore[no-untyped-def]
    """World-frame rotation variation dphi = vee(dR R^T) of tangent direction ``d``."""
    a = np.empty((3, 3))
    for i in range(3):
        for j in range(3):
            s = 0.0
            for c in range(3):
                s += T[3 + 3 * i + c, d] * y[3 + 3 * j + c]
            a[i, j] = s
    # dR R^T is skew to first order; take its skew part
    return 0.5 * (a[2, 1] - a[1, 2]), 0.5 * (a[0, 2] - a[2, 0]), 0.5 * (a[1, 0] - a[0, 1])


@njit(cache=True, nogil=True)
def _record(y, T, ys, zs, k):  # type: ignore[no-untyped-def]
    for d in range(3):
        p0, p1, p2 = _rotation_variation(y, T, d)
        ys[k, 0, d] = p0
        ys[k, 1, d] = p1
        ys[k, 2, d] = p2
        # z = dm + (m x y) / 2
        m0 = y[15]
        m1 = y[16]
        m2 = y[17]
        zs[k, 0, d] = T[15, d] + 0.5 * (m1 * p2 - m2 * p1)
        zs[k, 1, d] = T[16, d] + 0.5 * (m2 * p0 - m0 * p2)
        zs[k, 2, d] = T[17, d] + 0.5 * (m0 * p1 - m1 * p0)


@njit(cache=True, nogil=True)
def advance(y0, h, fd, binv, cinv, cosserat):  # type: ignore[no-untyped-def]
    """The state after one RK4 step of size ``h`` [m] from ``y0`` (18,), without tangents."""
    y = y0.copy()
    T = np.zeros((18, 0))
    work = np.empty((5, 18))
    workT = np.empty((5, 18, 0))
    _rk4(y, T, T.shape[1], h, fd, binv, cinv, cosserat, work, workT)  # not a literal 0
    return y


@njit(cache=True, nogil=True)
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
    count = ys.shape[0]
    phase = np.zeros(count)
    a = np.empty((3, 3), dtype=np.complex128)
    previous = 1.0 + 0.0j
    max_step = 0.0
    for k in range(count - 1, -1, -1):
        for i in range(3):
            for j in range(3):
                a[i, j] = ys[k, i, j] + 1j * zscale * zs[k, i, j]
        d = (
            a[0, 0] * (a[1, 1] * a[2, 2] - a[1, 2] * a[2, 1])
            - a[0, 1] * (a[1, 0] * a[2, 2] - a[1, 2] * a[2, 0])
            + a[0, 2] * (a[1, 0] * a[2, 1] - a[1, 1] * a[2, 0])
        )
        if previous == 0.0:  # Y + iZ singular at the previous node: no phase to read
            for j in range(k + 1):
                phase[j] = np.nan
            return phase, np.inf
        step = 2.0 * np.angle(d / previous)
        if k < count - 1:
            phase[k] = phase[k + 1] + step
            max_step = max(max_step, abs(step))
        previous = d
    return phase, max_step


@njit(cache=True, nogil=True)
def _hat(k):  # type: ignore[no-untyped-def]
    """``e_k^`` (3, 3)."""
    h = np.zeros((3, 3))
    if k == 0:
        h[1, 2] = -1.0
        h[2, 1] = 1.0
    elif k == 1:
        h[0, 2] = 1.0
        h[2, 0] = -1.0
    else:
        h[0, 1] = -1.0
        h[1, 0] = 1.0
    return h


@njit(cache=True, nogil=True)
def _exp_rotation(phi):  # type: ignore[no-untyped-def]
    """``exp(phi^)`` (3, 3) by Rodrigues' formula (series below 1e-8 rad)."""
    t2 = phi[0] * phi[0] + phi[1] * phi[1] + phi[2] * phi[2]
    t = np.sqrt(t2)
    if t < 1e-8:
        a = 1.0 - t2 / 6.0
        b = 0.5 - t2 / 24.0
    else:
        a = np.sin(t) / t
        b = (1.0 - np.cos(t)) / t2
    h = np.zeros((3, 3))
    h[0, 1] = -phi[2]
    h[0, 2] = phi[1]
    h[1, 0] = phi[2]
    h[1, 2] = -phi[0]
    h[2, 0] = -phi[1]
    h[2, 1] = phi[0]
    # h h by loops in a fixed order (as the C kernel): numba's @ goes to BLAS, whose order and
    # fused multiply-adds differ between machines and from the C
    out = np.empty((3, 3))
    for i in range(3):
        for j in range(3):
            hh = 0.0
            for c in range(3):
                hh += h[i, c] * h[c, j]
            out[i, j] = (1.0 if i == j else 0.0) + a * h[i, j] + b * hh
    return out


@njit(cache=True, nogil=True)
def _vee_skew(A):  # type: ignore[no-untyped-def]
    """The axial vector of the skew part of A (3, 3): zero iff A is symmetric; e for
    A = I + e^ + O(e^2)."""
    v = np.empty(3)
    v[0] = 0.5 * (A[2, 1] - A[1, 2])
    v[1] = 0.5 * (A[0, 2] - A[2, 0])
    v[2] = 0.5 * (A[1, 0] - A[0, 1])
    return v


@njit(cache=True, nogil=True)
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
    per further segment (phi, n, m). ``traj`` as in :func:`shoot`."""
    S = bounds.shape[0] - 1
    n = 6 + 9 * (S - 1)
    last = nodes.shape[0] - 1
    y = np.zeros(18)
    T9 = np.zeros((18, 9))
    work = np.empty((5, 18))
    workT = np.empty((5, 18, 9))
    F = np.empty(3)
    M = np.empty(3)
    dF = np.empty((3, 9))
    dM = np.empty((3, 9))
    A = np.empty((3, 3))
    dA = np.empty((3, 3))
    Rn = np.empty((3, 3))
    for i in range(n):
        for j in range(n):
            jac[i, j] = 0.0
    position = np.zeros(3)
    for seg in range(S):
        nd = 6 if seg == 0 else 9
        T = T9  # columns nd and up unused
        for i in range(18):
            for d in range(nd):
                T[i, d] = 0.0
        for i in range(3):
            y[i] = position[i]
        if seg == 0:
            for i in range(9):
                y[3 + i] = 0.0
            y[3] = 1.0
            y[7] = 1.0
            y[11] = 1.0
            for i in range(6):
                y[12 + i] = wrenches[0, i]
                T[12 + i, i] = 1.0
            column = 0
        else:
            for i in range(9):
                y[3 + i] = rotations[seg, i]
            for i in range(6):
                y[12 + i] = wrenches[seg, i]
            # d R / d phi_k = R e_k^ (body-frame perturbation)
            for k in range(3):
                h = _hat(k)
                for a in range(3):
                    for b in range(3):
                        value = 0.0
                        for c in range(3):
                            value += rotations[seg, 3 * a + c] * h[c, b]
                        T[3 + 3 * a + b, k] = value
            for i in range(6):
                T[12 + i, 3 + i] = 1.0
            column = 6 + 9 * (seg - 1)
        first, end = bounds[seg], bounds[seg + 1]
        if seg == 0 and traj.shape[0] > 0:
            traj[0, :] = y
        for k in range(first, end):
            _rk4(y, T, nd, nodes[k + 1] - nodes[k], fd, binv, cinv, cosserat, work, workT)
            idx = load_index[k + 1]
            if k + 1 < last and idx >= 0:
                _jump(y, T, nd, idx, 1.0, Fw, Mw, Fb, Mb, Db, Bf, F, M, dF, dM)
            if traj.shape[0] > 0:
                traj[k + 1, :] = y
        for i in range(3):
            position[i] = y[i]
        if seg < S - 1:
            # continuity with the next start: rotation (3), force (3), moment (3)
            row = 9 * seg
            nxt = seg + 1
            nxt_column = 6 + 9 * seg
            for a in range(3):
                for b in range(3):
                    Rn[a, b] = rotations[nxt, 3 * a + b]
            for a in range(3):
                for b in range(3):
                    value = 0.0
                    for c in range(3):
                        value += Rn[c, a] * y[3 + 3 * c + b]
                    A[a, b] = value
            v = _vee_skew(A)
            for i in range(3):
                res[row + i] = v[i]
                res[row + 3 + i] = y[12 + i] - wrenches[nxt, i]
                res[row + 6 + i] = y[15 + i] - wrenches[nxt, 3 + i]
            for d in range(nd):
                for a in range(3):
                    for b in range(3):
                        value = 0.0
                        for c in range(3):
                            value += Rn[c, a] * T[3 + 3 * c + b, d]
                        dA[a, b] = value
                dv = _vee_skew(dA)
                for i in range(3):
                    jac[row + i, column + d] = dv[i]
                    jac[row + 3 + i, column + d] = T[12 + i, d]
                    jac[row + 6 + i, column + d] = T[15 + i, d]
            # R_next^T = exp(-phi^) Rbar^T: d A / d phi_k = -e_k^ A
            for k in range(3):
                hk = _hat(k)  # e_k^ A by loops (not BLAS), as in the C
                for a in range(3):
                    for b in range(3):
                        value = 0.0
                        for c in range(3):
                            value += hk[a, c] * A[c, b]
                        dA[a, b] = -value
                dv = _vee_skew(dA)
                for i in range(3):
                    jac[row + i, nxt_column + k] = dv[i]
            for i in range(6):
                jac[row + 3 + i, nxt_column + 3 + i] = -1.0
        else:
            row = 9 * (S - 1)
            idx = load_index[last]
            if idx >= 0:
                _load_at(y, T, nd, idx, Fw, Mw, Fb, Mb, Db, Bf, F, M, dF, dM)
            else:
                F[:] = 0.0
                M[:] = 0.0
                dF[:, :] = 0.0
                dM[:, :] = 0.0
            for i in range(3):
                res[row + i] = y[12 + i] - F[i]
                res[row + 3 + i] = y[15 + i] - M[i]
                for d in range(nd):
                    jac[row + i, column + d] = T[12 + i, d] - dF[i, d]
                    jac[row + 3 + i, column + d] = T[15 + i, d] - dM[i, d]


@njit(cache=True, nogil=True)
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
        apart). ``traj`` must not be empty.
    """
    S = bounds.shape[0] - 1
    n = 6 + 9 * (S - 1)
    res = np.empty(n)
    jac = np.zeros((n, n))
    unknown_scale = np.empty(n)
    row_scale = np.empty(n)
    for i in range(6):
        unknown_scale[i] = scale[i]
    for seg in range(1, S):
        o = 6 + 9 * (seg - 1)
        r = 9 * (seg - 1)
        for i in range(3):
            unknown_scale[o + i] = 1.0
            row_scale[r + i] = 1.0
        for i in range(6):
            unknown_scale[o + 3 + i] = scale[i]
            row_scale[r + 3 + i] = scale[i]
    for i in range(6):
        row_scale[9 * (S - 1) + i] = scale[i]
    Rn = np.empty((3, 3))
    norm = np.inf
    previous = np.inf
    for it in range(max_iter + 1):
        shoot_segments(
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
        )
        norm = 0.0
        for i in range(n):
            norm += (res[i] * row_scale[i]) ** 2
        norm = np.sqrt(norm)
        if not np.isfinite(norm):
            return 3, it, norm
        if norm <= tol or (it > 0 and norm <= 100.0 * tol and norm > 0.5 * previous):
            # The rotation equations vanish also where the two frames at a boundary differ by
            # a half turn: such a root is not an equilibrium (status 4).
            for b in range(1, S):
                trace = 0.0
                for a in range(3):
                    for c in range(3):
                        trace += rotations[b, 3 * a + c] * traj[bounds[b], 3 + 3 * a + c]
                if trace < 1.0:
                    return 4, it, norm
            return 0, it, norm
        previous = norm
        if it == max_iter:
            break
        js = np.empty((n, n))
        rs = np.empty(n)
        for i in range(n):
            rs[i] = -res[i] * row_scale[i]
            for j in range(n):
                js[i, j] = row_scale[i] * jac[i, j] / unknown_scale[j]
        step = np.empty(n)
        if not _solve_linear(js, rs, step):
            return 2, it, norm
        for i in range(n):
            step[i] /= unknown_scale[i]
        for i in range(6):
            wrenches[0, i] += step[i]
        for seg in range(1, S):
            o = 6 + 9 * (seg - 1)
            turn = _exp_rotation(step[o : o + 3])
            for a in range(3):
                for b in range(3):
                    value = 0.0
                    for c in range(3):
                        value += rotations[seg, 3 * a + c] * turn[c, b]
                    Rn[a, b] = value
            for a in range(3):
                for b in range(3):
                    rotations[seg, 3 * a + b] = Rn[a, b]
            for i in range(6):
                wrenches[seg, i] += step[o + 3 + i]
    return 1, max_iter, norm
