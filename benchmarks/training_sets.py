"""Does richer training help on held-out loads? Table II alone against Table II plus combined
cases (``identify.combined``), in the xz-plane and in random bending planes.

Run: ``python benchmarks/training_sets.py [--joints 6] [--cases 30] [--layout 3 2 1]``.

Each training set identifies the default catheter (seed 0) on one fixed layout (the layout
search's choice for Table II alone, so that only the training differs) and is validated on
loads it never saw:

- Table IV, turned to 0, 15, ..., 90 deg (worst azimuth's RMS position error per point);
- 24 random coil-current cases (``validate_currents``, seed 0; torsion on);
- 40 combined cases of 3 Table IV components in random bending planes (seed 99).

Prints the RMS position errors [mm] per point and the identification's wall time.
"""

from __future__ import annotations

import argparse
import dataclasses
import time

import numpy as np

from catheter_prbm import RodModel, default_config
from catheter_prbm.config import CatheterConfig, CombinedSpec
from catheter_prbm.identify import identify
from catheter_prbm.identify.layout import topology_of
from catheter_prbm.identify.objective import pose_errors, rod_reference
from catheter_prbm.identify.plan import turned, validation_ranges
from catheter_prbm.identify.validate import plane_references, validate_currents, validate_planes
from catheter_prbm.prbm import PrbmModel
from catheter_prbm.prbm.joints import RotationVector


def held_out_combined(config: CatheterConfig, count: int = 40, seed: int = 99) -> list:
    """``count`` cases of 3 Table IV components (distinct ranges, random grid values), each
    turned by its own random azimuth."""
    grids = [item.loads(config) for item in validation_ranges(config)]
    rng = np.random.default_rng(seed)
    cases = []
    for _ in range(count):
        loads: list = []
        for index in rng.choice(len(grids), size=3, replace=False):
            case = grids[index][int(rng.integers(len(grids[index])))]
            loads += turned(case, float(rng.uniform(0.0, 360.0)))
        cases.append(tuple(loads))
    return cases


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--joints", type=int, default=6)
    parser.add_argument("--cases", type=int, default=30)
    parser.add_argument("--layout", type=int, nargs="+", default=[3, 2, 1])
    args = parser.parse_args()
    config = default_config()
    rod = RodModel(config)
    names = list(config.named_points)
    arc = [config.named_points[name] for name in names]
    references = plane_references(config, rod, arc)
    combined_cases = held_out_combined(config)
    combined_reference = rod_reference(rod, combined_cases, arc)
    topology = tuple(topology_of(config, tuple(args.layout)).items())
    sets = {
        "Table II": CombinedSpec(),
        f"+ {args.cases} combined, xz-plane": CombinedSpec(cases=args.cases),
        f"+ {args.cases} combined, random planes": CombinedSpec(cases=args.cases, planes=True),
    }
    print(f"n = {args.joints}, layout {args.layout}; RMS position error [mm] {' / '.join(names)}")
    for label, spec in sets.items():
        settings = dataclasses.replace(
            config,
            identify=dataclasses.replace(
                config.identify, joints=args.joints, topology=topology, combined=spec
            ),
        )
        start = time.perf_counter()
        result = identify(settings, rod=rod)
        seconds = time.perf_counter() - start
        planes = (
            validate_planes(
                config,
                result.parameters,
                result.topology,
                rod,
                joints=(RotationVector(),),
                references=references,
            )
            .rms("rotation-vector")
            .max(axis=0)
        )
        currents = validate_currents(config, result.parameters, result.topology, rod).metrics()
        model = PrbmModel(
            config, result.parameters, joint=RotationVector(), topology=result.topology
        )
        solved = model.solve_batch(combined_cases, on_failure="mask")
        e_x, _ = pose_errors(
            solved.positions, solved.rotations[..., 2], combined_reference, config.length
        )
        keep = np.ones(len(combined_cases), dtype=bool)
        keep[np.asarray(solved.failed, dtype=int)] = False
        combined = np.sqrt(np.mean((e_x[keep] * config.length) ** 2, axis=0))
        print(
            f"{label:34s} {seconds:6.1f} s | Table IV worst plane "
            + " / ".join(f"{1e3 * v:.4f}" for v in planes)
            + " | currents "
            + " / ".join(f"{1e3 * m['position_rms']:.4f}" for m in currents.values())
            + " | held-out combined 3D "
            + " / ".join(f"{1e3 * v:.4f}" for v in combined)
            + f" ({int((~keep).sum())} failed)",
            flush=True,
        )


if __name__ == "__main__":
    main()
