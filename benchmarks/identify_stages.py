"""PSO then IPOPT against PSO alone in the same wall time, on the default identification.

Run: ``python benchmarks/identify_stages.py``. First the default run (PSO, then IPOPT from the
best candidates) is timed; then PSO alone (``identify.ipopt.candidates = 0``) is given as many
iterations as fit in that same wall time (calibrated from a PSO-only run with the default
iterations). Printed: (2a) per stage and the validation RMS errors of both, from this one run.
"""

from __future__ import annotations

import dataclasses
import time

from catheter_prbm import RodModel, default_config
from catheter_prbm.config import IpoptSpec
from catheter_prbm.identify import identify
from catheter_prbm.identify.validate import validate_with_baseline


def run(config, rod):
    start = time.perf_counter()
    result = identify(config, rod=rod)
    seconds = time.perf_counter() - start
    validation, _ = validate_with_baseline(config, result.parameters, result.topology, rod)
    return result, seconds, validation.metrics()


def show(label, result, seconds, metrics):
    stages = ", ".join(f"{s.point} {s.objective:.5f}" for s in result.stages)
    print(f"{label}: {seconds:6.1f} s; (2a) per stage: {stages}")
    print(
        "    validation RMS position [L]: "
        + ", ".join(f"{name} {row['position_rms_L']:.3e}" for name, row in metrics.items())
    )


def main() -> None:
    config = default_config()
    rod = RodModel(config)
    identify(config, rod=rod)  # compile and warm up outside the timings
    both = run(config, rod)
    pso_only = dataclasses.replace(config.identify, ipopt=IpoptSpec(candidates=0))
    # PSO time is not proportional to iterations (warm starts, continuation): calibrate twice.
    iterations = config.identify.pso.iterations
    for _ in range(3):
        same_time = dataclasses.replace(
            pso_only, pso=dataclasses.replace(pso_only.pso, iterations=iterations)
        )
        alone = run(dataclasses.replace(config, identify=same_time), rod)
        if abs(alone[1] / both[1] - 1.0) < 0.1:
            break
        iterations = max(1, round(iterations * both[1] / alone[1]))
    print(f"default settings: PSO {config.identify.pso}, IPOPT {config.identify.ipopt}")
    show("PSO then IPOPT              ", *both)
    show(f"PSO alone, {iterations:4d} iterations ", *alone)
    better = both[0].stages[-1].objective < alone[0].stages[-1].objective
    print(
        f"final-stage (2a): PSO+IPOPT {'lower' if better else 'NOT lower'} than PSO alone "
        f"({both[0].stages[-1].objective:.5f} vs {alone[0].stages[-1].objective:.5f})"
    )


if __name__ == "__main__":
    main()
