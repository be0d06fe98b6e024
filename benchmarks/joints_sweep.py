"""Validation error against the number of PRBM joints (n = 2 to 8), the paper's plan each time.

Run: ``python benchmarks/joints_sweep.py [--figure docs/figures/error_vs_joints.png]``. For each
n: the default identification with ``--joints n`` (topology ceil(n s / L)), then the 3D
validation (Table IV, both directions). Prints RMS position [L] and angle [rad] per reference
point and the wall time, and draws the figure.
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path

import numpy as np

from catheter_prbm import RodModel, default_config
from catheter_prbm.identify import identify
from catheter_prbm.identify.validate import validate_with_baseline


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--figure", default="docs/figures/error_vs_joints.png")
    parser.add_argument("--joints", type=int, nargs="+", default=list(range(2, 9)))
    args = parser.parse_args()
    config = default_config()
    rod = RodModel(config)
    rows = []
    baseline = None
    for n in args.joints:
        start = time.perf_counter()
        result = identify(config, joints=n, rod=rod)
        seconds = time.perf_counter() - start
        ours, table_iii = validate_with_baseline(config, result.parameters, result.topology, rod)
        baseline = table_iii.metrics() if table_iii else None
        metrics = ours.metrics()
        rows.append((n, metrics, seconds, result.topology))
        print(
            f"n = {n}: {seconds:5.1f} s, topology {result.topology}; RMS position [L] "
            + ", ".join(f"{k} {v['position_rms_L']:.2e}" for k, v in metrics.items())
            + "; RMS angle [rad] "
            + ", ".join(f"{k} {v['angle_rms']:.2e}" for k, v in metrics.items())
        )
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    figure, (left, right) = plt.subplots(1, 2, figsize=(10, 4))
    joints = [row[0] for row in rows]
    for index, name in enumerate(rows[0][1]):
        color = f"C{index}"
        left.semilogy(
            joints, [row[1][name]["position_rms_L"] for row in rows], "o-", color=color, label=name
        )
        right.semilogy(
            joints, [row[1][name]["angle_rms"] for row in rows], "o-", color=color, label=name
        )
        if baseline:
            left.axhline(baseline[name]["position_rms_L"], color=color, ls=":", lw=1)
            right.axhline(baseline[name]["angle_rms"], color=color, ls=":", lw=1)
    left.set_xlabel("joints n")
    right.set_xlabel("joints n")
    left.set_ylabel("RMS position error [fraction of L]")
    right.set_ylabel("RMS angle error [rad]")
    left.legend(title="dotted: Table III")
    figure.suptitle("Identified PRBM vs rod, validation loads (Table IV, both directions)")
    figure.tight_layout()
    Path(args.figure).parent.mkdir(parents=True, exist_ok=True)
    figure.savefig(args.figure, dpi=120)
    print(f"wrote {args.figure}")
    np.set_printoptions(precision=3)


if __name__ == "__main__":
    main()
