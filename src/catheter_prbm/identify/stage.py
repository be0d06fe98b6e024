"""One subproblem of Algorithm 1: variables, bounds, constraints, the exact objective over a
whole swarm (batched statics) and the smooth NLP for IPOPT (the epigraph form of the
objective, with every case's equilibrium angles as variables under the equilibrium
equations)."""

from __future__ import annotations

import threading
from dataclasses import dataclass
from typing import Any

import casadi as ca
import numpy as np

from ..config import IpoptSpec
from ..prbm import PrbmChain
from ..prbm._compile import CASADI_LOCK
from ..prbm.statics import DIPOLE_BODY, LOAD_WIDTH, loads_array, statics_for
from .data import DataReference, data_objective, residuals, smooth_data_objective
from .objective import (
    PLANAR_TANGENT_TOLERANCE,
    ReferenceData,
    SmoothForm,
    objective_2a,
    pose_errors,
    smooth_form,
)
from .plan import Stage

# Cost of a load case without a stable PRBM equilibrium: above any attainable (2a) term
# (alpha + beta <= a few), so such parameter sets always lose [unitless].
FAILURE_PENALTY = 10.0
# Cost per unit of constraint violation (topology, (2b) on the last link) in PSO [unitless].
VIOLATION_PENALTY = 1e3

# Weights of the anchor term of the local stage's objective, tried in turn: the sum of squared
# relative deviations of the stage's lengths and compliances (1 / k) from the evenly spaced
# chain of stiffness n (initial_parameters), times the weight [unitless; the objective is 1 at
# the start]. Where (2a) leaves parameters undetermined (a flat valley: with 3 joints between
# coil 2 and the tip at n = 8, where only the tip is compared, k of the distal joints from 4
# to 33 changes (2a) by under 1e-4 relative), the term makes the minimum unique, so the result
# does not depend on where a candidate entered the valley; elsewhere it moves (2a) by far less
# than 1e-6 relative. A valley is also nonconvex, and IPOPT then crawls: a run that does not
# meet its convergence test is repeated from the same start with the next, stronger weight.
# Measured on that stage: 1e-6 and 1e-4 reached the iteration limit (150) in two of three
# candidates, 1e-2 converged in all three (17-34 iterations) at a (2a) 8e-4 relative above
# the best point the weaker weights reached. Every other stage of the default runs at
# n = 4 to 7 converges at 1e-6 (10-100 iterations).
REGULARISATION_STEPS = (1e-6, 1e-4, 1e-2)
REGULARISATION = REGULARISATION_STEPS[0]

