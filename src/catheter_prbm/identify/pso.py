"""Global stage: pyswarms' GlobalBestPSO on the unit cube of a stage's variables.

pyswarms 1.3.0 configures logging through ``logging.config.dictConfig`` whenever it is imported
and whenever an optimiser is built: by default a console handler and a ``report.log`` file in the
working directory, on the root logger. Here ``LOG_CFG`` points, for just those moments, at an
incremental configuration that only quietens pyswarms' own loggers. pyswarms draws its random
numbers from NumPy's global state; the run seeds it and restores the caller's state afterwards.
"""

from __future__ import annotations

import contextlib
import os
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from importlib import resources
from typing import Any

import numpy as np

from .._signals import check_interrupt
from ..config import PsoSpec


@contextlib.contextmanager
def _pyswarms_logging() -> Iterator[None]:
    with resources.as_file(
        resources.files("catheter_prbm").joinpath("data/pyswarms_logging.yaml")
    ) as path:
        previous = os.environ.get("LOG_CFG")
        os.environ["LOG_CFG"] = str(path)
        try:
            yield
        finally:
            if previous is None:
                del os.environ["LOG_CFG"]
            else:
                os.environ["LOG_CFG"] = previous


def _global_best_pso() -> Any:
    with _pyswarms_logging():
        from pyswarms.single.global_best import GlobalBestPSO
    return GlobalBestPSO


@dataclass(frozen=True)
class PsoOutcome:
    """Result of one PSO run (positions in the stage's variables, not the unit cube).

    Attributes
    ----------
    best_cost : float
    best_position : ndarray, shape (d,)
    personal_best : ndarray, shape (P, d)
    personal_cost : ndarray, shape (P,)
    history : list of float
        Global best cost after each iteration.
    evaluations : int
        Cost evaluations (particles x iterations).
    """

    best_cost: float
    best_position: np.ndarray
    personal_best: np.ndarray
    personal_cost: np.ndarray
    history: list[float]
    evaluations: int


def run_pso(
    cost: Callable[[np.ndarray], np.ndarray],
    lower: np.ndarray,
    upper: np.ndarray,
    spec: PsoSpec,
    seed: int,
    start: np.ndarray | None = None,
    on_iteration: Callable[[int, float], None] | None = None,
) -> PsoOutcome:
    """Minimise ``cost`` over the box [lower, upper] with a global-best swarm.

    The swarm lives on the unit cube (so c1, c2, w and the velocity clamp mean the same for
    lengths and stiffnesses); positions leaving it are put back on the nearest face
    (``bh_strategy="nearest"``; pyswarms' default, periodic, would teleport a particle from one
    bound to the other).

    Parameters
    ----------
    cost : callable
        ``cost(X)`` with X of shape (P, d) in the stage's variables -> costs (P,).
    lower, upper : ndarray, shape (d,)
    spec : PsoSpec
    seed : int
        Seeds the initial swarm and every random draw of the run.
    start : ndarray, shape (d,), optional
        A known good point (the previous stage's solution), given to one particle.
    on_iteration : callable, optional
        ``on_iteration(i, best_cost)`` after each iteration (progress).
    """
    lower = np.asarray(lower, dtype=float)
    upper = np.asarray(upper, dtype=float)
    span = upper - lower
    dimension = len(lower)
    rng = np.random.default_rng(seed)
    initial = rng.uniform(0.0, 1.0, (spec.particles, dimension))
    if start is not None:
        initial[0] = np.clip((np.asarray(start) - lower) / span, 0.0, 1.0)
    history: list[float] = []
    best = [np.inf]

    def unit_cost(unit: np.ndarray) -> np.ndarray:
        check_interrupt()
        values = np.asarray(cost(lower + unit * span), dtype=float)
        best[0] = min(best[0], float(values.min()))
        history.append(best[0])
        if on_iteration is not None:
            on_iteration(len(history), best[0])
        return values

    optimizer_class = _global_best_pso()
    # pyswarms draws from NumPy's legacy global generator; seed it for this run only.
    state = np.random.get_state()  # noqa: NPY002
    np.random.seed(seed)  # noqa: NPY002
    try:
        with _pyswarms_logging():
            optimizer = optimizer_class(
                n_particles=spec.particles,
                dimensions=dimension,
                options={"c1": spec.cognitive, "c2": spec.social, "w": spec.inertia},
                bounds=(np.zeros(dimension), np.ones(dimension)),
                bh_strategy="nearest",
                velocity_clamp=(-0.25, 0.25),
                init_pos=initial,
            )
        optimizer.optimize(unit_cost, iters=spec.iterations, verbose=False)
    finally:
        np.random.set_state(state)  # noqa: NPY002
    swarm = optimizer.swarm
    order = np.argsort(swarm.pbest_cost)
    personal = lower + swarm.pbest_pos[order] * span
    return PsoOutcome(
        best_cost=float(swarm.pbest_cost[order[0]]),
        best_position=personal[0].copy(),
        personal_best=personal,
        personal_cost=np.asarray(swarm.pbest_cost)[order].copy(),
        history=history,
        evaluations=spec.particles * len(history),
    )
