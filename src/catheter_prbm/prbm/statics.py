"""Static equilibrium of a PRBM chain as a CasADi rootfinder.

With joint angles theta (n_dofs,), the equilibrium is

    R(theta) = K theta - sum_i J_i(theta)^T W_i(theta) = 0,

K the diagonal of physical joint stiffnesses, J_i the LOCAL_WORLD_ALIGNED frame Jacobian of
reference point i and W_i its world wrench (force, moment). World-fixed components are constant,
body-fixed components turn with the point's frame, ``W_i = (f_w + R_i f_b, m_w + R_i m_b)``: a
configuration-dependent load enters R and its Jacobian through the same expression, as the
magnetic torques of a later issue will. The solver works on the normalised residual
``rho = (L / E I) R``, whose entries are dimensionless (radians of a unit-stiffness joint).

The expression ``J_i^T W_i`` is assembled revolute by revolute as ``a_d . (M_i + (p_i - o_d) x
F_i)``, which is the same thing without forming J.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import casadi as ca
import numpy as np

from ..errors import ConfigError, ConvergenceError
from ._compile import BufferCall, compile_functions
from .casadi_view import ChainKinematics
from .chain import PrbmChain

# Columns of the load array per reference point: world force [N], world moment [N m], body
# force [N], body moment [N m] (body: components in the point's frame).
LOAD_WIDTH = 12
FORCE_WORLD, MOMENT_WORLD, FORCE_BODY, MOMENT_BODY = (
    slice(0, 3),
    slice(3, 6),
    slice(6, 9),
    slice(9, 12),
)

# Accepted normalised residual |rho|_inf at a solution [unitless, rad of a unit-stiffness joint]:
# Newton reaches ~1e-15; 1e-10 leaves room for the worst-conditioned loaded chains while the
# angle error it allows (|rho| / smallest tangent eigenvalue) stays far below 1e-8 rad.
RESIDUAL_TOLERANCE = 1e-10
# Newton settings of CasADi's fast_newton (no globalisation: continuation provides it).
_NEWTON = {"abstol": 1e-14, "abstolStep": 1e-14, "max_iter": 40}
# A tangent stiffness eigenvalue at or below this (normalised) counts as critical, not stable.
STABILITY_MARGIN = 1e-9
# Largest joint-angle change accepted in one continuation step [rad]: a bigger jump means Newton
# left the branch being followed.
_MAX_STEP_ANGLE = 0.5
_MIN_LOAD_STEP = 1e-6
_BATCH = 256


def world_wrench(rotation: ca.SX, load: ca.SX) -> tuple[ca.SX, ca.SX]:
    """World force [N] (3,) and moment [N m] (3,) at a point from its 12 load columns."""
    force = load[FORCE_WORLD] + ca.mtimes(rotation, load[FORCE_BODY])
    moment = load[MOMENT_WORLD] + ca.mtimes(rotation, load[MOMENT_BODY])
    return force, moment


def residual_expression(kin: ChainKinematics, k: ca.SX, loads: ca.SX) -> ca.SX:
    """Normalised equilibrium residual rho(q; r, k, loads), SX of shape (n_dofs,).

    Parameters
    ----------
    kin : ChainKinematics
        Symbolic kinematics (holds q and r).
    k : casadi.SX
        Normalised stiffnesses, shape (n,).
    loads : casadi.SX
        Load columns, shape (LOAD_WIDTH n_points,), point by point.
    """
    chain = kin.chain
    scale = chain.length / chain.bending_stiffness
    wrenches = [
        world_wrench(pose.rotation, loads[LOAD_WIDTH * i : LOAD_WIDTH * (i + 1)])
        for i, pose in enumerate(kin.points)
    ]
    ratio = chain.torsional_stiffness / chain.bending_stiffness
    terms = []
    for d, revolute in enumerate(kin.revolutes):
        axis = chain.axes[d % len(chain.axes)]
        stiffness = k[revolute.joint] * (ratio if axis == 2 else 1.0)
        generalised = ca.SX(0)
        for pose, (force, moment) in zip(kin.points, wrenches, strict=True):
            if revolute.joint < pose.joints_before:
                lever = ca.cross(pose.position - revolute.origin, force)
                generalised = generalised + ca.dot(revolute.axis, moment + lever)
        terms.append(stiffness * kin.q[d] - scale * generalised)
    return ca.vertcat(*terms)


@dataclass(frozen=True)
class Stability:
    """Stability of a PRBM equilibrium from its tangent stiffness dR/dtheta.

    Attributes
    ----------
    stable : bool
        Every eigenvalue (real part) above :data:`STABILITY_MARGIN`.
    margin : float
        Smallest eigenvalue (real part) of the normalised tangent stiffness [unitless].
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
        Stability margin (smallest tangent eigenvalue, real part) [unitless].
    converged : ndarray of bool, shape (N,)
        Residual within tolerance and stable.
    continued : ndarray of bool, shape (N,)
        Reached by load continuation (the direct Newton solve failed or was unstable).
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


