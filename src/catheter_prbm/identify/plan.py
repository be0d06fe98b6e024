"""The identification plan: topology, training and validation loads, and the subproblems of
Algorithm 1, resolved from the configuration."""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass

import numpy as np

from ..config import CatheterConfig, IdentifySpec, LoadRangeSpec
from ..errors import ConfigError
from ..loads import LoadCase, LoadRange, PointLoad, table_ii, table_iv
from ..prbm import PrbmParameters


@dataclass(frozen=True)
class Stage:
    """One resolved subproblem.

    Attributes
    ----------
    point : str
        Stage reference point.
    points : tuple of str
        Reference points compared (up to ``point``, in arc-length order).
    alpha, beta : ndarray, shape (len(points),)
        Weights of (2a) [unitless].
    joints : int
        Joints identified so far (all joints before ``point``; their links before them too).
    new_joints : int
        How many of them are new in this stage.
    final : bool
        Every joint is identified here: the last link length follows from (2d).
    ranges : tuple of LoadRange
        Training load ranges at points up to ``point``.
    combined : tuple of load cases
        Combined training cases (``identify.combined``) whose loads all act at points up to
        ``point``.
    norm : {"l1", "l2"}
        How (2a) sums the weighted errors (:func:`objective_norm`).
    """

    point: str
    points: tuple[str, ...]
    alpha: np.ndarray
    beta: np.ndarray
    joints: int
    new_joints: int
    final: bool
    ranges: tuple[LoadRange, ...]
    combined: tuple[LoadCase, ...] = ()
    norm: str = "l1"

    def cases(self, config: CatheterConfig) -> list[LoadCase]:
        """The stage's load cases: each component of its ranges on its own, then the combined
        cases."""
        return [case for item in self.ranges for case in item.loads(config)] + list(self.combined)


def topology_for(config: CatheterConfig, joints: int) -> dict[str, int]:
    """Joints before each reference point: ``identify.topology``, else the joints apportioned to
    the intervals between reference points in proportion to their lengths (largest remainders,
    ties to the proximal interval), each interval getting at least one while joints last.

    For the default catheter and n = 4 the intervals (22.5, 15, 22.5 mm) get 2, 1, 1 joints:
    the paper's layout (coil1 after 2 joints, coil2 after 3).
    """
    points = config.named_points
    given = dict(config.identify.topology)
    if given:
        missing = sorted(set(points) - set(given))
        if missing:
            raise ConfigError(f"identify.topology: missing {missing!r}; give every point")
        if given["tip"] != joints:
            raise ConfigError(
                f"identify.topology.tip = {given['tip']}: expected {joints} (every joint "
                "precedes the tip)"
            )
        return given
    ordered = sorted(points.items(), key=lambda item: item[1])
    starts = [0.0] + [s for _, s in ordered[:-1]]
    lengths = np.array([s - start for (_, s), start in zip(ordered, starts, strict=True)])
    share = joints * lengths / lengths.sum()
    counts = np.floor(share).astype(int)
    # An interval of zero length (a coil at the tip) holds no joint; the others at least one
    # while joints last.
    open_interval = lengths > 0
    if joints >= np.count_nonzero(open_interval):
        counts = np.where(open_interval, np.maximum(counts, 1), 0)
    while counts.sum() > joints:  # minimum of one overshot: take from the largest
        counts[int(np.argmax(counts - share))] -= 1
    remainder = np.where(open_interval, share - counts, -np.inf)
    for index in np.argsort(-remainder, kind="stable")[: joints - counts.sum()]:
        counts[index] += 1
    cumulative = np.cumsum(counts)
    return {name: int(c) for (name, _), c in zip(ordered, cumulative, strict=True)}


