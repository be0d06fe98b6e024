"""Speed of this tree against an earlier commit, in one run (budget: at most 1.3x).

Run: ``python benchmarks/before_after.py [--before REV] [--rounds N] [--cases N]``, from a git
clone (the earlier tree is taken with ``git archive``). Each round runs ``_speed_probe.py``
once on the earlier tree and once on this one, alternating, each in a fresh process with its
own compile cache, on the same parameters (this tree's packaged default identification) and
the same seeded cases:

- batched spatial statics per case (``PrbmStatics.solve_batch``, random Table IV loads turned
  to random azimuths, without and with torsion joints);
- one ``Catheter.solve`` under random coil currents (torsion on, the control-loop call).

Figures are medians over the rounds of each process's median; the ratio is this / before.
The default earlier commit is the last one before the axisymmetric joints.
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
BEFORE_AXISYMMETRIC_JOINTS = "f8684ad"


def probe(source: Path, cache: Path, cases: int, repeats: int) -> dict[str, float]:
    environment = {**os.environ, "PYTHONPATH": str(source), "CATHETER_PRBM_CACHE": str(cache)}
    parameters = ROOT / "src" / "catheter_prbm" / "data" / "default_params.json"
    command = [sys.executable, str(HERE / "_speed_probe.py"), str(parameters), str(cases)]
    output = subprocess.run(
        [*command, str(repeats)], env=environment, check=True, capture_output=True, text=True
    ).stdout
    return json.loads(output.strip().splitlines()[-1])


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument(
        "--before", default=BEFORE_AXISYMMETRIC_JOINTS, help="earlier commit (default: %(default)s)"
    )
    parser.add_argument("--rounds", type=int, default=5)
    parser.add_argument("--cases", type=int, default=1000)
    parser.add_argument("--repeats", type=int, default=5, help="timings per process")
    args = parser.parse_args()
    with tempfile.TemporaryDirectory(prefix="catheter-prbm-before-") as scratch:
        base = Path(scratch)
        trees = {"before": earlier_source(args.before, base), "this": ROOT / "src"}
        samples: dict[str, dict[str, list[float]]] = {name: {} for name in trees}
        for round_number in range(args.rounds):
            for name, source in trees.items():
                figures = probe(source, base / f"cache-{name}", args.cases, args.repeats)
                for key, value in figures.items():
                    samples[name].setdefault(key, []).append(value)
            print(f"round {round_number + 1}/{args.rounds} done", file=sys.stderr, flush=True)
    print(f"this tree vs {args.before}: medians of {args.rounds} alternating rounds, per call")
    for key in samples["this"]:
        before = statistics.median(samples["before"][key])
        this = statistics.median(samples["this"][key])
        print(
            f"  {key:38s} before {1e6 * before:7.2f} us   this {1e6 * this:7.2f} us   "
            f"ratio {this / before:5.2f}"
        )


if __name__ == "__main__":
    main()
