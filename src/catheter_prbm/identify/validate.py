"""Validation in 3D: the spatial PRBM (the planar parameters for both bending axes) against the
rod reference under the validation loads (Table IV, each component on its own, both directions),
with the RMS and maximum errors per reference point in the layout of the paper's Table V.

Two more sets look where Table IV does not: the same loads turned by an azimuth phi about the
base axis (:func:`validate_planes`, every 15 deg from 0 to 90; an axisymmetric PRBM has the
same errors in every plane, the gimbal chain does not), and combined 3D loads under currents on
both coil sets in random directions (:func:`validate_currents`).
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass

import numpy as np

from ..config import CatheterConfig
from ..errors import ConvergenceError
from ..loads import DipoleLoad, LoadCase
from ..prbm import PrbmModel, PrbmParameters
from ..prbm.joints import Gimbal, JointModel, RotationVector, resolve_joint
from ..rod import RodModel
from .objective import ReferenceData, pose_errors, rod_reference
from .plan import turned, validation_ranges

# Table V of the seed paper: RMS and max errors; positions printed in mm, read here as fractions
# of L (read so: 2.65e-3 "mm" RMS is 2.65e-3 L), angles in rad.
PAPER_TABLE_V = {
    "coil1": {
        "position_rms": 2.65e-3,
        "position_max": 6.34e-3,
        "angle_rms": 3.41e-3,
        "angle_max": 2.81e-1,
    },
    "coil2": {
        "position_rms": 2.17e-3,
        "position_max": 5.89e-3,
        "angle_rms": 4.47e-3,
        "angle_max": 2.25e-1,
    },
    "tip": {
        "position_rms": 9.79e-4,
        "position_max": 3.55e-3,
        "angle_rms": 1.45e-3,
        "angle_max": 4.43e-2,
    },
}


@dataclass(frozen=True)
class Validation:
    """Errors of a PRBM against the rod under the validation loads.

    Attributes
    ----------
    points : tuple of str
        Reference points, in arc-length order.
    labels : list of str
        One label per load case (``coil1 f_x = +4.5 mN`` ...).
    position_error : ndarray, shape (C, n_points)
        |x - x^| [m].
    angle_error : ndarray, shape (C, n_points)
        arccos(u . u^) [rad].
    failed : list of int
        Cases without a stable PRBM equilibrium (excluded from the metrics).
    length : float
        L [m].
    """

    points: tuple[str, ...]
    labels: list[str]
    position_error: np.ndarray
    angle_error: np.ndarray
    failed: list[int]
    length: float

    def metrics(self) -> dict[str, dict[str, float]]:
        """Per point: ``position_rms``/``position_max`` [m], the same ``_L`` [fraction of L],
        ``angle_rms``/``angle_max`` [rad]."""
        keep = np.setdiff1d(np.arange(len(self.labels)), self.failed)
        result = {}
        for j, name in enumerate(self.points):
            e_x = self.position_error[keep, j]
            e_u = self.angle_error[keep, j]
            result[name] = {
                "position_rms": float(np.sqrt(np.mean(e_x**2))),
                "position_max": float(e_x.max()),
                "position_rms_L": float(np.sqrt(np.mean(e_x**2)) / self.length),
                "position_max_L": float(e_x.max() / self.length),
                "angle_rms": float(np.sqrt(np.mean(e_u**2))),
                "angle_max": float(e_u.max()),
            }
        return result


def _label(case: LoadCase) -> str:
    load = case[0]
    vector = load.force if any(load.force) else load.moment
    axis = int(np.argmax(np.abs(vector)))
    if any(load.force):
        return f"{load.name} f_{'xyz'[axis]} = {1e3 * vector[axis]:+.2f} mN"
    return f"{load.name} tau_{'xyz'[axis]} = {1e3 * vector[axis]:+.3f} N mm"


def validation_cases(
    config: CatheterConfig, azimuth: float = 0.0
) -> tuple[list[LoadCase], list[str]]:
    """The validation load cases and their labels, turned by ``azimuth`` [deg] about the base
    axis (+z)."""
    cases = [case for item in validation_ranges(config) for case in item.loads(config)]
    labels = [_label(case) for case in cases]
    if azimuth:
        cases = [tuple(turned(case, azimuth)) for case in cases]
        labels = [f"{label} @ {azimuth:g} deg" for label in labels]
    return cases, labels


def validate(
    config: CatheterConfig,
    parameters: PrbmParameters,
    topology: dict[str, int] | None = None,
    rod: RodModel | None = None,
    reference: ReferenceData | None = None,
    joint_type: str | None = None,
    azimuth: float = 0.0,
    torsion: bool | None = None,
    *,
    joint: JointModel | None = None,
) -> Validation:
    """Compare the spatial PRBM of ``parameters`` with the rod under the validation loads.

    Parameters
    ----------
    config : CatheterConfig
    parameters : PrbmParameters
    topology : dict, optional
        Joints before each point (default: from the parameters).
    rod : RodModel, optional
    reference : ReferenceData, optional
        Rod poses for :func:`validation_cases` at this azimuth (computed if omitted; pass it to
        compare many parameter sets on one reference).
    joint_type : {"rotation-vector", "gimbal"}, optional
        Deprecated (use ``joint``).
    azimuth : float
        Turn every validation load by this about the base axis [deg].
    torsion : bool, optional
        Deprecated (use ``joint``).
    joint : JointModel, optional
        The PRBM's spatial joints (default ``RotationVector()``).
    """
    joint = resolve_joint("validate", joint, RotationVector(), None, torsion, joint_type)
    cases, labels = validation_cases(config, azimuth)
    model = PrbmModel(config, parameters, topology=topology, joint=joint)
    points = tuple(point.name for point in model.chain.points)
    if reference is None:
        reference = rod_reference(
            rod or RodModel(config), cases, [point.s for point in model.chain.points]
        )
    result = model.solve_batch(cases, on_failure="mask")
    tangents = result.rotations[..., 2]
    e_x, e_u = pose_errors(result.positions, tangents, reference, config.length)
    return Validation(
        points=points,
        labels=labels,
        position_error=e_x * config.length,
        angle_error=e_u,
        failed=result.failed.tolist(),
        length=config.length,
    )


def validate_with_baseline(
    config: CatheterConfig,
    parameters: PrbmParameters,
    topology: dict[str, int] | None,
    rod: RodModel,
) -> tuple[Validation, Validation | None]:
    """Validation of ``parameters`` and of the paper's Table III on one rod reference (the
    baseline is None when Table III does not fit this catheter's reference points)."""
    from ..errors import ConfigError
    from ..prbm import PrbmChain

    cases, _ = validation_cases(config)
    points = PrbmChain.from_config(config, parameters, topology=topology).points
    reference = rod_reference(rod, cases, [point.s for point in points])
    ours = validate(config, parameters, topology, rod, reference)
    try:
        baseline = validate(config, PrbmParameters.table_iii(), None, rod, reference)
    except ConfigError:
        baseline = None
    return ours, baseline