# IPOPT settings of the local stage beside identify.ipopt's tolerance and iteration limit.
# - exact Hessians: on the epigraph form a stage converges in ~20 iterations (L-BFGS: 30-400;
#   on the smoothed sum of norms, with either Hessian, IPOPT does not meet its test in 150);
# - mu_init 1e-6: the start is a PSO candidate, near a minimum; the default 0.1 first drives
#   the iterate far into the interior and costs 2-5 times the iterations;
# - bound_relax_factor 0: the bounds and the topology hold exactly at the result, not to a
#   relative 1e-8 (the chain's topology check allows 1e-12 L);
# - bound_push and bound_frac 1e-10: the start stays where it is (the defaults, 1e-2, moved a
#   compliance at its bound by 40 % and every epigraph variable to at least 0.01, away from
#   the equilibria and errors it starts at; 2-5 % fewer iterations without that).
IPOPT_OPTIONS: dict[str, object] = {
    "print_level": 0,
    "sb": "yes",
    "hessian_approximation": "exact",
    "mu_init": 1e-6,
    "bound_relax_factor": 0.0,
    "bound_push": 1e-10,
    "bound_frac": 1e-10,
}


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
        # where the anchor term pulls: the evenly spaced chain of stiffness n
        even = np.asarray(chain.parameters.to_vector(), dtype=float)
        self.anchor = np.concatenate([even[: self.m], even[self.n + 1 : self.n + 1 + self.m]])
        self._lock = threading.Lock()
        self._solvers: dict[tuple[object, ...], _LocalSolver] = {}
        # a planar chain under loads in its plane: angle errors are signed in-plane angles
        self.planar = not chain.spatial and bool(
            np.all(np.abs(self.reference.tangents[..., 1]) <= PLANAR_TANGENT_TOLERANCE)
        )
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
        result = self.statics.solve_batch(loads, full, start)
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
        objective = self._objective(e_x, e_u)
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

    def anchor_term(self, variables: np.ndarray) -> float:
        """Sum of squared relative deviations of variables (dimension,) from the anchor (the
        data fit's scales: from 1), which :data:`REGULARISATION` weighs [unitless]."""
        v = np.asarray(variables, dtype=float)
        m = self.m
        lengths = (v[:m] - self.anchor[:m]) / self.anchor[:m]
        compliances = self.anchor[m:] / v[m : 2 * m] - 1.0
        return float(np.sum(lengths**2) + np.sum(compliances**2) + np.sum((v[2 * m :] - 1.0) ** 2))

    def _local_solver(self, spec: IpoptSpec) -> _LocalSolver:
        """The stage's IPOPT problem, built once per settings and shared by its candidates."""
        key = (spec.max_iterations, spec.tolerance, spec.smoothing)
        with self._lock:
            solver = self._solvers.get(key)
            if solver is None:
                # the kernel first (it takes the statics' lock, which holds CASADI_LOCK inside
                # it, never the other way round), then the graph under CASADI_LOCK: CasADi's
                # symbolic core is not thread-safe
                kernel = self.statics.kernel_for(self.loads)
                with CASADI_LOCK:
                    solver = self._solvers[key] = self._build_local_solver(spec, kernel)
        return solver

    def _build_local_solver(self, spec: IpoptSpec, kernel: Any) -> _LocalSolver:
        n, m = self.n, self.m
        final = self.stage.final
        dimension = self.dimension
        size = dimension + (1 if final else 0)
        x = ca.SX.sym("x", size)
        r_entries = [x[i] if i < m else ca.SX(self.base[i]) for i in range(n + 1)]
        if final:
            r_entries[n] = x[dimension]
        # The stiffnesses enter as compliances c = 1 / k: a joint's angle under a moment is
        # linear in c, and a nearly rigid joint (k -> infinity, where (2a) stops depending on
        # where the joint sits) is c -> 0, a regular point rather than one at infinity. In k
        # the objective's curvature carries factors 1 / k^4, and IPOPT needs hundreds of
        # iterations there (the 3, 2, 3 layout at n = 8, a distal joint at k ~ 20).
        c_entries = [x[m + j] if j < m else ca.SX(1.0 / self.base[n + 1 + j]) for j in range(n)]
        r = ca.vertcat(*r_entries)
        compliance = ca.vertcat(*c_entries)
        chain = self.chain
        ratio = chain.torsional_stiffness / chain.bending_stiffness
        per_coordinate = ca.vertcat(
            *[
                compliance[j] / (ratio if component == 2 else 1.0)
                for j in range(n)
                for component in chain.axes
            ]
        )
        # Every case's equilibrium angles are variables too, under the equilibrium equations:
        # IPOPT then sees explicit, sparse expressions (exact Hessians cost little), where a
        # rootfinder inside the NLP costs second derivatives by the implicit function theorem
        # (5-10 times the time per iteration). The angles start at the candidate's equilibria.
        theta = ca.SX.sym("theta", self.statics.n_dofs, self.count)
        coordinates = ca.repmat(per_coordinate, 1, self.count)
        loads = ca.SX(ca.DM(self.loads.T))
        for i, part in enumerate(self.moment_parts):
            loads = loads + (x[2 * m + i] - 1.0) * ca.DM(part.T)
        if self.modulus_cases.any():
            mask = ca.DM(self.modulus_cases.astype(float).reshape(1, -1))
            dofs = self.statics.n_dofs
            coordinates = coordinates / (1.0 + (x[dimension - 1] - 1.0) * ca.repmat(mask, dofs, 1))
        # With zero springs the residual is minus the loads' generalized forces tau; the
        # equilibrium K theta = tau is then theta + C rho_0 = 0 with C = K^-1 (the residual
        # scaled by each coordinate's compliance: the same roots).
        p = ca.vertcat(ca.repmat(r, 1, self.count), ca.SX.zeros(n, self.count), loads)
        residual = theta + coordinates * kernel.residual.map(self.count)(theta, p)
        positions, rotations = self.statics.poses.map(self.count)(
            theta, ca.repmat(r, 1, self.count)
        )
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
            form = SmoothForm(objective, ca.SX.sym("t", 0), ca.SX(0, 1))
        else:
            form = smooth_form(
                positions[:, columns],
                rotations[:, tangent_columns],
                self.reference,
                self.stage.alpha,
                self.stage.beta,
                self.chain.length,
                spec.smoothing,
                self.stage.norm,
                self.planar,
            )
        # f = objective / its start value + weight x the anchor term (:data:`REGULARISATION`)
        scale = ca.SX.sym("scale")
        weight = ca.SX.sym("weight")
        anchor = ca.SX.sym("anchor", 2 * m)
        pull = ca.sumsqr((x[:m] - anchor[:m]) / anchor[:m]) + ca.sumsqr(
            anchor[m:] * x[m : 2 * m] - 1
        )
        if self.scale_names:
            pull = pull + ca.sumsqr(x[2 * m : dimension] - 1.0)
        objective = form.objective / scale + weight * pull
        constraints: list[ca.SX] = [ca.vec(residual)]
        upper = [np.zeros(residual.numel())]
        lower = [np.zeros(residual.numel())]
        if form.constraints.numel():
            constraints.append(form.constraints)
            upper.append(np.zeros(form.constraints.numel()))
            lower.append(np.full(form.constraints.numel(), -np.inf))
        if len(self.topology_limit):
            constraints.append(ca.mtimes(ca.DM(self.topology_matrix), x[: 2 * m]))
            upper.append(self.topology_limit)
            lower.append(np.full(len(self.topology_limit), -np.inf))
        if final:
            constraints.append(ca.sum1(r) - 1.0)  # (2d)
            upper.append(np.zeros(1))
            lower.append(np.zeros(1))
        nlp: dict[str, Any] = {
            "x": ca.vertcat(x, ca.vec(theta), form.bounds),
            "p": ca.vertcat(scale, weight, anchor),
            "f": objective,
            "g": ca.vertcat(*constraints),
        }
        options: dict[str, Any] = {
            "print_time": False,
            **{f"ipopt.{key}": value for key, value in IPOPT_OPTIONS.items()},
            "ipopt.max_iter": spec.max_iterations,
            "ipopt.tol": spec.tolerance,
        }
        solver = ca.nlpsol("stage_refine", "ipopt", nlp, options)
        x_lower, x_upper = self.lower.copy(), self.upper.copy()
        x_lower[m : 2 * m], x_upper[m : 2 * m] = (
            1.0 / self.upper[m : 2 * m],
            1.0 / self.lower[m : 2 * m],
        )
        if final:
            x_lower = np.concatenate([x_lower, [self.link_length_bounds[0]]])
            x_upper = np.concatenate([x_upper, [self.link_length_bounds[1]]])
        free = np.full(residual.numel(), np.inf)
        bounds = form.bounds.numel()
        return _LocalSolver(
            solver,
            np.concatenate([x_lower, -free, np.zeros(bounds)]),
            np.concatenate([x_upper, free, np.full(bounds, np.inf)]),
            np.concatenate(lower),
            np.concatenate(upper),
            size,
        )

    def start_form(self, evaluation: Evaluation, spec: IpoptSpec) -> tuple[np.ndarray, float]:
        """Starting epigraph variables (T,) and the smooth form's objective [unitless] at one
        candidate's :meth:`evaluate` (M = 1): the epigraph variables just above its errors,
        in the order of :func:`smooth_form` (the weighted positions, then the weighted angles,
        case-major)."""
        e_x, e_u = evaluation.position_error[0], evaluation.angle_error[0]
        if self.fit is not None or self.stage.norm == "l2":
            return np.zeros(0), self.form_value(float(self._objective(e_x, e_u)))
        eps = spec.smoothing
        a = np.tile(self.stage.alpha, self.count)
        b = np.tile(self.stage.beta, self.count)
        errors = np.concatenate([np.hypot(e_x.reshape(-1)[a > 0], eps), e_u.reshape(-1)[b > 0]])
        weights = np.concatenate([a[a > 0], b[b > 0] / np.pi])
        return 1.1 * errors + 10.0 * eps, float(weights @ errors)

    def _objective(self, e_x: np.ndarray, e_u: np.ndarray) -> np.ndarray:
        """The stage's exact objective, without penalties, of errors (..., C, n_stage_points):
        (2a) in the stage's norm, or a data fit's J; shape (...)."""
        if self.fit is not None:
            return data_objective(e_x, e_u, self.fit.loss, self.fit.threshold)
        stage = self.stage
        return objective_2a(e_x, e_u, stage.alpha, stage.beta, stage.norm)

    def form_value(self, objective: float) -> float:
        """The smooth form's objective for an exact stage objective [unitless]: (2a) itself
        in the l1 norm, its square in l2 and for a data fit (the sum of squares, J^2)."""
        if self.fit is not None or self.stage.norm == "l2":
            return objective**2
        return objective

    def choice_value(
        self, variables: np.ndarray, objective: float, weight: float, scale: float
    ) -> float:
        """What IPOPT minimised, at a result: the smooth form's objective for the exact
        ``objective`` divided by ``scale`` plus ``weight`` times :meth:`anchor_term`."""
        return self.form_value(objective) / scale + weight * self.anchor_term(variables)

    def refine(
        self,
        start: np.ndarray,
        evaluation: Evaluation,
        spec: IpoptSpec,
        anchor: np.ndarray | None = None,
        scale: float | None = None,
        weights: tuple[float, ...] = REGULARISATION_STEPS,
    ) -> tuple[np.ndarray, dict[str, object]]:
        """IPOPT from ``start`` on the smooth form of the objective (:func:`smooth_form`; a data
        fit's :func:`smooth_data_objective`), under the bounds, the topology and, in the final
        stage, (2d) with the last link as a variable bounded by (2b).

        The equilibrium angles of every case are variables of the NLP under the equilibrium
        equations, starting at the candidate's equilibria; the caller checks that the result's
        equilibria, solved afresh along the loading path, are the NLP's (the same branch). The
        objective is divided by ``scale`` (order 1 for IPOPT's tolerances), with the anchor
        term weighted by the first of ``weights`` with which IPOPT meets its convergence test
        ("Solve_Succeeded"; each attempt from ``start``).

        Parameters
        ----------
        start : ndarray, shape (dimension,)
            Initial variables.
        evaluation : Evaluation
            :meth:`evaluate` of ``start`` alone (M = 1).
        spec : IpoptSpec
        anchor : ndarray, shape (2 m,), optional
            Where the anchor term pulls the lengths and stiffnesses (default :attr:`anchor`,
            the evenly spaced chain; another one probes for flat valleys).
        scale : float, optional
            What the smooth form's objective is divided by (default: its value at ``start``);
            one scale for every candidate of a stage makes their results comparable
            (:meth:`choice_value`).
        weights : tuple of float
            The anchor weights tried in turn (default :data:`REGULARISATION_STEPS`).

        Returns
        -------
        variables (dimension,), and IPOPT's statistics of the last attempt: ``return_status``,
        ``converged`` (IPOPT's convergence test was met), ``iter_count``, the anchor weight
        ``regularisation``, the iterations of every attempt ``attempts``, the final scaled
        objective ``f``, and the NLP's equilibria ``angles`` (C, n_dofs) [rad].
        """
        local = self._local_solver(spec)
        initial, value = self.start_form(evaluation, spec)
        value = value if scale is None else scale
        pulled = self.anchor if anchor is None else np.asarray(anchor, dtype=float)
        n = self.n
        x0 = np.concatenate([start, [1.0 - start[:n].sum()]]) if self.stage.final else start.copy()
        x0[self.m : 2 * self.m] = 1.0 / x0[self.m : 2 * self.m]  # compliances
        angles = np.nan_to_num(evaluation.angles[0], nan=0.0)
        x0 = np.concatenate([x0, angles.reshape(-1), initial])
        attempts = []
        for weight in weights:
            with CASADI_LOCK:  # IPOPT (MUMPS) and the virtual machine: one thread at a time
                solution = local.solver(
                    x0=np.clip(x0, local.lower, local.upper),
                    p=np.concatenate([[value if value > 0.0 else 1.0, weight], pulled]),
                    lbx=local.lower,
                    ubx=local.upper,
                    lbg=local.g_lower,
                    ubg=local.g_upper,
                )
                stats = local.solver.stats()
            attempts.append(int(stats.get("iter_count", 0)))
            if stats.get("return_status") == "Solve_Succeeded":
                break
        full = np.asarray(solution["x"]).ravel()
        status = str(stats.get("return_status"))
        count = self.count * self.statics.n_dofs
        info: dict[str, object] = {
            "return_status": status,
            "converged": status == "Solve_Succeeded",
            "iter_count": int(stats.get("iter_count", 0)),
            "regularisation": weight,
            "attempts": attempts,
            "f": float(solution["f"]),
            "angles": full[local.size : local.size + count].reshape(self.count, -1),
        }
        result = full[: self.dimension].copy()
        result[self.m : 2 * self.m] = 1.0 / result[self.m : 2 * self.m]
        return result, info


@dataclass(frozen=True)
class _LocalSolver:
    """A stage's IPOPT solver and the bounds of its variables and constraints."""

    solver: Any
    lower: np.ndarray
    upper: np.ndarray
    g_lower: np.ndarray
    g_upper: np.ndarray
    size: int
