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
    DIRECT_TRUST_ANGLE,
    RESIDUAL_TOLERANCE,
    loads_array,
    statics_for,
)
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
        e_x [unitless], e_u [rad].
    """

    objective: np.ndarray
    angles: np.ndarray
    failed: np.ndarray
    violation: np.ndarray
    position_error: np.ndarray
    angle_error: np.ndarray


class StageProblem:
    """Variables, bounds and objective of one stage.

    The variables are ``[r_0 .. r_{m-1}, k_0 .. k_{m-1}]`` for the m joints before the stage
    point: each joint's stiffness and the length of the link before it. Joints after the stage
    point carry no load in this stage and do not move the compared points; they keep the
    values of ``base``. In the final stage the last link is ``1 - sum`` (2d).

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
    ) -> None:
        self.chain = chain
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
        """Number of variables 2 m."""
        return 2 * self.m

    def full_parameters(self, variables: np.ndarray) -> np.ndarray:
        """``[r, k]`` (M, 2 n + 1) of variable sets (M, 2 m)."""
        variables = np.atleast_2d(variables)
        full = np.tile(self.base, (len(variables), 1))
        full[:, : self.m] = variables[:, : self.m]
        full[:, self.n + 1 : self.n + 1 + self.m] = variables[:, self.m :]
        if self.stage.final:
            full[:, self.n] = 1.0 - full[:, : self.n].sum(axis=1)
        return full

    def violation(self, variables: np.ndarray) -> np.ndarray:
        """Total constraint violation of variable sets (M, 2 m) [unitless]."""
        variables = np.atleast_2d(variables)
        excess = variables @ self.topology_matrix.T - self.topology_limit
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
        variables : ndarray, shape (M, 2 m)
        warm_start : ndarray, shape (M, C, n_dofs), optional
            Previous equilibria of the same sets (NaN entries are replaced by zero).
        """
        variables = np.atleast_2d(variables)
        sets = len(variables)
        full = np.repeat(self.full_parameters(variables), self.count, axis=0)
        loads = np.tile(self.loads, (sets, 1))
        start = None
        if warm_start is not None:
            start = np.nan_to_num(warm_start.reshape(sets * self.count, -1), nan=0.0)
        result = self.statics.solve_arrays(loads, full, start)
        shape = (sets, self.count)
        positions = result.positions.reshape(*shape, -1, 3)[:, :, self.indices]
        rotations = result.rotations.reshape(*shape, -1, 3, 3)[:, :, self.indices]
        tangents = rotations[..., 2]
        e_x, e_u = pose_errors(positions, tangents, self.reference, self.chain.length)
        failed_mask = ~result.converged.reshape(shape)
        e_x = np.where(failed_mask[..., None], 0.0, e_x)
        e_u = np.where(failed_mask[..., None], 0.0, e_u)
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
        start : ndarray, shape (2 m,)
            Initial variables.
        angles : ndarray, shape (C, n_dofs)
            Equilibria at ``start``: each case's Newton starts there.
        spec : IpoptSpec

        Returns
        -------
        variables (2 m,), and IPOPT's statistics (``return_status``, ``success``, ``iter_count``,
        smooth objective ``f``).
        """
        n, m = self.n, self.m
        final = self.stage.final
        size = 2 * m + (1 if final else 0)
        x = ca.MX.sym("x", size)
        r_entries = [x[i] if i < m else ca.MX(self.base[i]) for i in range(n + 1)]
        if final:
            r_entries[n] = x[2 * m]
        k_entries = [x[m + j] if j < m else ca.MX(self.base[n + 1 + j]) for j in range(n)]
        r = ca.vertcat(*r_entries)
        parameters = ca.vertcat(r, *k_entries)
        theta0 = ca.MX.sym("theta0", self.statics.n_dofs, self.count)
        kernel = self.statics.kernel(False)
        # The kernel's rootfinder does not raise on failure (error_on_fail off): a failed
        # Newton solve returns its last iterate, and the objective becomes NaN unless the
        # residual is converged, which IPOPT treats as an evaluation error and backtracks.
        p = ca.vertcat(ca.repmat(parameters, 1, self.count), ca.DM(self.loads.T))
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
        result = np.asarray(solution["x"]).ravel()[: 2 * m]
        info: dict[str, object] = {
            "return_status": stats.get("return_status"),
            "success": bool(stats.get("success")),
            "iter_count": int(stats.get("iter_count", 0)),
            "f": float(solution["f"]),
        }
        return result, info
