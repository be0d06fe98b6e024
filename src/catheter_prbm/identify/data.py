"""Identification from measured experiments (``identify --data``): the training cases, the
stages the data allow, and the sigma-weighted robust objective.

Each measurement m of a stage has a residual r_m = |x - x^| / sigma (a position) or
arccos(u . u^) / sigma (a tangent) [unitless], and the stage objective is

    J = sqrt(2 sum_m rho(r_m)),

rho(r) = r^2 / 2 (``l2``; J is then the root of the sum of squared residuals, the l2 form of
(2a) with alpha = (L / sigma_x)^2 and beta = (pi / sigma_u)^2) or Huber's rho: r^2 / 2 up to
the threshold delta and delta (r - delta / 2) beyond it, so that an outlier pulls with a
bounded force. The root does not move the minimum; it keeps J on the scale of one residual.

A stage of Algorithm 1 trains on the experiments whose loads (and currents' coils) all act at
or before its point and compares the measurements at points up to it; a stage that no
experiment serves is merged into the next one (its joints are identified there).
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass

import casadi as ca
import numpy as np

from ..config import CatheterConfig, DataSpec
from ..errors import ConfigError
from ..loads import AnyLoad, DipoleLoad, PointLoad
from ..measurements import Experiment, read_measurements
from .plan import Stage


@dataclass(frozen=True)
class DataCase:
    """One training case of a data fit: an experiment, or a rod pose used as one.

    Attributes
    ----------
    name : str
        Experiment name (``model <i>`` for a rod case).
    loads : tuple of PointLoad
        Applied world loads.
    currents : dict of str to tuple of 3 float
        Coil set currents [A].
    measured : bool
        True for a measured experiment (the scales on the coil moments and on E apply), False
        for a rod reference case (``--with-model``).
    positions, tangents : dict of float to (tuple of 3 float, float)
        Arc length [m] to the measured value ([m] or unit vector) and its sigma [m] or [rad].
    rows : dict of (str, float) to int
        The file's row of each measurement (``kind``, ``s``); empty for rod cases.
    """

    name: str
    loads: tuple[PointLoad, ...]
    currents: dict[str, tuple[float, float, float]]
    measured: bool
    positions: dict[float, tuple[tuple[float, float, float], float]]
    tangents: dict[float, tuple[tuple[float, float, float], float]]
    rows: dict[tuple[str, float], int] = dataclasses.field(default_factory=dict)

    @property
    def reach(self) -> float:
        """The arc length of the furthest load or current [m] (0 without any)."""
        where = [load.s for load in self.loads if any(load.force) or any(load.moment)]
        return max(where, default=0.0)

    def measured_before(self, s: float) -> bool:
        """Whether any measurement lies at or before ``s`` [m]."""
        return any(t <= s for t in [*self.positions, *self.tangents])


@dataclass(frozen=True)
class DataSet:
    """The cases of a data fit and how they are weighed.

    Attributes
    ----------
    cases : tuple of DataCase
    spec : DataSpec
        Loss, thresholds and scale bounds.
    source : str
        The measurement file (or a description).
    """

    cases: tuple[DataCase, ...]
    spec: DataSpec
    source: str

    @classmethod
    def from_experiments(
        cls, experiments: list[Experiment], config: CatheterConfig, source: str
    ) -> DataSet:
        """The data set of measured ``experiments`` under ``config``'s ``identify.data``."""
        return cls(tuple(data_cases(experiments, config, source)), config.identify.data, source)

    @classmethod
    def read(cls, path: str, config: CatheterConfig) -> DataSet:
        """The data set of a measurement file (``path``, read by
        :func:`~catheter_prbm.measurements.read_measurements`)."""
        return cls.from_experiments(read_measurements(path, config), config, str(path))

    @property
    def coils(self) -> tuple[str, ...]:
        """Coil sets carrying a current in some experiment, in order of first appearance."""
        names: dict[str, None] = {}
        for case in self.cases:
            for name, value in case.currents.items():
                if any(value):
                    names.setdefault(name)
        return tuple(names)

    @property
    def spatial(self) -> bool:
        """Whether the fit needs the spatial chain: currents (coil torques turn the coils out
        of any plane) or loads out of the xz-plane."""
        for case in self.cases:
            if any(any(v) for v in case.currents.values()):
                return True
            for load in case.loads:
                if load.force[1] != 0.0 or load.moment[0] != 0.0 or load.moment[2] != 0.0:
                    return True
        return False

    @property
    def measured_count(self) -> int:
        """Measured experiments."""
        return sum(1 for case in self.cases if case.measured)


