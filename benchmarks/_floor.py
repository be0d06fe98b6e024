"""The floor for the planar PRBM statics: a minimal hand-written numba Newton (the benchmark
needs numba, which the package no longer depends on: ``pip install numba``).

The same residual as :func:`catheter_prbm.prbm.statics.residual_expression` for a planar chain
under world forces and moments at its points, with its exact tangent written out:

    rho_j = k_j theta_j - (L / E I) tau_j,  tau_j = sum_{i distal to j} M_i + ((p_i - o_j) x F_i)_y
    T_jm = k_j delta_jm + (L / E I) sum_{i distal to max(j, m)} (p_i - o_max(j, m)) . F_i

(a turn about y moves a point by e_y x (p - o), and (e_y x a) x F has y-component -a . F), and the
same acceptance and continuation as :class:`~catheter_prbm.prbm.statics.PrbmStatics`: Newton
(CasADi fast_newton's stops), accepted if |rho|_inf <= RESIDUAL_TOLERANCE, every LDL pivot >
STABILITY_MARGIN, no angle moved more than DIRECT_TRUST_ANGLE and the root on the side the start's
generalized forces push to; otherwise continuation from the unloaded state (step 0.25, doubled to
at most 0.5 after a success, halved after a failure, a failure below 1e-6), each step from the
secant prediction and accepted on the same tests and within 0.5 rad of the prediction.

No CasADi, no buffers, no Python between steps: what a solve costs when nothing wraps it. The
benchmarks print the package's figures as ratios to it, measured in the same run, after checking
that both give the same angles (``check``).
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from catheter_prbm.prbm.statics import (
    DIRECT_TRUST_ANGLE,
    FORCE_WORLD,
    MOMENT_WORLD,
    NEWTON_OPTIONS,
    RESIDUAL_TOLERANCE,
    STABILITY_MARGIN,
)

_ABSTOL = NEWTON_OPTIONS["abstol"]
_ABSTOL_STEP = NEWTON_OPTIONS["abstolStep"]
_MAX_ITER = NEWTON_OPTIONS["max_iter"]
_MAX_STEP_ANGLE = 0.5  # as statics._MAX_STEP_ANGLE
_MIN_LOAD_STEP = 1e-6  # as statics._MIN_LOAD_STEP


@njit(cache=True)
def _evaluate(theta, lengths, k, scale, link, offset, fx, fz, my, rho, tangent, work):
    """rho (n,) and T (n, n) at theta for point loads (fx, fz, my) on links ``link`` at
    ``offset`` along them [m], from suffix sums over the links (``work``: (6, n + 1))."""
    n = theta.shape[0]
    ox, oz, sfx, sfz, spf, smt = work[0], work[1], work[2], work[3], work[4], work[5]
    for m in range(n + 1):
        sfx[m] = 0.0
        sfz[m] = 0.0
        spf[m] = 0.0  # sum p . F
        smt[m] = 0.0  # sum M_y + (p x F)_y
    x, z, angle = 0.0, 0.0, 0.0
    for m in range(n + 1):
        if m > 0:
            angle += theta[m - 1]
        s, c = math.sin(angle), math.cos(angle)
        for i in range(link.shape[0]):
            if link[i] == m:
                px, pz = x + offset[i] * s, z + offset[i] * c
                sfx[m] += fx[i]
                sfz[m] += fz[i]
                spf[m] += px * fx[i] + pz * fz[i]
                smt[m] += my[i] + pz * fx[i] - px * fz[i]
        x += lengths[m] * s
        z += lengths[m] * c
        if m < n:
            ox[m] = x  # joint m (0-based) at the end of link m
            oz[m] = z
    for m in range(n - 1, -1, -1):  # distal to joint m: links m + 1 .. n
        sfx[m] += sfx[m + 1]
        sfz[m] += sfz[m + 1]
        spf[m] += spf[m + 1]
        smt[m] += smt[m + 1]
    for j in range(n):
        tau = smt[j + 1] - oz[j] * sfx[j + 1] + ox[j] * sfz[j + 1]
        rho[j] = k[j] * theta[j] - scale * tau
        for m in range(j, n):
            value = scale * (spf[m + 1] - ox[m] * sfx[m + 1] - oz[m] * sfz[m + 1])
            tangent[j, m] = value + (k[j] if m == j else 0.0)
            tangent[m, j] = tangent[j, m]


@njit(cache=True)
def _factor(tangent, a):
    """LDL^T of symmetric ``tangent`` (no pivoting) into ``a``; returns the smallest pivot."""
    n = tangent.shape[0]
    a[:, :] = tangent
    smallest = np.inf
    for c in range(n):
        d = a[c, c]
        smallest = min(smallest, d)
        if d == 0.0:
            return -np.inf
        for r in range(c + 1, n):
            factor = a[r, c] / d
            for q in range(c + 1, n):
                a[r, q] -= factor * a[c, q]
            a[r, c] = factor
    return smallest


@njit(cache=True)
def _solve(a, b, x):
    """x = A^-1 b with A's LDL^T factors in ``a`` (from :func:`_factor`)."""
    n = b.shape[0]
    for r in range(n):
        value = b[r]
        for c in range(r):
            value -= a[r, c] * x[c]
        x[r] = value
    for r in range(n):
        x[r] /= a[r, r]
    for r in range(n - 1, -1, -1):
        value = x[r]
        for c in range(r + 1, n):
            value -= a[c, r] * x[c]
        x[r] = value


