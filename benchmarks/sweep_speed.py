"""Design sweeps on Dask (issue 14): designs per minute on 1 and 2 local workers.

Run: ``python benchmarks/sweep_speed.py [--designs 12]``.

A sweep of the default catheter over seeds and ``identify.bound_width`` (designs that share
their compiled kernels, as a sweep over identification settings does), each design the whole
of ``identify`` plus its outputs. The caches are warmed by one design first; then the same
sweep runs into a fresh directory on 1 worker and on 2, and the wall time of each whole run
(cluster start and shut-down included) gives designs per minute. On the 2-core machine the
issue asks for at least 1.6x the 1-worker rate with 2 workers.
"""

from __future__ import annotations

import argparse
import tempfile
import time
from pathlib import Path

from catheter_prbm.sweep import parse_sweep, run_design, run_sweep


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--designs", type=int, default=12, help="an even number")
    args = parser.parse_args()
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
