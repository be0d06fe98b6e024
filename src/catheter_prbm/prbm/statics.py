"""Static equilibrium of a PRBM chain as a CasADi rootfinder.

With joint angles theta (n_dofs,), the equilibrium is

    R(theta) = K theta - sum_i J_i(theta)^T W_i(theta) = 0,

K the diagonal of physical joint stiffnesses, J_i the LOCAL_WORLD_ALIGNED frame Jacobian of
reference point i and W_i its world wrench (force, moment). World-fixed components are constant,
body-fixed components turn with the point's frame and a coil dipole m feels (R_i m) x B,
``W_i = (f_w + R_i f_b, m_w + R_i m_b + (R_i m) x B)``: every configuration-dependent load enters R
and its Jacobian through that one expression (:func:`world_wrench`). The solver works on the
normalised residual ``rho = (L / E I) R``, whose entries are dimensionless (radians of a
unit-stiffness joint).

``J_i^T W_i`` is summed without forming J, from distal sums (:func:`residual_expression`).
"""

from __future__ import annotations

import math
import threading
import warnings
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any, NamedTuple

import casadi as ca
import numpy as np

from ..errors import CatheterPrbmDeprecationWarning, ConfigError, ConvergenceError
from ..loads import AnyLoad, DipoleLoad, check_load_number
from ._compile import CASADI_LOCK, ThreadBuffers, compile_buffers
from ._driver import (
    BATCH_CONTINUED,
    BATCH_FRACTION,
    BATCH_MARGIN,
    BATCH_RESIDUAL,
    BATCH_STATUS,
    BATCH_STEPS,
    CONVERGED,
    DEFER,
    POSE_ANGLES,
    POSE_MARGIN,
    POSE_RESIDUAL,
    POSE_STABLE,
    POSE_STATUS,
    Driver,
    driver_source,
    pose_slices,
)
from .casadi_view import ChainKinematics
from .chain import PrbmChain
from .joints import RotationVector

# Columns of the load array per reference point: world force [N], world moment [N m], body force
# [N], body moment [N m] (body: components in the point's frame), magnetic dipole [A m^2] (in the
# point's frame) and the uniform field there [T] (world frame).
LOAD_WIDTH = 18
FORCE_WORLD, MOMENT_WORLD, FORCE_BODY, MOMENT_BODY = (
    slice(0, 3),
    slice(3, 6),
    slice(6, 9),
    slice(9, 12),
)
DIPOLE_BODY, FIELD = slice(12, 15), slice(15, 18)
# After the point columns, one distributed world force per unit length of tube [N/m] (3,), the
# tube's weight: each link carries r_m L of it at its midpoint.
DISTRIBUTED_WIDTH = 3

# Accepted normalised residual |rho|_inf at a solution [unitless, rad of a unit-stiffness joint]:
# Newton reaches ~1e-15; 1e-10 leaves room for the worst-conditioned loaded chains while the
# angle error it allows (|rho| / smallest tangent eigenvalue) stays far below 1e-8 rad.
RESIDUAL_TOLERANCE = 1e-10
# Newton settings of CasADi's fast_newton (no globalisation: continuation provides it).
# Stopping at 1e-12 (Newton's next iterate is then at ~1e-20) saves an iteration over 1e-14
# while staying 100 times inside RESIDUAL_TOLERANCE.
NEWTON_OPTIONS = {"abstol": 1e-12, "abstolStep": 1e-12, "max_iter": 40}
# A tangent stiffness eigenvalue at or below this (normalised) counts as critical, not stable.
STABILITY_MARGIN = 1e-9
# Largest joint-angle change accepted in one continuation step [rad]: a bigger jump means Newton
# left the branch being followed.
_MAX_STEP_ANGLE = 0.5
# A Newton solve straight from the warm start (the unloaded state by default) is accepted only
# if no joint angle moved more than this [rad]. Beyond it Newton can land, without warning, on a
# remote stable equilibrium (a chain folded back against its load) that the quasi-static loading
# path never reaches; such cases are solved by continuation, which defines the branch.
DIRECT_TRUST_ANGLE = 1.0
_MIN_LOAD_STEP = 1e-6
# Continuation rounds (load steps tried) per case before it fails.
_MAX_ROUNDS = 400
# Cases per compiled map call: large enough that the Python loop over chunks costs < 0.3 us per
# case. Remainders and short batches (continuation rounds of a few dozen cases) go in maps of
# _SMALL_BATCH, so padding wastes at most _SMALL_BATCH - 1 evaluations per call, not 63 (this
# halved the continuation's share of a random Table IV batch).
_BATCH = 64
_SMALL_BATCH = 8


def _deprecated(old: str, new: str) -> None:
    warnings.warn(
        f"{old} is deprecated and goes in the next release; use {new}",
        CatheterPrbmDeprecationWarning,
        stacklevel=3,
    )


def world_wrench(rotation: ca.SX, load: ca.SX) -> tuple[ca.SX, ca.SX]:
    """World force [N] (3,) and moment [N m] (3,) at a point from its load columns.

    Every configuration-dependent load enters here, as a function of the point's rotation R:
    body-fixed components turn with it, and a coil's dipole m (fixed in the coil) feels the
    torque (R m) x B in the world field B.
    """
    force = load[FORCE_WORLD] + ca.mtimes(rotation, load[FORCE_BODY])
    moment = load[MOMENT_WORLD] + ca.mtimes(rotation, load[MOMENT_BODY])
    moment = moment + ca.cross(ca.mtimes(rotation, load[DIPOLE_BODY]), load[FIELD])
    return force, moment


def coordinate_stiffness(chain: PrbmChain, k: Any, ratio: Any = None) -> list[Any]:
    """Normalised spring of every coordinate, in configuration order: ``k_j`` for bending,
    ``k_j G J / E I`` for twist (the joint energy of :mod:`~catheter_prbm.prbm.joints`, in
    units of E I / L); ``ratio`` is G J / E I (default the chain's; a symbol in shared
    compiled code)."""
    if ratio is None:
        ratio = chain.torsional_stiffness / chain.bending_stiffness
    return [
        k[j] * (ratio if component == 2 else 1.0)
        for j in range(chain.n_joints)
        for component in chain.axes
    ]