@njit(cache=True)
def _newton(q, lengths, k, scale, link, offset, fx, fz, my, rho, tangent, a, step, work):
    """CasADi fast_newton on rho from q (updated in place); returns (|rho|_inf, stable). The
    Newton step uses the LDL^T factors (the tangent is symmetric under world loads), with a
    zero pivot as a singular step."""
    for _ in range(_MAX_ITER):
        _evaluate(q, lengths, k, scale, link, offset, fx, fz, my, rho, tangent, work)
        if np.abs(rho).max() <= _ABSTOL:
            break
        if _factor(tangent, a) == -np.inf:
            q[:] = np.nan
            break
        _solve(a, rho, step)
        q -= step
        if np.abs(step).max() <= _ABSTOL_STEP:
            break
    _evaluate(q, lengths, k, scale, link, offset, fx, fz, my, rho, tangent, work)
    residual = np.abs(rho).max()
    if not np.isfinite(residual):
        return np.inf, False
    return residual, _factor(tangent, a) > STABILITY_MARGIN


@njit(cache=True)
def _on_path(q, q0, lengths, k, scale, link, offset, fx, fz, my, rho, tangent, work):
    """The root lies on the side the start's generalized forces push to."""
    moved = q - q0
    if np.abs(moved).max() <= 1e-12:
        return True
    _evaluate(q0, lengths, k, scale, link, offset, fx, fz, my, rho, tangent, work)
    push = -rho / k
    return np.dot(moved, push) / (np.linalg.norm(moved) * np.linalg.norm(push) + 1e-300) > 0.0