def data_cases(
    experiments: list[Experiment], config: CatheterConfig, source: str
) -> list[DataCase]:
    """Training cases of measured ``experiments``; every measured point must be a named point
    of the catheter (the PRBM carries frames there).

    Raises
    ------
    ConfigError
        A measurement between named points (naming the file and row).
    """
    points = config.named_points
    names = ", ".join(f"{name} ({s:g} m)" for name, s in points.items())
    cases = []
    for experiment in experiments:
        positions: dict[float, tuple[tuple[float, float, float], float]] = {}
        tangents: dict[float, tuple[tuple[float, float, float], float]] = {}
        rows: dict[tuple[str, float], int] = {}
        for item in experiment.measurements:
            if config.point_name(item.s) is None:
                raise ConfigError(
                    f"{source}: row {item.row}: a {item.kind} at s = {item.s:g} m: identify "
                    f"--data compares the PRBM at the named points only; expected one of {names}"
                )
            s = config.named_points[str(config.point_name(item.s))]
            target = positions if item.kind == "position" else tangents
            target[s] = (item.value, item.sigma)
            rows[(item.kind, s)] = item.row
        cases.append(
            DataCase(
                experiment.name,
                experiment.loads,
                dict(experiment.currents),
                True,
                positions,
                tangents,
                rows,
            )
        )
    return cases


def model_cases(
    loads: list[tuple[PointLoad, ...]],
    positions: np.ndarray,
    tangents: np.ndarray,
    arc_lengths: list[float],
    spec: DataSpec,
) -> list[DataCase]:
    """The rod reference as cases of a data fit (``--with-model``): each case's poses at
    ``arc_lengths`` with sigma ``model_position_sigma`` and ``model_angle_sigma``.

    Parameters
    ----------
    loads : list of load cases
    positions, tangents : ndarray, shape (C, len(arc_lengths), 3)
        Rod poses [m], unit tangents.
    arc_lengths : list of float
        [m].
    spec : DataSpec
    """
    cases = []
    for c, case in enumerate(loads):
        x = {
            s: (_triple(positions[c, j]), spec.model_position_sigma)
            for j, s in enumerate(arc_lengths)
        }
        u = {
            s: (_triple(tangents[c, j]), spec.model_angle_sigma) for j, s in enumerate(arc_lengths)
        }
        cases.append(DataCase(f"model {c + 1}", tuple(case), {}, False, x, u))
    return cases


def _triple(vector: np.ndarray) -> tuple[float, float, float]:
    x, y, z = (float(v) for v in vector)
    return (x, y, z)


def case_loads(
    config: CatheterConfig, case: DataCase, moment_scales: dict[str, float] | None = None
) -> list[AnyLoad]:
    """The applied loads and the coil dipoles of ``case``: m = scale N A I per coil axis (coil
    frame), in the config's field.

    Parameters
    ----------
    config : CatheterConfig
    case : DataCase
    moment_scales : dict of str to float, optional
        Scale on each coil set's moment [unitless] (default 1).
    """
    result: list[AnyLoad] = list(case.loads)
    field = config.magnetic_field.vector
    for name, current in case.currents.items():
        coil = config.coil(name)
        scale = (moment_scales or {}).get(name, 1.0)
        moment = [scale * m * i for m, i in zip(coil.moment_per_ampere, current, strict=True)]
        if any(moment):
            result.append(
                DipoleLoad(coil.position, (moment[0], moment[1], moment[2]), field, coil.name)
            )
    return result


