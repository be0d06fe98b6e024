"""One subproblem of Algorithm 1: variables, bounds, constraints, the exact objective over a
whole swarm (batched statics) and the smooth NLP for IPOPT (gradients through the
equilibrium by implicit differentiation of the rootfinder)."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import casadi as ca
import numpy as np

from ..config import IpoptSpec
from ..prbm import PrbmChain
from ..prbm._compile import CASADI_LOCK
from ..prbm.statics import (
    DIPOLE_BODY,
    DIRECT_TRUST_ANGLE,
    LOAD_WIDTH,
    RESIDUAL_TOLERANCE,
    loads_array,
    statics_for,
)
from .data import DataReference, data_objective, residuals, smooth_data_objective
from .objective import ReferenceData, objective_2a, pose_errors, smooth_objective
from .plan import Stage

# Cost of a load case without a stable PRBM equilibrium: above any attainable (2a) term
# (alpha + beta <= a few), so such parameter sets always lose [unitless].
FAILURE_PENALTY = 10.0
# Cost per unit of constraint violation (topology, (2b) on the last link) in PSO [unitless].
VIOLATION_PENALTY = 1e3


@dataclass(frozen=True)
class Evaluation:
    """Exact (2a) of parameter sets (M of them) on a stage's cases.

    Attributes
    ----------
    objective : ndarray, shape (M,)
        (2a) as written, plus penalties for failed cases and violated constraints.
    angles : ndarray, shape (M, C, n_dofs)
        Equilibria [rad] (NaN where failed).
    failed : ndarray, shape (M,)
        Failed cases per parameter set.
    violation : ndarray, shape (M,)
        Constraint violation [unitless].
    position_error, angle_error : ndarray, shape (M, C, n_stage_points)
        e_x [unitless], e_u [rad]; for a data fit the residuals [sigmas].
    """

    objective: np.ndarray
    angles: np.ndarray
    failed: np.ndarray
    violation: np.ndarray
    position_error: np.ndarray
    angle_error: np.ndarray


@dataclass(frozen=True)
class DataFit:
    """A stage fitted to measured experiments instead of (2a) on the rod reference.

    Attributes
    ----------
    reference : DataReference
        Measured poses and weights of the stage's cases at every chain point.
    loss : {"huber", "l2"}
    threshold : float
        Huber's delta [sigmas].
    measured : ndarray of bool, shape (C,)
        Which cases are measured experiments (the scales apply to them only).
    moment_scales : tuple of (str, float)
        Coil sets whose moment scale is a variable of the stage, with their arc lengths [m].
    modulus_scale : bool
        Whether the scale on E is a variable of the stage.
    """

    reference: DataReference
    loss: str
    threshold: float
    measured: np.ndarray
    moment_scales: tuple[tuple[str, float], ...] = ()
    modulus_scale: bool = False

    @property
    def scale_names(self) -> list[str]:
        """The scale variables, in order: ``moment:<coil>`` then ``modulus``."""
        names = [f"moment:{name}" for name, _ in self.moment_scales]
        return names + (["modulus"] if self.modulus_scale else [])


class StageProblem:
    """Variables, bounds and objective of one stage.

    The variables are ``[r_0 .. r_{m-1}, k_0 .. k_{m-1}]`` for the m joints before the stage
    point: each joint's stiffness and the length of the link before it. Joints after the stage
    point carry no load in this stage and do not move the compared points; they keep the
    values of ``base``. In the final stage the last link is ``1 - sum`` (2d). A data fit
    (``fit``) appends its scale variables (:attr:`DataFit.scale_names`): a coil set's moment
    scale multiplies its dipoles in the measured cases, the modulus scale their stiffnesses.

    Parameters
    ----------
    chain : PrbmChain
        Planar chain with the full topology (its parameters are the placeholders ``base``).
    stage : Stage
    cases : list of load cases
    reference : ReferenceData
        Rod poses of every chain point for ``cases``.
    lower, upper : ndarray, shape (2 m,)
        Bounds of the variables.
    link_length_bounds : (float, float)
        (2b), used for the last link of the final stage.
    distributed : ndarray, shape (3,), optional
        World force per unit length along the tube in every case [N/m] (the tube's weight, as
        the rod reference carries it); default zero.
    fit : DataFit, optional
        Fit measured experiments (``reference`` is then unused); default (2a) on ``reference``.
    """

    def __init__(
        self,
        chain: PrbmChain,
        stage: Stage,
        cases: list,
        reference: ReferenceData,
        lower: np.ndarray,
        upper: np.ndarray,
        link_length_bounds: tuple[float, float],
        distributed: np.ndarray | None = None,
        fit: DataFit | None = None,
    ) -> None:
        self.chain = chain
        self.fit = fit
        self.stage = stage
        self.statics = statics_for(chain)
        self.n = chain.n_joints
        self.m = stage.joints
        self.lower = np.asarray(lower, dtype=float)
        self.upper = np.asarray(upper, dtype=float)
        self.link_length_bounds = link_length_bounds
        self.base = chain.parameters.to_vector()
        self.indices = [chain.points.index(chain.point(name)) for name in stage.points]
        # combined load columns (point columns, then the distributed force) per case
        self.loads = self.statics.combined_loads(
            np.array([loads_array(chain, case) for case in cases]), distributed, len(cases)
        )
        self.count = len(cases)
        self.reference = ReferenceData(
            reference.positions[:, self.indices], reference.tangents[:, self.indices]
        )
        # the measured poses and weights at the stage's points (a data fit only)
        self.measured = fit.reference.select(self.indices) if fit else None
        self.scale_names = fit.scale_names if fit else []
        # each moment scale's dipole columns in the measured cases, (count, n_loads)
        self.moment_parts: list[np.ndarray] = []
        self.modulus_cases = np.zeros(self.count, bool)
        if fit is not None:
            for _, s in fit.moment_scales:
                part = np.zeros_like(self.loads)
                start = chain.point_index(s) * LOAD_WIDTH
                columns = slice(start + DIPOLE_BODY.start, start + DIPOLE_BODY.stop)
                part[fit.measured, columns] = self.loads[fit.measured, columns]
                self.moment_parts.append(part)
            if fit.modulus_scale:
                self.modulus_cases = np.asarray(fit.measured, bool).copy()
        # Linear topology constraints A v <= b on the variables (joint positions S_j).
        rows, limits = [], []
        for point in chain.points:
            q, s = point.joints_before, point.s / chain.length
            if 1 <= q <= self.m:  # S_q <= s
                row = np.zeros(2 * self.m)
                row[:q] = 1.0
                rows.append(row)
                limits.append(s)
            if q + 1 <= self.m:  # S_{q+1} >= s
                row = np.zeros(2 * self.m)
                row[: q + 1] = -1.0
                rows.append(row)
                limits.append(-s)
        self.topology_matrix = np.array(rows).reshape(-1, 2 * self.m)
        self.topology_limit = np.array(limits)

    @property
    def dimension(self) -> int:
        """Number of variables 2 m (and the data fit's scales)."""
        return 2 * self.m + len(self.scale_names)

    def full_parameters(self, variables: np.ndarray) -> np.ndarray:
        """``[r, k]`` (M, 2 n + 1) of variable sets (M, dimension)."""
        variables = np.atleast_2d(variables)
        full = np.tile(self.base, (len(variables), 1))
        full[:, : self.m] = variables[:, : self.m]
        full[:, self.n + 1 : self.n + 1 + self.m] = variables[:, self.m : 2 * self.m]
        if self.stage.final:
            full[:, self.n] = 1.0 - full[:, : self.n].sum(axis=1)
        return full

    def scales(self, variables: np.ndarray) -> dict[str, float]:
        """The scale variables of one variable set (dimension,) by name."""
        values = np.asarray(variables, dtype=float)[2 * self.m :]
        return {name: float(v) for name, v in zip(self.scale_names, values, strict=True)}

    def _case_arrays(self, variables: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Per-case parameters and loads (M C, ...) of variable sets (M, dimension), set-major:
        the moment scales multiply their dipole columns, the modulus scale the stiffnesses of
        the measured cases."""
        sets = len(variables)
        full = np.repeat(self.full_parameters(variables), self.count, axis=0)
        loads = np.tile(self.loads, (sets, 1))
        scales = variables[:, 2 * self.m :]
        for i, part in enumerate(self.moment_parts):
            delta = (scales[:, i] - 1.0)[:, None, None] * part[None]
            loads += delta.reshape(sets * self.count, -1)
        if self.modulus_cases.any():
            factor = np.where(self.modulus_cases[None], scales[:, -1:], 1.0).reshape(-1)
            full[:, self.n + 1 :] *= factor[:, None]
        return full, loads

    def violation(self, variables: np.ndarray) -> np.ndarray:
        """Total constraint violation of variable sets (M, dimension) [unitless]."""
        variables = np.atleast_2d(variables)
        excess = variables[:, : 2 * self.m] @ self.topology_matrix.T - self.topology_limit
        total = np.clip(excess, 0.0, None).sum(axis=1)
        if self.stage.final:
            last = 1.0 - variables[:, : self.n].sum(axis=1)
            low, high = self.link_length_bounds
            total += np.clip(low - last, 0.0, None) + np.clip(last - high, 0.0, None)
        return total

    def evaluate(self, variables: np.ndarray, warm_start: np.ndarray | None = None) -> Evaluation:
        """Exact (2a) with penalties for M variable sets, solving all M x C equilibria at once.

        Parameters
        ----------
        variables : ndarray, shape (M, dimension)
        warm_start : ndarray, shape (M, C, n_dofs), optional
            Previous equilibria of the same sets (NaN entries are replaced by zero).
        """
        variables = np.atleast_2d(variables)
        sets = len(variables)
        full, loads = self._case_arrays(variables)
        start = None
        if warm_start is not None:
            start = np.nan_to_num(warm_start.reshape(sets * self.count, -1), nan=0.0)
        result = self.statics.solve_arrays(loads, full, start)
        shape = (sets, self.count)
        positions = result.positions.reshape(*shape, -1, 3)[:, :, self.indices]
        rotations = result.rotations.reshape(*shape, -1, 3, 3)[:, :, self.indices]
        tangents = rotations[..., 2]
        fit, measured = self.fit, self.measured
        if fit is not None and measured is not None:
            e_x, e_u = residuals(positions, tangents, measured)
        else:
            e_x, e_u = pose_errors(positions, tangents, self.reference, self.chain.length)
        failed_mask = ~result.converged.reshape(shape)
        e_x = np.where(failed_mask[..., None], 0.0, e_x)
        e_u = np.where(failed_mask[..., None], 0.0, e_u)
        if fit is not None:
            objective = data_objective(e_x, e_u, fit.loss, fit.threshold)
        else:
            objective = objective_2a(e_x, e_u, self.stage.alpha, self.stage.beta, self.stage.norm)
        failed = failed_mask.sum(axis=1)
        violation = self.violation(variables)
        objective = objective + FAILURE_PENALTY * failed + VIOLATION_PENALTY * violation
        return Evaluation(
            objective,
            result.angles.reshape(*shape, -1),
            failed,
            violation,
            e_x,
            e_u,
        )

    # ------------------------------------------------------------------------------------------
    # local stage
    # ------------------------------------------------------------------------------------------

    def refine(
        self, start: np.ndarray, angles: np.ndarray, spec: IpoptSpec
    ) -> tuple[np.ndarray, dict[str, object]]:
        """IPOPT from ``start`` on the smooth objective, under the bounds, the topology and, in
        the final stage, (2d) with the last link as a variable bounded by (2b).

        Parameters
        ----------
        start : ndarray, shape (dimension,)
            Initial variables.
        angles : ndarray, shape (C, n_dofs)
            Equilibria at ``start``: each case's Newton starts there.
        spec : IpoptSpec

        Returns
        -------
        variables (dimension,), and IPOPT's statistics (``return_status``, ``success``,
        ``iter_count``, smooth objective ``f``).
        """
        n, m = self.n, self.m
        final = self.stage.final
        dimension = self.dimension
        size = dimension + (1 if final else 0)
        x = ca.MX.sym("x", size)
        r_entries = [x[i] if i < m else ca.MX(self.base[i]) for i in range(n + 1)]
        if final:
            r_entries[n] = x[dimension]
        k_entries = [x[m + j] if j < m else ca.MX(self.base[n + 1 + j]) for j in range(n)]
        r = ca.vertcat(*r_entries)
        k = ca.vertcat(*k_entries)
        theta0 = ca.MX.sym("theta0", self.statics.n_dofs, self.count)
        kernel = self.statics.kernel_for(self.loads)
        # The kernel's rootfinder does not raise on failure (error_on_fail off): a failed
        # Newton solve returns its last iterate, and the objective becomes NaN unless the
        # residual is converged, which IPOPT treats as an evaluation error and backtracks.
        stiffness = ca.repmat(k, 1, self.count)
        loads = ca.MX(ca.DM(self.loads.T))
        for i, part in enumerate(self.moment_parts):
            loads = loads + (x[2 * m + i] - 1.0) * ca.DM(part.T)
        if self.modulus_cases.any():
            mask = ca.DM(self.modulus_cases.astype(float).reshape(1, -1))
            stiffness = stiffness * (1.0 + (x[dimension - 1] - 1.0) * ca.repmat(mask, n, 1))
        p = ca.vertcat(ca.repmat(r, 1, self.count), stiffness, loads)
        theta = kernel.rootfinder.map(self.count)(theta0, p)
        residual = kernel.residual.map(self.count)(theta, p)
        # The same branch rule as the batched statics: a root further than the direct-solve
        # trust angle from its start may belong to another branch.
        jump = ca.mmax(ca.fabs(theta - theta0))
        unconverged = ca.logic_or(
            ca.mmax(ca.fabs(residual)) > RESIDUAL_TOLERANCE, jump > DIRECT_TRUST_ANGLE
        )
        poses = self.statics.poses.map(self.count)
        positions, rotations = poses(theta, ca.repmat(r, 1, self.count))
        n_points = self.statics.n_points
        columns = [c * n_points + j for c in range(self.count) for j in self.indices]
        tangent_columns = [3 * col + 2 for col in columns]
        if self.fit is not None and self.measured is not None:
            objective = smooth_data_objective(
                positions[:, columns],
                rotations[:, tangent_columns],
                self.measured,
                self.fit.loss,
                self.fit.threshold,
                spec.smoothing,
            )
        else:
            objective = smooth_objective(
                positions[:, columns],
                rotations[:, tangent_columns],
                self.reference,
                self.stage.alpha,
                self.stage.beta,
                self.chain.length,
                spec.smoothing,
                self.stage.norm,
            )
        objective = ca.if_else(unconverged, np.nan, objective)
        constraints = (
            [ca.mtimes(ca.DM(self.topology_matrix), x[: 2 * m])] if len(self.topology_limit) else []
        )
        g_lower = [-np.inf * np.ones(len(self.topology_limit))]
        g_upper = [self.topology_limit]
        if final:
            constraints.append(ca.sum1(r) - 1.0)  # (2d)
            g_lower.append(np.zeros(1))
            g_upper.append(np.zeros(1))
        nlp: dict[str, Any] = {
            "x": x,
            "p": ca.vec(theta0),
            "f": objective,
            "g": ca.vertcat(*constraints),
        }
        options: dict[str, Any] = {
            "print_time": False,
            "show_eval_warnings": False,
            "ipopt.print_level": 0,
            "ipopt.sb": "yes",
            "ipopt.hessian_approximation": "limited-memory",
            "ipopt.max_iter": spec.max_iterations,
            "ipopt.tol": spec.tolerance,
        }
        solver = ca.nlpsol("stage_refine", "ipopt", nlp, options)
        x0 = np.concatenate([start, [1.0 - start[:n].sum()]]) if final else start
        lower, upper = self.lower, self.upper
        if final:
            lower = np.concatenate([lower, [self.link_length_bounds[0]]])
            upper = np.concatenate([upper, [self.link_length_bounds[1]]])
        with CASADI_LOCK:  # IPOPT (MUMPS) and the virtual machine: one thread at a time
            solution = solver(
                x0=np.clip(x0, lower, upper),
                p=np.nan_to_num(angles.T, nan=0.0).ravel(order="F"),
                lbx=lower,
                ubx=upper,
                lbg=np.concatenate(g_lower),
                ubg=np.concatenate(g_upper),
            )
            stats = solver.stats()
        result = np.asarray(solution["x"]).ravel()[:dimension]
        info: dict[str, object] = {
            "return_status": stats.get("return_status"),
            "success": bool(stats.get("success")),
            "iter_count": int(stats.get("iter_count", 0)),
            "f": float(solution["f"]),
        }
        return result, info
