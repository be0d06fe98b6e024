"""Cost of the axisymmetric joints: rotation-vector vs the earlier gimbal chain, in one run.

Run: ``python benchmarks/joint_models_speed.py [--cases N] [--repeats R]``. For each joint
model (with and without torsion) on the default identified parameters:

- batched spatial statics per case: ``PrbmStatics.solve_arrays`` over N random load cases
  (Table IV ranges, both signs, one component per case, turned to a random azimuth);
- one ``Catheter.solve`` under random coil currents (the control-loop call, torsion on).

Figures are medians of R repetitions measured in this one run, with the ratio rotation-vector /
gimbal (issue 9's budget: at most 1.3x). Compare ratios from one run only: the machines are
noisy.
"""

from __future__ import annotations

import argparse
import statistics
import time
from collections.abc import Callable

import numpy as np

from catheter_prbm import Catheter, default_config, table_iv
from catheter_prbm.actuation import default_parameters
from catheter_prbm.identify.validate import turned
from catheter_prbm.prbm import PrbmModel
from prbm_speed import random_cases


def median_s(function: Callable[[], object], repeats: int) -> float:
    times = []
    for _ in range(repeats):
        start = time.perf_counter()
        function()
        times.append(time.perf_counter() - start)
    return statistics.median(times)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--cases", type=int, default=1000)
    parser.add_argument("--repeats", type=int, default=7)
    args = parser.parse_args()
    config = default_config()
    parameters, topology = default_parameters()
    rng = np.random.default_rng(4)
    cases = [
        turned(case, rng.uniform(0.0, 360.0))
        for case in random_cases(config, table_iv(config), args.cases, True, 1, 1e-3)
    ]
    currents = [rng.uniform(-0.3, 0.3, 6) for _ in range(200)]
    batch: dict[tuple[str, bool], float] = {}
    single: dict[str, float] = {}
    for joint_type in ("gimbal", "rotation-vector"):
        for torsion in (False, True):
            model = PrbmModel(config, parameters, True, torsion, topology, joint_type=joint_type)
            arrays = np.array([model.loads_array(case).ravel() for case in cases])
            p = model.parameters.to_vector()
            model.statics.solve_arrays(arrays[:64], p)  # compile / load first
            batch[joint_type, torsion] = median_s(
                lambda m=model, a=arrays, p=p: m.statics.solve_arrays(a, p), args.repeats
            ) / len(cases)
        catheter = Catheter(joint_type=joint_type)
        catheter.solve(currents[0])
        per_call = []
        for _ in range(args.repeats):
            start = time.perf_counter()
            for vector in currents:
                catheter.solve(vector)
            per_call.append((time.perf_counter() - start) / len(currents))
        single[joint_type] = statistics.median(per_call)
    print(f"batched spatial statics, {len(cases)} Table IV cases at random azimuths, per case:")
    for torsion in (False, True):
        g, r = batch["gimbal", torsion], batch["rotation-vector", torsion]
        label = "with torsion   " if torsion else "without torsion"
        print(
            f"  {label}  gimbal {1e6 * g:7.2f} us   rotation-vector {1e6 * r:7.2f} us   "
            f"ratio {r / g:5.2f}"
        )
    g, r = single["gimbal"], single["rotation-vector"]
    print(
        f"one Catheter.solve (random currents, median of {len(currents)}-call means):\n"
        f"  gimbal {1e6 * g:7.2f} us   rotation-vector {1e6 * r:7.2f} us   ratio {r / g:5.2f}"
    )


if __name__ == "__main__":
    main()
