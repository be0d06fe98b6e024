"""Algorithm 1: the sequential subproblems, each solved by PSO and refined with IPOPT."""

from __future__ import annotations

import dataclasses
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import cast

import numpy as np

from .._signals import check_interrupt, guarded
from ..config import CatheterConfig, IdentifySpec, IpoptSpec, PsoSpec
from ..errors import ConfigError, ConvergenceError
from ..loads import AnyLoad, LoadCase, gravity_loads, tube_weight
from ..prbm import PrbmChain, PrbmParameters
from ..prbm.chain import TOPOLOGY_TOLERANCE
from ..prbm.joints import JointModel, Planar, RotationVector
from ..rod import RodModel
from .data import DataCase, DataReference, DataSet, case_loads, check_scales, data_stages
from .data import model_cases as rod_cases
from .layout import (
    Trial,
    every_layout,
    layout_index,
    layout_of,
    minimum_counts,
    open_intervals,
    search_layout,
    topology_of,
)
from .objective import ReferenceData, objective_2a, perturbed, rod_reference
from .plan import Stage, check_plan, initial_parameters, layout_mode, stages_for, topology_for
from .pso import PsoOutcome, run_pso
from .stage import (
    FAILURE_PENALTY,
    REGULARISATION,
    VIOLATION_PENALTY,
    DataFit,
    Evaluation,
    StageProblem,
)

Progress = Callable[[str], None]


@dataclass(frozen=True)
class StageResult:
    """What one subproblem produced.

    Attributes
    ----------
    point : str
        Stage point.
    cases : int
        Training load cases.
    variables : dict
        ``link_lengths`` and ``stiffness`` identified so far (normalised).
    pso_objective : float
        Exact (2a) of PSO's best.
    objective : float
        Exact (2a) of the stage's result.
    regularisation : float or None
        The anchor weight of the IPOPT run that gave the result; None when no IPOPT result was
        usable and the result is PSO's best feasible position.
    ipopt : list of dict
        One entry per refined candidate: start and end objective, IPOPT's status
        (``return_status``, ``converged``, ``iter_count``, the anchor weight
        ``regularisation`` and the iterations of each attempt ``attempts``), and ``usable``
        (``"usable"``, or why the result was set aside: ``"unstable"``, ``"infeasible"``,
        ``"other branch"``).
    seconds : dict
        Wall time of ``pso`` and ``ipopt`` [s].
    scales : dict of str to float
        The data fit's scale variables of this stage (``moment:<coil>``, ``modulus``).
    valley : dict
        The flat-valley probe (:func:`probe_valley`) of the identified run's stages: the
        ``parameters`` it moved by more than :data:`DETERMINED` relative, each with the range
        of its two values, the stage ``objective`` at both and the anchor ``weight``; or the
        ``reason`` it has none; empty before the probe.
    """

    point: str
    cases: int
    variables: dict[str, list[float]]
    pso_objective: float
    objective: float
    regularisation: float | None = None
    ipopt: list[dict[str, object]] = field(default_factory=list)
    seconds: dict[str, float] = field(default_factory=dict)
    scales: dict[str, float] = field(default_factory=dict)
    valley: dict[str, object] = field(default_factory=dict)

    @property
    def converged(self) -> int:
        """How many of the stage's IPOPT runs met IPOPT's convergence test."""
        return sum(bool(item.get("converged")) for item in self.ipopt)


@dataclass(frozen=True)
class Identification:
    """The identified PRBM and how it was reached.

    Attributes
    ----------
    parameters : PrbmParameters
    topology : dict of str to int
    chain : PrbmChain
        Planar chain with the identified parameters.
    stages : list of StageResult
    seed : int
    settings : dict
        The identification settings used (for params.json).
    seconds : float
        Total wall time [s].
    layout : LayoutChoice
        How the joint layout was chosen.
    scales : dict of str to float
        The scales a data fit identified (``moment:<coil>``, ``modulus``) [unitless]; empty
        without ``data`` or scale bounds.
    data : DataSet or None
        The measured data fitted (and the rod cases with ``--with-model``), if any.
    """

    parameters: PrbmParameters
    topology: dict[str, int]
    chain: PrbmChain
    stages: list[StageResult]
    seed: int
    settings: dict[str, object]
    seconds: float
    layout: LayoutChoice
    scales: dict[str, float] = field(default_factory=dict)
    data: DataSet | None = None


