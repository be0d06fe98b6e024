"""Figure of the default tube under the Table II loads (rod reference).

Run: ``python scripts/plot_table_ii.py [-o docs/figures/rod_table_ii.png]``.
"""

from __future__ import annotations

import argparse
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np

from catheter_prbm import RodModel, default_config, table_ii

TITLES = (
    "$f_{1x}$ at coil 1, 3-15 mN",
    r"$\tau_{1y}$ at coil 1, 0.1-0.5 N mm",
    "$f_{2x}$ at coil 2, 3-15 mN",
    r"$\tau_{2y}$ at coil 2, 0.1-0.5 N mm",
    "$f_{3x}$ at tip, 5-9 mN",
    "$f_{3z}$ at tip, -5 to -9 mN (+1 mN lateral)",
)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("-o", "--output", default="docs/figures/rod_table_ii.png")
    args = parser.parse_args()
    config = default_config()
    rod = RodModel(config)
    grid = table_ii(config)
    s = np.linspace(0.0, config.length, 121)
    fig, axes = plt.subplots(2, 3, figsize=(12, 7.5), sharex=True, sharey=True)
    for axis, load_range, title in zip(axes.flat, grid.ranges, TITLES, strict=True):
        cases = load_range.loads(config)
        colours = plt.cm.viridis(np.linspace(0.0, 0.9, len(cases)))
        for case, colour in zip(cases, colours, strict=True):
            sol = rod.solve(case)
            shape = 1e3 * sol.positions(s)
            axis.plot(shape[:, 0], shape[:, 2], color=colour, lw=1.5)
            for point, marker in (("coil1", "s"), ("coil2", "D")):
                x, _, z = 1e3 * sol.position(point)
                axis.plot(x, z, marker, color=colour, ms=4)
        axis.plot([0, 0], [0, 1e3 * config.length], "k:", lw=0.8)
        axis.set_title(title, fontsize=10)
        axis.set_aspect("equal")
        axis.grid(alpha=0.3)
    for axis in axes[-1]:
        axis.set_xlabel("x [mm]")
    for axis in axes[:, 0]:
        axis.set_ylabel("z [mm]")
    fig.suptitle("Kirchhoff rod reference, default catheter (Table I), Table II training loads")
    fig.tight_layout()
    Path(args.output).parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(args.output, dpi=110)
    print(f"wrote {args.output}")


if __name__ == "__main__":
    main()