def case_reach(config: CatheterConfig, case: DataCase) -> float:
    """The furthest arc length any load or current of ``case`` acts at [m]."""
    reach = case.reach
    for name, current in case.currents.items():
        if any(current):
            reach = max(reach, config.coil(name).position)
    return reach


def data_stages(
    config: CatheterConfig, stages: list[Stage], data: DataSet
) -> list[tuple[Stage, list[int]]]:
    """The stages the data allow, each with the indices of its cases: the experiments whose
    loads act at or before the stage point and that measure a point up to it. A stage
    without cases is merged into the next one.

    Raises
    ------
    ConfigError
        No experiment serves the final stage.
    """
    points = config.named_points
    result: list[tuple[Stage, list[int]]] = []
    done = 0
    for stage in stages:
        s = points[stage.point]
        rows = [
            i
            for i, case in enumerate(data.cases)
            if case_reach(config, case) <= s + 1e-12 and case.measured_before(s + 1e-12)
        ]
        if not rows:
            if stage.final:
                raise ConfigError(
                    f"{data.source}: no experiment measures the catheter up to "
                    f"{stage.point}; expected at least one"
                )
            continue
        result.append((dataclasses.replace(stage, new_joints=stage.joints - done), rows))
        done = stage.joints
    return result


@dataclass(frozen=True)
class DataReference:
    """Measured poses and weights of a stage's cases at the chain's points.

    Attributes
    ----------
    positions, tangents : ndarray, shape (C, n_points, 3)
        Measured values (zero where not measured) [m], [unitless].
    position_weight, angle_weight : ndarray, shape (C, n_points)
        1 / sigma (zero where not measured) [1/m], [1/rad].
    """

    positions: np.ndarray
    tangents: np.ndarray
    position_weight: np.ndarray
    angle_weight: np.ndarray

    @classmethod
    def of(cls, cases: list[DataCase], arc_lengths: list[float]) -> DataReference:
        """The reference of ``cases`` at ``arc_lengths`` [m] (the chain's points)."""
        shape = (len(cases), len(arc_lengths))
        positions, tangents = np.zeros((*shape, 3)), np.zeros((*shape, 3))
        wx, wu = np.zeros(shape), np.zeros(shape)
        for c, case in enumerate(cases):
            for j, s in enumerate(arc_lengths):
                for table, values, weights in (
                    (case.positions, positions, wx),
                    (case.tangents, tangents, wu),
                ):
                    for t, (value, sigma) in table.items():
                        if abs(t - s) <= 1e-12:
                            values[c, j] = value
                            weights[c, j] = 1.0 / sigma
        return cls(positions, tangents, wx, wu)

    def select(self, indices: list[int]) -> DataReference:
        """The reference at the chain points ``indices`` only."""
        return DataReference(
            self.positions[:, indices],
            self.tangents[:, indices],
            self.position_weight[:, indices],
            self.angle_weight[:, indices],
        )


def residuals(
    positions: np.ndarray, tangents: np.ndarray, reference: DataReference
) -> tuple[np.ndarray, np.ndarray]:
    """Position and tangent residuals in sigmas, each of shape (..., C, n_points) (zero where
    nothing is measured).

    Parameters
    ----------
    positions, tangents : ndarray, shape (..., C, n_points, 3)
        PRBM poses [m], unit tangents.
    reference : DataReference
    """
    distance = np.linalg.norm(positions - reference.positions, axis=-1)
    cosine = np.clip(np.sum(tangents * reference.tangents, axis=-1), -1.0, 1.0)
    angle = np.where(reference.angle_weight > 0, np.arccos(cosine), 0.0)
    return distance * reference.position_weight, angle * reference.angle_weight


