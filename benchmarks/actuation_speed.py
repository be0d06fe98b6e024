"""Time per forward solve and per currents_for of the actuated catheter (default, identified
PRBM: spatial chain with torsion, 12 revolutes).

Run: ``python benchmarks/actuation_speed.py [--repeats N]``. Medians from this one run:
- forward, cold: ``Catheter.solve(currents)`` from the unloaded state (Python call, array
  currents);
- forward, warm: the same with the previous solution's joint angles as the warm start (a
  control loop's situation);
- the compiled equilibrium kernel alone, for the share of Python overhead;
- ``currents_for`` of reachable targets (forward images of random currents), and its final
  forward solve included.
Goals: forward at most 50 us, inverse at most 5 ms.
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
    # equilibrium with poses, on this thread's buffers (inputs of the last solve)
    kernel = catheter.prbm.statics.kernel("magnetic").single.call
    cold = median_us(lambda: catheter.solve(currents), args.repeats)
    warm = median_us(lambda: catheter.solve(currents, warm_start=state.angles), args.repeats)
    raw = median_us(kernel, args.repeats)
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
    print(f"actuated PRBM: {catheter.prbm.chain.n_dofs} revolutes, {len(catheter.coils)} coil sets")
    print(f"  forward solve, cold (array currents):  {cold:8.1f} us")
    print(f"  forward solve, cold (named currents):  {named:8.1f} us")
    print(f"  forward solve, warm start:             {warm:8.1f} us")
    print(f"  compiled equilibrium kernel alone:     {raw:8.1f} us")
    print(f"  actuation Jacobian:                    {jacobian:8.1f} us")
    median_ms = 1e3 * statistics.median(times)
    print(
        f"  currents_for, median of {len(targets)}:          {median_ms:8.2f} ms"
        f" (max {1e3 * max(times):.2f} ms; {reached}/{len(targets)} reached to 1e-8 m)"
    )


if __name__ == "__main__":
    main()