def _bounds(
    spec: IdentifySpec, stage: Stage, previous: np.ndarray | None, previous_joints: int
) -> tuple[np.ndarray, np.ndarray]:
    """Box of the stage's variables [r_0..r_{m-1}, k_0..k_{m-1}]: (2b)-(2c) for new ones,
    previous value times [1 - w, 1 + w] (within (2b)-(2c)) for earlier ones."""
    m = stage.joints
    r_low, r_high = spec.link_length_bounds
    k_low, k_high = spec.stiffness_bounds
    lower = np.concatenate([np.full(m, r_low), np.full(m, k_low)])
    upper = np.concatenate([np.full(m, r_high), np.full(m, k_high)])
    if previous is not None:
        w = spec.bound_width
        # previous = [r_0..r_{p-1}, k_0..k_{p-1}] for the p joints of the previous stage
        old = list(range(previous_joints)) + [m + j for j in range(previous_joints)]
        lower[old] = np.maximum(lower[old], previous * (1.0 - w))
        upper[old] = np.minimum(upper[old], previous * (1.0 + w))
    return lower, upper


def _extend(
    previous: np.ndarray | None, previous_joints: int, stage: Stage, base: np.ndarray, n: int
) -> np.ndarray | None:
    """The previous stage's solution as a point of this stage's variables (new joints at
    their placeholder values)."""
    if previous is None:
        return None
    m = stage.joints
    r = base[:m].copy()
    k = base[n + 1 : n + 1 + m].copy()
    r[:previous_joints] = previous[:previous_joints]
    k[:previous_joints] = previous[previous_joints:]
    return np.concatenate([r, k])


@dataclass(frozen=True)
class LayoutChoice:
    """How the joint layout was chosen.

    Attributes
    ----------
    mode : {"given", "apportioned", "search"}
        ``identify.topology``, the apportioned layout, or the layout search.
    layout : tuple of int
        Joints per interval between reference points, proximal first.
    trials : list of Trial
        The search's screening runs, in order (empty unless ``mode`` is ``search``).
    full : dict of tuple to float
        Final-stage (2a) (the training objective) of every layout run in full: the apportioned
        one, the descent's end and the screened layouts of least selection objective.
    seconds : float
        Wall time of the search [s] (0 without one).
    screened_selection, selection : dict of tuple to float
        :func:`selection_objective` of every screening run and of every full run; of the full
        runs no worse than the apportioned layout's on the training objective, the least
        selection objective is kept.
    parameters : dict of tuple to PrbmParameters
        The parameters of every full run (what that layout, fixed, identifies).
    """

    mode: str
    layout: tuple[int, ...]
    trials: list[Trial] = field(default_factory=list)
    full: dict[tuple[int, ...], float] = field(default_factory=dict)
    seconds: float = 0.0
    screened_selection: dict[tuple[int, ...], float] = field(default_factory=dict)
    selection: dict[tuple[int, ...], float] = field(default_factory=dict)
    parameters: dict[tuple[int, ...], PrbmParameters] = field(default_factory=dict)


# A screening run of the layout search, per stage: PSO for at most 30 iterations (its best
# (2a) moves by under 1 % after that at n = 8), then IPOPT from the best PSO candidate alone for
# at most 100 iterations. At n = 8 this costs a quarter less than 100 PSO and 60 IPOPT
# iterations and its (2a) lies closer to the full runs' (l1, beta 0.1, 5, 2, 1: 0.050 against
# 0.059, full run 0.049), ordering the layouts the search visits as the full runs do
# (docs/identification.md, "Joint layout").
SCREEN_PSO_ITERATIONS = 30
SCREEN_CANDIDATES = 1
SCREEN_ITERATIONS = 100


@dataclass
class _Run:
    """One Algorithm 1 run on one layout."""

    topology: dict[str, int]
    stages: list[StageResult]
    problems: list[StageProblem]
    solutions: list[np.ndarray]  # each stage's variables

    @property
    def objective(self) -> float:
        return self.stages[-1].objective

    @property
    def problem(self) -> StageProblem:
        """The final stage's problem."""
        return self.problems[-1]

    @property
    def variables(self) -> np.ndarray:
        """The final stage's variables."""
        return self.solutions[-1]

    @property
    def parameters(self) -> PrbmParameters:
        """The run's parameters (r normalised to sum 1)."""
        full = self.problem.full_parameters(self.variables[None])[0]
        n = self.problem.n
        r = full[: n + 1]
        return PrbmParameters(tuple(r / r.sum()), tuple(full[n + 1 :]))


