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
import math
from dataclasses import dataclass

import casadi as ca
import numpy as np

from ..config import CatheterConfig, DataSpec
from ..errors import ConfigError
from ..loads import AnyLoad, PointLoad, coil_dipoles
from ..measurements import Experiment, as_triple, read_measurements
from ..prbm import PrbmParameters
from .objective import tangent_angle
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

    def measured_in(self, low: float, high: float) -> bool:
        """Whether any measurement lies in (``low``, ``high``] [m]."""
        return any(low < t <= high for t in [*self.positions, *self.tangents])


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
        if self.coils:
            return True
        return not all(load.planar for case in self.cases for load in case.loads)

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
        for load in experiment.loads:
            if config.point_name(load.s) is None:
                row = experiment.rows[0] if experiment.rows else 0
                raise ConfigError(
                    f"{source}: experiment {experiment.name!r} (row {row}): a load at s = "
                    f"{load.s:g} m: identify --data applies loads at the named points only; "
                    f"expected one of {names}"
                )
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
            s: (as_triple(positions[c, j]), spec.model_position_sigma)
            for j, s in enumerate(arc_lengths)
        }
        u = {
            s: (as_triple(tangents[c, j]), spec.model_angle_sigma)
            for j, s in enumerate(arc_lengths)
        }
        cases.append(DataCase(f"model {c + 1}", tuple(case), {}, False, x, u))
    return cases


def case_loads(
    config: CatheterConfig, case: DataCase, moment_scales: dict[str, float] | None = None
) -> list[AnyLoad]:
    """The applied loads and the coil dipoles of ``case``
    (:func:`~catheter_prbm.loads.coil_dipoles`; ``moment_scales`` [unitless] default 1)."""
    return [*case.loads, *coil_dipoles(config, case.currents, moment_scales)]


def case_reach(config: CatheterConfig, case: DataCase) -> float:
    """The furthest arc length any load or current of ``case`` acts at [m] (0 without any)."""
    where = [load.s for load in case.loads if any(load.force) or any(load.moment)]
    where += [config.coil(name).position for name, current in case.currents.items() if any(current)]
    return max(where, default=0.0)


