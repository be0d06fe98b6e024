"""Generate the example measurement file from the rod reference.

Run: ``python scripts/make_example_data.py [--out docs/data/example_measurements.csv]
[--noise-free] [--seed 0]``, then copy the file to ``src/catheter_prbm/data/`` (the package
ships it; a test keeps the two equal).

The experiments are the Table II training loads of the default catheter (30 cases, each
component on its own; compressive tip loads with the 1 mN lateral seed force). For each, the
rod's positions and tangents of coil1, coil2 and the tip are "measured" with Gaussian noise
(positions: 0.1 mm per component; tangents: turned by an angle of 0.01 rad RMS about a random
axis normal to them) and sigma set to those values; 5 % of the measurements, drawn at random,
are outliers (bad frames, a marker lost or swapped: 10 mm off in a random direction, or turned
by 0.5 rad). ``--noise-free`` writes the rod's values exactly (sigma as above). Seeded: the
same seed writes the same file.
"""

from __future__ import annotations

import argparse

from catheter_prbm import default_config
from catheter_prbm.loads import table_ii
from catheter_prbm.measurements import Experiment, simulate_experiments, write_measurements

POSITION_SIGMA = 1e-4  # [m], 0.1 mm per component
TANGENT_SIGMA = 1e-2  # [rad]
OUTLIER_FRACTION = 0.05
OUTLIER_POSITION = 1e-2  # [m]: a bad frame (a marker lost or swapped)
OUTLIER_ANGLE = 0.5  # [rad]


def experiments(config, noisy: bool, seed: int) -> list[Experiment]:
    """The example experiments (see the module docstring)."""
    return simulate_experiments(
        config,
        table_ii(config, 1e-3).cases(config),
        noise=(POSITION_SIGMA, TANGENT_SIGMA) if noisy else (0.0, 0.0),
        sigma=(POSITION_SIGMA, TANGENT_SIGMA),
        outliers=(OUTLIER_FRACTION if noisy else 0.0, OUTLIER_POSITION, OUTLIER_ANGLE),
        seed=seed,
    )


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--out", default="docs/data/example_measurements.csv")
    parser.add_argument("--noise-free", action="store_true")
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args()
    config = default_config()
    data = experiments(config, not args.noise_free, args.seed)
    write_measurements(args.out, data, config)
    print(f"wrote {args.out}: {len(data)} experiments, {6 * len(data)} measurements")


if __name__ == "__main__":
    main()
