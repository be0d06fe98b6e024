"""Design sweeps on Dask: designs per minute on local workers.

Run: ``python benchmarks/sweep_speed.py [--kind design|settings] [--designs N]``.

``--kind design`` (default): designs that change the catheter, tube outer radius times coil 2
position (N designs, 4 joints), each the whole of ``identify``, its validation and its
workspace, with ``--outputs light`` (params.json and the row), on 2 workers. Goal: at least
15 designs per minute (every design shares the compiled statics of its structure).

``--kind settings``: the default catheter over seeds and ``identify.bound_width``, each design
with its full outputs, on 1 and on 2 workers (goal: 2 workers at least 1.6x the rate of 1).

The caches are warmed by one design first (in this process: the compile cache on disk); each
sweep then runs into a fresh directory, and the wall time of the whole run (cluster start and
shut-down included) gives designs per minute.
"""

from __future__ import annotations

import argparse
import tempfile
import time
from pathlib import Path

from catheter_prbm.sweep import parse_sweep, run_design, run_sweep


def design_sweep(count: int) -> None:
    side = max(2, round(count**0.5))
    radii = [round(0.5e-3 + 0.1e-3 * i / (side - 1), 7) for i in range(side)]
    positions = [round(0.036 + 0.003 * i / (side - 1), 6) for i in range(side)]
    text = (
        f'[sweep]\n"tube.outer_radius" = {radii}\n"coils.coil2.position" = {positions}\n'
        "joints = [4]\n"
    )
    sweep = parse_sweep(text, "benchmark", ".")
    with tempfile.TemporaryDirectory() as scratch:
        clock = time.perf_counter()
        run_design(sweep.designs[0], str(Path(scratch) / "warm"), "light")
        print(f"warm-up design: {time.perf_counter() - clock:.1f} s")
        out = Path(scratch) / "workers2"
        result = run_sweep(sweep, out, workers=2, progress=False, outputs="light")
        assert not result.failed, result.failed
        seconds = sorted(float(row["seconds"]) for row in result.rows.values())
        rate = 60.0 * len(sweep.designs) / result.seconds
        print(
            f"{len(sweep.designs)} designs ({side} radii x {side} coil 2 positions, 4 joints, "
            f"--outputs light) on 2 workers in {result.seconds:.1f} s: {rate:.1f} designs/min "
            f"(goal >= 15); median design {seconds[len(seconds) // 2]:.1f} s"
        )


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--kind", choices=("design", "settings"), default="design")
    parser.add_argument("--designs", type=int, default=16, help="design: a square; settings: even")
    args = parser.parse_args()
    if args.kind == "design":
        design_sweep(args.designs)
        return
    seeds = list(range(args.designs // 2))
    text = f'[sweep]\nseeds = {seeds}\n"identify.bound_width" = [0.3, 0.2]\n'
    sweep = parse_sweep(text, "benchmark", ".")
    with tempfile.TemporaryDirectory() as scratch:
        clock = time.perf_counter()
        run_design(sweep.designs[0], str(Path(scratch) / "warm"))
        print(f"warm-up design: {time.perf_counter() - clock:.1f} s")
        rates = {}
        for workers in (1, 2):
            out = Path(scratch) / f"workers{workers}"
            result = run_sweep(sweep, out, workers=workers, progress=False)
            assert not result.failed, result.failed
            seconds = [float(row["seconds"]) for row in result.rows.values()]
            rates[workers] = 60.0 * len(sweep.designs) / result.seconds
            median = sorted(seconds)[len(seconds) // 2]
            print(
                f"{workers} worker(s): {len(sweep.designs)} designs in {result.seconds:.1f} s, "
                f"{rates[workers]:.2f} designs/min (median design {median:.1f} s)"
            )
        print(f"2 workers / 1 worker: {rates[2] / rates[1]:.2f}x (goal >= 1.6x)")


if __name__ == "__main__":
    main()
