"""Objective (2a): weighted position and angle errors of the reference points, PRBM vs rod.

For load case i and reference point j,

    e_x = |x_ij - x^_ij| / L,    e_u = arccos(u_ij . u^_ij),
    (2a) = sum_ij alpha_j e_x + beta_j e_u / pi,

with x the point's position and u its unit tangent, or, in the ``l2`` norm
(``identify.norm``), sqrt(sum_ij alpha_j e_x^2 + beta_j (e_u / pi)^2): the errors squared,
then weighted and summed under a root, as the validation's RMS errors sum squares.
:func:`objective_2a` evaluates either exactly as written. It is not differentiable where an
error vanishes (a norm), and arccos has an infinite slope there, so the gradient-based stage
solves :func:`smooth_form`, a smooth NLP with the same minimisers: in the ``l1`` norm an epigraph
variable per norm under a smooth constraint (position cones smoothed by eps, 1e-9 by default,
``identify.ipopt.smoothing``), in the ``l2`` norm the sum of squares under the root.
"""

from __future__ import annotations

from dataclasses import dataclass

import casadi as ca
import numpy as np

from ..config import OBJECTIVE_NORMS
from ..loads import LoadCase
from ..rod import RodModel


@dataclass(frozen=True)
class ReferenceData:
    """Rod reference poses of the chain's reference points under load cases.

    Attributes
    ----------
    positions : ndarray, shape (C, n_points, 3)
        Positions [m].
    tangents : ndarray, shape (C, n_points, 3)
        Unit tangents d3.
    """

    positions: np.ndarray
    tangents: np.ndarray


def rod_reference(rod: RodModel, cases: list[LoadCase], arc_lengths: list[float]) -> ReferenceData:
    """Solve the rod for every case (each from the unloaded state) and record the poses.

    Parameters
    ----------
    rod : RodModel
        The reference model.
    cases : list of load cases
    arc_lengths : list of float
        Where to record, [m] (the chain's reference points, in order).
    """
    positions = np.empty((len(cases), len(arc_lengths), 3))
    tangents = np.empty_like(positions)
    for c, case in enumerate(cases):
        solution = rod.solve(case)
        for j, s in enumerate(arc_lengths):
            positions[c, j] = solution.position(s)
            tangents[c, j] = solution.tangent(s)
    return ReferenceData(positions, tangents)


def perturbed(reference: ReferenceData, relative: float, seed: int = 0) -> ReferenceData:
    """``reference`` with every position and tangent component multiplied by ``1 + relative
    u``, u uniform in [-1, 1) from ``numpy.random.default_rng(seed)`` (tangents renormalised).

    A relative 1e-13 is about what another CPU, compiler or library build changes in the rod's
    last bits: an identification that depends on such bits changes under it.

    Parameters
    ----------
    reference : ReferenceData
    relative : float
        Size of the perturbation [unitless], >= 0.
    seed : int
    """
    if relative == 0.0:
        return reference
    rng = np.random.default_rng(seed)
    shape = reference.positions.shape
    positions = reference.positions * (1.0 + relative * rng.uniform(-1.0, 1.0, shape))
    tangents = reference.tangents * (1.0 + relative * rng.uniform(-1.0, 1.0, shape))
    tangents /= np.linalg.norm(tangents, axis=-1, keepdims=True)
    return ReferenceData(positions, tangents)


def pose_errors(
    positions: np.ndarray, tangents: np.ndarray, reference: ReferenceData, length: float
) -> tuple[np.ndarray, np.ndarray]:
    """Position errors / L and angle errors [rad], each of shape (..., C, n_points).

    Parameters
    ----------
    positions, tangents : ndarray, shape (..., C, n_points, 3)
        PRBM poses [m], unit tangents.
    reference : ReferenceData
    length : float
        L [m].
    """
    position_error = np.linalg.norm(positions - reference.positions, axis=-1) / length
    return position_error, tangent_angle(tangents, reference.tangents)


