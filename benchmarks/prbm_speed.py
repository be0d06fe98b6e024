"""Time per PRBM equilibrium (4 joints, Table III) and the speed-up over the rod reference.

Run: ``python benchmarks/prbm_speed.py [--cases N] [--repeats R]``. Load cases are drawn at
random (seeded) from the component ranges of Table II (planar) and Table IV (spatial, both
signs), one component per case, each solved from the unloaded state. Figures are medians
measured in this one run; compare ratios from the same run only (the machines are noisy).

Reported per model:
- one call from Python on the first case only (a direct Newton case, no continuation):
  ``PrbmModel.solve`` (load parsing, compiled Newton, poses) and the bare compiled equilibrium
  through its buffer (``PrbmStatics.newton_pass``); ``floor_ratios.py`` times the whole case mix;
- batched: ``PrbmStatics.solve_batch`` over all cases, per case (includes stability checks
  and any continuation), the median of the repeats divided by the number of cases (a mean
  over the cases);
- the rod reference on the same cases, the mean per case, and the ratio of the means rod /
  batched PRBM.
"""

from __future__ import annotations

import argparse
import statistics
import time
from collections.abc import Callable

import numpy as np

from catheter_prbm import LoadGrid, PointLoad, RodModel, default_config, table_ii, table_iv
from catheter_prbm.prbm import PrbmModel


def median_s(function: Callable[[], object], repeats: int) -> float:
    times = []
    for _ in range(repeats):
        start = time.perf_counter()
        function()
        times.append(time.perf_counter() - start)
    return statistics.median(times)


def random_cases(
    config, grid: LoadGrid, count: int, both_signs: bool, seed: int, seed_force: float
):
    """One component per case; compressive tip loads get the paper's lateral seed force [N]
    (without it the straight column beyond its Euler load has no stable neighbour to follow)."""
    rng = np.random.default_rng(seed)
    lateral = PointLoad.at(config, "tip", force=(seed_force, 0.0, 0.0))
    cases = []
    for _ in range(count):
        item = grid.ranges[rng.integers(len(grid.ranges))]
        low, high = sorted((item.start, item.stop))
        value = rng.uniform(low, high) * (rng.choice((-1.0, 1.0)) if both_signs else 1.0)
        vector = [0.0, 0.0, 0.0]
        vector[{"x": 0, "y": 1, "z": 2}[item.axis]] = value
        key = "force" if item.quantity == "force" else "moment"
        extra = item.extra
        if item.at == "tip" and item.axis == "z" and value < 0 and not extra:
            extra = (lateral,)
        cases.append((PointLoad.at(config, item.at, **{key: vector}), *extra))
    return cases


def bench(label: str, model: PrbmModel, rod: RodModel, cases, repeats: int) -> None:
    config = model.config
    statics = model.statics
    arrays = np.array([model.loads_array(case).ravel() for case in cases])
    p = model.parameters.to_vector()
    zero = np.zeros(statics.n_dofs)
    model.solve(cases[0])
    rod.solve(cases[0])

    single_api = median_s(lambda: model.solve(cases[0]), 200 * repeats)
    single_raw = median_s(lambda: statics.newton_pass(zero, p, arrays[0]), 200 * repeats)
    batch = median_s(lambda: statics.solve_batch(arrays, p), repeats) / len(cases)
    result = statics.solve_batch(arrays, p)
    rod_times = []
    worst = 0.0
    for index, case in enumerate(cases):
        start = time.perf_counter()
        solution = rod.solve(case)
        rod_times.append(time.perf_counter() - start)
        for i, point in enumerate(model.chain.points):
            error = np.linalg.norm(result.positions[index, i] - solution.position(point.s))
            worst = max(worst, error / config.length)
    rod_case = statistics.fmean(rod_times)
    print(f"{label} PRBM, {model.chain.n_joints} joints, {statics.n_dofs} revolutes")
    print(f"  one call on case 0 (direct), PrbmModel.solve: {1e6 * single_api:9.2f} us")
    print(f"  one call on case 0, compiled equilibrium:     {1e6 * single_raw:9.2f} us")
    print(
        f"  batched over {len(cases)} cases, mean per case:     {1e6 * batch:9.2f} us "
        f"({int(result.continued.sum())} needed continuation, {len(result.failed)} failed)"
    )
    print(f"  rod reference, same cases, mean per case:     {1e6 * rod_case:9.2f} us")
    print(f"  speed-up rod / batched PRBM (means):          {rod_case / batch:9.0f} x")
    print(f"  Table III PRBM vs rod, worst point:  {worst:9.2e} L")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--cases", type=int, default=1000)
    parser.add_argument("--repeats", type=int, default=7)
    args = parser.parse_args()
    # here, not at the top: before_after.py's probe imports this module's case generator into
    # older trees, which have no joint types
    from catheter_prbm.prbm.joints import joint_model

    config = default_config()
    rod = RodModel(config)
    for label, spatial, grid, both in (
        ("planar", False, table_ii(config), False),
        ("spatial", True, table_iv(config), True),
    ):
        cases = random_cases(config, grid, args.cases, both, seed=1, seed_force=1e-3)
        bench(
            label,
            PrbmModel(config, joint=joint_model(spatial, False, "rotation-vector")),
            rod,
            cases,
            args.repeats,
        )


if __name__ == "__main__":
    main()