def residual_expression(
    kin: ChainKinematics, k: ca.SX, loads: ca.SX, scale: Any = None, ratio: Any = None
) -> ca.SX:
    """Normalised equilibrium residual rho(q; r, k, loads), SX of shape (n_dofs,).

    Coordinate d (axis a_d through o_d: a revolute's axis, or a column of a rotation-vector
    joint's left Jacobian in world axes) carries the moment of every load distal to it:
    ``tau_d = a_d . sum_i (M_i + (p_i - o_d) x F_i) = a_d . (S_M - o_d x S_F)`` (computed for
    rotation-vector joints as ``J_l^T (R_parent^T W)``, without forming the axes) with the
    distal sums ``S_F = sum_i F_i`` and ``S_M = sum_i (M_i + p_i x F_i)``, accumulated from the
    tip (this is ``J_i^T W_i`` summed, without forming J; it keeps the expression, and the
    Jacobian CasADi derives from it, small).

    A distributed world force f per unit length (the tube's weight) puts ``f r_m L`` at the
    midpoint of link m, the resultant of f over a straight link: exact for the rigid links.

    Parameters
    ----------
    kin : ChainKinematics
        Symbolic kinematics (holds q and r).
    k : casadi.SX
        Normalised stiffnesses, shape (n,).
    loads : casadi.SX
        Load columns, shape (LOAD_WIDTH n_points + DISTRIBUTED_WIDTH,): point by point, then
        the distributed force [N/m].
    scale : casadi.SX or float, optional
        L / E I [1/(N m)]; default the chain's (a symbol in shared compiled code).
    ratio : casadi.SX or float, optional
        G J / E I [unitless]; default the chain's.
    """
    chain = kin.chain
    if scale is None:
        scale = chain.length / chain.bending_stiffness
    # Distal sums after each PRBM joint j (loads on links j+1..n): index by joints_before.
    sum_force = [ca.SX.zeros(3) for _ in range(chain.n_joints + 1)]
    sum_moment = [ca.SX.zeros(3) for _ in range(chain.n_joints + 1)]
    for i, pose in enumerate(kin.points):
        force, moment = world_wrench(pose.rotation, loads[LOAD_WIDTH * i : LOAD_WIDTH * (i + 1)])
        m = pose.joints_before
        sum_force[m] = sum_force[m] + force
        sum_moment[m] = sum_moment[m] + moment + ca.cross(pose.position, force)
    start = LOAD_WIDTH * len(kin.points)
    per_length = loads[start : start + DISTRIBUTED_WIDTH]
    for m in range(1, chain.n_joints + 1):  # link 0 is the clamped base link
        rotation, origin = kin.links[m]
        link = kin.r[m] * kin.length
        weight = per_length * link
        midpoint = origin + rotation[:, 2] * (0.5 * link)
        sum_force[m] = sum_force[m] + weight
        sum_moment[m] = sum_moment[m] + ca.cross(midpoint, weight)
    for m in range(chain.n_joints - 1, -1, -1):  # suffix sums: distal to joint m+1
        sum_force[m] = sum_force[m] + sum_force[m + 1]
        sum_moment[m] = sum_moment[m] + sum_moment[m + 1]
    terms = []
    joint = chain.joint
    springs = coordinate_stiffness(chain, k, ratio)
    for j, (parent, theta, origin) in enumerate(kin.joints):
        # Loads distal to PRBM joint j (0-based) are those with joints_before >= j + 1; their
        # moment about the joint point gives the generalized forces: a_d . W for revolutes
        # (world axes), J_l^T (R_parent^T W) for rotation-vector joints (prbm.joints).
        wrench = sum_moment[j + 1] - ca.cross(origin, sum_force[j + 1])
        if isinstance(joint, RotationVector):
            forces = joint.generalized_forces(theta, ca.mtimes(parent.T, wrench))
        else:
            width = joint.n_coordinates
            axes = kin.revolutes[j * width : (j + 1) * width]
            forces = [ca.dot(revolute.axis, wrench) for revolute in axes]
        for c in range(joint.n_coordinates):
            terms.append(springs[j * joint.n_coordinates + c] * theta[c] - scale * forces[c])
    return ca.vertcat(*terms)


@dataclass(frozen=True)
class Stability:
    """Stability of a PRBM equilibrium from its tangent stiffness dR/dtheta.

    Attributes
    ----------
    stable : bool
        The normalised tangent stiffness is positive definite (symmetric tangents) or has
        eigenvalues with real parts above :data:`STABILITY_MARGIN` (others).
    margin : float
        Smallest LDL^T pivot of the symmetric part of the normalised tangent (positive iff it
        is positive definite), or, where that part is not, the smallest real part of an
        eigenvalue [unitless].
    criterion : {"energy", "divergence"}
        ``"energy"`` when the tangent is symmetric (conservative loads: world forces, planar
        moments): positive definite Hessian of the potential energy. ``"divergence"`` otherwise
        (body-fixed loads, spatial moments): no adjacent equilibrium along the loading path.
    """

    stable: bool
    margin: float
    criterion: str


