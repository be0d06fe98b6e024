"""Objective (2a): weighted position and angle errors of the reference points, PRBM vs rod.

For load case i and reference point j,

    e_x = |x_ij - x^_ij| / L,    e_u = arccos(u_ij . u^_ij),
    (2a) = sum_ij alpha_j e_x + beta_j e_u / pi,

with x the point's position and u its unit tangent, or, in the ``l2`` norm
(``identify.norm``), sqrt(sum_ij alpha_j e_x^2 + beta_j (e_u / pi)^2): the errors squared,
then weighted and summed under a root, as the validation's RMS errors sum squares.
:func:`objective_2a` evaluates either exactly as written. It is not differentiable where an
error vanishes (a norm), and arccos has an infinite slope there, so the gradient-based stage
minimises a smooth equivalent instead: ``arccos(u . u^) = 2 asin(|u - u^| / 2)`` for unit
vectors (same value, bounded slope), and each norm |e| becomes ``sqrt(|e|^2 + eps^2)``, which
changes each term by at most eps (1e-9 by default, ``identify.ipopt.smoothing``) and makes it
smooth everywhere; in the ``l2`` norm the squared position errors are smooth as they are, and
the root of the sum becomes ``sqrt(sum + eps^2)``.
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
    cosine = np.clip(np.sum(tangents * reference.tangents, axis=-1), -1.0, 1.0)
    return position_error, np.arccos(cosine)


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


def smooth_objective(
    positions: ca.MX,
    tangents: ca.MX,
    reference: ReferenceData,
    alpha: np.ndarray,
    beta: np.ndarray,
    length: float,
    smoothing: float,
    norm: str = "l1",
) -> ca.MX:
    """The smooth equivalent of (2a) in ``norm`` as a CasADi expression.

    Parameters
    ----------
    positions, tangents : casadi.MX, shape (3, C n_points)
        Case-major: column ``c n_points + j`` is point j of case c [m], [unitless].
    reference : ReferenceData
    alpha, beta : ndarray, shape (n_points,)
    length : float
        L [m].
    smoothing : float
        eps [unitless].
    norm : {"l1", "l2"}
    """
    count = reference.positions.shape[0]
    ref_x = ca.DM(reference.positions.reshape(-1, 3).T)
    ref_u = ca.DM(reference.tangents.reshape(-1, 3).T)
    dx = (positions - ref_x) / length
    du = tangents - ref_u
    eps2 = smoothing**2
    chord = ca.sqrt(ca.sum1(du**2) + eps2)
    e_u = 2.0 * ca.asin(ca.fmin(chord / 2.0, 1.0))
    a = ca.DM(np.tile(alpha, count)).T
    b = ca.DM(np.tile(beta, count)).T
    if norm == "l2":
        return ca.sqrt(ca.sum2(a * ca.sum1(dx**2) + b * (e_u / np.pi) ** 2) + eps2)
    if norm != "l1":
        raise ValueError(f"norm = {norm!r}: expected one of {', '.join(NORMS)}")
    e_x = ca.sqrt(ca.sum1(dx**2) + eps2)
    return ca.sum2(a * e_x + b * e_u / np.pi)