class PrbmStatics:
    """Compiled equilibrium, pose and sensitivity functions of one chain structure.

    The structure is the chain without its parameter values (axes, points, topology, L, E I,
    G J); link lengths ``r`` and stiffnesses ``k`` are inputs, so one instance serves a whole
    identification. Use :func:`statics_for` to share instances.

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
        self.n_loads = LOAD_WIDTH * self.n_points
        kin = ChainKinematics(chain)
        self.kinematics = kin
        q, r = kin.q, kin.r
        k = ca.SX.sym("k", chain.n_joints)
        w = ca.SX.sym("w", self.n_loads)
        rho = residual_expression(kin, k, w)
        p = ca.vertcat(r, k, w)
        self.residual = ca.Function("residual", [q, p], [rho], ["q", "p"], ["rho"])
        tangent = ca.densify(ca.jacobian(rho, q))
        self.residual_tangent = ca.Function(
            "residual_tangent", [q, p], [rho, tangent], ["q", "p"], ["rho", "tangent"]
        )
        self.rootfinder = ca.rootfinder("equilibrium_rf", "fast_newton", self.residual, _NEWTON)
        q0 = ca.MX.sym("q0", self.n_dofs)
        pm = ca.MX.sym("p", p.numel())
        qs = self.rootfinder(q0, pm)
        rho_s, tangent_s = self.residual_tangent(qs, pm)
        self.equilibrium = ca.Function(
            "equilibrium", [q0, pm], [qs, rho_s, tangent_s], ["q0", "p"], ["q", "rho", "tangent"]
        )
        positions = ca.horzcat(*[pose.position for pose in kin.points])
        rotations = ca.horzcat(*[pose.rotation for pose in kin.points])
        self.poses = ca.Function("poses", [q, r], [positions, rotations], ["q", "r"], ["p", "R"])
        self.sensitivity = ca.Function(
            "sensitivity", [q0, pm], [qs, ca.jacobian(qs, pm)], ["q0", "p"], ["q", "dq_dp"]
        )
        compiled = compile_functions(
            f"prbm_{chain.n_joints}_{''.join('xyz'[a] for a in chain.axes)}",
            [self.equilibrium, self.equilibrium.map(_BATCH), self.poses.map(_BATCH)],
        )
        self._single = BufferCall(compiled["equilibrium"])
        self._batch = BufferCall(compiled[f"map{_BATCH}_equilibrium"])
        self._poses = BufferCall(compiled[f"map{_BATCH}_poses"])

    # ------------------------------------------------------------------------------------------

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

    def solve_arrays(
        self,
        loads: np.ndarray,
        parameters: np.ndarray,
        warm_start: np.ndarray | None = None,
    ) -> BatchResult:
        """Equilibria of N cases given as arrays; never raises on a failed case.

        Each case is first solved by Newton from its warm start; cases that do not converge, or
        converge to an unstable equilibrium, are re-solved by load continuation from the
        unloaded state.

        Parameters
        ----------
        loads : ndarray, shape (N, n_points, LOAD_WIDTH) or (N, n_points * LOAD_WIDTH)
            Load columns per reference point [N, N m].
        parameters : ndarray, shape (2 n + 1,) or (N, 2 n + 1)
            ``[r, k]`` for all cases or per case [unitless].
        warm_start : ndarray, shape (N, n_dofs), optional
            Initial joint angles [rad]; default zero (unloaded).
        """
        loads = np.asarray(loads, dtype=float)
        count = loads.shape[0]
        loads = loads.reshape(count, -1)
        if loads.shape[1] != self.n_loads:
            raise ConfigError(
                f"loads shape {loads.shape}: expected ({count}, {self.n_points} x {LOAD_WIDTH})"
            )
        parameters = self._parameter_matrix(parameters, count)
        start = np.zeros((count, self.n_dofs)) if warm_start is None else np.asarray(warm_start)
        angles = np.empty((count, self.n_dofs))
        residual = np.empty(count)
        tangent = np.empty((count, self.n_dofs, self.n_dofs))
        batch = self._batch
        width = self.n_parameters + self.n_loads
        for begin in range(0, count, _BATCH):
            end = min(begin + _BATCH, count)
            size = end - begin
            q0 = batch.inputs[0].reshape(_BATCH, self.n_dofs)
            p = batch.inputs[1].reshape(_BATCH, width)
            q0[:size] = start[begin:end]
            p[:size, : self.n_parameters] = parameters[begin:end]
            p[:size, self.n_parameters :] = loads[begin:end]
            if size < _BATCH:  # pad with the last case
                q0[size:] = q0[size - 1]
                p[size:] = p[size - 1]
            batch()
            angles[begin:end] = batch.outputs[0].reshape(_BATCH, self.n_dofs)[:size]
            rho = batch.outputs[1].reshape(_BATCH, self.n_dofs)[:size]
            residual[begin:end] = np.abs(rho).max(axis=1)
            blocks = batch.outputs[2].reshape(_BATCH, self.n_dofs, self.n_dofs)[:size]
            tangent[begin:end] = np.swapaxes(blocks, 1, 2)  # column-major blocks
        residual[~np.isfinite(residual)] = np.inf
        stable, margin, _ = stability_of(np.nan_to_num(tangent, nan=np.inf))
        converged = (residual <= RESIDUAL_TOLERANCE) & stable
        continued = ~converged
        for index in np.flatnonzero(continued):
            outcome = self._continuation(parameters[index], loads[index])
            angles[index], residual[index], margin[index], converged[index] = outcome[:4]
        angles[~converged] = np.nan
        positions, rotations = self.frame_poses(angles, parameters)
        return BatchResult(angles, positions, rotations, residual, margin, converged, continued)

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
        rotations = np.empty((count, self.n_points, 3, 3))
        call = self._poses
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
            # R of point i: 3x3 column-major block -> transpose.
            blocks = call.outputs[1].reshape(_BATCH, self.n_points, 3, 3)[:size]
            rotations[begin:end] = np.swapaxes(blocks, 2, 3)
        return positions, rotations

    def solve_one(
        self, q0: np.ndarray, parameters: np.ndarray, loads: np.ndarray
    ) -> tuple[np.ndarray, float, np.ndarray]:
        """One Newton solve: (angles [rad], |rho|_inf, tangent (n_dofs, n_dofs))."""
        call = self._single
        call.inputs[0][:] = q0
        call.inputs[1][: self.n_parameters] = parameters
        call.inputs[1][self.n_parameters :] = loads
        call()
        rho = np.abs(call.outputs[1]).max()
        tangent = call.outputs[2].reshape(self.n_dofs, self.n_dofs).T.copy()
        return call.outputs[0].copy(), float(rho) if np.isfinite(rho) else np.inf, tangent

    def _continuation(
        self, parameters: np.ndarray, loads: np.ndarray, max_steps: int = 2000
    ) -> tuple[np.ndarray, float, float, bool, dict[str, object]]:
        """Follow the stable branch from the unloaded state to the full load.

        Returns angles, residual, margin, success and diagnostics.
        """
        q = np.zeros(self.n_dofs)
        q_previous: np.ndarray | None = None
        factor, step, previous_step = 0.0, 0.25, 0.25
        steps = 0
        residual, margin = 0.0, float(min(parameters[self.chain.n_joints + 1 :]))
        while factor < 1.0 and steps < max_steps:
            steps += 1
            target = min(1.0, factor + step)
            h = target - factor
            guess = q if q_previous is None else q + (q - q_previous) * (h / previous_step)
            angles, rho, tangent = self.solve_one(guess, parameters, target * loads)
            stable, margins, _ = stability_of(tangent[None])
            jump = np.abs(angles - guess).max() if np.isfinite(angles).all() else np.inf
            if rho <= RESIDUAL_TOLERANCE and stable[0] and jump <= _MAX_STEP_ANGLE:
                q_previous, q = q, angles
                factor, previous_step = target, h
                residual, margin = rho, float(margins[0])
                step = min(2.0 * h, 0.5)
            else:
                step = 0.5 * h
                if step < _MIN_LOAD_STEP:
                    break
        success = factor >= 1.0
        diagnostics: dict[str, object] = {
            "load_fraction": factor,
            "continuation_steps": steps,
            "residual": residual,
            "stability_margin": margin,
        }
        if not success:
            return np.full(self.n_dofs, np.nan), np.inf, margin, False, diagnostics
        return q, residual, margin, True, diagnostics

    def solve_case(
        self, loads: np.ndarray, parameters: np.ndarray, warm_start: np.ndarray | None = None
    ) -> tuple[np.ndarray, float, Stability, dict[str, object]]:
        """One case, raising :class:`ConvergenceError` if no stable solution is found.

        Returns angles [rad] (n_dofs,), residual, stability and diagnostics.
        """
        loads = np.asarray(loads, dtype=float).reshape(-1)
        parameters = np.asarray(parameters, dtype=float)
        q0 = np.zeros(self.n_dofs) if warm_start is None else np.asarray(warm_start, dtype=float)
        angles, rho, tangent = self.solve_one(q0, parameters, loads)
        stable, margin, symmetric = stability_of(tangent[None])
        diagnostics: dict[str, object] = {"method": "newton", "residual": rho}
        if not (rho <= RESIDUAL_TOLERANCE and stable[0]):
            angles, rho, _, ok, diagnostics = self._continuation(parameters, loads)
            diagnostics["method"] = "continuation"
            if not ok:
                raise ConvergenceError(
                    "PRBM statics: no stable equilibrium reached by load continuation", diagnostics
                )
            _, _, tangent = self.solve_one(angles, parameters, loads)
            stable, margin, symmetric = stability_of(tangent[None])
        stability = Stability(
            bool(stable[0]), float(margin[0]), "energy" if symmetric[0] else "divergence"
        )
        return angles, rho, stability, diagnostics

    def derivatives(
        self, angles: np.ndarray, parameters: np.ndarray, loads: np.ndarray
    ) -> np.ndarray:
        """d theta / d [r, k, loads] at an equilibrium by implicit differentiation through the
        rootfinder, shape (n_dofs, 2 n + 1 + n_points LOAD_WIDTH) [rad per unit input].

        The rootfinder is started at the equilibrium itself, so it returns that root and its
        derivative -(dR/dtheta)^-1 dR/dp.
        """
        p = np.concatenate([np.asarray(parameters, float), np.asarray(loads, float).ravel()])
        q, jac = self.sensitivity(np.asarray(angles, dtype=float), p)
        if np.abs(np.asarray(q).ravel() - angles).max() > 1e-9:
            raise ConvergenceError("sensitivity: the rootfinder left the given equilibrium")
        return np.asarray(jac)


_CACHE: dict[tuple[object, ...], PrbmStatics] = {}


def statics_for(chain: PrbmChain) -> PrbmStatics:
    """The (shared) :class:`PrbmStatics` of a chain's structure."""
    key = (
        chain.n_joints,
        chain.axes,
        chain.length,
        chain.bending_stiffness,
        chain.torsional_stiffness,
        tuple((p.name, p.s, p.joints_before) for p in chain.points),
    )
    if key not in _CACHE:
        _CACHE[key] = PrbmStatics(chain)
    return _CACHE[key]


def loads_array(chain: PrbmChain, loads: Sequence[object]) -> np.ndarray:
    """Load columns (n_points, LOAD_WIDTH) of point loads at the chain's reference points.

    Parameters
    ----------
    chain : PrbmChain
        The chain.
    loads : sequence of PointLoad
        Each at an arc length where the chain has a reference point.
    """
    array = np.zeros((len(chain.points), LOAD_WIDTH))
    for load in loads:
        index = chain.point_index(load.s)  # type: ignore[attr-defined]
        force = np.asarray(load.force)  # type: ignore[attr-defined]
        moment = np.asarray(load.moment)  # type: ignore[attr-defined]
        body = load.frame == "body"  # type: ignore[attr-defined]
        if not chain.spatial and (force[1] != 0.0 or moment[0] != 0.0 or moment[2] != 0.0):
            raise ConfigError(
                f"load at s = {load.s:g} m has out-of-plane components (f_y, m_x or m_z): a "  # type: ignore[attr-defined]
                "planar PRBM bends in the xz-plane only; use a spatial chain"
            )
        array[index, FORCE_BODY if body else FORCE_WORLD] += force
        array[index, MOMENT_BODY if body else MOMENT_WORLD] += moment
    return array
