"""Throughput of ``Catheter.solve`` from several threads sharing one Catheter.

Run: ``python benchmarks/threads_speed.py [--calls N] [--repeats R]``. N forward solves under
random coil currents, split over 1, 2 and 4 threads of a ``ThreadPoolExecutor``; solves per
second are medians of R repetitions in this one run. The compiled statics run in CasADi's
buffer call, which releases the GIL, so threads can use both cores; the Python around each
solve (load arrays, acceptance tests, the state object) holds it, which bounds the gain.

Also printed: the cost per solve of what thread safety added on the single-thread path (the
per-thread buffer lookup), measured against the solve itself.
"""

from __future__ import annotations

import argparse
import statistics
import time
from concurrent.futures import ThreadPoolExecutor

import numpy as np

from catheter_prbm import Catheter


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--calls", type=int, default=4000)
    parser.add_argument("--repeats", type=int, default=5)
    args = parser.parse_args()
    catheter = Catheter()
    rng = np.random.default_rng(0)
    currents = [rng.uniform(-0.3, 0.3, 6) for _ in range(args.calls)]
    catheter.solve(currents[0])
    rates = {}
    for threads in (1, 2, 4):
        with ThreadPoolExecutor(threads) as pool:
            list(pool.map(catheter.solve, currents[: 4 * threads]))  # each thread's buffers
            samples = []
            for _ in range(args.repeats):
                start = time.perf_counter()
                list(pool.map(catheter.solve, currents, chunksize=64))
                samples.append(args.calls / (time.perf_counter() - start))
        rates[threads] = statistics.median(samples)
    print(f"Catheter.solve, {args.calls} calls, one shared Catheter (solves per second):")
    for threads, rate in rates.items():
        print(f"  {threads} thread(s): {rate:9.0f} /s   ({rate / rates[1]:4.2f} x one thread)")
    buffers = catheter.prbm.statics.kernel("magnetic").single
    lookups = 100_000
    start = time.perf_counter()
    for _ in range(lookups):
        buffers.call  # noqa: B018  (the per-thread lookup every compiled call makes)
    lookup = (time.perf_counter() - start) / lookups
    solve = 1.0 / rates[1]
    print(
        f"per-thread buffer lookup: {1e9 * lookup:.0f} ns per compiled call, "
        f"{lookup / solve:.2%} of one solve ({1e6 * solve:.1f} us): the single-thread path "
        "with thread safety is at most that much slower than with shared buffers"
    )


if __name__ == "__main__":
    main()