# Azimuths of the bending-plane sweep [deg]: Table IV turned in 15 deg steps over a quadrant
# (the tube's symmetry makes the other quadrants repeat it).
AZIMUTHS = (0.0, 15.0, 30.0, 45.0, 60.0, 75.0, 90.0)


@dataclass(frozen=True)
class PlaneSweep:
    """Validation of PRBMs with the validation loads turned to several azimuths.

    Attributes
    ----------
    azimuths : tuple of float
        [deg].
    validations : dict of str to list of Validation
        Per joint type, one validation per azimuth.
    """

    azimuths: tuple[float, ...]
    validations: dict[str, list[Validation]]

    def rms(self, joint_type: str, quantity: str = "position_rms") -> np.ndarray:
        """``quantity`` of every point at every azimuth, shape (n_azimuths, n_points)."""
        return np.array(
            [
                [row[quantity] for row in validation.metrics().values()]
                for validation in self.validations[joint_type]
            ]
        )


def plane_references(
    config: CatheterConfig,
    rod: RodModel,
    arc_lengths: Sequence[float],
    azimuths: Sequence[float] = AZIMUTHS,
) -> dict[float, ReferenceData]:
    """Rod poses at ``arc_lengths`` [m] for the validation loads turned to each azimuth [deg]."""
    return {
        azimuth: rod_reference(rod, validation_cases(config, azimuth)[0], list(arc_lengths))
        for azimuth in azimuths
    }