def tangent_angle(u: np.ndarray, v: np.ndarray) -> np.ndarray:
    """arccos(u . v) of unit vectors (..., 3), computed as atan2(|u x v|, u . v) [rad]: the same
    value, accurate to rounding at every angle, where arccos of a rounded cosine is off by up
    to ~1.5e-8 rad near zero (arccos(1 - 1e-16)).

    Parameters
    ----------
    u, v : ndarray, shape (..., 3)
        Unit vectors.
    """
    sine = np.linalg.norm(np.cross(u, v), axis=-1)
    return np.arctan2(sine, np.sum(u * v, axis=-1))


# The norms of the weighted errors over cases and points (IdentifySpec.norm resolved).
NORMS = tuple(norm for norm in OBJECTIVE_NORMS if norm != "auto")


def objective_2a(
    position_error: np.ndarray,
    angle_error: np.ndarray,
    alpha: np.ndarray,
    beta: np.ndarray,
    norm: str = "l1",
) -> np.ndarray:
    """(2a) as written: sum over cases and points of alpha e_x + beta e_u / pi (``l1``), or
    the root of the sum of alpha e_x^2 + beta (e_u / pi)^2 (``l2``).

    Parameters
    ----------
    position_error, angle_error : ndarray, shape (..., C, n_points)
        e_x [unitless], e_u [rad].
    alpha, beta : ndarray, shape (n_points,)
        Weights [unitless].
    norm : {"l1", "l2"}

    Returns
    -------
    ndarray, shape (...)
    """
    if norm == "l1":
        terms = alpha * position_error + beta * angle_error / np.pi
        return np.asarray(terms.sum(axis=(-2, -1)))
    if norm == "l2":
        terms = alpha * position_error**2 + beta * (angle_error / np.pi) ** 2
        return np.asarray(np.sqrt(terms.sum(axis=(-2, -1))))
    raise ValueError(f"norm = {norm!r}: expected one of {', '.join(NORMS)}")


# Largest |y| component of a reference tangent for which the angle error of a planar chain is
# taken as the signed in-plane angle (the chain's tangents have y = 0 exactly) [unitless].
PLANAR_TANGENT_TOLERANCE = 1e-12


def signed_planar_angle(tangents: ca.SX, reference: ca.DM) -> ca.SX:
    """phi - phi^ in (-pi, pi] of unit tangents in the xz-plane, columnwise, shape (1, N): for
    ``u = (sin phi, 0, cos phi)`` and ``u^ = (sin phi^, 0, cos phi^)`` the y component of
    ``u^ x u`` is ``sin(phi - phi^)`` and ``u^ . u`` its cosine. Its magnitude is arccos(u . u^)
    exactly, and it is smooth where that has a kink (at zero).

    Parameters
    ----------
    tangents : casadi.SX, shape (3, N)
    reference : casadi.DM, shape (3, N)
    """
    sine = reference[2, :] * tangents[0, :] - reference[0, :] * tangents[2, :]
    return ca.atan2(sine, ca.sum1(reference * tangents))


@dataclass(frozen=True)
class SmoothForm:
    """A stage objective in the form IPOPT is given: minimise ``objective`` over the stage's
    variables and the epigraph ``bounds`` subject to ``constraints <= 0``.

    Attributes
    ----------
    objective : casadi.SX, scalar
        [unitless]
    bounds : casadi.SX, shape (T, 1)
        Epigraph variables t (T >= 0; none in the l2 norm) [unitless], each >= 0.
    constraints : casadi.SX, shape (G, 1)
        Smooth functions that must be <= 0 (G >= 0).
    """

    objective: ca.SX
    bounds: ca.SX
    constraints: ca.SX


