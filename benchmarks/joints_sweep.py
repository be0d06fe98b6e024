"""Validation error against the number of PRBM joints: the layout search, the apportioned
layout, and the best free fit to the validation loads as the bound.

Run: ``python benchmarks/joints_sweep.py [--joints 4 5 ... 10] [--figure FILE] [--json FILE]
[--norm auto|l1|l2]``; ``--replot FILE.json`` draws the figure again from a saved run.

For each n, three parameter sets of the default catheter (seed 0):

- ``search``: ``identify`` with ``identify.layout = "search"`` (trained on Table II);
- ``apportioned``: ``identify`` with the joints apportioned to the intervals (Table II);
- ``free fit``: the bound. ``identify`` with the validation loads themselves as the training set
  (Table IV's bending loads in the xz-plane, which by the tube's symmetry stand for every
  bending plane and both directions, and its compressive tip loads), subproblems that weigh
  the position of every reference point up to theirs (alpha 1, beta 0.1 as
  ``identify.angle_weight`` beyond 4 joints), the paper's l1 sum, and the layout
  search: the best fit of a chain of n joints placed anywhere, as close as PSO and IPOPT get.
  The bound of each point is the least error at that point over every layout the free fit's
  search ran in full (each identified again with its layout fixed): layouts whose l1 sums lie
  close can trade one point's error for another's, and a point's bound is the best any of
  these n-joint chains reaches there.

Each is validated on the spatial chain (rotation-vector joints) against the rod:

- Table IV turned to 0, 15, ..., 90 deg about the tube axis, one rod reference per azimuth:
  the worst azimuth's RMS position error per point (the "every bending plane" figure);
- the 24 random coil-current cases of ``validate_currents`` (combined 3D loads, torsion on):
  RMS position error per point.

Prints one row per n and parameter set (wall time of the identification included), the ratio of
the search to the bound, and draws the figure.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import time
from pathlib import Path

import numpy as np

from catheter_prbm import RodModel, default_config
from catheter_prbm.config import CatheterConfig, LoadRangeSpec, SubproblemSpec
from catheter_prbm.identify import identify
from catheter_prbm.identify.layout import topology_of
from catheter_prbm.identify.plan import ANGLE_WEIGHT_BEYOND
from catheter_prbm.identify.validate import plane_references, validate_currents, validate_planes
from catheter_prbm.loads import table_iv
from catheter_prbm.prbm.joints import RotationVector

KINDS = ("search", "apportioned", "free fit")
# Weight of the angle errors in the free fit's objective, beside 1 on the positions: the same as
# the identification's beyond 4 joints, so that the bound makes the same trade [unitless].
FREE_FIT_ANGLE_WEIGHT = ANGLE_WEIGHT_BEYOND


def with_identify(config: CatheterConfig, **changes: object) -> CatheterConfig:
    return dataclasses.replace(config, identify=dataclasses.replace(config.identify, **changes))


def free_fit_config(config: CatheterConfig) -> CatheterConfig:
    """The bound's settings: Table IV as training, positions of every point weighed."""
    specs = []
    for item in table_iv(config).ranges:
        # a y force (an x moment) is an x force (a y moment) turned by 90 deg: the same errors
        if (item.quantity, item.axis) in (("force", "y"), ("moment", "x")):
            continue
        specs.append(
            LoadRangeSpec(
                str(item.at), item.quantity, item.axis, item.start, item.stop, item.increment
            )
        )
    # Algorithm 1's stages (one per point), each weighing the positions of every point up to
    # it, with a light weight on the angles (a single stage over all joints at once is a far
    # harder search and ends worse)
    order = sorted(config.named_points, key=config.named_points.__getitem__)
    plan = tuple(
        SubproblemSpec(name, (1.0,) * (i + 1), (FREE_FIT_ANGLE_WEIGHT,) * (i + 1))
        for i, name in enumerate(order)
    )
    # the paper's l1 sum: fitted to these loads it ends below the l2 fit at every point that
    # was compared (n = 10, layout 6, 3, 1: 0.013 / 0.023 / 0.016 mm against 0.013 / 0.025 /
    # 0.021), so it is the tighter bound
    return with_identify(
        config, training=tuple(specs), subproblems=plan, layout="search", norm="l1"
    )


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--joints", type=int, nargs="+", default=list(range(4, 11)))
    parser.add_argument("--figure", default="docs/figures/error_vs_joints.png")
    parser.add_argument("--json", default=None, help="also write the figures as JSON")
    parser.add_argument(
        "--norm",
        default="auto",
        choices=["auto", "l1", "l2"],
        help="identify.norm of the search and apportioned runs (the free fit stays l1)",
    )
    parser.add_argument(
        "--replot", default=None, help="draw the figure from a --json file of an earlier run"
    )
    args = parser.parse_args()
    config = default_config()
    names = list(config.named_points)
    if args.replot:
        saved = json.loads(Path(args.replot).read_text())
        plot(
            {kind: {int(n): row for n, row in saved[kind].items()} for kind in KINDS},
            names,
            args.figure,
        )
        return
    rod = RodModel(config)
    # one rod reference per azimuth, shared by every parameter set
    references = plane_references(config, rod, sorted(config.named_points.values()))
    settings = {
        "search": with_identify(config, layout="search", norm=args.norm),
        "apportioned": with_identify(config, layout="apportioned", norm=args.norm),
        "free fit": free_fit_config(config),
    }
    rows: dict[str, dict[int, dict[str, object]]] = {kind: {} for kind in KINDS}

    def worst_planes(result) -> np.ndarray:  # type: ignore[no-untyped-def]
        return validate_planes(
            config,
            result.parameters,
            result.topology,
            rod,
            references=references,
            joints=(RotationVector(),),
        ).rms("rotation-vector")

    bounds: dict[int, dict[str, object]] = {}
    for n in args.joints:
        for kind in KINDS:
            start = time.perf_counter()
            result = identify(settings[kind], joints=n, rod=rod)
            seconds = time.perf_counter() - start
            planes = worst_planes(result)
            if kind == "free fit":
                per_layout = {tuple(result.layout.layout): 1e3 * planes.max(axis=0)}
                for layout in result.layout.full:
                    if layout not in per_layout:
                        fixed = with_identify(
                            settings[kind], layout="auto", topology=topology_of(config, layout)
                        )
                        other = identify(fixed, joints=n, rod=rod)
                        per_layout[layout] = 1e3 * worst_planes(other).max(axis=0)
                bounds[n] = {
                    "bound_mm": np.min(list(per_layout.values()), axis=0).tolist(),
                    "layouts": {str(list(k)): v.tolist() for k, v in per_layout.items()},
                }
            currents = validate_currents(config, result.parameters, result.topology, rod)
            row = {
                "layout": list(result.layout.layout),
                "seconds": seconds,
                "planes_worst_mm": (1e3 * planes.max(axis=0)).tolist(),
                # worst over best plane, the largest of the points (1: axisymmetric)
                "planes_spread": float((planes.max(axis=0) / planes.min(axis=0)).max()),
                "currents_mm": [1e3 * m["position_rms"] for m in currents.metrics().values()],
            }
            rows[kind][n] = row
            print(
                f"n = {n:2d} {kind:11s} layout {row['layout']} {seconds:6.1f} s | Table IV, "
                "worst plane, RMS [mm] "
                + " / ".join(f"{v:.3f}" for v in row["planes_worst_mm"])
                + " | currents RMS [mm] "
                + " / ".join(f"{v:.3f}" for v in row["currents_mm"]),
                flush=True,
            )
        bound = np.array(bounds[n]["bound_mm"])
        rows["free fit"][n]["bound_mm"] = bound.tolist()
        rows["free fit"][n]["bound_layouts"] = bounds[n]["layouts"]
        ratio = np.array(rows["search"][n]["planes_worst_mm"]) / bound
        print(
            f"n = {n:2d} bound per point (least over the free fit's {len(bounds[n]['layouts'])} "
            "full-run layouts) [mm] " + " / ".join(f"{v:.3f}" for v in bound) + "; search / "
            "bound (Table IV, worst plane): " + " / ".join(f"{v:.2f}" for v in ratio),
            flush=True,
        )
    if args.json:
        Path(args.json).write_text(json.dumps(rows, indent=1))
    plot(rows, names, args.figure)