def stability_of(tangent: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Stable mask, margin and symmetric mask of tangents, shape (N, n, n) -> 3 x (N,)."""
    tangent = np.asarray(tangent)
    asym = np.abs(tangent - np.swapaxes(tangent, 1, 2)).max(axis=(1, 2))
    size = np.abs(tangent).max(axis=(1, 2))
    symmetric = asym <= 1e-10 * np.maximum(size, 1.0)
    margin = np.empty(len(tangent))
    finite = np.isfinite(tangent).all(axis=(1, 2))
    margin[~finite] = -np.inf
    sym = symmetric & finite
    if sym.any():
        margin[sym] = np.linalg.eigvalsh(0.5 * (tangent[sym] + np.swapaxes(tangent[sym], 1, 2)))[
            :, 0
        ]
    general = ~symmetric & finite
    if general.any():
        margin[general] = np.linalg.eigvals(tangent[general]).real.min(axis=1)
    return margin > STABILITY_MARGIN, margin, symmetric


def ldl_pivots(matrix: ca.SX) -> ca.SX:
    """Pivots of the LDL^T factorisation (no pivoting) of the symmetric part of ``matrix``.

    A symmetric matrix is positive definite iff every pivot is positive (Sylvester); a
    non-positive pivot, or a non-finite one after it, means it is not. SX of shape (n,).
    """
    n = matrix.size1()
    a = 0.5 * (matrix + matrix.T)
    lower = [[ca.SX(0)] * n for _ in range(n)]
    pivots: list[ca.SX] = []
    for k in range(n):
        pivot = a[k, k] - sum((lower[k][j] ** 2 * pivots[j] for j in range(k)), ca.SX(0))
        pivots.append(pivot)
        for i in range(k + 1, n):
            total = sum((lower[i][j] * lower[k][j] * pivots[j] for j in range(k)), ca.SX(0))
            lower[i][k] = (a[i, k] - total) / pivot
    return ca.vertcat(*pivots)


def stability_from_pivots(
    tangent: np.ndarray, pivots: np.ndarray, asymmetry: np.ndarray
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Stable mask, margin and symmetric mask from compiled LDL^T pivots, shapes (N,...).

    Symmetric tangents: positive definite iff every pivot exceeds :data:`STABILITY_MARGIN`;
    margin = smallest pivot. Non-symmetric: a positive definite symmetric part suffices (all
    eigenvalues then have positive real parts); otherwise the eigenvalues decide, and the
    margin is their smallest real part.
    """
    size = np.abs(tangent).max(axis=(1, 2))
    symmetric = asymmetry <= 1e-10 * np.maximum(size, 1.0)
    with np.errstate(invalid="ignore"):
        definite = np.all(pivots > STABILITY_MARGIN, axis=1)
        margin = np.where(np.isfinite(pivots).all(axis=1), pivots.min(axis=1), -np.inf)
    stable = definite.copy()
    check = ~definite & ~symmetric & np.isfinite(tangent).all(axis=(1, 2))
    if check.any():
        stable[check], margin[check], _ = stability_of(tangent[check])
    return stable, margin, symmetric


class _Root(NamedTuple):
    """One compiled Newton solve (see :meth:`PrbmStatics._solve_one`)."""

    angles: np.ndarray  # (n_dofs,) [rad]
    residual: float  # |rho|_inf
    tangent: np.ndarray  # (n_dofs, n_dofs)
    stable: bool
    margin: float
    symmetric: bool
    jump: float  # largest joint-angle change from the start [rad]
    on_path: bool  # the root lies on the side the start's generalized forces push to
    positions: np.ndarray  # (n_points, 3) [m]
    rotations: np.ndarray  # (n_points, 3, 3)


class CaseSolution(NamedTuple):
    """One equilibrium (:meth:`PrbmStatics.solve`); a named tuple, so it also unpacks as
    ``angles, residual, stability, diagnostics, positions, rotations``.

    Attributes
    ----------
    angles : ndarray, shape (n_dofs,)
        Joint coordinates [rad].
    residual : float
        |rho|_inf at the angles [unitless].
    stability : Stability
        The tangent stiffness test.
    diagnostics : dict
        How the case was solved: ``method`` (``"newton"`` or ``"continuation"``), ``residual``,
        and for continuation ``load_fraction``, ``continuation_steps``, ``stability_margin``.
    positions : ndarray, shape (n_points, 3)
        Reference point positions [m].
    rotations : ndarray, shape (n_points, 3, 3)
        Reference frame rotations (world <- point).
    """

    angles: np.ndarray
    residual: float
    stability: Stability
    diagnostics: dict[str, object]
    positions: np.ndarray
    rotations: np.ndarray


@dataclass(frozen=True)
class BatchResult:
    """Equilibria of many cases (arrays indexed by case first).

    Attributes
    ----------
    angles : ndarray, shape (N, n_dofs)
        Joint angles [rad] (NaN where the case failed).
    positions : ndarray, shape (N, n_points, 3)
        Reference point positions [m].
    rotations : ndarray, shape (N, n_points, 3, 3)
        Reference frame rotations (world <- point).
    residual : ndarray, shape (N,)
        |rho|_inf at the returned angles [unitless].
    margin : ndarray, shape (N,)
        Stability margin, as :attr:`Stability.margin` [unitless].
    converged : ndarray of bool, shape (N,)
        Residual within tolerance and stable.
    continued : ndarray of bool, shape (N,)
        Solved by load continuation: the direct Newton root failed, was unstable, moved
        more than :data:`DIRECT_TRUST_ANGLE` from its start, or lay against the start's
        generalized forces (off the loading path).
    """

    angles: np.ndarray
    positions: np.ndarray
    rotations: np.ndarray
    residual: np.ndarray
    margin: np.ndarray
    converged: np.ndarray
    continued: np.ndarray

    @property
    def failed(self) -> np.ndarray:
        """Indices of the cases without a stable solution."""
        return np.flatnonzero(~self.converged)


GEOMETRY_SCALARS = 3  # L, L / E I, G J / E I; then the points' arc lengths
_RATIO = 2  # where G J / E I sits in the geometry vector


def geometry_vector(chain: PrbmChain) -> np.ndarray:
    """What compiled statics take of a chain besides r and k, shape (3 + n_points,): the tube
    length L [m], L / E I [1/(N m)], G J / E I [unitless] and the points' arc lengths [m]."""
    return np.array(
        [
            chain.length,
            chain.length / chain.bending_stiffness,
            chain.torsional_stiffness / chain.bending_stiffness,
            *(point.s for point in chain.points),
        ]
    )


class _Symbolic:
    """A chain's kinematics and residual as CasADi expressions, with its geometry (L, E I,
    G J, the points' arc lengths) either as the chain's numbers (``shared=False``: what the
    virtual machine and the identification's NLP evaluate, p = [r, k, loads]) or as symbols
    (``shared=True``: the compiled code every chain of the structure shares,
    p = [r, k, geometry, loads], :func:`geometry_vector`)."""

    def __init__(self, chain: PrbmChain, shared: bool) -> None:
        self.chain = chain
        self.n_dofs = chain.n_dofs
        self.n_points = len(chain.points)
        self.n_point_loads = LOAD_WIDTH * self.n_points
        self.n_loads = self.n_point_loads + DISTRIBUTED_WIDTH
        self.scale: Any
        self.ratio: Any
        if shared:
            g = ca.SX.sym("g", GEOMETRY_SCALARS + self.n_points)
            self.geometry = g
            self.kinematics = ChainKinematics(chain, length=g[0], arcs=g[GEOMETRY_SCALARS:])
            self.scale, self.ratio = g[1], g[2]
        else:
            self.geometry = ca.SX.sym("g", 0)
            self.kinematics = ChainKinematics(chain)
            self.scale = chain.length / chain.bending_stiffness
            self.ratio = chain.torsional_stiffness / chain.bending_stiffness
        self.n_parameters = 2 * chain.n_joints + 1 + self.geometry.numel()
        kin = self.kinematics
        # dense: a point on the base link has constant (structurally sparse) pose entries
        positions = ca.densify(ca.horzcat(*[pose.position for pose in kin.points]))
        rotations = ca.densify(ca.horzcat(*[pose.rotation for pose in kin.points]))
        inputs, names = [kin.q, kin.r], ["q", "r"]
        if shared:
            inputs, names = [*inputs, self.geometry], [*names, "g"]
        self.poses = ca.Function("poses", inputs, [positions, rotations], names, ["p", "R"])


def _residual_symbols(symbolic: _Symbolic, layout: str) -> tuple[ca.SX, ca.SX, ca.SX]:
    """(q, p, rho) of a load layout: joint angles, p = [r, k, (geometry,) loads] and the
    normalised residual, with the load columns the layout leaves out set to zero (see
    :class:`_Kernel`)."""
    chain, kin = symbolic.chain, symbolic.kinematics
    k = ca.SX.sym("k", chain.n_joints)
    w = ca.SX.sym("w", symbolic.n_loads)
    used = w
    if layout != "full":
        keep_columns = [FORCE_WORLD, MOMENT_WORLD]
        if layout == "magnetic":
            keep_columns += [DIPOLE_BODY, FIELD]
        mask = np.zeros(symbolic.n_loads, dtype=bool)
        mask[symbolic.n_point_loads :] = True  # the distributed force is world-fixed
        for i in range(symbolic.n_points):
            for columns in keep_columns:
                mask[LOAD_WIDTH * i + columns.start : LOAD_WIDTH * i + columns.stop] = True
        used = ca.vertcat(*[w[i] if keep else 0 for i, keep in enumerate(mask)])
    rho = residual_expression(kin, k, used, symbolic.scale, symbolic.ratio)
    return kin.q, ca.vertcat(kin.r, k, symbolic.geometry, w), rho


def _parameter_jacobian(statics: _Symbolic) -> ca.Function:
    """``parameter_jacobian(q, p) -> (d rho / d q, d rho / d p)`` of every load column."""
    q, p, rho = _residual_symbols(statics, "full")
    return ca.Function(
        "parameter_jacobian",
        [q, p],
        [ca.densify(ca.jacobian(rho, q)), ca.densify(ca.jacobian(rho, p))],
        ["q", "p"],
        ["drho_dq", "drho_dp"],
        {"cse": True},
    )


class _Kernel:
    """Equilibrium functions for one load layout: ``"world"`` (world forces and moments),
    ``"magnetic"`` (and coil dipoles) or ``"full"`` (and body-fixed loads).

    Unused load columns are left out of the expression, so the common world-load case does not
    pay for rotating zero body loads (a third of the spatial chain's instructions).
    """

    single: ThreadBuffers
    batch: ThreadBuffers
    small_batch: ThreadBuffers
    driver: Driver | None

    def __init__(self, statics: _Symbolic, layout: str, shared: _Kernel | None = None) -> None:
        chain = statics.chain
        q, p, rho = _residual_symbols(statics, layout)
        cse = {"cse": True}  # common subexpressions: ~25 % fewer instructions in the tangent
        self.residual = ca.Function("residual", [q, p], [rho], ["q", "p"], ["rho"], cse)
        tangent = ca.densify(ca.jacobian(rho, q))
        self.residual_tangent = ca.Function(
            "residual_tangent", [q, p], [rho, tangent], ["q", "p"], ["rho", "tangent"], cse
        )
        # The rootfinder's Newton steps and the equilibrium's tangent at the root come from one
        # function (outputs in the order the rootfinder takes: Jacobian, residual), so the
        # generated C holds the residual's Jacobian once, not twice (the rootfinder's own
        # would be a second copy: ~40 % of a kernel's code and of its compile time).
        self.tangent_residual = ca.Function(
            "tangent_residual", [q, p], [tangent, rho], ["q", "p"], ["tangent", "rho"], cse
        )
        # Failures are detected from the residual and stability outputs (as the compiled code
        # does), not by an exception, so the virtual-machine fallback behaves the same.
        self.rootfinder = ca.rootfinder(
            "equilibrium_rf",
            "fast_newton",
            self.residual,
            {
                **NEWTON_OPTIONS,
                "error_on_fail": False,
                "jacobian_function": self.tangent_residual,
            },
        )
        q0 = ca.MX.sym("q0", statics.n_dofs)
        pm = ca.MX.sym("p", p.numel())
        qs = self.rootfinder(q0, pm)
        tangent_s, rho_s = self.tangent_residual(qs, pm)
        t = ca.SX.sym("t", statics.n_dofs, statics.n_dofs)
        checks = ca.Function(
            "checks", [t], [ldl_pivots(t), ca.mmax(ca.fabs(t - t.T))], {"cse": True}
        )
        pivots_s, asymmetry_s = checks(tangent_s)
        # A root is on the loading path only if it lies on the side the start's generalized
        # forces push to: moved . K^-1 (-rho(q0)) > 0. Near a bifurcation (a column close to or
        # beyond its buckling load) Newton's first step is long and can carry it to the mirror
        # branch, against the imperfection, whose generalized force at the start decides the
        # side. One residual evaluation at q0 (no tangent: the check costs ~5 % of a solve).
        rho_0 = self.residual(q0, pm)
        k_dofs = ca.vertcat(
            *coordinate_stiffness(
                chain, pm[chain.n_joints + 1 : 2 * chain.n_joints + 1], self._ratio(statics, pm)
            )
        )
        push = -rho_0 / k_dofs
        moved = qs - q0
        alignment = ca.dot(moved, push) / (ca.norm_2(moved) * ca.norm_2(push) + 1e-300)
        # Scalars for the single-call path (no NumPy reductions in Python): |rho|_inf,
        # |tangent|_max, the smallest pivot, the largest joint-angle change from q0 and the
        # cosine between the root's displacement and the start's push.
        summary = ca.vertcat(
            ca.mmax(ca.fabs(rho_s)),
            ca.mmax(ca.fabs(tangent_s)),
            ca.mmin(pivots_s),
            ca.mmax(ca.fabs(qs - q0)),
            alignment,
        )
        self.equilibrium = ca.Function(
            "equilibrium",
            [q0, pm],
            [qs, rho_s, tangent_s, pivots_s, asymmetry_s, summary],
            ["q0", "p"],
            ["q", "rho", "tangent", "pivots", "asymmetry", "summary"],
        )
        # The single-case path also returns the reference frames' poses at the solution.
        pose_inputs = [qs, pm[: chain.n_joints + 1]]
        if statics.geometry.numel():
            start = 2 * chain.n_joints + 1
            pose_inputs.append(pm[start : start + statics.geometry.numel()])
        positions_s, rotations_s = statics.poses(*pose_inputs)
        self.equilibrium_poses = ca.Function(
            "equilibrium_poses",
            [q0, pm],
            [qs, rho_s, tangent_s, pivots_s, asymmetry_s, summary, positions_s, rotations_s],
            ["q0", "p"],
            ["q", "rho", "tangent", "pivots", "asymmetry", "summary", "positions", "rotations"],
        )
        self.sensitivity = ca.Function(
            "sensitivity", [q0, pm], [qs, ca.jacobian(qs, pm)], ["q0", "p"], ["q", "dq_dp"]
        )
        if shared is not None:  # the compiled code of the structure
            self.single, self.batch = shared.single, shared.batch
            self.small_batch, self.driver = shared.small_batch, shared.driver
            return
        constants = {
            "tolerance": RESIDUAL_TOLERANCE,
            "margin": STABILITY_MARGIN,
            "trust": DIRECT_TRUST_ANGLE,
            "max_step": _MAX_STEP_ANGLE,
            "min_step": _MIN_LOAD_STEP,
            "max_rounds": _MAX_ROUNDS,
        }
        compiled = compile_buffers(
            f"prbm_{chain.n_joints}_{chain.structure_name}_{layout}",
            [
                self.equilibrium,
                self.equilibrium.map(_BATCH),
                self.equilibrium.map(_SMALL_BATCH),
                self.equilibrium_poses,
            ],
            driver_source(
                self.equilibrium, self.equilibrium_poses, statics.n_parameters, constants
            ),
        )
        # Compiled functions shared by threads, per-thread buffers. One case: the
        # equilibrium with the frame poses (outputs 0-5 as the batch's).
        self.single = compiled["equilibrium_poses"]
        self.batch = compiled[f"map{_BATCH}_equilibrium"]
        self.small_batch = compiled[f"map{_SMALL_BATCH}_equilibrium"]
        # The direct solve and continuation loop in C (None in the virtual machine).
        plain = compiled["equilibrium"]
        self.driver = (
            Driver(plain.function, self.single.function, plain.library) if plain.library else None
        )

    @staticmethod
    def _ratio(statics: _Symbolic, pm: ca.MX) -> Any:
        """G J / E I inside a function of p: its geometry entry, or the chain's number."""
        if statics.geometry.numel():
            return pm[2 * statics.chain.n_joints + 1 + _RATIO]
        return statics.ratio


class _Shared:
    """The compiled code of one chain structure (joint count and model, torsion, the points'
    names and topology), built once per process and shared by every chain of that structure,
    whatever its tube (L, E I, G J) and the points' arc lengths, which are inputs
    (:func:`geometry_vector`)."""

    def __init__(self, chain: PrbmChain) -> None:
        self.symbolic = symbolic = _Symbolic(chain, shared=True)
        self.lock = threading.RLock()
        compiled = compile_buffers(
            f"prbm_{chain.n_joints}_{chain.structure_name}_poses", [symbolic.poses.map(_BATCH)]
        )
        self.pose_batch = compiled[f"map{_BATCH}_poses"]
        self.built: dict[str, Any] = {}  # kernels by layout, and the parameter Jacobians

    def kernel(self, layout: str) -> _Kernel:
        kernel: _Kernel = _once(
            self.built, self.lock, layout, lambda: _Kernel(self.symbolic, layout)
        )
        return kernel

    def parameter_jacobian(self) -> ThreadBuffers:
        """The compiled residual Jacobians (built on first use: control code needs them,
        the identification does not; only the residual's Jacobians, not a rootfinder)."""
        chain = self.symbolic.chain

        def build() -> ThreadBuffers:
            compiled = compile_buffers(
                f"prbm_{chain.n_joints}_{chain.structure_name}_jacobians",
                [_parameter_jacobian(self.symbolic)],
            )
            return compiled["parameter_jacobian"]

        buffers: ThreadBuffers = _once(self.built, self.lock, "parameter_jacobian", build)
        return buffers


def structure_key(chain: PrbmChain) -> tuple[object, ...]:
    """What a chain's compiled statics depend on: the joint count, the joint model and
    torsion (``structure_name``) and the reference points' names and topology; not the tube
    or the arc lengths."""
    return (
        chain.n_joints,
        chain.structure_name,
        tuple((p.name, p.joints_before) for p in chain.points),
    )


_SHARED: dict[tuple[object, ...], _Shared] = {}
_SHARED_LOCK = threading.Lock()


def _once(cache: dict[Any, Any], lock: Any, key: Any, build: Any) -> Any:
    """``cache[key]``, built by ``build()`` once, whichever thread asks first."""
    value = cache.get(key)
    if value is None:
        with lock:  # one build (and compilation) per key
            value = cache.get(key)
            if value is None:
                value = cache[key] = build()
    return value


def _shared_for(chain: PrbmChain) -> _Shared:
    shared: _Shared = _once(_SHARED, _SHARED_LOCK, structure_key(chain), lambda: _Shared(chain))
    return shared


def shared_structures() -> int:
    """How many chain structures this process has compiled statics for (the evidence that
    designs of one structure share them)."""
    return len(_SHARED)


class PrbmStatics:
    """Equilibrium, pose and sensitivity functions of one chain.

    Link lengths ``r`` and stiffnesses ``k`` are inputs, so one instance serves a whole
    identification; the compiled code is that of the chain's structure (:class:`_Shared`),
    shared with every chain of the same joints, joint model and topology, the tube and the
    points' arc lengths being inputs too. Use :func:`statics_for` to share instances.

    Thread safety: an instance holds no per-call state. The compiled functions are shared; each
    thread evaluates them in call buffers of its own (:class:`~._compile.ThreadBuffers`), and
    the kernels built on first use are built once under a lock. Virtual-machine evaluations
    (``derivatives``, the uncompiled fallback) hold :data:`~._compile.CASADI_LOCK`.

    Parameters
    ----------
    chain : PrbmChain
        The chain (its parameters are only defaults).
    """

    def __init__(self, chain: PrbmChain) -> None:
        self.chain = chain
        self.n_dofs = chain.n_dofs
        self.n_points = len(chain.points)
        self.n_parameters = 2 * chain.n_joints + 1
        self.n_point_loads = LOAD_WIDTH * self.n_points
        self.n_loads = self.n_point_loads + DISTRIBUTED_WIDTH  # and the distributed force
        self._shape = (self.n_loads,)
        self._symbolic = _Symbolic(chain, shared=False)
        self.kinematics = self._symbolic.kinematics
        self.poses = self._symbolic.poses
        self._shared = _shared_for(chain)
        self.geometry = geometry_vector(chain)
        self.geometry.setflags(write=False)
        self._lock = threading.RLock()  # guards the kernels and functions built on first use
        self._kernels: dict[str, _Kernel] = {}
        self._zero = np.zeros(self.n_dofs)
        self._zero.setflags(write=False)

    def _with_geometry(self, parameters: np.ndarray) -> np.ndarray:
        """[r, k] (n_parameters,) or (M, n_parameters) with the chain's geometry appended:
        the parameters of the shared compiled code."""
        if parameters.ndim == 1:
            return np.concatenate([parameters, self.geometry])
        return np.hstack(
            [parameters, np.broadcast_to(self.geometry, (len(parameters), self.geometry.size))]
        )

    def kernel(self, layout: bool | str) -> _Kernel:
        """Equilibrium functions for a load layout: ``"world"`` (or False: world loads only),
        ``"magnetic"`` (world loads and dipoles) or ``"full"`` (or True: every column)."""
        name = "full" if layout is True else "world" if layout is False else str(layout)
        if name not in ("world", "magnetic", "full"):
            raise ValueError(f"kernel layout {layout!r}: expected world, magnetic or full")
        kernel: _Kernel = _once(
            self._kernels,
            self._lock,
            name,
            lambda: _Kernel(self._symbolic, name, self._shared.kernel(name)),
        )
        return kernel

    @property
    def residual(self) -> ca.Function:
        """``residual(q, p) -> rho`` (all load columns), p = [r, k, loads]."""
        return self.kernel(True).residual

    @property
    def residual_tangent(self) -> ca.Function:
        """``residual_tangent(q, p) -> (rho, d rho / d q)`` (all load columns)."""
        return self.kernel(True).residual_tangent

    def kernel_for(self, loads: np.ndarray) -> _Kernel:
        """The kernel for combined loads (..., n_loads) from their nonzero point columns."""
        points = loads.reshape(-1, self.n_loads)[:, : self.n_point_loads]
        columns = points.reshape(-1, LOAD_WIDTH)
        if columns[:, FORCE_BODY.start : MOMENT_BODY.stop].any():
            return self.kernel("full")
        if columns[:, DIPOLE_BODY].any():
            return self.kernel("magnetic")
        return self.kernel("world")

    # ------------------------------------------------------------------------------------------

    def combined_loads(
        self, loads: np.ndarray, distributed: np.ndarray | None = None, count: int = 1
    ) -> np.ndarray:
        """Point load columns and the distributed force of ``count`` cases as one array.

        Parameters
        ----------
        loads : ndarray, shape (count, n_points, LOAD_WIDTH) or (count, n_points LOAD_WIDTH)
            Load columns per reference point [N, N m, A m^2, T]; for one case also
            (n_points, LOAD_WIDTH) or flat. Or already combined, (count, n_loads), with the
            distributed force last (then ``distributed`` must be None).
        distributed : ndarray, shape (3,) or (count, 3), optional
            World force per unit length along the tube [N/m] (the tube's weight); default zero.
        count : int
            Number of cases.

        Returns
        -------
        ndarray, shape (count, n_loads)
        """
        points = np.asarray(loads, dtype=float)
        if distributed is None and points.size == count * self.n_loads:
            return points.reshape(count, self.n_loads)
        if points.size != count * self.n_point_loads:
            raise ConfigError(
                f"loads shape {points.shape}: expected ({count}, {self.n_points}, {LOAD_WIDTH}) "
                f"point load columns, or ({count}, {self.n_loads}) with the distributed force"
            )
        combined = np.empty((count, self.n_loads))
        combined[:, : self.n_point_loads] = points.reshape(count, self.n_point_loads)
        if distributed is None:
            combined[:, self.n_point_loads :] = 0.0
            return combined
        per_length = np.asarray(distributed, dtype=float)
        if per_length.shape not in ((DISTRIBUTED_WIDTH,), (count, DISTRIBUTED_WIDTH)):
            raise ConfigError(
                f"distributed force shape {per_length.shape}: expected (3,) or ({count}, 3) [N/m]"
            )
        combined[:, self.n_point_loads :] = per_length
        return combined

    def _parameter_matrix(self, parameters: np.ndarray, count: int) -> np.ndarray:
        parameters = np.asarray(parameters, dtype=float)
        if parameters.ndim == 1:
            parameters = np.broadcast_to(parameters, (count, parameters.size))
        if parameters.shape != (count, self.n_parameters):
            raise ConfigError(
                f"parameters shape {parameters.shape}: expected ({count}, {self.n_parameters}) "
                "or (n_parameters,) as [r, k]"
            )
        return parameters

    def _evaluate(
        self, kernel: _Kernel, q0: np.ndarray, p: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """Newton from q0 (M, n_dofs) with p (M, width).

        Returns angles (M, n_dofs), |rho|_inf (M,), stable (M,), margin (M,) and on_path (M,):
        the root lies on the side the start's generalized forces push to (see
        :meth:`solve`).
        """
        count = len(q0)
        nd = self.n_dofs
        angles = np.empty((count, nd))
        residual = np.empty(count)
        tangent = np.empty((count, nd, nd))
        pivots = np.empty((count, nd))
        asymmetry = np.empty(count)
        width = p.shape[1]
        alignment = np.empty(count)
        begin = 0
        while begin < count:
            remaining = count - begin
            if count <= 4:  # a few cases: the single function, no padding
                buffers, chunk = kernel.single, 1
            elif remaining > _BATCH - _SMALL_BATCH:
                buffers, chunk = kernel.batch, _BATCH
            else:
                buffers, chunk = kernel.small_batch, _SMALL_BATCH
            call = buffers.call
            end = min(begin + chunk, count)
            size = end - begin
            q_in = call.inputs[0].reshape(chunk, nd)
            p_in = call.inputs[1].reshape(chunk, width)
            q_in[:size] = q0[begin:end]
            p_in[:size] = p[begin:end]
            if size < chunk:  # pad with the last case
                q_in[size:] = q_in[size - 1]
                p_in[size:] = p_in[size - 1]
            call()
            out = [call.outputs[i].reshape(chunk, -1) for i in range(6)]
            angles[begin:end] = out[0][:size]
            residual[begin:end] = np.abs(out[1][:size]).max(axis=1)
            tangent[begin:end] = out[2][:size].reshape(size, nd, nd)
            pivots[begin:end] = out[3][:size]
            asymmetry[begin:end] = out[4][:size, 0]
            alignment[begin:end] = out[5][:size, 4]
            begin = end
        tangent = np.swapaxes(tangent, 1, 2)  # column-major blocks
        residual[~np.isfinite(residual)] = np.inf
        stable, margin, _ = stability_from_pivots(tangent, pivots, asymmetry)
        moved = np.abs(angles - q0).max(axis=1)
        with np.errstate(invalid="ignore"):
            on_path = (alignment > 0.0) | (moved <= 1e-12)
        return angles, residual, stable, margin, on_path

    def solve_arrays(self, *args: Any, **kwargs: Any) -> BatchResult:
        """Deprecated: :meth:`solve_batch` (the same arguments and result)."""
        _deprecated("PrbmStatics.solve_arrays", "PrbmStatics.solve_batch")
        return self.solve_batch(*args, **kwargs)

    def solve_batch(
        self,
        loads: np.ndarray,
        parameters: np.ndarray,
        warm_start: np.ndarray | None = None,
        distributed: np.ndarray | None = None,
    ) -> BatchResult:
        """Equilibria of N cases given as arrays; never raises on a failed case.

        Each case is first solved by Newton from its warm start; cases that do not converge, or
        converge to an unstable equilibrium, are re-solved together by load continuation from
        the unloaded state.

        Parameters
        ----------
        loads : ndarray, shape (N, n_points, LOAD_WIDTH) or (N, n_points * LOAD_WIDTH)
            Load columns per reference point [N, N m].
        parameters : ndarray, shape (2 n + 1,) or (N, 2 n + 1)
            ``[r, k]`` for all cases or per case [unitless].
        warm_start : ndarray, shape (N, n_dofs), optional
            Initial joint angles [rad]; default zero (unloaded).
        distributed : ndarray, shape (3,) or (N, 3), optional
            World force per unit length along the tube [N/m] (the tube's weight); default zero.
        """
        loads = np.asarray(loads, dtype=float)
        count = loads.shape[0]
        loads = self.combined_loads(loads, distributed, count)
        parameters = self._parameter_matrix(parameters, count)
        start = np.zeros((count, self.n_dofs)) if warm_start is None else np.asarray(warm_start)
        if start.shape != (count, self.n_dofs):
            raise ConfigError(f"warm_start shape {start.shape}: expected ({count}, {self.n_dofs})")
        kernel = self.kernel_for(loads)
        full = self._with_geometry(parameters)
        p = np.hstack([full, loads])
        if kernel.driver is not None:
            angles, out = kernel.driver.solve(start, p)
            converged = out[:, BATCH_STATUS] == CONVERGED
            residual, margin = out[:, BATCH_RESIDUAL].copy(), out[:, BATCH_MARGIN].copy()
            continued = out[:, BATCH_CONTINUED] == 1.0
            deferred = np.flatnonzero(out[:, BATCH_STATUS] == DEFER)
        else:
            angles = np.empty((count, self.n_dofs))
            residual, margin = np.empty(count), np.empty(count)
            converged, continued = np.zeros(count, bool), np.zeros(count, bool)
            deferred = np.arange(count)
        if len(deferred):  # in Python: eigenvalues decide stability (or no compiler)
            i = deferred
            angles[i], residual[i], margin[i], converged[i], continued[i] = self._solve_python(
                kernel, start[i], full[i], loads[i], p[i]
            )
        angles[~converged] = np.nan
        positions, rotations = self.frame_poses(angles, parameters)
        return BatchResult(angles, positions, rotations, residual, margin, converged, continued)

    def _solve_python(
        self,
        kernel: _Kernel,
        start: np.ndarray,
        parameters: np.ndarray,
        loads: np.ndarray,
        p: np.ndarray,
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """The batch path without the C driver: batched direct Newton, then continuation of
        the rejected cases together (``parameters`` with the geometry appended). Returns
        angles, residual, margin, converged, continued."""
        angles, residual, stable, margin, on_path = self._evaluate(kernel, start, p)
        with np.errstate(invalid="ignore"):
            near = (np.abs(angles - start).max(axis=1) <= DIRECT_TRUST_ANGLE) & on_path
        converged = (residual <= RESIDUAL_TOLERANCE) & stable & near
        continued = ~converged
        if continued.any():
            index = np.flatnonzero(continued)
            q, rho, mar, ok, _ = self._continuation(kernel, parameters[index], loads[index])
            angles[index], residual[index], margin[index], converged[index] = q, rho, mar, ok
        return angles, residual, margin, converged, continued

    def frame_poses(
        self, angles: np.ndarray, parameters: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray]:
        """Positions (N, n_points, 3) [m] and rotations (N, n_points, 3, 3) of the points.

        Parameters
        ----------
        angles : ndarray, shape (N, n_dofs)
            Joint angles [rad].
        parameters : ndarray, shape (2 n + 1,) or (N, 2 n + 1)
            ``[r, k]`` (only r is used) [unitless].
        """
        angles = np.asarray(angles, dtype=float).reshape(-1, self.n_dofs)
        count = len(angles)
        parameters = self._parameter_matrix(parameters, count)
        n_r = self.chain.n_joints + 1
        positions = np.empty((count, self.n_points, 3))
        blocks = np.empty((count, self.n_points, 3, 3))
        call = self._shared.pose_batch.call
        call.inputs[2].reshape(_BATCH, self.geometry.size)[:] = self.geometry
        for begin in range(0, count, _BATCH):
            end = min(begin + _BATCH, count)
            size = end - begin
            q = call.inputs[0].reshape(_BATCH, self.n_dofs)
            r = call.inputs[1].reshape(_BATCH, n_r)
            q[:size] = angles[begin:end]
            r[:size] = parameters[begin:end, :n_r]
            q[size:] = 0.0
            r[size:] = r[size - 1]
            call()
            positions[begin:end] = call.outputs[0].reshape(_BATCH, self.n_points, 3)[:size]
            blocks[begin:end] = call.outputs[1].reshape(_BATCH, self.n_points, 3, 3)[:size]
        # R of point i is a 3x3 column-major block: transpose.
        return positions, np.swapaxes(blocks, 2, 3)

    def solve_one(self, *args: Any, **kwargs: Any) -> tuple[np.ndarray, float, np.ndarray]:
        """Deprecated (:meth:`solve` decides when one Newton pass is enough): the arguments and
        result of :meth:`newton_pass`."""
        _deprecated("PrbmStatics.solve_one", "PrbmStatics.solve")
        return self.newton_pass(*args, **kwargs)

    def newton_pass(
        self,
        q0: np.ndarray,
        parameters: np.ndarray,
        loads: np.ndarray,
        distributed: np.ndarray | None = None,
    ) -> tuple[np.ndarray, float, np.ndarray]:
        """The compiled kernel's one Newton pass from ``q0``, without acceptance test or
        continuation (what :meth:`solve` builds on; for benchmarks and diagnostics): angles
        [rad] (n_dofs,), |rho|_inf and the tangent stiffness (n_dofs, n_dofs); arguments as
        :meth:`solve`'s."""
        root = self._solve_one(
            np.asarray(q0, dtype=float),
            self._with_geometry(np.asarray(parameters, dtype=float)),
            self.combined_loads(loads, distributed)[0],
        )
        return root.angles, root.residual, root.tangent

    def _solve_one(
        self,
        q0: np.ndarray,
        parameters: np.ndarray,
        loads: np.ndarray,
        kernel: _Kernel | None = None,
    ) -> _Root:
        """One compiled Newton solve with its stability test and frame poses, for combined
        loads (n_loads,) and ``parameters`` with the geometry appended. Scalar code: this is
        the single-case fast path."""
        call = (kernel or self.kernel_for(loads)).single.call
        call.inputs[0][:] = q0
        split = len(parameters)
        call.inputs[1][:split] = parameters
        call.inputs[1][split:] = loads.ravel()
        call()
        angles, _, flat, _, asymmetry, summary, positions, rotations = call.outputs
        residual, size, margin, jump, alignment = summary.tolist()
        tangent = flat.reshape(self.n_dofs, self.n_dofs).T
        symmetric = asymmetry[0] <= 1e-10 * max(size, 1.0)
        stable = margin > STABILITY_MARGIN  # NaN compares False
        if not stable and not symmetric and math.isfinite(size):
            eig_stable, eig_margin, _ = stability_of(tangent[None])
            stable, margin = bool(eig_stable[0]), float(eig_margin[0])
        n = self.n_points
        return _Root(
            angles=angles.copy(),
            residual=residual if math.isfinite(residual) else math.inf,
            tangent=tangent.copy(),
            stable=bool(stable),
            margin=margin if math.isfinite(margin) else -math.inf,
            symmetric=bool(symmetric),
            jump=jump if math.isfinite(jump) else math.inf,
            on_path=alignment > 0.0 or jump <= 1e-12,
            positions=positions.reshape(n, 3).copy(),
            rotations=rotations.reshape(n, 3, 3).transpose(0, 2, 1).copy(),
        )

    def _continuation(
        self,
        kernel: _Kernel,
        parameters: np.ndarray,
        loads: np.ndarray,
        max_steps: int = _MAX_ROUNDS,
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, dict[str, np.ndarray]]:
        """Follow the stable branch of M cases from the unloaded state to the full load.

        All cases advance together (one batched Newton per round), each with its own load step:
        a step is accepted if Newton converges to a stable equilibrium within
        ``_MAX_STEP_ANGLE`` of the secant prediction and on the side the prediction's
        generalized forces push to, and then doubles (up to 0.5);
        otherwise it halves, and the case fails below ``_MIN_LOAD_STEP``.

        Parameters
        ----------
        parameters : ndarray, shape (M, 2 n + 1 + 3 + n_points)
            ``[r, k]`` with the geometry appended (:func:`geometry_vector`).
        loads : ndarray, shape (M, n_loads)
            Combined loads (:meth:`combined_loads`), all scaled by the load factor.

        Returns
        -------
        angles (M, n_dofs), residual (M,), margin (M,), success (M,), and diagnostics
        ``load_fraction`` and ``continuation_steps`` (M,).
        """
        count = len(loads)
        nd = self.n_dofs
        q = np.zeros((count, nd))
        q_previous = np.zeros((count, nd))
        have_previous = np.zeros(count, dtype=bool)
        factor = np.zeros(count)
        step = np.full(count, 0.25)
        previous_step = np.full(count, 0.25)
        residual = np.zeros(count)
        margin = np.full(count, np.inf)
        steps = np.zeros(count, dtype=int)
        active = np.ones(count, dtype=bool)
        for _ in range(max_steps):
            index = np.flatnonzero(active)
            if not len(index):
                break
            target = np.minimum(1.0, factor[index] + step[index])
            h = target - factor[index]
            ratio = np.where(have_previous[index], h / previous_step[index], 0.0)[:, None]
            guess = q[index] + (q[index] - q_previous[index]) * ratio
            p = np.hstack([parameters[index], target[:, None] * loads[index]])
            angles, rho, stable, margins, on_path = self._evaluate(kernel, guess, p)
            with np.errstate(invalid="ignore"):
                jump = np.abs(angles - guess).max(axis=1)
            # on_path: the step lands on the side the prediction's generalized forces push to
            # (no jump to a mirror branch near a bifurcation)
            ok = (rho <= RESIDUAL_TOLERANCE) & stable & (jump <= _MAX_STEP_ANGLE) & on_path
            steps[index] += 1
            good, bad = index[ok], index[~ok]
            q_previous[good], q[good] = q[good], angles[ok]
            have_previous[good] = True
            factor[good], previous_step[good] = target[ok], h[ok]
            residual[good], margin[good] = rho[ok], margins[ok]
            step[good] = np.minimum(2.0 * h[ok], 0.5)
            step[bad] = 0.5 * h[~ok]
            active[good[factor[good] >= 1.0]] = False
            active[bad[step[bad] < _MIN_LOAD_STEP]] = False
        success = factor >= 1.0
        q[~success] = np.nan
        residual[~success] = np.inf
        diagnostics = {"load_fraction": factor, "continuation_steps": steps}
        return q, residual, margin, success, diagnostics

    def _pose_result(self, out: np.ndarray) -> CaseSolution:
        """:meth:`solve`'s result from the C driver's output (see
        :meth:`~._driver.Driver.solve_pose`); raises as it does."""
        return pose_output(out, self.n_dofs, self.n_points)

    def solve_output(self, *args: Any, **kwargs: Any) -> np.ndarray | None:
        """Deprecated: the C driver's raw output of one case (used inside the package only)."""
        _deprecated("PrbmStatics.solve_output", "PrbmStatics.solve")
        return self._solve_output(*args, **kwargs)

    def _solve_output(
        self,
        loads: np.ndarray,
        parameters: np.ndarray,
        layout: str | None = None,
    ) -> np.ndarray | None:
        """One case from the unloaded state in the C driver: its output array (see
        :meth:`~._driver.Driver.solve_pose`; :func:`pose_output` unpacks it), or None where
        :meth:`solve` would take the Python path (no driver, or the driver defers).
        ``loads`` are combined load columns (shape ``(n_loads,)``). Raises
        :class:`ConvergenceError` as :meth:`solve` does."""
        kernel = self._kernel_of(loads, layout)
        if kernel.driver is None:
            return None
        out = kernel.driver.solve_pose(self._zero, self._with_geometry(parameters), loads)
        if out[POSE_STATUS] == DEFER:
            return None
        if out[POSE_STATUS] != CONVERGED:
            output_diagnostics(out)  # raises where solve would
        return out

    def _kernel_of(self, loads: np.ndarray, layout: str | None) -> _Kernel:
        """The kernel of ``layout``, or the smallest that covers ``loads``' nonzero columns."""
        kernel = self._kernels.get(layout) if layout is not None else None
        if kernel is None:
            kernel = self.kernel(layout) if layout is not None else self.kernel_for(loads)
        return kernel

    def _continue_one(
        self, kernel: _Kernel, parameters: np.ndarray, loads: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, dict[str, np.ndarray]]:
        """:meth:`_continuation` of one case, in C where compiled (as _continuation returns)."""
        if kernel.driver is not None:
            p = np.concatenate([parameters, loads])[None]
            angles, out = kernel.driver.solve(self._zero[None], p, direct=False)
            if out[0, BATCH_STATUS] != DEFER:
                info = {
                    "load_fraction": out[:, BATCH_FRACTION],
                    "continuation_steps": out[:, BATCH_STEPS].astype(int),
                }
                converged = out[:, BATCH_STATUS] == CONVERGED
                return angles, out[:, BATCH_RESIDUAL], out[:, BATCH_MARGIN], converged, info
        return self._continuation(kernel, parameters[None], loads[None])

    def solve_case(
        self, *args: Any, **kwargs: Any
    ) -> tuple[np.ndarray, float, Stability, dict[str, object]]:
        """Deprecated: :meth:`solve` (its first four fields)."""
        _deprecated("PrbmStatics.solve_case", "PrbmStatics.solve")
        return self.solve(*args, **kwargs)[:4]

    def solve_pose(self, *args: Any, **kwargs: Any) -> CaseSolution:
        """Deprecated: :meth:`solve` (the same arguments and result)."""
        _deprecated("PrbmStatics.solve_pose", "PrbmStatics.solve")
        return self.solve(*args, **kwargs)

    def solve(
        self,
        loads: np.ndarray,
        parameters: np.ndarray,
        warm_start: np.ndarray | None = None,
        layout: str | None = None,
        distributed: np.ndarray | None = None,
    ) -> CaseSolution:
        """One case, raising :class:`ConvergenceError` if no stable solution is found.

        Newton from the warm start (default: the unloaded state); if that root is not
        converged, not stable, more than :data:`DIRECT_TRUST_ANGLE` from its start, or not on
        the loading path (the root on the other side than the start's generalized forces push
        to, ``(q - q0) . K^-1 (-rho(q0)) <= 0``, as the mirror branch of a column near or beyond
        buckling, against its imperfection), load continuation from the unloaded state, which
        follows the loading path and so the side of the imperfection.

        Parameters
        ----------
        loads : ndarray, shape (n_points, LOAD_WIDTH) or (n_points LOAD_WIDTH,)
            Load columns per reference point [N, N m, A m^2, T].
        parameters : ndarray, shape (2 n + 1,)
            ``[r, k]`` [unitless].
        warm_start : ndarray, shape (n_dofs,), optional
            Initial joint angles [rad]; default zero (unloaded).
        layout : {"world", "magnetic", "full"}, optional
            Kernel to use (default: chosen from the nonzero load columns).
        distributed : ndarray, shape (3,), optional
            World force per unit length along the tube [N/m] (the tube's weight); default zero.

        Returns
        -------
        CaseSolution
            Angles [rad] (n_dofs,), residual, stability, diagnostics, positions [m]
            (n_points, 3) and rotations (n_points, 3, 3) of the reference frames.
        """
        if not (distributed is None and type(loads) is np.ndarray and loads.shape == self._shape):
            loads = self.combined_loads(loads, distributed)[0]  # (else: combined already)
        parameters = self._with_geometry(np.asarray(parameters, dtype=float))
        q0 = self._zero if warm_start is None else np.asarray(warm_start, dtype=float)
        kernel = self._kernel_of(loads, layout)
        if kernel.driver is not None:  # the whole case in C, unless it defers
            out = kernel.driver.solve_pose(q0, parameters, loads)
            if out[POSE_STATUS] != DEFER:
                return self._pose_result(out)
        root = self._solve_one(q0, parameters, loads, kernel)
        diagnostics: dict[str, object] = {"method": "newton", "residual": root.residual}
        if not (
            root.residual <= RESIDUAL_TOLERANCE
            and root.stable
            and root.jump <= DIRECT_TRUST_ANGLE
            and root.on_path
        ):
            q, res, mar, ok, info = self._continue_one(kernel, parameters, loads)
            diagnostics = {
                "method": "continuation",
                "load_fraction": float(info["load_fraction"][0]),
                "continuation_steps": int(info["continuation_steps"][0]),
                "residual": float(res[0]),
                "stability_margin": float(mar[0]),
            }
            if not ok[0]:
                raise ConvergenceError(
                    "PRBM statics: no stable equilibrium reached by load continuation", diagnostics
                )
            # Newton from the continued root returns it (and its stability and poses).
            root = self._solve_one(q[0], parameters, loads, kernel)._replace(
                angles=q[0], residual=float(res[0])
            )
        stability = Stability(
            root.stable, root.margin, "energy" if root.symmetric else "divergence"
        )
        return CaseSolution(
            root.angles, root.residual, stability, diagnostics, root.positions, root.rotations
        )

    def implicit_jacobian(
        self,
        angles: np.ndarray,
        parameters: np.ndarray,
        loads: np.ndarray,
        distributed: np.ndarray | None = None,
    ) -> np.ndarray:
        """d theta / d [r, k, loads, distributed] at an equilibrium from the implicit function
        theorem, ``-(d rho / d theta)^-1 d rho / d p``, with both Jacobians of the CasADi
        residual (the same result as :meth:`derivatives`, without the rootfinder call: the fast
        path for control code), shape (n_dofs, 2 n + 1 + n_loads); arguments as
        :meth:`solve`'s.
        """
        call = self._shared.parameter_jacobian().call
        full = self._with_geometry(np.asarray(parameters, dtype=float))
        call.inputs[0][:] = angles
        call.inputs[1][: full.size] = full
        call.inputs[1][full.size :] = self.combined_loads(loads, distributed)[0]
        call()
        width = full.size + self.n_loads
        drho_dq = call.outputs[0].reshape(self.n_dofs, self.n_dofs).T
        drho_dp = call.outputs[1].reshape(width, self.n_dofs).T
        # the geometry's columns out: d rho / d [r, k, loads]
        keep = np.r_[0 : self.n_parameters, full.size : width]
        return -np.linalg.solve(drho_dq, drho_dp[:, keep])

    def derivatives(
        self,
        angles: np.ndarray,
        parameters: np.ndarray,
        loads: np.ndarray,
        distributed: np.ndarray | None = None,
    ) -> np.ndarray:
        """d theta / d [r, k, loads, distributed] at an equilibrium by implicit differentiation
        through the rootfinder, shape (n_dofs, 2 n + 1 + n_loads) [rad per unit input];
        arguments as :meth:`solve`'s.

        The rootfinder is started at the equilibrium itself, so it returns that root and its
        derivative -(dR/dtheta)^-1 dR/dp. All load columns are differentiated (the body-load
        kernel), whether or not they are zero.
        """
        p = np.concatenate(
            [np.asarray(parameters, float), self.combined_loads(loads, distributed)[0]]
        )
        sensitivity = self.kernel(True).sensitivity
        with CASADI_LOCK:  # a virtual-machine evaluation
            q, jac = sensitivity(np.asarray(angles, dtype=float), p)
        if np.abs(np.asarray(q).ravel() - angles).max() > 1e-9:
            raise ConvergenceError("sensitivity: the rootfinder left the given equilibrium")
        return np.asarray(jac)


_CACHE: dict[tuple[object, ...], PrbmStatics] = {}
_CACHE_LOCK = threading.Lock()


def statics_for(chain: PrbmChain) -> PrbmStatics:
    """The (shared) :class:`PrbmStatics` of a chain's structure."""
    key = (
        chain.n_joints,
        chain.structure_name,
        chain.length,
        chain.bending_stiffness,
        chain.torsional_stiffness,
        tuple((p.name, p.s, p.joints_before) for p in chain.points),
    )
    statics: PrbmStatics = _once(_CACHE, _CACHE_LOCK, key, lambda: PrbmStatics(chain))
    return statics


def loads_array(chain: PrbmChain, loads: Sequence[AnyLoad]) -> np.ndarray:
    """Load columns (n_points, LOAD_WIDTH) of point loads and dipoles at the chain's points.

    Parameters
    ----------
    chain : PrbmChain
        The chain.
    loads : sequence of PointLoad or DipoleLoad
        Each at an arc length where the chain has a reference point.
    """
    array = np.zeros((len(chain.points), LOAD_WIDTH))
    fill_loads(chain, loads, array)
    return array


def pose_output(out: np.ndarray, n_dofs: int, n_points: int) -> CaseSolution:
    """One case from the C driver's output (arrays are views of ``out``; layout in
    :mod:`._driver`); raises :class:`ConvergenceError` if load continuation did not
    converge."""
    diagnostics = output_diagnostics(out)  # first: it raises
    angles, positions, rotations = pose_slices(n_dofs, n_points)
    return CaseSolution(
        out[angles],
        float(out[POSE_RESIDUAL]),
        output_stability(out),
        diagnostics,
        out[positions].reshape(n_points, 3),
        out[rotations].reshape(n_points, 3, 3).transpose(0, 2, 1),
    )


def output_stability(out: np.ndarray) -> Stability:
    """The stability test of one case from the C driver's output."""
    margin, symmetric, stable = out[POSE_MARGIN : POSE_STABLE + 1].tolist()
    return Stability(bool(stable), margin, "energy" if symmetric else "divergence")


def output_diagnostics(out: np.ndarray) -> dict[str, object]:
    """How one case was solved, from the C driver's output; raises
    :class:`ConvergenceError` if load continuation did not converge."""
    status, residual, _, _, _, continued, steps, fraction, path_margin = out[:POSE_ANGLES].tolist()
    if not continued:
        return {"method": "newton", "residual": residual}
    diagnostics: dict[str, object] = {
        "method": "continuation",
        "load_fraction": fraction,
        "continuation_steps": int(steps),
        "residual": residual,
        "stability_margin": path_margin,
    }
    if status != CONVERGED:
        raise ConvergenceError(
            "PRBM statics: no stable equilibrium reached by load continuation", diagnostics
        )
    return diagnostics


def fill_loads(chain: PrbmChain, loads: Sequence[AnyLoad], array: np.ndarray) -> str:
    """Add the load columns of ``loads`` to ``array`` (n_points, LOAD_WIDTH), a zeroed array or
    view (:func:`loads_array`); returns the kernel layout they need: ``"world"``,
    ``"magnetic"`` (dipoles) or ``"full"`` (body-fixed loads)."""
    layout = "world"
    fields: set[tuple[float, float, float]] = set()
    for load in loads:
        index = chain.point_index(load.s)
        check_load_number(load, chain.length, chain.bending_stiffness)
        if isinstance(load, DipoleLoad):
            if not chain.spatial:
                raise ConfigError(
                    f"dipole at s = {load.s:g} m: magnetic torques turn the coils out of any "
                    "plane; use a spatial chain (joint=RotationVector())"
                )
            array[index, DIPOLE_BODY] += load.dipole
            fields.add(load.field)
            if layout == "world":
                layout = "magnetic"
            continue
        force, moment = load.force, load.moment  # tuples of floats (PointLoad checks them)
        body = load.frame == "body"
        if not chain.spatial and not load.planar:
            raise ConfigError(
                f"load at s = {load.s:g} m has out-of-plane components (f_y, m_x or m_z): a "
                "planar PRBM bends in the xz-plane only; use a spatial chain "
                "(joint=RotationVector())"
            )
        row = array[index]
        offset = FORCE_BODY.start if body else FORCE_WORLD.start
        for c in range(3):  # scalar adds: cheaper than converting the tuples to arrays
            row[offset + c] += force[c]
            row[offset + 3 + c] += moment[c]
        if body and (any(force) or any(moment)):
            layout = "full"
    if len(fields) > 1:
        raise ConfigError(f"dipole loads in fields {sorted(fields)!r}: expected one uniform field")
    if fields:
        array[:, FIELD] = fields.pop()
    return layout
