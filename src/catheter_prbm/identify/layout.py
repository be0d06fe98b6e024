"""Joint layouts: how many PRBM joints lie in each interval between reference points, and the
local search over them.

A layout of n joints on a catheter whose reference points (coils, tip) sit at arc lengths
``s_1 < ... < s_q`` is the count of joints in each interval ``(s_{i-1}, s_i]`` (``s_0 = 0``);
the topology (joints before each point) is its cumulative sum. An interval of zero length (a
coil at the tip) holds no joint; when there are at least as many joints as open intervals,
every open interval holds one or more (a point with no joint of its own between it and the
previous one cannot be fitted on its own).

The search is a best-improvement descent over layouts: from the apportioned layout, every
layout that moves one joint from one interval to another is scored, and the best one that
improves on the current layout becomes the next; it stops when none improves. Each score is a
whole Algorithm 1 run on that layout (the caller's ``score``), so the layouts are compared on
the objective the identification minimises.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from ..config import CatheterConfig

Layout = tuple[int, ...]

# A neighbour must beat the current layout by this fraction of its score to be taken: the
# scores come from stochastic searches, and a difference in the last digits is no evidence
# that one layout is better [unitless].
IMPROVEMENT = 1e-6


@dataclass(frozen=True)
class Trial:
    """One scored layout.

    Attributes
    ----------
    layout : tuple of int
        Joints per interval, proximal first.
    objective : float
        Its score (final-stage (2a) [unitless]; inf when no stable fit was found).
    step : int
        Descent step at which it was scored (0: the start).
    """

    layout: Layout
    objective: float
    step: int


def ordered_points(config: CatheterConfig) -> list[tuple[str, float]]:
    """Named reference points in arc-length order, (name, s [m])."""
    return sorted(config.named_points.items(), key=lambda item: item[1])


def layout_index(config: CatheterConfig, point: str) -> int:
    """How many intervals lie up to ``point`` (its position in arc-length order, plus one)."""
    return [name for name, _ in ordered_points(config)].index(point) + 1


def open_intervals(config: CatheterConfig) -> np.ndarray:
    """Whether each interval between consecutive reference points has a length, shape (q,)."""
    s = np.array([0.0] + [value for _, value in ordered_points(config)])
    return np.diff(s) > 0


def minimum_counts(config: CatheterConfig, joints: int) -> Layout:
    """Fewest joints in each interval: 1 in each open interval when there are enough joints,
    else 0; 0 in intervals of zero length."""
    is_open = open_intervals(config)
    floor = 1 if joints >= int(is_open.sum()) else 0
    return tuple(int(floor if o else 0) for o in is_open)


def layout_of(config: CatheterConfig, topology: dict[str, int]) -> Layout:
    """Joints per interval of a topology (joints before each point)."""
    cumulative = [topology[name] for name, _ in ordered_points(config)]
    return tuple(int(c) for c in np.diff([0, *cumulative]))


def topology_of(config: CatheterConfig, layout: Layout) -> dict[str, int]:
    """Joints before each point of a layout."""
    cumulative = np.cumsum(layout)
    return {name: int(c) for (name, _), c in zip(ordered_points(config), cumulative, strict=True)}


def neighbours(
    layout: Layout, minimum: Layout, closed: tuple[bool, ...] | None = None
) -> list[Layout]:
    """Layouts that move one joint from interval i to interval j != i, keeping every count at
    or above ``minimum`` and no joint in a ``closed`` interval (zero length).

    Order: by source interval, then target interval (deterministic).
    """
    closed = closed or (False,) * len(layout)
    result = []
    for i, count in enumerate(layout):
        if count - 1 < minimum[i]:
            continue
        for j in range(len(layout)):
            if j == i or closed[j]:
                continue
            candidate = list(layout)
            candidate[i] -= 1
            candidate[j] += 1
            result.append(tuple(candidate))
    return result


def every_layout(
    joints: int, minimum: Layout, closed: tuple[bool, ...] | None = None
) -> list[Layout]:
    """Every layout of ``joints`` joints with at least ``minimum`` joints per interval and none
    in a ``closed`` interval, in lexicographic order (the first interval's count first)."""
    closed = closed or (False,) * len(minimum)
    result: list[Layout] = []

    def extend(prefix: tuple[int, ...], left: int) -> None:
        i = len(prefix)
        if i == len(minimum):
            if left == 0:
                result.append(prefix)
            return
        if closed[i]:
            extend((*prefix, 0), left)
            return
        rest = sum(minimum[i + 1 :])
        for count in range(minimum[i], left - rest + 1):
            extend((*prefix, count), left - count)

    extend((), joints)
    return result


def search_layout(
    start: Layout,
    minimum: Layout,
    score: Callable[[Layout], float],
    closed: tuple[bool, ...] | None = None,
    progress: Callable[[Trial], None] | None = None,
) -> tuple[Layout, list[Trial]]:
    """Best-improvement descent over layouts from ``start``.

    Parameters
    ----------
    start : tuple of int
        First layout (joints per interval).
    minimum : tuple of int
        Fewest joints per interval.
    score : callable
        Layout -> objective to minimise (called once per distinct layout).
    closed : tuple of bool, optional
        Intervals that never hold a joint (zero length); default none.
    progress : callable, optional
        Receives every trial as it is scored.

    Returns
    -------
    The best layout found and every trial, in the order scored.
    """
    trials: list[Trial] = []
    seen: dict[Layout, float] = {}

    def evaluate(layout: Layout, step: int) -> float:
        if layout not in seen:
            value = float(score(layout))
            seen[layout] = value
            trial = Trial(layout, value, step)
            trials.append(trial)
            if progress is not None:
                progress(trial)
        return seen[layout]

    current = tuple(start)
    best = evaluate(current, 0)
    step = 0
    while True:
        step += 1
        options = neighbours(current, minimum, closed)
        scored = [(evaluate(layout, step), layout) for layout in options]
        if not scored:
            return current, trials
        value, layout = min(scored, key=lambda item: item[0])
        if not value < best - IMPROVEMENT * abs(best):
            return current, trials
        current, best = layout, value