def initial_parameters(
    config: CatheterConfig, topology: dict[str, int], joints: int
) -> PrbmParameters:
    """Parameters consistent with ``topology``: the joints of each interval between reference
    points spread evenly inside it; stiffness ``n`` (Hencky's value)."""
    points = sorted(config.named_points.items(), key=lambda item: item[1])
    positions: list[float] = []
    start, before = 0.0, 0
    for name, s in points:
        count = topology[name] - before
        for i in range(count):
            positions.append(start + (s - start) * (i + 0.5) / count)
        start, before = s, topology[name]
    lengths = np.diff([0.0, *positions, config.length]) / config.length
    return PrbmParameters(tuple(lengths / lengths.sum()), (float(joints),) * joints)


def _range(config: CatheterConfig, spec: LoadRangeSpec) -> LoadRange:
    extra: tuple[PointLoad, ...] = ()
    seed = config.identify.lateral_seed_force
    compressive = spec.at == "tip" and spec.axis == "z" and min(spec.start, spec.stop) < 0
    if compressive and spec.quantity == "force" and seed > 0:
        extra = (PointLoad.at(config, "tip", force=(seed, 0.0, 0.0)),)
    return LoadRange(
        spec.at, spec.quantity, spec.axis, spec.start, spec.stop, spec.increment, extra=extra
    )


def _has_paper_coils(config: CatheterConfig) -> bool:
    return {coil.name for coil in config.coils} == {"coil1", "coil2"}


def training_ranges(config: CatheterConfig) -> tuple[LoadRange, ...]:
    """Training loads: ``identify.training``, else Table II (axial tip loads compressive, with
    the lateral seed force)."""
    if config.identify.training:
        return tuple(_range(config, spec) for spec in config.identify.training)
    if not _has_paper_coils(config):
        raise ConfigError(
            "identify.training: required for a catheter whose coils are not coil1 and coil2 "
            "(the default is Table II of the paper)"
        )
    return table_ii(config, config.identify.lateral_seed_force).ranges


def validation_ranges(config: CatheterConfig) -> tuple[LoadRange, ...]:
    """Validation loads: ``identify.validation``, else Table IV; each range in both directions
    (values and their negatives); compressive axial tip loads get the lateral seed force."""
    if config.identify.validation:
        specs = list(config.identify.validation)
    elif _has_paper_coils(config):
        specs = [
            LoadRangeSpec(str(r.at), r.quantity, r.axis, r.start, r.stop, r.increment)
            for r in table_iv(config).ranges
        ]
    else:
        raise ConfigError(
            "identify.validation: required for a catheter whose coils are not coil1 and coil2 "
            "(the default is Table IV of the paper)"
        )
    ranges = []
    for spec in specs:
        ranges.append(_range(config, spec))
        mirrored = LoadRangeSpec(
            spec.at, spec.quantity, spec.axis, -spec.start, -spec.stop, spec.increment
        )
        ranges.append(_range(config, mirrored))
    return tuple(ranges)


def turned(case: LoadCase, azimuth: float) -> list[PointLoad]:
    """A load case turned by ``azimuth`` [deg] about the base axis: world-fixed forces and
    moments rotated by R_z(azimuth)."""
    c, s = math.cos(math.radians(azimuth)), math.sin(math.radians(azimuth))
    rotation = np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])
    result = []
    for load in case:
        if load.frame != "world":
            raise ValueError("turned: world-fixed loads only")
        fx, fy, fz = (float(v) for v in rotation @ np.asarray(load.force))
        mx, my, mz = (float(v) for v in rotation @ np.asarray(load.moment))
        force, moment = (fx, fy, fz), (mx, my, mz)
        result.append(dataclasses.replace(load, force=force, moment=moment))
    return result