def data_stages(
    config: CatheterConfig, stages: list[Stage], data: DataSet
) -> list[tuple[Stage, list[int]]]:
    """The stages the data allow, each with the indices of its cases: the experiments whose
    loads act at or before the stage point and that measure a point up to it. A stage is
    served if one of them measures a point beyond the last served stage's point (which its
    new joints move); a stage not served is merged into the next one.

    Raises
    ------
    ConfigError
        No experiment serves the final stage.
    """
    points = config.named_points
    result: list[tuple[Stage, list[int]]] = []
    done, reached = 0, 0.0
    for stage in stages:
        s = points[stage.point] + 1e-12
        rows = [
            i
            for i, case in enumerate(data.cases)
            if case_reach(config, case) <= s and case.measured_in(-1.0, s)
        ]
        if not any(data.cases[i].measured_in(reached, s) for i in rows):
            if stage.final:
                raise ConfigError(
                    f"{data.source}: no experiment measures the catheter between "
                    f"{1e3 * reached:g} mm and {stage.point} under loads up to it; expected at "
                    "least one"
                )
            continue
        result.append((dataclasses.replace(stage, new_joints=stage.joints - done), rows))
        done, reached = stage.joints, s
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
    angle = np.where(reference.angle_weight > 0, tangent_angle(tangents, reference.tangents), 0.0)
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
    positions: ca.SX,
    tangents: ca.SX,
    reference: DataReference,
    loss: str,
    threshold: float,
    smoothing: float,
) -> ca.SX:
    """J^2 = 2 sum rho(r) (:func:`data_objective` squared: the same minimisers, and a Hessian
    that keeps the cases apart) in smooth form as a CasADi expression: the angle as
    2 asin(|u - u^| / 2) with the chord smoothed by eps (as in (2a)), and for Huber's loss each
    position residual as sqrt(r^2 + eps^2) (Huber's rho is then once differentiable).

    Parameters
    ----------
    positions, tangents : casadi.SX, shape (3, C n_points)
        Case-major columns, as :func:`~catheter_prbm.identify.objective.smooth_form`.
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
        return ca.sum2(wx**2 * squared + (wu * angle) ** 2)
    if loss != "huber":
        raise ValueError(f"loss = {loss!r}: expected huber or l2")
    r_x = ca.sqrt(wx**2 * squared + eps2)
    r_u = wu * angle

    def huber(r: ca.SX) -> ca.SX:
        return ca.if_else(r <= threshold, 0.5 * r**2, threshold * (r - 0.5 * threshold))

    # columns without a measurement have weight zero: r_x = eps there, a constant
    return 2.0 * ca.sum2(huber(r_x) + huber(r_u))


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


@dataclass(frozen=True)
class Residual:
    """One measurement against the identified PRBM.

    Attributes
    ----------
    experiment : str
    row : int
        The file's row (0 for a rod case).
    kind : {"position", "tangent"}
    point : str
        The named point.
    measured, predicted : tuple of 3 float
        Position [m] or unit tangent.
    residual : float
        |x - x^| [m] or the angle between the tangents [rad] (NaN if the PRBM failed).
    sigma : float
        [m] or [rad].
    """

    experiment: str
    row: int
    kind: str
    point: str
    measured: tuple[float, float, float]
    predicted: tuple[float, float, float]
    residual: float
    sigma: float

    @property
    def sigmas(self) -> float:
        """The residual in sigmas [unitless]."""
        return self.residual / self.sigma


@dataclass(frozen=True)
class DataResiduals:
    """Every measured experiment's residuals under the identified PRBM (and scales).

    Attributes
    ----------
    items : list of Residual
        Experiment by experiment, in the file's order.
    threshold : float
        Outliers lie beyond this many sigmas (``identify.data.outlier_threshold``).
    failed : list of str
        Experiments without a stable PRBM equilibrium.
    """

    items: list[Residual]
    threshold: float
    failed: list[str]

    def flagged(self, item: Residual) -> bool:
        """Whether ``item`` lies beyond :attr:`threshold` sigmas (an outlier)."""
        return item.sigmas > self.threshold

    def outliers(self) -> list[Residual]:
        """The measurements beyond :attr:`threshold` sigmas."""
        return [item for item in self.items if self.flagged(item)]

    def summary(self) -> dict[tuple[str, str], dict[str, float]]:
        """Per (point, kind): ``count``, ``outliers``, ``rms`` of every residual and
        ``rms_inliers`` of those within the threshold [m] or [rad], ``rms_sigmas``."""
        result: dict[tuple[str, str], dict[str, float]] = {}
        for key in dict.fromkeys((item.point, item.kind) for item in self.items):
            chosen = [i for i in self.items if (i.point, i.kind) == key and np.isfinite(i.residual)]
            values = np.array([i.residual for i in chosen])
            inliers = np.array([i.residual for i in chosen if not self.flagged(i)])
            result[key] = {
                "count": len(chosen),
                "outliers": sum(1 for i in chosen if self.flagged(i)),
                "rms": float(np.sqrt(np.mean(values**2))) if len(values) else math.nan,
                "rms_inliers": float(np.sqrt(np.mean(inliers**2))) if len(inliers) else math.nan,
                "rms_sigmas": float(np.sqrt(np.mean([i.sigmas**2 for i in chosen])))
                if chosen
                else math.nan,
            }
        return result


def data_residuals(
    config: CatheterConfig,
    parameters: PrbmParameters,
    topology: dict[str, int],
    data: DataSet,
    scales: dict[str, float],
) -> DataResiduals:
    """The residuals of every measured experiment of ``data`` under the PRBM of
    ``parameters`` with the identified ``scales`` (the spatial chain, with torsion when the
    data carry currents, as identified).

    Parameters
    ----------
    config : CatheterConfig
    parameters : PrbmParameters
    topology : dict of str to int
    data : DataSet
    scales : dict of str to float
        ``moment:<coil>`` and ``modulus`` [unitless]; missing ones are 1.
    """
    from ..prbm import PrbmModel
    from ..prbm.joints import RotationVector

    modulus = scales.get("modulus", 1.0)
    if modulus != 1.0:
        stiffness = tuple(modulus * k for k in parameters.stiffness)
        parameters = PrbmParameters(parameters.link_lengths, stiffness)
    joint = RotationVector(torsion=bool(data.coils))
    model = PrbmModel(config, parameters, topology=topology, joint=joint)
    moments = {
        name.split(":", 1)[1]: value for name, value in scales.items() if name.startswith("moment:")
    }
    measured = [case for case in data.cases if case.measured]
    batch = model.solve_batch(
        [case_loads(config, case, moments) for case in measured], on_failure="mask"
    )
    items = []
    failed_cases = set(batch.failed.tolist())
    failed = [case.name for c, case in enumerate(measured) if c in failed_cases]
    for c, case in enumerate(measured):
        for kind, table in (("position", case.positions), ("tangent", case.tangents)):
            for s, (value, sigma) in table.items():
                j = model.chain.point_index(s)
                if kind == "position":
                    predicted = batch.positions[c, j]
                    residual = float(np.linalg.norm(predicted - np.asarray(value)))
                else:
                    predicted = batch.rotations[c, j, :, 2]
                    cosine = float(np.clip(np.dot(predicted, value), -1.0, 1.0))
                    residual = math.acos(cosine)
                items.append(
                    Residual(
                        case.name,
                        case.rows.get((kind, s), 0),
                        kind,
                        str(config.point_name(s)),
                        value,
                        as_triple(predicted),
                        residual,
                        sigma,
                    )
                )
    return DataResiduals(items, data.spec.outlier_threshold, failed)
