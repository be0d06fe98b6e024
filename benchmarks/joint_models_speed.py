"""Cost of the axisymmetric joints: rotation-vector vs the earlier gimbal chain, in one run.

Run: ``python benchmarks/joint_models_speed.py [--cases N] [--repeats R]``. For each joint
model (with and without torsion) on the default identified parameters:

- batched spatial statics per case: ``PrbmStatics.solve_batch`` over N random load cases
  (Table IV ranges, both signs, one component per case, turned to a random azimuth);
- the same cases, one compiled Newton pass each from the unloaded state (no continuation,
  no Python bookkeeping: the kernels alone, the steadiest of these figures);
- one ``Catheter.solve`` under random coil currents (the control-loop call, torsion on).

Figures are medians of R repetitions measured in this one run, with the ratio rotation-vector /
gimbal (budget: at most 1.3x). Compare ratios from one run only: the machines are
noisy.
"""

from __future__ import annotations

import argparse
import statistics
from functools import partial

import numpy as np

from catheter_prbm import Catheter, default_config, table_iv
from catheter_prbm.actuation import default_parameters
from catheter_prbm.identify.validate import turned
from catheter_prbm.prbm import PrbmModel
from catheter_prbm.prbm.joints import joint_model
from prbm_speed import median_s, random_cases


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
    # Build and warm every model first, then time them interleaved, repetition by repetition,
    # so that a slow spell of the machine hits all of them alike.
    batch_work = {}
    pass_work = {}
    solve_work = {}
    for joint_type in ("gimbal", "rotation-vector"):
        for torsion in (False, True):
            model = PrbmModel(
                config, parameters, topology=topology, joint=joint_model(True, torsion, joint_type)
            )
            arrays = np.array([model.loads_array(case).ravel() for case in cases])
            p = model.parameters.to_vector()
            model.statics.solve_batch(arrays[:64], p)  # compile / load first
            statics = model.statics
            batch_work[joint_type, torsion] = partial(statics.solve_batch, arrays, p)
            zero = np.zeros((len(cases), statics.n_dofs))
            # the kernel's inputs: [r, k], the chain's geometry, then the combined load columns
            full = statics._with_geometry(p)
            loads = statics.combined_loads(arrays, None, len(cases))
            inputs = np.hstack([np.broadcast_to(full, (len(cases), full.size)), loads])
            pass_work[joint_type, torsion] = partial(
                statics._evaluate, statics.kernel("world"), zero, inputs
            )
        catheter = Catheter(joint=joint_model(True, True, joint_type))
        catheter.solve(currents[0])
        solve_work[joint_type] = lambda c=catheter: [c.solve(vector) for vector in currents]
    batch_samples: dict[tuple[str, bool], list[float]] = {key: [] for key in batch_work}
    pass_samples: dict[tuple[str, bool], list[float]] = {key: [] for key in pass_work}
    solve_samples: dict[str, list[float]] = {key: [] for key in solve_work}
    for _ in range(args.repeats):
        for key, work in batch_work.items():
            batch_samples[key].append(median_s(work, 1) / len(cases))
        for key, work in pass_work.items():
            pass_samples[key].append(median_s(work, 1) / len(cases))
        for name, work in solve_work.items():
            solve_samples[name].append(median_s(work, 1) / len(currents))
    batch = {key: statistics.median(values) for key, values in batch_samples.items()}
    newton = {key: statistics.median(values) for key, values in pass_samples.items()}
    single = {key: statistics.median(values) for key, values in solve_samples.items()}
    for title, figures in (
        (f"batched spatial statics, {len(cases)} Table IV cases at random azimuths", batch),
        ("one compiled Newton pass, same cases", newton),
    ):
        print(f"{title}, per case:")
        for torsion in (False, True):
            g, r = figures["gimbal", torsion], figures["rotation-vector", torsion]
            label = "with torsion   " if torsion else "without torsion"
            print(
                f"  {label}  gimbal {1e6 * g:7.2f} us   rotation-vector {1e6 * r:7.2f} us   "
                f"ratio {r / g:5.2f}"
            )
    g, r = single["gimbal"], single["rotation-vector"]
    print(
        f"one Catheter.solve (random currents; median of {args.repeats} means of "
        f"{len(currents)} calls):\n"
        f"  gimbal {1e6 * g:7.2f} us   rotation-vector {1e6 * r:7.2f} us   ratio {r / g:5.2f}"
    )


if __name__ == "__main__":
    main()
