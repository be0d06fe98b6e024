"""Time per forward solve and per currents_for of the actuated catheter (default, identified
PRBM: spatial chain with torsion, 12 revolutes).

Run: ``python benchmarks/actuation_speed.py [--repeats N]``. Medians from this one run:
- forward, cold: ``Catheter.solve(currents)`` from the unloaded state (Python call, array
  currents);
- forward, warm: the same with the previous solution's joint angles as the warm start (a
  control loop's situation);
- the compiled equilibrium kernel alone, its buffer set to the cold case (unloaded start, the
  same loads), for the share of Python overhead;
- ``Catheter.solve_batch`` over 1000 random current vectors against the batched statics on the
  same load arrays, per case;
- ``currents_for`` of reachable targets (forward images of random currents), its final forward
  solve included, in ms and in cold forward solves of this run; and tracking: 100 targets along a
  path, each from the previous Reach (``previous=``).
Goals: solve_batch at most 1.5x the batched statics; currents_for median at most 40
forward solves, p99 at most 3x its median; tracking at most 10 forward solves per target.
"""

from __future__ import annotations

import argparse
import statistics
import time

import numpy as np

from catheter_prbm import Catheter


def median_us(function, repeats: int) -> float:
    for _ in range(max(1, repeats // 4)):  # warm caches and clocks before timing
        function()
    times = []
    for _ in range(repeats):
        start = time.perf_counter()
        function()
        times.append(time.perf_counter() - start)
    return 1e6 * statistics.median(times)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--repeats", type=int, default=2000)
    parser.add_argument("--targets", type=int, default=40)
    args = parser.parse_args()
    catheter = Catheter()
    rng = np.random.default_rng(0)
    limits = np.repeat([catheter.config.coil(n).max_current for n in catheter.coils], 3)
    currents = rng.uniform(-0.5, 0.5, 6) * limits
    state = catheter.solve(currents)  # compiles or loads the kernels
    statics = catheter.prbm.statics
    cold = median_us(lambda: catheter.solve(currents), args.repeats)
    warm = median_us(lambda: catheter.solve(currents, warm_start=state.angles), args.repeats)
    # the equilibrium with poses on this thread's buffer, set to the cold case
    kernel = statics.kernel("magnetic").single.call
    kernel.inputs[0][:] = 0.0
    # the kernel's parameters: [r, k] and the chain's geometry (L, L / E I, G J / E I, arc lengths)
    full = statics._with_geometry(catheter.prbm.parameters.to_vector())
    kernel.inputs[1][: full.size] = full
    kernel.inputs[1][full.size :] = state.load_columns
    raw = median_us(kernel, args.repeats)
    many = rng.uniform(-0.5, 0.5, (1000, 6)) * limits
    arrays = catheter._base_loads + many @ catheter._per_ampere
    p = catheter.prbm.parameters.to_vector()
    batch_api = median_us(lambda: catheter.solve_batch(many), 7) / len(many)
    batch_raw = median_us(lambda: statics.solve_batch(arrays, p), 7) / len(many)
    mapping = {"coil1": currents[:3], "coil2": currents[3:]}
    named = median_us(lambda: catheter.solve(mapping), args.repeats)
    jacobian = median_us(lambda: catheter.actuation_jacobian(state), args.repeats // 10)
    targets = [
        catheter.solve(rng.uniform(-0.6, 0.6, 6) * limits).tip_position for _ in range(args.targets)
    ]
    catheter.currents_for(targets[0])  # builds the NLP once
    times, reached = [], 0
    for target in targets:
        start = time.perf_counter()
        result = catheter.currents_for(target)
        times.append(time.perf_counter() - start)
        reached += result.reached
    # tracking: 100 targets 0.1 mm apart along a line from a reachable one
    path = [targets[1] + np.array([1e-4, -5e-5, 0.0]) * i for i in range(100)]
    previous = catheter.currents_for(path[0])
    tracking, tracked = [], 0
    for target in path[1:]:
        start = time.perf_counter()
        previous = catheter.currents_for(target, previous=previous)
        tracking.append(time.perf_counter() - start)
        tracked += previous.reached
    print(f"actuated PRBM: {catheter.prbm.chain.n_dofs} revolutes, {len(catheter.coils)} coil sets")
    print(f"  forward solve, cold (array currents):  {cold:8.1f} us")
    print(f"  forward solve, cold (named currents):  {named:8.1f} us")
    print(f"  forward solve, warm start:             {warm:8.1f} us")
    print(f"  compiled equilibrium kernel alone:     {raw:8.1f} us (cold case)")
    print(f"  actuation Jacobian:                    {jacobian:8.1f} us")
    print(
        f"  solve_batch of 1000, per case:         {batch_api:8.2f} us "
        f"({batch_api / batch_raw:.2f} x the batched statics, {batch_raw:.2f} us)"
    )
    forward = cold * 1e-6
    median = statistics.median(times)
    p99 = float(np.percentile(times, 99))
    print(
        f"  currents_for, median of {len(targets)}:          {1e3 * median:8.2f} ms"
        f" = {median / forward:.0f} forward solves; p99 {p99 / median:.1f} x the median"
        f" ({reached}/{len(targets)} reached to 1e-8 m)"
    )
    track = statistics.median(tracking)
    print(
        f"  tracking 99 targets (previous=), median: {1e3 * track:6.2f} ms"
        f" = {track / forward:.0f} forward solves ({tracked}/{len(tracking)} reached)"
    )


if __name__ == "__main__":
    main()
