"""Torsion stiffness of the spatial PRBM: derived from G J, or identified from 3D loads.

Run: ``python benchmarks/torsion_choice.py [--joints 8]``.

The model's torsion revolute of joint j has stiffness ``k_j G J / L``: the bending compliance
distribution ``1 / k_j`` applied to G J. It is derived, not fitted: a pure end moment and a pure
end torque are both constant along the tube, so the bending angle and the twist at a point
are the same sums ``sum_j 1 / k_j`` over the joints before it, scaled by L / E I and L / G J,
and the bending stiffnesses are identified to match the first.

The alternative identifies the torsion from 3D loads: one scale c on every joint's torsion
stiffness, ``c k_j G J / L``, fitted (bounded scalar minimisation) to the RMS tip position
error under 24 random coil-current cases (seed 1) and validated on the 24 cases of
``validate_currents`` (seed 0). The PRBM's G J is scaled through its Poisson ratio (the rod
keeps the tube's), which bounds c to [1.3 / 1.5, 2]. ``c = 0`` (no torsion coordinate at all)
is printed too.

Prints the fitted c and the validation RMS / max position errors per point for each choice.
"""

from __future__ import annotations

import argparse
import dataclasses

from scipy.optimize import minimize_scalar

from catheter_prbm import RodModel, default_config
from catheter_prbm.config import CatheterConfig
from catheter_prbm.identify import identify
from catheter_prbm.identify.validate import current_cases, validate_currents
from catheter_prbm.prbm.joints import RotationVector

# Poisson ratio limit of TubeSpec: nu < 0.5 [unitless].
NU_MAX = 0.5 - 1e-9


def scaled(config: CatheterConfig, c: float) -> CatheterConfig:
    """The catheter with G (so G J) scaled by c, through the Poisson ratio."""
    nu = (1.0 + config.tube.poissons_ratio) / c - 1.0
    return dataclasses.replace(config, tube=dataclasses.replace(config.tube, poissons_ratio=nu))


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--joints", type=int, default=8)
    args = parser.parse_args()
    config = default_config()
    rod = RodModel(config)
    result = identify(config, joints=args.joints, rod=rod)
    print(f"n = {args.joints}, layout {result.layout.layout}")
    training = current_cases(config, seed=1)
    low = (1.0 + config.tube.poissons_ratio) / (1.0 + NU_MAX)

    def tip_rms(c: float) -> float:
        validation = validate_currents(
            scaled(config, c), result.parameters, result.topology, rod, currents=training
        )
        return validation.metrics()["tip"]["position_rms"]

    fit = minimize_scalar(tip_rms, bounds=(low, 2.0), method="bounded", options={"xatol": 1e-3})
    print(
        f"fitted torsion scale c = {fit.x:.4f} (bounds [{low:.4f}, 2]); training tip RMS "
        f"{1e3 * fit.fun:.4f} mm vs {1e3 * tip_rms(1.0):.4f} mm at c = 1"
    )
    choices = {
        "derived (c = 1)": validate_currents(config, result.parameters, result.topology, rod),
        f"identified (c = {fit.x:.3f})": validate_currents(
            scaled(config, fit.x), result.parameters, result.topology, rod
        ),
        "no torsion coordinate": validate_currents(
            config, result.parameters, result.topology, rod, joint=RotationVector()
        ),
    }
    for label, validation in choices.items():
        metrics = validation.metrics()
        print(
            f"{label:26s} validation RMS / max [mm]: "
            + "; ".join(
                f"{name} {1e3 * m['position_rms']:.4f} / {1e3 * m['position_max']:.4f}"
                for name, m in metrics.items()
            )
        )


if __name__ == "__main__":
    main()
