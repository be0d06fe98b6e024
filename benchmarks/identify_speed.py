"""Wall time of the identification, this tree against an earlier commit, in one run.

Run: ``python benchmarks/identify_speed.py [--before REV] [--rounds N] [--joints N ...]``, from
a git clone (the earlier tree is taken with ``git archive``). For each number of joints, each
round runs one fresh process per tree, alternating; a process identifies once to warm its
compile cache (kept per tree across rounds) and its rod, then times ``identify`` on the
default catheter (seed 0; the library call behind ``catheter-prbm identify``, without the
validation and the report). Figures: the median over rounds of each process's time, the ratio
this / before, and how many of each run's IPOPT refinements met their convergence test.

The default earlier commit is the last one before the identification's stages were made to
converge (IPOPT on the epigraph form, the layout searched at every n).
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import tempfile
from pathlib import Path

from _earlier import earlier_source

HERE = Path(__file__).resolve().parent
ROOT = HERE.parent
BEFORE = "b5450b2"

PROBE = r"""
import dataclasses, json, sys, time
from catheter_prbm import RodModel, default_config
from catheter_prbm.identify import identify
joints = int(sys.argv[1])
config = default_config()
config = dataclasses.replace(config, identify=dataclasses.replace(config.identify, joints=joints))
rod = RodModel(config)
identify(config, rod=rod)  # warm: compiled kernels, rod reference kernels
clock = time.perf_counter()
result = identify(config, rod=rod)
seconds = time.perf_counter() - clock
runs = [item for stage in result.stages for item in stage.ipopt]
converged = sum(1 for item in runs if item.get("return_status") == "Solve_Succeeded")
print(json.dumps({"seconds": seconds, "converged": converged, "runs": len(runs),
                  "layout": list(result.layout.layout),
                  "parameters": list(result.parameters.to_vector())}))
"""


def probe(source: Path, cache: Path, joints: int) -> dict[str, object]:
    environment = {
        **os.environ,
        "PYTHONPATH": str(source),
        "CATHETER_PRBM_CACHE": str(cache),
        "CATHETER_PRBM_WARMUP": "0",
    }
    output = subprocess.run(
        [sys.executable, "-c", PROBE, str(joints)],
        env=environment,
        check=True,
        capture_output=True,
        text=True,
    ).stdout
    return dict(json.loads(output.strip().splitlines()[-1]))


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--before", default=BEFORE, help="earlier commit (default: %(default)s)")
    parser.add_argument("--rounds", type=int, default=5)
    parser.add_argument("--joints", type=int, nargs="+", default=[4, 8])
    args = parser.parse_args()
    with tempfile.TemporaryDirectory(prefix="catheter-prbm-identify-") as scratch:
        base = Path(scratch)
        trees = {"before": earlier_source(args.before, base), "this": ROOT / "src"}
        print(f"identify, warm: this tree against {args.before}, {args.rounds} rounds")
        for joints in args.joints:
            times: dict[str, list[float]] = {name: [] for name in trees}
            last: dict[str, dict[str, object]] = {}
            for round_ in range(args.rounds):
                for name, source in trees.items():
                    result = probe(source, base / f"cache-{name}", joints)
                    times[name].append(float(str(result["seconds"])))
                    last[name] = result
                    print(
                        f"  n = {joints}, round {round_ + 1}, {name}: {result['seconds']:.2f} s",
                        file=sys.stderr,
                    )
            before, this = (statistics.median(times[name]) for name in ("before", "this"))
            ratio = this / before
            print(f"--joints {joints}: before {before:.2f} s, this {this:.2f} s, ratio {ratio:.2f}")
            for name in trees:
                info = last[name]
                print(
                    f"  {name}: IPOPT runs converged {info['converged']} of {info['runs']}, "
                    f"layout {tuple(info['layout'])}"
                )


if __name__ == "__main__":
    main()
