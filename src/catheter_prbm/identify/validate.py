"""Validation in 3D: the spatial PRBM (the planar parameters for both bending axes) against the
rod reference under the validation loads (Table IV, each component on its own, both directions),
with the RMS and maximum errors per reference point in the layout of the paper's Table V."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..config import CatheterConfig
from ..loads import LoadCase
from ..prbm import PrbmModel, PrbmParameters
from ..rod import RodModel
from .objective import ReferenceData, pose_errors, rod_reference
from .plan import validation_ranges

# Table V of the seed paper: RMS and max errors; positions printed in mm, read here as fractions
# of L (the reading: 2.65e-3 "mm" RMS is 2.65e-3 L), angles in rad.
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


def validation_cases(config: CatheterConfig) -> tuple[list[LoadCase], list[str]]:
    """The validation load cases and their labels."""
    cases = [case for item in validation_ranges(config) for case in item.loads(config)]
    return cases, [_label(case) for case in cases]


def validate(
    config: CatheterConfig,
    parameters: PrbmParameters,
    topology: dict[str, int] | None = None,
    rod: RodModel | None = None,
    reference: ReferenceData | None = None,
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
        Rod poses for :func:`validation_cases` (computed if omitted; pass it to compare many
        parameter sets on one reference).
    """
    cases, labels = validation_cases(config)
    model = PrbmModel(config, parameters, spatial=True, topology=topology)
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