def smooth_form(
    positions: ca.SX,
    tangents: ca.SX,
    reference: ReferenceData,
    alpha: np.ndarray,
    beta: np.ndarray,
    length: float,
    smoothing: float,
    norm: str = "l1",
    planar: bool = False,
) -> SmoothForm:
    """(2a) in ``norm`` as a smooth NLP with the same minimisers.

    ``l1``: (2a) is a weighted sum of Euclidean norms, with a kink wherever one of them
    vanishes, and the minimum sits on such kinks (a stage can match the rod's angle under
    every pure moment exactly). Each weighted norm gets an epigraph variable t >= 0 and the
    objective becomes the linear sum_i w_i t_i under one smooth constraint per norm (the
    standard way to hand a sum of norms to an interior-point method; the kink is then where
    a constraint becomes active, which the barrier handles, not curvature the line search
    has to cross):

    - a position error, ``sqrt(|x - x^|^2 / L^2 + eps^2) - t <= 0`` (eps keeps the cone
      smooth at its apex and raises the term by at most eps);
    - an angle error of a planar chain, ``d - t <= 0`` and ``-d - t <= 0`` with d the signed
      in-plane angle (:func:`signed_planar_angle`): exact, and linear in d;
    - an angle error of a spatial chain, ``2 asin(sqrt(|u - u^|^2 + eps^2) / 2) - t <= 0``
      (``arccos(u . u^) = 2 asin(|u - u^| / 2)`` for unit vectors: the same value with a
      bounded slope).

    Terms of weight zero are left out. ``l2``: (2a) is the root of the sum of weighted
    squares; the objective is that sum itself (the same minimisers), with the squared angle
    of a planar chain ``d^2`` and of a spatial chain the smoothed asin form squared.

    Parameters
    ----------
    positions, tangents : casadi.SX, shape (3, C n_points)
        Case-major: column ``c n_points + j`` is point j of case c [m], [unitless].
    reference : ReferenceData
    alpha, beta : ndarray, shape (n_points,)
    length : float
        L [m].
    smoothing : float
        eps [unitless].
    norm : {"l1", "l2"}
    planar : bool
        The chain's and the reference's tangents lie in the xz-plane.
    """
    if norm not in NORMS:
        raise ValueError(f"norm = {norm!r}: expected one of {', '.join(NORMS)}")
    count = reference.positions.shape[0]
    ref_x = ca.DM(reference.positions.reshape(-1, 3).T)
    ref_u = ca.DM(reference.tangents.reshape(-1, 3).T)
    dx = (positions - ref_x) / length
    eps2 = smoothing**2
    a = np.tile(np.asarray(alpha, dtype=float), count)
    b = np.tile(np.asarray(beta, dtype=float), count)
    if planar:
        angle = signed_planar_angle(tangents, ref_u)
    else:
        chord = ca.sqrt(ca.sum1((tangents - ref_u) ** 2) + eps2)
        angle = 2.0 * ca.asin(ca.fmin(chord / 2.0, 1.0))
    squared = ca.sum1(dx**2)
    if norm == "l2":
        # the root is monotonic: minimise the sum of squares itself, whose Hessian keeps the
        # cases apart (the root's couples every pair)
        total = ca.mtimes(squared, ca.DM(a)) + ca.mtimes(angle**2, ca.DM(b / np.pi**2))
        return SmoothForm(total, ca.SX.sym("t", 0), ca.SX(0, 1))
    positional = np.flatnonzero(a > 0)
    angular = np.flatnonzero(b > 0)
    t = ca.SX.sym("t", len(positional) + len(angular))
    t_x, t_u = t[: len(positional)], t[len(positional) :]
    # |v| <= t as sqrt(|v|^2 + eps^2) - t <= 0: the gradient in t is -1 everywhere (the plain
    # |v|^2 - t^2 <= 0 has a vanishing gradient and an unbounded multiplier at the apex, and
    # |v|^2 / t - t <= 0 took three times the iterations on the default stages)
    parts = [ca.sqrt(squared[positional] + eps2).T - t_x]
    if planar:
        parts += [angle[angular].T - t_u, -angle[angular].T - t_u]
    else:
        parts.append(angle[angular].T - t_u)
    weights = np.concatenate([a[positional], b[angular] / np.pi])
    return SmoothForm(ca.dot(ca.DM(weights), t), t, ca.vertcat(*parts))