def combined_cases(config: CatheterConfig) -> list[LoadCase]:
    """The combined training cases of ``identify.combined``: each sums ``components`` load
    cases drawn from different training ranges (a uniformly drawn range, then a uniformly
    drawn value of its grid), every component but the first turned by a uniform random
    azimuth when ``planes`` is on. Seeded by ``identify.combined.seed``."""
    spec = config.identify.combined
    if not spec.cases:
        return []
    ranges = training_ranges(config)
    if spec.components > len(ranges):
        raise ConfigError(
            f"identify.combined.components = {spec.components}: expected at most "
            f"{len(ranges)}, the number of training ranges"
        )
    grids = [item.loads(config) for item in ranges]
    rng = np.random.default_rng(spec.seed)
    cases: list[LoadCase] = []
    for _ in range(spec.cases):
        chosen = rng.choice(len(ranges), size=spec.components, replace=False)
        loads: list[PointLoad] = []
        for order, index in enumerate(chosen):
            case = grids[index][int(rng.integers(len(grids[index])))]
            azimuth = float(rng.uniform(0.0, 360.0)) if spec.planes and order else 0.0
            loads += turned(case, azimuth) if azimuth else list(case)
        cases.append(tuple(loads))
    return cases


# The paper's number of joints: ``auto`` settings keep its plan up to it and go beyond it above.
PAPER_JOINTS = 4


def layout_mode(spec: IdentifySpec, joints: int) -> str:
    """The layout rule in force: ``given`` (``identify.topology``), ``apportioned`` or
    ``search`` (``identify.layout``; ``auto`` searches at every n)."""
    if spec.topology:
        return "given"
    if spec.layout == "auto":
        return "search"
    return spec.layout


def position_weights(spec: IdentifySpec, joints: int) -> str:
    """Whose positions the default plan weighs: ``stage`` (the paper's plan) or ``all``
    (``identify.positions``; ``auto`` is ``all`` for more than 4 joints)."""
    if spec.positions == "auto":
        return "all" if joints > PAPER_JOINTS else "stage"
    return spec.positions


# beta of the default plan beyond the paper's joints (identify.angle_weight = "auto"): with
# beta = 1 the angle terms (1 mrad costs as much as 0.019 mm of position) weigh as much as the
# position terms once the chain reaches a few hundredths of a mm; at 0.1, 0.019 mm of position
# weighs as 10 mrad (l1) or 3.2 mrad (l2, where beta multiplies the squared angle). Measured
# at n = 6 to 10 (docs/identification.md, "Angle weight").
ANGLE_WEIGHT_BEYOND = 0.1


def angle_weight(spec: IdentifySpec, joints: int) -> float:
    """beta of the default plan [unitless]: ``identify.angle_weight``; ``auto`` is 1 (the
    paper's) for up to 4 joints and :data:`ANGLE_WEIGHT_BEYOND` for more."""
    if spec.angle_weight == "auto":
        return ANGLE_WEIGHT_BEYOND if joints > PAPER_JOINTS else 1.0
    return float(spec.angle_weight)


def objective_norm(spec: IdentifySpec, joints: int) -> str:
    """How every stage's (2a) sums its weighted errors: ``identify.norm``; ``auto`` is ``l1``
    (the paper's sum) for up to 4 joints and ``l2`` (root of the sum of squares) for more."""
    if spec.norm == "auto":
        return "l2" if joints > PAPER_JOINTS else "l1"
    return spec.norm


