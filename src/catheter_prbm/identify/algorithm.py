"""Algorithm 1: the sequential subproblems, each solved by PSO and refined with IPOPT."""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

from .._signals import check_interrupt, guarded
from ..config import CatheterConfig, IdentifySpec
from ..errors import ConfigError, ConvergenceError
from ..loads import LoadCase, gravity_loads, tube_weight
from ..prbm import PrbmChain, PrbmParameters
from ..rod import RodModel
from .objective import ReferenceData, rod_reference
from .plan import Stage, initial_parameters, stages_for, topology_for
from .pso import run_pso
from .stage import StageProblem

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
        Exact (2a) of the stage's result (after IPOPT, if it improved).
    ipopt : list of dict
        One entry per refined candidate: start and end objective, IPOPT status.
    seconds : dict
        Wall time of ``pso`` and ``ipopt`` [s].
    """

    point: str
    cases: int
    variables: dict[str, list[float]]
    pso_objective: float
    objective: float
    ipopt: list[dict[str, object]] = field(default_factory=list)
    seconds: dict[str, float] = field(default_factory=dict)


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
    """

    parameters: PrbmParameters
    topology: dict[str, int]
    chain: PrbmChain
    stages: list[StageResult]
    seed: int
    settings: dict[str, object]
    seconds: float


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


