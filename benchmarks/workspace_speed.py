"""Time of one design's workspace (``catheter_prbm.workspace.workspace``), default catheter.

Run: ``python benchmarks/workspace_speed.py [--samples N] [--repeats R]``. Medians of R warm
runs in this one process (the first run, which loads the compiled statics, is reported apart):
the whole call with the default 12 rod comparisons, without them, and its parts: the batched
PRBM solves of the N samples and the 12 rod solves. Goal: 4,000 samples within 2 s.
"""

from __future__ import annotations

import argparse
import time

from catheter_prbm import Catheter
from catheter_prbm.workspace import current_samples, workspace
from prbm_speed import median_s


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--samples", type=int, default=4000)
    parser.add_argument("--repeats", type=int, default=5)
    args = parser.parse_args()
    catheter = Catheter()
    start = time.perf_counter()
    workspace(catheter, args.samples)
    first = time.perf_counter() - start
    full = median_s(lambda: workspace(catheter, args.samples), args.repeats)
    bare = median_s(lambda: workspace(catheter, args.samples, rod_samples=0), args.repeats)
    limits = [coil.max_current for coil in catheter.config.coils for _ in range(3)]
    currents = current_samples(limits, args.samples)
    batch = median_s(lambda: catheter.solve_batch(currents, on_failure="mask"), args.repeats)
    rod = Catheter(catheter.config, model="rod")
    rods = median_s(lambda: [rod.solve(row) for row in currents[:12]], args.repeats)
    print(f"workspace of {args.samples} samples (median of {args.repeats} warm runs)")
    print(f"  first call in this process    {first:7.3f} s")
    print(f"  with 12 rod comparisons       {full:7.3f} s   (goal: 2 s)")
    print(f"  without the rod               {bare:7.3f} s")
    per_sample = 1e6 * batch / args.samples
    print(f"  solve_batch alone             {batch:7.3f} s   ({per_sample:.0f} us per sample)")
    print(f"  12 rod solves                 {rods:7.3f} s")


if __name__ == "__main__":
    main()