def plot(rows: dict[str, dict[int, dict[str, object]]], names: list[str], path: str) -> None:
    """The figure: per point, the search, the apportioned layout and the bound against n."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    figure, (left, right) = plt.subplots(1, 2, figsize=(11, 4.2), sharey=True)
    styles = {"search": "o-", "apportioned": "s--", "free fit": ":"}
    for index, name in enumerate(names):
        for kind in KINDS:
            joints = sorted(rows[kind])
            label = f"{name}, {'bound (free fit)' if kind == 'free fit' else kind}"
            field = "bound_mm" if kind == "free fit" else "planes_worst_mm"
            left.semilogy(
                joints,
                [rows[kind][n][field][index] for n in joints],  # type: ignore[index]
                styles[kind],
                color=f"C{index}",
                label=label,
            )
            right.semilogy(
                joints,
                [rows[kind][n]["currents_mm"][index] for n in joints],  # type: ignore[index]
                styles[kind],
                color=f"C{index}",
            )
    for axis in (left, right):
        axis.axhline(0.06, color="k", lw=0.8, alpha=0.5)
        axis.set_xlabel("joints n")
        axis.grid(True, which="both", alpha=0.3)
    left.set_ylabel("RMS position error [mm]")
    left.set_title("Table IV, worst of 7 bending planes")
    right.set_title("24 random coil-current cases (3D, torsion)")
    left.legend(fontsize=7, ncol=3)
    figure.suptitle(
        "PRBM vs rod: layout search, apportioned layout, free-fit bound (line: 0.1 % L)"
    )
    figure.tight_layout()
    Path(path).parent.mkdir(parents=True, exist_ok=True)
    figure.savefig(path, dpi=120)
    print(f"wrote {path}")


if __name__ == "__main__":
    main()
