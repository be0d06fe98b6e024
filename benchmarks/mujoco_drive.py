"""Cost of coil actuation in MuJoCo: time per simulation step of the packaged MJCF (default
catheter, torsion joints) with and without catheter_prbm.mujoco.CoilDrive.

Run: ``python benchmarks/mujoco_drive.py [--steps N] [--repeats R]``. Medians of R runs of N
steps from this one run, in microseconds per step:
- ``mj_step`` alone (MuJoCo's own springs, no coil torques);
- ``CoilDrive.step`` (mj_step1, the drive's forces, mj_step2) under constant currents;
- ``mj_step`` inside ``CoilDrive.installed`` (the passive-force callback);
- ``CoilDrive.forces`` alone (coil torques and twist correction at a bent pose);
and the ratio of each to ``mj_step`` alone. Also the steps and seconds ``CoilDrive.rest``
takes from straight to rest under 0.3 A.
"""

from __future__ import annotations

import argparse
import statistics
import time

import mujoco
import numpy as np

from catheter_prbm.descriptions import MJCF_PATH
from catheter_prbm.mujoco import CoilDrive

CURRENTS = {"coil1": (0.3, 0.0, 0.0), "coil2": (0.0, 0.2, 0.0)}


def per_step_us(run, steps: int, repeats: int) -> float:
    run(max(1, steps // 10))  # warm up
    times = []
    for _ in range(repeats):
        start = time.perf_counter()
        run(steps)
        times.append((time.perf_counter() - start) / steps)
    return 1e6 * statistics.median(times)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--steps", type=int, default=2000)
    parser.add_argument("--repeats", type=int, default=7)
    args = parser.parse_args()
    model = mujoco.MjModel.from_xml_path(MJCF_PATH)
    drive = CoilDrive(model)
    data = mujoco.MjData(model)

    def bare(n: int) -> None:
        for _ in range(n):
            mujoco.mj_step(model, data)

    def driven(n: int) -> None:
        drive.step(data, CURRENTS, n)

    def callback(n: int) -> None:
        with drive.installed(CURRENTS):
            for _ in range(n):
                mujoco.mj_step(model, data)

    drive.step(data, CURRENTS, 3000)  # a bent pose for the forces alone
    vector = drive.current_vector(CURRENTS)

    def forces(n: int) -> None:
        for _ in range(n):
            drive.forces(data, vector)

    rows = [
        ("mj_step alone", per_step_us(bare, args.steps, args.repeats)),
        ("CoilDrive.step", per_step_us(driven, args.steps, args.repeats)),
        ("mj_step in installed()", per_step_us(callback, args.steps, args.repeats)),
        ("CoilDrive.forces alone", per_step_us(forces, args.steps, args.repeats)),
    ]
    base = rows[0][1]
    print(f"{'per step':<26} {'median [us]':>12} {'/ mj_step':>10}")
    for label, value in rows:
        print(f"{label:<26} {value:12.1f} {value / base:10.1f}")
    rest = mujoco.MjData(model)
    start = time.perf_counter()
    steps = drive.rest(rest, CURRENTS)
    seconds = time.perf_counter() - start
    print(f"rest from straight under {CURRENTS}: {steps} steps, {seconds:.2f} s")
    print(f"tip at rest [mm]: {np.round(1e3 * rest.site('tip').xpos, 4)}")


if __name__ == "__main__":
    main()