@guarded
def identify(
    config: CatheterConfig,
    seed: int | None = None,
    joints: int | None = None,
    progress: Progress | None = None,
    rod: RodModel | None = None,
) -> Identification:
    """Identify a PRBM of ``config``'s catheter with Algorithm 1.

    Parameters
    ----------
    config : CatheterConfig
        Catheter and ``identify`` settings.
    seed : int, optional
        Random seed (default ``identify.seed``): the same seed gives the same parameters.
    joints : int, optional
        Number of joints (default ``identify.joints``).
    progress : callable, optional
        Receives one line per stage and step.
    rod : RodModel, optional
        Reference model (default ``RodModel(config)``).

    Raises
    ------
    ConfigError
        Inconsistent plan or settings.
    ConvergenceError
        No stage candidate with stable equilibria under every training load.
    """
    started = time.perf_counter()
    spec = config.identify
    seed = spec.seed if seed is None else seed
    n = spec.joints if joints is None else joints
    if isinstance(n, bool) or not isinstance(n, int) or n < 1:
        raise ConfigError(f"joints = {n!r}: expected an integer >= 1")
    say = progress or (lambda message: None)
    topology = topology_for(config, n)
    stages = stages_for(config, n, topology)
    chain = PrbmChain.from_config(
        config, initial_parameters(config, topology, n), spatial=False, topology=topology
    )
    rod = rod or RodModel(config)
    arc_lengths = [point.s for point in chain.points]
    base = chain.parameters.to_vector()
    previous: np.ndarray | None = None
    previous_joints = 0
    results: list[StageResult] = []
    # The stages' load sets are cumulative: solve the rod once per distinct case.
    solved: dict[LoadCase, int] = {}
    clock = time.perf_counter()
    for stage in stages:
        for case in stage.cases(config):
            solved.setdefault(case, len(solved))
    everything = rod_reference(rod, list(solved), arc_lengths)
    say(
        f"rod reference for {len(solved)} training load cases ({time.perf_counter() - clock:.1f} s)"
    )
    for index, stage in enumerate(stages, start=1):
        label = f"[{index}/{len(stages)}] {stage.point}"
        cases = stage.cases(config)
        rows = [solved[case] for case in cases]
        reference = ReferenceData(everything.positions[rows], everything.tangents[rows])
        lower, upper = _bounds(spec, stage, previous, previous_joints)
        # the rod reference carries the weights when gravity is on; so must the PRBM
        weights = tuple(gravity_loads(config))
        problem = StageProblem(
            chain,
            stage,
            [(*case, *weights) for case in cases],
            reference,
            lower,
            upper,
            spec.link_length_bounds,
            tube_weight(config),
        )
        warm: dict[str, np.ndarray] = {}

        def cost(
            variables: np.ndarray,
            problem: StageProblem = problem,
            warm: dict[str, np.ndarray] = warm,
        ) -> np.ndarray:
            start = warm.get("angles")
            if start is not None and start.shape[0] != len(variables):
                start = None
            evaluation = problem.evaluate(variables, start)
            warm["angles"] = evaluation.angles
            return evaluation.objective

        clock = time.perf_counter()
        start = _extend(previous, previous_joints, stage, base, n)
        report_every = max(1, spec.pso.iterations // 4)

        def on_iteration(
            i: int, best: float, label: str = label, report_every: int = report_every
        ) -> None:
            if i % report_every == 0 or i == spec.pso.iterations:
                say(f"{label}: PSO iteration {i}/{spec.pso.iterations}, best (2a) {best:.6g}")

        outcome = run_pso(cost, lower, upper, spec.pso, seed + index, start, on_iteration)
        pso_seconds = time.perf_counter() - clock
        best_x = outcome.best_position
        best_eval = problem.evaluate(best_x[None])
        best_cost = float(best_eval.objective[0])
        best_failed = int(best_eval.failed[0])
        pso_cost = best_cost
        clock = time.perf_counter()
        refinements: list[dict[str, object]] = []
        candidates = _distinct(outcome.personal_best, spec.ipopt.candidates)
        for candidate in candidates:
            evaluation = problem.evaluate(candidate[None])
            if evaluation.failed[0] or evaluation.violation[0] > 0:
                continue
            x, info = problem.refine(candidate, evaluation.angles[0], spec.ipopt)
            check_interrupt()  # IPOPT swallows a Ctrl-C; raise it here
            after = problem.evaluate(x[None])
            exact = float(after.objective[0])
            refinements.append({"start": float(evaluation.objective[0]), "end": exact, **info})
            if exact < best_cost and after.failed[0] == 0 and after.violation[0] <= 1e-9:
                best_x, best_cost, best_failed = x, exact, 0
        ipopt_seconds = time.perf_counter() - clock
        if not np.isfinite(best_cost) or best_failed:
            raise ConvergenceError(
                f"identification stage {stage.point}: no parameters with stable equilibria "
                "under every training load",
                {"pso_best": outcome.best_cost},
            )
        m = stage.joints
        say(
            f"{label}: PSO (2a) {pso_cost:.6g} in {pso_seconds:.1f} s; IPOPT (2a) "
            f"{best_cost:.6g} in {ipopt_seconds:.1f} s"
        )
        results.append(
            StageResult(
                point=stage.point,
                cases=len(cases),
                variables={
                    "link_lengths": best_x[:m].tolist(),
                    "stiffness": best_x[m:].tolist(),
                },
                pso_objective=pso_cost,
                objective=best_cost,
                ipopt=refinements,
                seconds={"pso": pso_seconds, "ipopt": ipopt_seconds},
            )
        )
        previous, previous_joints = best_x, m
    assert previous is not None
    full = problem.full_parameters(previous[None])[0]
    r = full[: n + 1]
    parameters = PrbmParameters(tuple(r / r.sum()), tuple(full[n + 1 :]))
    final_chain = chain.with_parameters(parameters)
    settings = {
        "joints": n,
        "seed": seed,
        "link_length_bounds": list(spec.link_length_bounds),
        "stiffness_bounds": list(spec.stiffness_bounds),
        "bound_width": spec.bound_width,
        "lateral_seed_force": spec.lateral_seed_force,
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
        "subproblems": [
            {"point": s.point, "alpha": s.alpha.tolist(), "beta": s.beta.tolist()} for s in stages
        ],
    }
    return Identification(
        parameters=parameters,
        topology=topology,
        chain=final_chain,
        stages=results,
        seed=seed,
        settings=settings,
        seconds=time.perf_counter() - started,
    )


def _distinct(positions: np.ndarray, count: int, tolerance: float = 1e-6) -> list[np.ndarray]:
    """Up to ``count`` of the (sorted) positions, skipping near-duplicates."""
    chosen: list[np.ndarray] = []
    for position in positions:
        if len(chosen) >= count:
            break
        if all(np.abs(position - other).max() > tolerance for other in chosen):
            chosen.append(position)
    return chosen