def stages_for(config: CatheterConfig, joints: int, topology: dict[str, int]) -> list[Stage]:
    """The subproblems of Algorithm 1: ``identify.subproblem``, or one per coil and then the
    tip, weighing every angle up to the stage point by :func:`angle_weight` and the positions
    of :func:`position_weights` (the paper's plan: the stage point's only, beta 1)."""
    points = sorted(config.named_points.items(), key=lambda item: item[1])
    order = [name for name, _ in points]
    specs = list(config.identify.subproblems)
    if not specs:
        from ..config import SubproblemSpec

        every = position_weights(config.identify, joints) == "all"
        beta = angle_weight(config.identify, joints)
        for index, name in enumerate(order):
            alpha = tuple(1.0 if i == index or every else 0.0 for i in range(index + 1))
            specs.append(SubproblemSpec(name, alpha, (beta,) * (index + 1)))
    if specs[-1].point != order[-1]:
        raise ConfigError(
            f"identify.subproblem: the last subproblem is at {specs[-1].point!r}: expected "
            f"{order[-1]!r}, so that every joint is identified"
        )
    ranges = training_ranges(config)
    combined = combined_cases(config)
    norm = objective_norm(config.identify, joints)
    stages = []
    done = 0
    for spec in specs:
        s = config.named_points[spec.point]
        # the points up to this one in arc-length order (a coil at the tip comes before it)
        compared = tuple(order[: order.index(spec.point) + 1])
        stage_ranges = tuple(r for r in ranges if config.arc_length(r.at) <= s)
        if not stage_ranges:
            raise ConfigError(
                f"identify.subproblem {spec.point!r}: no training loads at or before it"
            )
        if not any(spec.alpha) and not any(spec.beta):
            raise ConfigError(
                f"identify.subproblem {spec.point!r}: alpha = {list(spec.alpha)!r} and beta = "
                f"{list(spec.beta)!r}: expected a nonzero weight (with none, (2a) is zero for "
                "any parameters)"
            )
        count = topology[spec.point]
        if count < done:
            raise ConfigError(
                f"identify.subproblem {spec.point!r}: comes after a point with more joints "
                "before it; list subproblems in arc-length order"
            )
        stage_combined = tuple(case for case in combined if max(load.s for load in case) <= s)
        cases = [case for item in stage_ranges for case in item.loads(config)]
        if not any(_loaded(case) for case in [*cases, *stage_combined]):
            raise ConfigError(
                f"identify.training: every load at or before {spec.point!r} is zero: expected "
                "a nonzero load (without one the rod and every PRBM stay straight, and (2a) "
                "cannot tell parameters apart)"
            )
        stages.append(
            Stage(
                point=spec.point,
                points=compared,
                alpha=np.asarray(spec.alpha, dtype=float),
                beta=np.asarray(spec.beta, dtype=float),
                joints=count,
                new_joints=count - done,
                final=spec.point == order[-1],
                ranges=stage_ranges,
                combined=stage_combined,
                norm=norm,
            )
        )
        done = count
    return stages


def _loaded(case: LoadCase) -> bool:
    """Whether any force or moment of a load case is nonzero."""
    return any(any(load.force) or any(load.moment) for load in case)


def check_plan(config: CatheterConfig) -> None:
    """Check the ``[identify]`` settings that only the identification would otherwise meet:
    every training and validation range (point, quantity, axis, numbers), the number of load
    cases (at most :data:`~catheter_prbm.config.MAX_LOAD_CASES` per set), the topology and the
    subproblem plan, and link-length bounds that n + 1 links summing to 1 can meet.

    The default Table II / IV sets are checked only where they apply (coils named coil1 and
    coil2); a catheter without them needs explicit loads only when it is identified.
    """
    from ..config import MAX_LOAD_CASES

    spec = config.identify
    sets = {"identify.training": list(spec.training), "identify.validation": list(spec.validation)}
    for name, specs in sets.items():
        total = 0
        for item in specs:
            try:
                total += _range(config, item).count
            except ConfigError as error:
                raise ConfigError(
                    f"{name} ({item.at} {item.quantity} {item.axis}): {error}"
                ) from None
        if total > MAX_LOAD_CASES:
            raise ConfigError(
                f"{name}: {total} load cases: expected at most {MAX_LOAD_CASES} (larger increments)"
            )
    n = spec.joints
    low, high = spec.link_length_bounds
    if low * (n + 1) > 1.0 + 1e-12 or high * (n + 1) < 1.0 - 1e-12:
        raise ConfigError(
            f"identify.link_length_bounds = {[low, high]!r}: {n + 1} link lengths in these bounds "
            f"cannot sum to 1 (need r_min <= {1 / (n + 1):.6g} <= r_max)"
        )
    if (spec.training or _has_paper_coils(config)) and config.coils:
        topology = topology_for(config, n)
        stages_for(config, n, topology)
