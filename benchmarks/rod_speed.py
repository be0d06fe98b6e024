"""Time per rod solve and accuracy of the rod reference, on the default catheter.

Run: ``python benchmarks/rod_speed.py [--repeats N]``. Prints medians over repeated solves,
measured in this one run (the machines are noisy: compare figures from the same run only), and
the position error of the default discretisation against a 16 times finer one. The last row
solves Table II on the installed C kernels.
"""

from __future__ import annotations

import argparse
import statistics
import time

import numpy as np

from catheter_prbm import PointLoad, RodModel, default_config, table_ii


def median_ms(function, repeats: int) -> float:
    times = []
    for _ in range(repeats):
        start = time.perf_counter()
        function()
        times.append(time.perf_counter() - start)
    return 1e3 * statistics.median(times)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--repeats", type=int, default=50)
    args = parser.parse_args()

    config = default_config()
    rod = RodModel(config)
    fine = RodModel(config, steps=16 * config.rod.steps)
    L = config.length

    in_plane = [
        PointLoad.at(config, "tip", force=(7e-3, 0.0, 0.0)),
        PointLoad.at(config, "coil1", moment=(0.0, 2e-4, 0.0)),
    ]
    spatial = [
        PointLoad.at(config, "coil1", force=(3e-3, -2e-3, 1e-3), moment=(1e-4, 0.5e-4, 0.2e-4)),
        PointLoad.at(config, "coil2", moment=(-0.5e-4, 1.5e-4, 0.0)),
        PointLoad.at(config, "tip", force=(2e-3, 4e-3, -3e-3)),
    ]
    cases = table_ii(config).cases(config)
    rod.solve(in_plane)  # load the kernels outside the timings

    print(
        f"rod reference, {config.rod.model}, {config.rod.steps} RK4 steps, median of {args.repeats}"
    )
    planar_ms = median_ms(lambda: rod.solve(in_plane), args.repeats)
    spatial_ms = median_ms(lambda: rod.solve(spatial), args.repeats)
    print(f"  in-plane solve (tip force + coil moment): {planar_ms:8.3f} ms")
    print(f"  3D solve (forces and moments, 3 points):  {spatial_ms:8.3f} ms")

    per_case = []
    errors = []
    for case in cases:
        per_case.append(median_ms(lambda case=case: rod.solve(case), max(3, args.repeats // 10)))
        coarse, reference = rod.solve(case), fine.solve(case)
        errors.append(
            max(
                np.linalg.norm(coarse.position(p) - reference.position(p))
                for p in ("coil1", "coil2", "tip")
            )
        )
    print(
        f"  Table II ({len(cases)} cases): median {statistics.median(per_case):.3f} ms per solve, "
        f"max {max(per_case):.3f} ms, sum {sum(per_case):.1f} ms"
    )
    print(
        f"  Table II accuracy vs {fine.steps} steps: max position error {max(errors) / L:.2e} L, "
        f"median {statistics.median(errors) / L:.2e} L"
    )

    buckled = [PointLoad.at(config, "tip", force=(1e-7, 0.0, -2.0 * config.tube.euler_load))]
    sol = rod.solve(buckled)
    buckled_ms = median_ms(lambda: rod.solve(buckled), 5)
    print(
        f"  post-buckling (2 P_E, 1e-7 N seed): {buckled_ms:8.3f} ms, "
        f"{sol.diagnostics['continuation_steps']} continuation steps"
    )
    print("goal: at most 2 ms per solve at 1e-8 L accuracy")

    times = []
    for _ in range(max(3, args.repeats // 10)):
        start = time.perf_counter()
        for case in cases:
            rod.solve(case)
        times.append(1e3 * (time.perf_counter() - start) / len(cases))
    print(f"  Table II per solve (the installed C kernels): {statistics.median(times):.3f} ms")


if __name__ == "__main__":
    main()