def validate_planes(
    config: CatheterConfig,
    parameters: PrbmParameters,
    topology: dict[str, int] | None = None,
    rod: RodModel | None = None,
    joint_types: Sequence[str] | None = None,
    azimuths: Sequence[float] = AZIMUTHS,
    torsion: bool | None = None,
    references: Mapping[float, ReferenceData] | None = None,
    *,
    joints: Sequence[JointModel] = (RotationVector(), Gimbal()),
) -> PlaneSweep:
    """The validation loads turned to each azimuth [deg], for each joint model, on one rod
    reference per azimuth (the rod is solved at every azimuth, not rotated).

    Parameters
    ----------
    joint_types : sequence of {"rotation-vector", "gimbal"}, optional
        Deprecated (use ``joints``).
    torsion : bool, optional
        Deprecated (use ``joints``).
    references : mapping of float to ReferenceData, optional
        Rod poses of the chain's points for :func:`validation_cases` at each azimuth [deg]
        (:func:`plane_references`; pass them to compare many parameter sets on one reference).
    joints : sequence of JointModel
        The spatial joint models compared (results keyed by their names); default
        ``RotationVector()`` and ``Gimbal()``.
    """
    if joint_types is not None or torsion is not None:
        flags = bool(torsion)
        joints = [
            resolve_joint("validate_planes", None, RotationVector(torsion=flags), None, None, kind)
            for kind in (joint_types or [joint.name for joint in joints])
        ]
    rod = rod or RodModel(config)
    points = PrbmModel(config, parameters, topology=topology, joint=joints[0]).chain.points
    if references is None:
        references = plane_references(config, rod, [point.s for point in points], azimuths)
    results: dict[str, list[Validation]] = {joint.name: [] for joint in joints}
    for azimuth in azimuths:
        reference = references[azimuth]
        for joint in joints:
            results[joint.name].append(
                validate(config, parameters, topology, rod, reference, azimuth=azimuth, joint=joint)
            )
    return PlaneSweep(tuple(float(a) for a in azimuths), results)


def current_cases(config: CatheterConfig, count: int = 24, seed: int = 0) -> np.ndarray:
    """Currents on every coil set in random directions, shape (count, 3 n_coils) [A].

    Each coil set's current vector (x, y side coils, z axial coil) has a direction uniform on
    the sphere and a magnitude uniform in [0.25, 1] of the set's ``max_current``, each
    component then clipped to the limit; a fixed seed makes the set the same in every run.
    """
    rng = np.random.default_rng(seed)
    rows = []
    for _ in range(count):
        row: list[float] = []
        for coil in config.coils:
            direction = rng.normal(size=3)
            direction /= np.linalg.norm(direction)
            magnitude = rng.uniform(0.25, 1.0) * coil.max_current
            row.extend(np.clip(magnitude * direction, -coil.max_current, coil.max_current))
        rows.append(row)
    return np.array(rows)


def validate_currents(
    config: CatheterConfig,
    parameters: PrbmParameters,
    topology: dict[str, int] | None = None,
    rod: RodModel | None = None,
    joint_type: str | None = None,
    torsion: bool | None = None,
    currents: np.ndarray | None = None,
    *,
    joint: JointModel | None = None,
) -> Validation:
    """PRBM vs rod under coil currents (:func:`current_cases` by default; coil torques
    (R m) x B in the configured field, the loads control code applies).

    Parameters
    ----------
    joint_type, torsion : optional
        Deprecated (use ``joint``).
    currents : ndarray, shape (C, 3 n_coils), optional
        Currents [A], coil sets in config order.
    joint : JointModel, optional
        The actuated PRBM's joints (default ``RotationVector(torsion=True)``, as
        :class:`~catheter_prbm.actuation.Catheter`'s).
    """
    from ..actuation import DEFAULT_JOINT, Catheter

    joint = resolve_joint("validate_currents", joint, DEFAULT_JOINT, None, torsion, joint_type)

    currents = current_cases(config) if currents is None else np.asarray(currents, dtype=float)
    catheter = Catheter(config, parameters, topology, joint=joint)
    rod = rod or RodModel(config)
    names = [point.name for point in catheter.prbm.chain.points]
    positions = np.zeros((len(currents), len(names)))
    angles = np.zeros((len(currents), len(names)))
    failed: list[int] = []
    labels = []
    for c, vector in enumerate(currents):
        labels.append(
            "I = "
            + "; ".join(
                f"{name} ({', '.join(f'{v:+.3f}' for v in vector[3 * i : 3 * i + 3])}) A"
                for i, name in enumerate(catheter.coils)
            )
        )
        dipoles: list[DipoleLoad] = catheter.dipoles(vector)
        reference = rod.solve(dipoles, gravity=config.gravity.enabled)
        try:
            state = catheter.solve(vector)
        except ConvergenceError:
            failed.append(c)
            continue
        for j, name in enumerate(names):
            point = catheter.prbm.chain.point(name)
            positions[c, j] = np.linalg.norm(state.positions[name] - reference.position(point.s))
            cosine = float(np.clip(state.rotations[name][:, 2] @ reference.tangent(point.s), -1, 1))
            angles[c, j] = math.acos(cosine)
    return Validation(tuple(names), labels, positions, angles, failed, config.length)