@njit(cache=True)
def solve_case(lengths, k, scale, link, offset, fx, fz, my):
    """One case from the unloaded state: (angles (n,), converged)."""
    n = k.shape[0]
    rho = np.empty(n)
    tangent = np.empty((n, n))
    a = np.empty((n, n))
    step = np.empty(n)
    work = np.empty((6, n + 1))
    zero = np.zeros(n)
    q = zero.copy()
    residual, stable = _newton(
        q, lengths, k, scale, link, offset, fx, fz, my, rho, tangent, a, step, work
    )
    if (
        residual <= RESIDUAL_TOLERANCE
        and stable
        and np.abs(q).max() <= DIRECT_TRUST_ANGLE
        and _on_path(q, zero, lengths, k, scale, link, offset, fx, fz, my, rho, tangent, work)
    ):
        return q, True
    # continuation from the unloaded state
    q = zero.copy()
    previous = zero.copy()
    have_previous = False
    factor, increment, previous_step = 0.0, 0.25, 0.25
    tfx, tfz, tmy = fx.copy(), fz.copy(), my.copy()
    for _ in range(400):
        target = min(1.0, factor + increment)
        h = target - factor
        ratio = h / previous_step if have_previous else 0.0
        guess = q + (q - previous) * ratio
        tfx[:] = target * fx
        tfz[:] = target * fz
        tmy[:] = target * my
        angles = guess.copy()
        residual, stable = _newton(
            angles, lengths, k, scale, link, offset, tfx, tfz, tmy, rho, tangent, a, step, work
        )
        ok = (
            residual <= RESIDUAL_TOLERANCE
            and stable
            and np.abs(angles - guess).max() <= _MAX_STEP_ANGLE
            and _on_path(
                angles, guess, lengths, k, scale, link, offset, tfx, tfz, tmy, rho, tangent, work
            )
        )
        if ok:
            previous, q = q, angles
            have_previous = True
            factor, previous_step = target, h
            increment = min(2.0 * h, 0.5)
            if factor >= 1.0:
                return q, True
        else:
            increment = 0.5 * h
            if increment < _MIN_LOAD_STEP:
                break
    return np.full(n, np.nan), False


@njit(cache=True)
def solve_batch(lengths, k, scale, link, offset, fx, fz, my):
    """Every case (rows of fx, fz, my): angles (N, n) and converged (N,)."""
    count = fx.shape[0]
    n = k.shape[0]
    angles = np.empty((count, n))
    converged = np.empty(count, dtype=np.bool_)
    for c in range(count):
        angles[c], converged[c] = solve_case(lengths, k, scale, link, offset, fx[c], fz[c], my[c])
    return angles, converged


def problem(model, arrays):
    """The floor's arguments for a planar PrbmModel and its load arrays (N, n_points, 18):
    (lengths, k, scale, link, offset) and (fx, fz, my) of shape (N, n_points)."""
    chain = model.chain
    if chain.spatial:
        raise ValueError("the floor is the planar chain's")
    arrays = np.asarray(arrays).reshape(len(arrays), len(chain.points), -1)
    lengths = np.asarray(chain.physical_link_lengths(), dtype=float)
    starts = np.concatenate([[0.0], np.cumsum(lengths)[:-1]])
    link = np.array([p.joints_before for p in chain.points], dtype=np.int64)
    offset = np.array([p.s - starts[p.joints_before] for p in chain.points])
    k = np.asarray(chain.parameters.stiffness, dtype=float)
    scale = chain.length / chain.bending_stiffness
    forces = arrays[:, :, FORCE_WORLD]
    moments = arrays[:, :, MOMENT_WORLD]
    if np.any(arrays[:, :, 6:]):
        raise ValueError("the floor takes world forces and moments only")
    fixed = (lengths, k, scale, link, offset)
    return fixed, (forces[:, :, 0].copy(), forces[:, :, 2].copy(), moments[:, :, 1].copy())


def check(model, arrays, tolerance=1e-10):
    """Solve every case with the floor and the package; raise unless they agree to
    ``tolerance`` [rad] (and on which cases converge). Returns the floor's (angles, converged)."""
    fixed, (fx, fz, my) = problem(model, arrays)
    angles, converged = solve_batch(*fixed, fx, fz, my)
    result = model.statics.solve_batch(arrays, model.parameters.to_vector())
    if not np.array_equal(converged, result.converged):
        raise AssertionError("floor and package disagree on which cases converge")
    difference = np.abs(angles[converged] - result.angles[converged]).max(initial=0.0)
    if difference > tolerance:
        raise AssertionError(f"floor vs package: {difference:.3g} rad (> {tolerance:g})")
    return angles, converged
