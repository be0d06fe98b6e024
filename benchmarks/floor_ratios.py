"""The planar PRBM statics against the floor (``_floor.py``: a hand-written numba Newton for the
same residual, acceptance and continuation), measured in one run.

Run: ``python benchmarks/floor_ratios.py [--cases N] [--singles M] [--repeats R]``.

Cases: N random Table II-range cases (one component per case, seeded; compressive tip loads
with the paper's 1 mN lateral seed), and Table II's own 30 cases. The floor and the package are
first checked to give the same angles (1e-10 rad) and the same failures on every case.

Printed, each as the package's figure, the floor's, and their ratio:
- batch of N, per case: ``PrbmStatics.solve_batch`` vs the floor's loop over the cases;
- batch of Table II's 30, per case;
- one call per case, ``PrbmModel.solve(loads)`` (load parsing, compiled Newton, stability,
  poses; continuation where the direct root is not accepted) vs one call of the floor from
  Python, over M of the N cases, as the mean per call of the direct and of the continued cases
  (each case's time is the median of R calls). The package's solution builds its attributes
  when read: these rows read the angles, as the floor returns them; one more row reads the
  poses, stability and residual as well (work the floor does not do).
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
import _floor
from catheter_prbm import default_config, table_ii
from catheter_prbm.prbm import PrbmModel
from catheter_prbm.prbm.joints import Planar
from prbm_speed import median_s, random_cases


def batch_ratio(model, cases, repeats: int) -> tuple[float, float, int]:
    arrays = np.array([model.loads_array(case) for case in cases])
    _floor.check(model, arrays)
    fixed, loads = _floor.problem(model, arrays)
    p = model.parameters.to_vector()
    package = median_s(lambda: model.statics.solve_batch(arrays, p), repeats) / len(cases)
    floor = median_s(lambda: _floor.solve_batch(*fixed, *loads), repeats) / len(cases)
    continued = int(model.statics.solve_batch(arrays, p).continued.sum())
    return package, floor, continued


def row(label: str, package: float, floor: float) -> None:
    print(f"  {label:<44} {1e6 * package:9.2f} us {1e6 * floor:9.2f} us {package / floor:7.2f}")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--cases", type=int, default=1000)
    parser.add_argument("--singles", type=int, default=200)
    parser.add_argument("--repeats", type=int, default=7)
    args = parser.parse_args()
    config = default_config()
    model = PrbmModel(config, joint=Planar())
    cases = random_cases(config, table_ii(config), args.cases, False, seed=1, seed_force=1e-3)
    table = table_ii(config).cases(config)
    print(f"planar PRBM, {model.chain.n_joints} joints; package vs floor, same run")
    print(f"  {'figure':<44} {'package':>12} {'floor':>12} {'ratio':>7}")
    package, floor, continued = batch_ratio(model, cases, args.repeats)
    row(f"batch of {len(cases)} ({continued} continued), per case", package, floor)
    package, floor, continued = batch_ratio(model, table, 5 * args.repeats)
    row(f"batch of Table II's {len(table)} ({continued} continued), per case", package, floor)
    arrays = np.array([model.loads_array(case) for case in cases[: args.singles]])
    fixed, (fx, fz, my) = _floor.problem(model, arrays)
    continued = model.statics.solve_batch(arrays, model.parameters.to_vector()).continued
    times: dict[bool, list[tuple[float, float]]] = {False: [], True: []}
    posed: list[float] = []  # direct cases, angles and every point's pose read
    for i, case in enumerate(cases[: args.singles]):
        model.solve(case)
        # the angles read, as the floor returns them (a solution builds what is read)
        package = median_s(lambda case=case: model.solve(case).angles, args.repeats)
        floor = median_s(lambda i=i: _floor.solve_case(*fixed, fx[i], fz[i], my[i]), args.repeats)
        times[bool(continued[i])].append((package, floor))
        if not continued[i]:
            posed.append(median_s(lambda case=case: read_all(model.solve(case)), args.repeats))
    for kind, label in ((False, "direct"), (True, "continued")):
        if times[kind]:
            package = float(np.mean([t[0] for t in times[kind]]))
            floor = float(np.mean([t[1] for t in times[kind]]))
            row(f"one PrbmModel.solve, {len(times[kind])} {label} cases, mean", package, floor)
    if posed:
        floor = float(np.mean([t[1] for t in times[False]]))
        row("  the same direct cases, poses read too", float(np.mean(posed)), floor)


def read_all(solution) -> None:
    """Read what a caller may: angles, positions, rotations, stability, residual."""
    _ = (solution.angles, solution.positions, solution.rotations, solution.stability)
    _ = solution.residual


if __name__ == "__main__":
    main()