class _Runner:
    """Algorithm 1 on any layout of one catheter and n: the rod reference is solved once, and
    stage results are shared between layouts with the same joints up to the stage point."""

    def __init__(
        self,
        config: CatheterConfig,
        n: int,
        seed: int,
        rod: RodModel,
        say: Progress,
        data: DataSet | None = None,
        with_model: bool = False,
        perturbation: float = 0.0,
    ) -> None:
        self.config = config
        self.perturbation = perturbation
        self.n = n
        self.seed = seed
        self.rod = rod
        self.say = say
        self.data = data
        self.with_model = with_model
        # the measured cases, then (with the model) the rod reference's (built on first use)
        self.cases: list[DataCase] | None = None
        self.memo: dict[tuple[object, ...], tuple[StageResult, np.ndarray, StageProblem]] = {}
        self.reference: ReferenceData | None = None
        self.solved: dict[LoadCase, int] = {}
        # With gravity on, every case carries the weights of all coils and of the whole tube,
        # so a stage's result depends on the joints after its point too: no sharing.
        self.share = not config.gravity.enabled
        # Training loads out of the xz-plane need the spatial chain (rotation-vector joints,
        # the bending stiffness shared by both axes: the same variables).
        combined = config.identify.combined
        spatial = bool(combined.cases and combined.planes) or bool(data and data.spatial)
        # Measured currents turn the coils out of any plane and twist the tube: the spatial
        # chain with its torsion (G J, as the actuated Catheter).
        torsion = bool(data and data.coils)
        self.joint: JointModel = RotationVector(torsion=torsion) if spatial else Planar()

    def _rod_reference(self, stages: list[Stage], arc_lengths: list[float]) -> ReferenceData:
        if self.reference is None:
            clock = time.perf_counter()
            for stage in stages:
                for case in stage.cases(self.config):
                    self.solved.setdefault(case, len(self.solved))
            reference = rod_reference(self.rod, list(self.solved), arc_lengths)
            self.reference = perturbed(reference, self.perturbation)
            self.say(
                f"rod reference for {len(self.solved)} training load cases "
                f"({time.perf_counter() - clock:.1f} s)"
            )
        return self.reference

    def run(
        self,
        topology: dict[str, int],
        ipopt: IpoptSpec,
        verbose: bool,
        pso: PsoSpec | None = None,
    ) -> _Run:
        """Every stage of Algorithm 1 on ``topology`` with the IPOPT settings ``ipopt`` and the
        PSO settings ``pso`` (default ``identify.pso``); ``verbose`` reports each PSO and IPOPT
        step."""
        config, n = self.config, self.n
        pso = pso or config.identify.pso
        say = self.say if verbose else (lambda message: None)
        stages = stages_for(config, n, topology)
        chain = PrbmChain.from_config(
            config,
            initial_parameters(config, topology, n),
            topology=topology,
            joint=self.joint,
        )
        arc_lengths = [point.s for point in chain.points]
        plan: list[tuple[Stage, list[int] | None]]
        if self.data is None:
            self._rod_reference(stages, arc_lengths)
            plan = [(stage, None) for stage in stages]
        else:
            cases = tuple(self._data_cases(stages, arc_lengths))
            data = DataSet(cases, self.data.spec, self.data.source)
            plan = [(stage, rows) for stage, rows in data_stages(config, stages, data)]
        base = chain.parameters.to_vector()
        previous: np.ndarray | None = None
        previous_joints = 0
        scales: dict[str, float] = {}
        results: list[StageResult] = []
        problems: list[StageProblem] = []
        solutions: list[np.ndarray] = []
        layout = layout_of(config, topology)
        problem: StageProblem | None = None
        for index, (stage, rows) in enumerate(plan, start=1):
            label = f"[{index}/{len(plan)}] {stage.point}"
            prefix = layout if not self.share else layout[: layout_index(config, stage.point)]
            key = (index, prefix, ipopt, pso)
            if key in self.memo:
                result, best_x, problem = self.memo[key]
                say(f"{label}: as found for the same joints before {stage.point}")
            else:
                result, best_x, problem = self._stage(
                    chain,
                    stage,
                    index,
                    label,
                    base,
                    (previous, previous_joints, scales),
                    ipopt,
                    pso,
                    say,
                    rows,
                )
                self.memo[key] = (result, best_x, problem)
            results.append(result)
            problems.append(problem)
            solutions.append(best_x)
            previous, previous_joints = best_x[: 2 * stage.joints], stage.joints
            scales = {**scales, **result.scales}
        assert problems, "a plan has at least one stage"
        return _Run(topology, results, problems, solutions)

    def _data_cases(self, stages: list[Stage], arc_lengths: list[float]) -> list[DataCase]:
        """The measured cases, and with the model the rod reference's as cases too."""
        if self.cases is None:
            assert self.data is not None
            cases = list(self.data.cases)
            if self.with_model:
                reference = self._rod_reference(stages, arc_lengths)
                loads = list(self.solved)
                cases += rod_cases(
                    loads, reference.positions, reference.tangents, arc_lengths, self.data.spec
                )
            self.cases = cases
        return self.cases

    def _stage(
        self,
        chain: PrbmChain,
        stage: Stage,
        index: int,
        label: str,
        base: np.ndarray,
        before: tuple[np.ndarray | None, int, dict[str, float]],
        ipopt: IpoptSpec,
        pso: PsoSpec,
        say: Progress,
        data_rows: list[int] | None = None,
    ) -> tuple[StageResult, np.ndarray, StageProblem]:
        config, spec = self.config, self.config.identify
        previous, previous_joints, previous_scales = before
        lower, upper = _bounds(spec, stage, previous, previous_joints)
        # the rod reference carries the weights when gravity is on; so must the PRBM
        weights = tuple(gravity_loads(config))
        fit: DataFit | None = None
        if data_rows is None:
            assert self.reference is not None
            cases = stage.cases(config)
            rows = [self.solved[case] for case in cases]
            reference = ReferenceData(self.reference.positions[rows], self.reference.tangents[rows])
            loads: list[list[AnyLoad]] = [[*case, *weights] for case in cases]
        else:
            assert self.cases is not None and self.data is not None
            chosen = [self.cases[i] for i in data_rows]
            loads = [[*case_loads(config, case), *weights] for case in chosen]
            fit = self._fit(chain, chosen)
            reference = ReferenceData(fit.reference.positions, fit.reference.tangents)
            scale_bounds = [_scale_bounds(self.data, name) for name in fit.scale_names]
            lower = np.concatenate([lower, [b[0] for b in scale_bounds]])
            upper = np.concatenate([upper, [b[1] for b in scale_bounds]])
        problem = StageProblem(
            chain,
            stage,
            loads,
            reference,
            lower,
            upper,
            spec.link_length_bounds,
            tube_weight(config),
            fit,
        )
        warm: dict[str, np.ndarray] = {}

        def cost(variables: np.ndarray) -> np.ndarray:
            start = warm.get("angles")
            if start is not None and start.shape[0] != len(variables):
                start = None
            evaluation = problem.evaluate(variables, start)
            warm["angles"] = evaluation.angles
            return evaluation.objective

        clock = time.perf_counter()
        start = _extend(previous, previous_joints, stage, base, self.n)
        if start is not None and problem.scale_names:
            values = [previous_scales.get(name, 1.0) for name in problem.scale_names]
            start = np.clip(np.concatenate([start, values]), lower, upper)
        report_every = max(1, pso.iterations // 4)

        crit = "(2a)" if fit is None else "J"

        def on_iteration(i: int, best: float) -> None:
            if i % report_every == 0 or i == pso.iterations:
                say(f"{label}: PSO iteration {i}/{pso.iterations}, best {crit} {best:.6g}")

        outcome = run_pso(cost, lower, upper, pso, pso_seed(self.seed, index), start, on_iteration)
        pso_seconds = time.perf_counter() - clock
        best_eval = problem.evaluate(outcome.best_position[None])
        pso_cost = float(best_eval.objective[0])
        # one scale for every candidate of the stage, so that their results compare in what
        # IPOPT minimised (StageProblem.choice_value)
        scale = problem.start_form(best_eval, ipopt)[1] if not best_eval.failed[0] else 0.0
        scale = scale if np.isfinite(scale) and scale > 0.0 else 1.0
        clock = time.perf_counter()
        refinements: list[dict[str, object]] = []
        refined: list[_Refined] = []
        for candidate in _distinct(outcome.personal_best, ipopt.candidates):
            evaluation = problem.evaluate(candidate[None])
            if evaluation.failed[0]:
                continue
            x, info = problem.refine(candidate, evaluation, ipopt, scale=scale)
            check_interrupt()  # IPOPT swallows a Ctrl-C; raise it here
            after = problem.evaluate(x[None])
            nlp_angles = np.asarray(info.pop("angles"))
            exact = float(after.objective[0])
            usable = _usable(after, nlp_angles)
            refinements.append({"start": float(evaluation.objective[0]), "end": exact, **info})
            refinements[-1]["usable"] = usable
            if usable == "usable":
                weight = float(cast(float, info["regularisation"]))
                refined.append(_Refined(x, exact, weight, bool(info["converged"])))
        ipopt_seconds = time.perf_counter() - clock
        pick = _choose(problem, refined, outcome, scale)
        if pick is None:
            raise ConvergenceError(
                f"identification stage {stage.point}: no parameters with stable equilibria "
                "under every training load that meet the bounds and the topology",
                {"pso_best": outcome.best_cost},
            )
        best_x, best_cost = pick.variables, pick.objective
        converged = sum(bool(item["converged"]) for item in refinements)
        m = stage.joints
        say(
            f"{label}: PSO {crit} {pso_cost:.6g} in {pso_seconds:.1f} s; IPOPT {crit} "
            f"{best_cost:.6g} in {ipopt_seconds:.1f} s ({converged} of {len(refinements)} "
            "runs converged)"
        )
        result = StageResult(
            point=stage.point,
            regularisation=pick.weight,
            cases=len(loads),
            variables={
                "link_lengths": best_x[:m].tolist(),
                "stiffness": best_x[m : 2 * m].tolist(),  # the data fit's scales follow
            },
            pso_objective=pso_cost,
            objective=best_cost,
            ipopt=refinements,
            seconds={"pso": pso_seconds, "ipopt": ipopt_seconds},
            scales=problem.scales(best_x),
        )
        return result, best_x, problem

    def _fit(self, chain: PrbmChain, cases: list[DataCase]) -> DataFit:
        """The data fit of a stage's cases: its reference at the chain's points and the scales
        the cases can identify (a coil's moment where a measured case carries its current;
        E where measured and rod cases meet)."""
        assert self.data is not None
        spec = self.data.spec
        measured = np.array([case.measured for case in cases])
        moments: list[tuple[str, float]] = []
        if spec.moment_scale_bounds:
            for name in self.data.coils:
                if any(case.measured and any(case.currents.get(name, ())) for case in cases):
                    moments.append((name, self.config.coil(name).position))
        modulus = bool(spec.modulus_scale_bounds and measured.any() and not measured.all())
        return DataFit(
            DataReference.of(cases, [point.s for point in chain.points]),
            spec.loss,
            spec.huber_threshold,
            measured,
            tuple(moments),
            modulus,
        )


def _scale_bounds(data: DataSet, name: str) -> tuple[float, ...]:
    """The bounds of a scale variable [unitless]."""
    if name == "modulus":
        return data.spec.modulus_scale_bounds
    return data.spec.moment_scale_bounds


# The layout search runs in full this many of the screened layouts of least selection
# objective (beside the apportioned layout and the descent's end) [count].
SELECTION_CANDIDATES = 2
# With at most this many layouts in all (n = 4 on the default catheter: 3), every one is run in
# full, as the search would run that many in full anyway [count].
FULL_RUNS = 2 + SELECTION_CANDIDATES


def selection_objective(run: _Run) -> float:
    """What layouts are compared on: the final stage's (2a) of the run's parameters in the l1
    norm, the paper's sum (with its failure and constraint penalties) [unitless], whatever norm
    the fit minimised; for a measured data fit, its objective J.

    Why l1 here even where the fit is l2 (``identify.norm``, beyond 4 joints): within a layout
    l2 gives the few largest errors (Table II's compressive tip loads beyond the Euler load, its
    largest coil loads) the weight that keeps them fitted, but between layouts it lets those few
    decide, where l1 weighs every case's error in proportion. Measured on the default catheter
    (``docs/identification.md``, "Joint layout"): at n = 5 to 10 the layout of least l1 among the
    descent's end and its neighbours, each fitted in full in l2, is the free-fit bound's layout
    at every n; the least l2 is not at n = 10 (5, 3, 2 for 6, 3, 1: coil 1 1.5x the bound on
    Table IV against 1.14x) and is a 0.8 % tie the other way at n = 8 (4, 3, 1 for 5, 2, 1:
    coil 1 1.76x against 1.05x)."""
    if run.problem.fit is not None:
        return run.objective
    evaluation = run.problem.evaluate(run.variables[None])
    stage = run.problem.stage
    value = objective_2a(
        evaluation.position_error, evaluation.angle_error, stage.alpha, stage.beta, "l1"
    )[0]
    penalty = FAILURE_PENALTY * evaluation.failed[0] + VIOLATION_PENALTY * evaluation.violation[0]
    return float(value + penalty)


def _search(runner: _Runner, say: Progress) -> tuple[_Run, LayoutChoice]:
    """The layout search: with at most :data:`FULL_RUNS` layouts in all, a full run of each;
    else a descent over layouts on screening runs (the training objective) from the
    apportioned layout, then full runs of the apportioned layout, of the descent's end and of
    the :data:`SELECTION_CANDIDATES` screened layouts of least :func:`selection_objective`.
    Of the full runs no worse than the apportioned layout's on the training objective (within
    :data:`TIE_TOLERANCE`), the one of least :func:`selection_objective` is kept; values within
    :data:`TIE_TOLERANCE` of the least are ties, and of those the layout with more joints
    proximal wins."""
    config, n = runner.config, runner.n
    clock = time.perf_counter()
    start = layout_of(config, topology_for(config, n))
    closed = tuple(bool(not o) for o in open_intervals(config))
    failures: dict[tuple[int, ...], str] = {}
    ipopt = config.identify.ipopt
    screening = dataclasses.replace(
        ipopt,
        candidates=min(ipopt.candidates, SCREEN_CANDIDATES),
        max_iterations=min(ipopt.max_iterations, SCREEN_ITERATIONS),
    )
    pso = config.identify.pso
    screening_pso = dataclasses.replace(pso, iterations=min(pso.iterations, SCREEN_PSO_ITERATIONS))

    screened: dict[tuple[int, ...], float] = {}  # selection objective of each screening run

    def score(layout: tuple[int, ...]) -> float:
        try:
            run = runner.run(topology_of(config, layout), screening, False, screening_pso)
        except ConvergenceError as error:
            failures[layout] = str(error)
            return float("inf")
        screened[layout] = selection_objective(run)
        return run.objective

    def report(trial: Trial) -> None:
        joined = ", ".join(str(c) for c in trial.layout)
        value = f"{trial.objective:.6g}" if np.isfinite(trial.objective) else "no stable fit"
        crit = "(2a)" if runner.data is None else "J"
        say(f"layout search step {trial.step}: joints per interval {joined}, {crit} {value}")

    minimum = minimum_counts(config, n)
    layouts = every_layout(n, minimum, closed)
    trials: list[Trial] = []
    if len(layouts) <= FULL_RUNS:
        # every layout would be run in full anyway: no screening
        candidates = [start, *(layout for layout in layouts if layout != start)]
    else:
        best, trials = search_layout(start, minimum, score, closed, report)
        ranked = sorted(screened, key=lambda layout: (screened[layout], layout))
        candidates = list(dict.fromkeys((start, best, *ranked[:SELECTION_CANDIDATES])))
    full: dict[tuple[int, ...], float] = {}
    selection: dict[tuple[int, ...], float] = {}
    parameters: dict[tuple[int, ...], PrbmParameters] = {}
    runs: list[_Run] = []
    for layout in candidates:
        joined = ", ".join(str(c) for c in layout)
        say(f"layout {joined}: full run ({ipopt.candidates} IPOPT candidates)")
        try:
            run = runner.run(topology_of(config, layout), ipopt, True)
        except ConvergenceError as error:
            failures[layout] = str(error)
            full[layout] = float("inf")
            continue
        full[layout] = run.objective
        selection[layout] = selection_objective(run)
        parameters[layout] = run.parameters
        runs.append(run)
    if not runs:
        raise ConvergenceError(
            "identification: no layout with stable equilibria under every training load",
            {"layouts": {str(k): v for k, v in failures.items()}},
        )
    # never worse than the apportioned layout on the training objective (within the tie
    # tolerance: a difference in the last digits is no evidence)
    limit = full[start] + TIE_TOLERANCE * abs(full[start])
    allowed = [run for run in runs if run.objective <= limit] or runs
    least = min(selection[layout_of(config, run.topology)] for run in allowed)
    ties = [
        run
        for run in allowed
        if selection[layout_of(config, run.topology)] <= least + TIE_TOLERANCE * abs(least)
    ]

    # of tied selection values, the layout with more joints proximal (lexicographically
    # largest): a deterministic rule, not the last bits of the values
    chosen = max(ties, key=lambda run: layout_of(config, run.topology))
    layout = layout_of(config, chosen.topology)
    seconds = time.perf_counter() - clock
    return chosen, LayoutChoice(
        "search", layout, trials, full, seconds, screened, selection, parameters
    )


@guarded
def identify(
    config: CatheterConfig,
    seed: int | None = None,
    joints: int | None = None,
    progress: Progress | None = None,
    rod: RodModel | None = None,
    data: DataSet | None = None,
    with_model: bool = False,
    reference_perturbation: float = 0.0,
) -> Identification:
    """Identify a PRBM of ``config``'s catheter with Algorithm 1.

    Parameters
    ----------
    config : CatheterConfig
        Catheter and ``identify`` settings.
    seed : int, optional
        Random seed (default ``identify.seed``): the same seed gives the same layout and
        parameters.
    joints : int, optional
        Number of joints (default ``identify.joints``).
    progress : callable, optional
        Receives one line per stage and step (and per layout of a layout search).
    rod : RodModel, optional
        Reference model (default ``RodModel(config)``).
    data : DataSet, optional
        Measured experiments to fit instead of the rod reference (``identify --data``;
        :mod:`~catheter_prbm.identify.data`), weighed by ``identify.data``.
    with_model : bool
        With ``data``: fit the rod reference under the training loads too, its poses counted as
        measurements of sigma ``identify.data.model_position_sigma`` and ``model_angle_sigma``.
    reference_perturbation : float
        Multiply every rod reference pose component by ``1 + reference_perturbation u``, u
        seeded uniform in [-1, 1) (:func:`~.objective.perturbed`) [unitless]: with 1e-13, what
        another machine's last bits do, a check that the result does not depend on them.
        Default 0 (none).

    Raises
    ------
    ConfigError
        Inconsistent plan or settings (or scales the data cannot identify).
    ConvergenceError
        No stage candidate with stable equilibria under every training load.
    """
    started = time.perf_counter()
    check_plan(config)  # [identify] problems now, not after the rod reference or PSO
    spec = config.identify
    seed = spec.seed if seed is None else seed
    n = spec.joints if joints is None else joints
    if isinstance(n, bool) or not isinstance(n, int) or n < 1:
        raise ConfigError(f"joints = {n!r}: expected an integer >= 1")
    say = progress or (lambda message: None)
    if data is not None:
        check_scales(data, with_model)
    elif with_model:
        raise ConfigError("with_model: only with data (the rod reference is fitted anyway)")
    if not (isinstance(reference_perturbation, float | int) and 0.0 <= reference_perturbation < 1):
        raise ConfigError(
            f"reference_perturbation = {reference_perturbation!r}: expected a number in [0, 1)"
        )
    runner = _Runner(
        config,
        n,
        seed,
        rod or RodModel(config),
        say,
        data,
        with_model,
        float(reference_perturbation),
    )
    mode = layout_mode(spec, n)
    if mode == "search":
        run, choice = _search(runner, say)
    else:
        run = runner.run(topology_for(config, n), spec.ipopt, verbose=True)
        layout = layout_of(config, run.topology)
        choice = LayoutChoice(
            mode, layout, full={layout: run.objective}, parameters={layout: run.parameters}
        )
    topology = run.topology
    parameters = run.parameters
    say("flat-valley probe of each stage (IPOPT with the anchor moved)")
    stage_results = [
        dataclasses.replace(
            result, valley=probe_valley(problem, x, spec.ipopt, result.regularisation)
        )
        for result, problem, x in zip(run.stages, run.problems, run.solutions, strict=True)
    ]
    final_chain = PrbmChain.from_config(config, parameters, topology=topology, joint=Planar())
    stages = stages_for(config, n, topology)
    settings = {
        "joints": n,
        "seed": seed,
        "layout": spec.layout,
        "positions": spec.positions,
        "angle_weight": spec.angle_weight,
        "norm": spec.norm,
        "link_length_bounds": list(spec.link_length_bounds),
        "stiffness_bounds": list(spec.stiffness_bounds),
        "bound_width": spec.bound_width,
        "lateral_seed_force": spec.lateral_seed_force,
        "combined": dataclasses.asdict(spec.combined),
        "pso": {
            "particles": spec.pso.particles,
            "iterations": spec.pso.iterations,
            "c1": spec.pso.cognitive,
            "c2": spec.pso.social,
            "w": spec.pso.inertia,
        },
        "ipopt": {
            "candidates": spec.ipopt.candidates,
            "max_iterations": spec.ipopt.max_iterations,
            "tolerance": spec.ipopt.tolerance,
            "smoothing": spec.ipopt.smoothing,
        },
        # the plan as run: the norm and weights the "auto" settings resolved to
        "objective_norm": stages[-1].norm,
        "subproblems": [
            {"point": s.point, "alpha": s.alpha.tolist(), "beta": s.beta.tolist()} for s in stages
        ],
    }
    scales: dict[str, float] = {}
    for stage_result in run.stages:
        scales.update(stage_result.scales)
    if data is not None:
        settings["data"] = {
            "source": data.source,
            "experiments": data.measured_count,
            "with_model": with_model,
            **dataclasses.asdict(data.spec),
        }
        settings["subproblems"] = [{"point": s.point} for s in run.stages]
        # the (2a) plan's weights and norm do not enter a data fit
        for key in ("positions", "angle_weight", "norm", "objective_norm"):
            settings.pop(key, None)
    return Identification(
        parameters=parameters,
        topology=topology,
        chain=final_chain,
        stages=stage_results,
        seed=seed,
        settings=settings,
        seconds=time.perf_counter() - started,
        layout=choice,
        scales=scales,
        data=data,
    )


# A refined candidate is kept only if the equilibria solved afresh along the loading path at its
# parameters are the NLP's own to this [rad] (else the NLP followed another branch), and if it
# meets the bounds and the topology to this [unitless, fraction of L] (the chain's check).
BRANCH_TOLERANCE = 1e-6
FEASIBILITY = TOPOLOGY_TOLERANCE
# Two refined results whose choice values lie within this of each other [relative] are the
# same minimum reached twice, or a tie: the lexicographically smallest variables win, so the
# choice does not rest on the last bits of either value.
TIE_TOLERANCE = 1e-9


# A parameter whose two values under the flat-valley probe differ by more than this [relative]
# is reported as undetermined by the objective (the agreement the identification promises
# under last-bit changes of its inputs).
DETERMINED = 1e-5


def probe_valley(
    problem: StageProblem, x: np.ndarray, spec: IpoptSpec, weight: float | None
) -> dict[str, object]:
    """Which of a stage's lengths and stiffnesses its objective leaves undetermined.

    The stage's result ``x`` minimises (2a) plus the anchor term of weight ``weight``, which
    pulls towards the evenly spaced chain of stiffness n. IPOPT is run again from ``x`` with
    the same weight and the anchor at the middle of the stage's box: in a flat valley of (2a)
    the minimum then slides along the valley, elsewhere it stays put. Every parameter that
    moves by more than :data:`DETERMINED` relative is listed with the range of its two values
    (a lower bound on the valley's extent), with the exact objective at both ends.

    Parameters
    ----------
    problem : StageProblem
    x : ndarray, shape (dimension,)
        The stage's result.
    spec : IpoptSpec
    weight : float or None
        The anchor weight of the IPOPT run that gave ``x`` (None: ``x`` is PSO's).

    Returns
    -------
    ``{"parameters": {name: [low, high]}, "objective": [f(x), f(probe)], "weight": w}``
    (names ``r_i``, ``k_i`` for joint i, 1-based; ``parameters`` empty when nothing moved), or
    ``{"reason": ...}`` when there is nothing to probe or the probe failed.
    """
    if weight is None:
        return {"reason": "the stage's result is PSO's (no usable IPOPT result)"}
    m = problem.m
    probe = 0.5 * (problem.lower + problem.upper)[: 2 * m]
    evaluation = problem.evaluate(x[None])
    if evaluation.failed[0]:
        return {"reason": "no stable equilibrium at the stage's result"}
    y, info = problem.refine(x, evaluation, spec, anchor=probe, weights=(weight,))
    check_interrupt()
    after = problem.evaluate(y[None])
    usable = _usable(after, np.asarray(info["angles"]))
    if not info["converged"] or usable != "usable":
        why = "did not converge" if not info["converged"] else usable
        return {"reason": f"the probe's IPOPT run {why}"}
    names = [f"r_{i + 1}" for i in range(m)] + [f"k_{i + 1}" for i in range(m)]
    moved = {
        name: [float(min(a, b)), float(max(a, b))]
        for name, a, b in zip(names, x[: 2 * m], y[: 2 * m], strict=True)
        if abs(b - a) > DETERMINED * abs(a)
    }
    objective = [float(evaluation.objective[0]), float(after.objective[0])] if moved else []
    return {"parameters": moved, "objective": objective, "weight": weight}


def pso_seed(seed: int, stage: int) -> int:
    """The PSO seed of stage ``stage`` (1, 2, ...) of a run of ``seed``: ``seed + stage``
    modulo 2^32, NumPy's range of seeds."""
    return (seed + stage) % 2**32


@dataclass(frozen=True)
class _Refined:
    """A stage result candidate: variables, exact objective, the anchor weight IPOPT used
    (None for PSO's best) and whether IPOPT met its convergence test."""

    variables: np.ndarray
    objective: float
    weight: float | None
    converged: bool


def _usable(after: Evaluation, nlp_angles: np.ndarray) -> str:
    """Whether a refined result can be the stage's: ``"usable"``, or why not."""
    if after.failed[0] or not np.all(np.isfinite(nlp_angles)):
        return "unstable"
    if after.violation[0] > FEASIBILITY:
        return "infeasible"
    # the NLP's equilibria must be those of the loading path at its result
    if float(np.max(np.abs(after.angles[0] - nlp_angles))) > BRANCH_TOLERANCE:
        return "other branch"
    return "usable"


def _choose(
    problem: StageProblem, refined: list[_Refined], outcome: PsoOutcome, scale: float
) -> _Refined | None:
    """The stage's result, of the usable IPOPT results and PSO's best feasible position: the
    least :meth:`~.stage.StageProblem.choice_value` (what IPOPT minimised, on the stage's one
    scale; PSO's best with the first anchor weight), converged IPOPT results first; values
    within :data:`TIE_TOLERANCE` are ties, to the lexicographically smallest variables (so the
    choice does not rest on the last bits of either value). None without any candidate."""
    candidates = [item for item in refined if item.converged]
    if not candidates:
        candidates = list(refined)
        personal = outcome.personal_best
        evaluation = problem.evaluate(personal)
        usable = (evaluation.failed == 0) & (evaluation.violation <= FEASIBILITY)
        if usable.any():
            index = int(np.flatnonzero(usable)[np.argmin(evaluation.objective[usable])])
            exact = float(evaluation.objective[index])
            candidates.append(_Refined(personal[index], exact, None, False))
    if not candidates:
        return None

    def value(item: _Refined) -> float:
        weight = REGULARISATION if item.weight is None else item.weight
        return problem.choice_value(item.variables, item.objective, weight, scale)

    values = [value(item) for item in candidates]
    least = min(values)
    ties = [
        item
        for item, v in zip(candidates, values, strict=True)
        if v <= least + TIE_TOLERANCE * abs(least)
    ]
    return min(ties, key=lambda item: tuple(np.round(item.variables, 9)))


def _distinct(positions: np.ndarray, count: int, tolerance: float = 1e-6) -> list[np.ndarray]:
    """Up to ``count`` of the (sorted) positions, skipping near-duplicates."""
    chosen: list[np.ndarray] = []
    for position in positions:
        if len(chosen) >= count:
            break
        if all(np.abs(position - other).max() > tolerance for other in chosen):
            chosen.append(position)
    return chosen
