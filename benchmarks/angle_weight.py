"""The angle weight of the default plan beyond 4 joints (``identify.angle_weight``): position
and angle errors of the layout search's PRBM for beta = 1 (the paper's), 0.1 (the default for
n > 4) and 0.03.

Run: ``python benchmarks/angle_weight.py [--joints 6 8 10] [--weights 1 0.1 0.03]``.

For each n and beta, ``identify`` on the default catheter (seed 0, Table II, layout search,
every point's position weighed) and the validation on Table IV (rotation-vector chain, the
xz-plane: the chain gives the same errors in every bending plane): RMS position [mm] and RMS
angle [mrad] per point, the tip angle under the tip loads alone, and the layout. The (2a)
objective adds alpha |dx| / L and beta |du| / pi per case and point: at beta = 1 an angle error
of 1 mrad weighs as much as 0.019 mm of position; at 0.1, 0.019 mm of position weighs as 10 mrad
(in l2, where the weights multiply the squared errors, as 3.2 mrad).
"""

from __future__ import annotations

import argparse
import dataclasses
import time

import numpy as np

from catheter_prbm import RodModel, default_config
from catheter_prbm.identify import identify
from catheter_prbm.identify.validate import validate


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--joints", type=int, nargs="+", default=[6, 8, 10])
    parser.add_argument("--weights", type=float, nargs="+", default=[1.0, 0.1, 0.03])
    args = parser.parse_args()
    config = default_config()
    rod = RodModel(config)
    print(
        "n | beta | layout | Table IV RMS position [mm] | RMS angle [mrad] | tip angle, tip loads "
        "[mrad] | identify [s]"
    )
    for n in args.joints:
        for beta in args.weights:
            spec = dataclasses.replace(config.identify, layout="search", angle_weight=beta)
            start = time.perf_counter()
            result = identify(dataclasses.replace(config, identify=spec), joints=n, rod=rod)
            seconds = time.perf_counter() - start
            check = validate(config, result.parameters, result.topology, rod)
            metrics = check.metrics()
            tip_loads = [i for i, label in enumerate(check.labels) if label.startswith("tip")]
            tip = check.points.index("tip")
            tip_angle = np.sqrt(np.mean(check.angle_error[tip_loads, tip] ** 2))
            position = " / ".join(f"{1e3 * m['position_rms']:.3f}" for m in metrics.values())
            angle = " / ".join(f"{1e3 * m['angle_rms']:.2f}" for m in metrics.values())
            layout = ", ".join(str(c) for c in result.layout.layout)
            print(
                f"{n} | {beta:g} | {layout} | {position} | {angle} | {1e3 * tip_angle:.2f} | "
                f"{seconds:.0f}",
                flush=True,
            )


if __name__ == "__main__":
    main()
