"""Throughput from several threads sharing one model, in one run.

Run: ``python benchmarks/threads_speed.py [--calls N] [--repeats R]``. Medians of R
repetitions of the same work split over 1, 2 and 4 threads:

- ``Catheter.solve`` under N random coil currents (one shared Catheter);
- the compiled single-case kernel alone (each thread its own buffers), N calls;
- ``PrbmStatics.solve_batch`` on batches of 256 random spatial cases.

The compiled kernels are called through ctypes, which releases the GIL, so they run on both
cores; the Python around one solve (load arrays, acceptance tests, the state) holds it.

Also printed: the cost per solve of what thread safety added on the single-thread path (the
per-thread buffer lookup), measured against the solve itself.
"""

from __future__ import annotations

import argparse
import statistics
import threading
import time
from concurrent.futures import ThreadPoolExecutor

import numpy as np

from catheter_prbm import Catheter


def threaded(work, items, threads: int, repeats: int) -> float:
    """Median items per second of ``work(item)`` over ``items`` split over ``threads``."""
    with ThreadPoolExecutor(threads) as pool:
        list(pool.map(work, items[: 4 * threads]))  # each thread's buffers
        samples = []
        for _ in range(repeats):
            start = time.perf_counter()
            list(pool.map(work, items, chunksize=max(1, len(items) // (4 * threads))))
            samples.append(len(items) / (time.perf_counter() - start))
    return statistics.median(samples)


def raw_kernel_rate(catheter: Catheter, calls: int, threads: int, repeats: int) -> float:
    """Compiled single-case calls per second, each thread on its own buffers."""
    buffers = catheter.prbm.statics.kernel("magnetic").single
    state = catheter.solve(np.full(6, 0.1))
    # the kernel's parameters: [r, k] and the chain's geometry (L, L / E I, G J / E I, arc lengths)
    full = catheter.prbm.statics._with_geometry(catheter.prbm.parameters.to_vector())
    samples = []
    for _ in range(repeats):
        errors: list[BaseException] = []

        def job(count: int, errors: list[BaseException] = errors) -> None:
            try:
                call = buffers.call
                call.inputs[0][:] = 0.0
                call.inputs[1][: full.size] = full
                call.inputs[1][full.size :] = state.load_columns
                for _ in range(count):
                    call()
            except BaseException as error:  # reported by the main thread
                errors.append(error)

        workers = [threading.Thread(target=job, args=(calls // threads,)) for _ in range(threads)]
        start = time.perf_counter()
        for worker in workers:
            worker.start()
        for worker in workers:
            worker.join()
        if errors:
            raise errors[0]
        samples.append(calls / (time.perf_counter() - start))
    return statistics.median(samples)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--calls", type=int, default=4000)
    parser.add_argument("--repeats", type=int, default=5)
    args = parser.parse_args()
    catheter = Catheter()
    rng = np.random.default_rng(0)
    currents = [rng.uniform(-0.3, 0.3, 6) for _ in range(args.calls)]
    catheter.solve(currents[0])
    statics = catheter.prbm.statics
    p = catheter.prbm.parameters.to_vector()
    batches = []
    for _ in range(16):
        loads = np.zeros((256, statics.n_points, 18))
        loads[:, -1, :3] = rng.uniform(-4e-3, 4e-3, (256, 3))  # tip forces [N]
        batches.append(loads)
    rows = []
    for threads in (1, 2, 4):
        rows.append(
            (
                threads,
                threaded(catheter.solve, currents, threads, args.repeats),
                raw_kernel_rate(catheter, args.calls, threads, args.repeats),
                256 * threaded(lambda b: statics.solve_batch(b, p), batches, threads, args.repeats),
            )
        )
    print("per second, one shared Catheter; ratio to one thread in brackets")
    print(f"{'threads':>8} {'Catheter.solve':>22} {'compiled kernel':>22} {'batched cases':>22}")
    for threads, *rates in rows:
        cells = [
            f"{rate:12.0f} ({rate / base:4.2f} x)"
            for rate, base in zip(rates, rows[0][1:], strict=True)
        ]
        print(f"{threads:8d} " + " ".join(f"{cell:>22}" for cell in cells))
    rates = {threads: solve for threads, solve, *_ in rows}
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