def rho(r: np.ndarray, loss: str, threshold: float) -> np.ndarray:
    """The loss of residuals ``r`` [sigmas] >= 0: r^2 / 2 (``l2``) or Huber's."""
    if loss == "l2":
        return np.asarray(0.5 * r**2)
    if loss == "huber":
        return np.where(r <= threshold, 0.5 * r**2, threshold * (r - 0.5 * threshold))
    raise ValueError(f"loss = {loss!r}: expected huber or l2")


def data_objective(
    position_residual: np.ndarray, angle_residual: np.ndarray, loss: str, threshold: float
) -> np.ndarray:
    """J = sqrt(2 sum rho(r)) over cases and points, shape (...).

    Parameters
    ----------
    position_residual, angle_residual : ndarray, shape (..., C, n_points)
        Residuals [sigmas].
    loss : {"huber", "l2"}
    threshold : float
        Huber's delta [sigmas].
    """
    total = rho(position_residual, loss, threshold) + rho(angle_residual, loss, threshold)
    return np.asarray(np.sqrt(2.0 * total.sum(axis=(-2, -1))))


def smooth_data_objective(
    positions: ca.MX,
    tangents: ca.MX,
    reference: DataReference,
    loss: str,
    threshold: float,
    smoothing: float,
) -> ca.MX:
    """The smooth equivalent of :func:`data_objective` as a CasADi expression: the angle as
    2 asin(|u - u^| / 2) with the chord smoothed by eps (as in (2a)), and for Huber's loss each
    position residual as sqrt(r^2 + eps^2) (Huber's rho is then once differentiable); the
    root of the sum becomes sqrt(sum + eps^2).

    Parameters
    ----------
    positions, tangents : casadi.MX, shape (3, C n_points)
        Case-major columns, as :func:`~catheter_prbm.identify.objective.smooth_objective`.
    reference : DataReference
    loss : {"huber", "l2"}
    threshold : float
        [sigmas].
    smoothing : float
        eps [unitless].
    """
    ref_x = ca.DM(reference.positions.reshape(-1, 3).T)
    ref_u = ca.DM(reference.tangents.reshape(-1, 3).T)
    wx = ca.DM(reference.position_weight.reshape(1, -1))
    wu = ca.DM(reference.angle_weight.reshape(1, -1))
    eps2 = smoothing**2
    squared = ca.sum1((positions - ref_x) ** 2)
    chord = ca.sqrt(ca.sum1((tangents - ref_u) ** 2) + eps2)
    angle = 2.0 * ca.asin(ca.fmin(chord / 2.0, 1.0))
    if loss == "l2":
        total = ca.sum2(wx**2 * squared + (wu * angle) ** 2)
        return ca.sqrt(total + eps2)
    if loss != "huber":
        raise ValueError(f"loss = {loss!r}: expected huber or l2")
    r_x = ca.sqrt(wx**2 * squared + eps2)
    r_u = wu * angle

    def huber(r: ca.MX) -> ca.MX:
        return ca.if_else(r <= threshold, 0.5 * r**2, threshold * (r - 0.5 * threshold))

    # columns without a measurement have weight zero: r_x = eps there, a constant
    return ca.sqrt(2.0 * ca.sum2(huber(r_x) + huber(r_u)) + eps2)


def check_scales(data: DataSet, with_model: bool) -> None:
    """Check that the scales asked for can be identified from ``data``.

    Raises
    ------
    ConfigError
        ``modulus_scale_bounds`` without ``--with-model`` (E then only multiplies every
        stiffness, which the fit identifies anyway), or ``moment_scale_bounds`` with no
        currents in the data.
    """
    spec = data.spec
    if spec.modulus_scale_bounds and not with_model:
        raise ConfigError(
            "identify.data.modulus_scale_bounds: a scale on E needs --with-model (without the "
            "rod reference it only multiplies every joint stiffness, which is identified anyway)"
        )
    if spec.moment_scale_bounds and not data.coils:
        raise ConfigError(
            f"identify.data.moment_scale_bounds: {data.source} has no current rows; the coil "
            "moments cannot be identified without them"
        )
