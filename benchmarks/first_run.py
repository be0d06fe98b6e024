"""First runs against warm ones: ``identify`` and ``deflect --model rod``.

Run: ``python benchmarks/first_run.py [--rounds 2] [--skip-identify]``.

Each round runs, as fresh processes of the installed ``catheter-prbm`` command, the command
on empty caches (a new ``CATHETER_PRBM_CACHE`` for the compiled C of the statics, a new
matplotlib cache) and then the same command again on the caches the first run filled (warm).
Wall times, medians over the rounds, and the ratio first / warm of the medians measured in the
same run. The goals: ``identify`` at most 2x, ``deflect --model rod`` at most 1.5x (its
kernels come built with the package: nothing to compile).
"""

from __future__ import annotations

import argparse
import os
import statistics
import subprocess
import tempfile
import time
from pathlib import Path

DEFLECT = ["deflect", "--model", "rod", "--force", "tip", "0.003", "0", "-0.002"]


def _run(arguments: list[str], caches: Path, out: Path) -> float:
    env = {
        **os.environ,
        "CATHETER_PRBM_CACHE": str(caches / "prbm"),
        "MPLCONFIGDIR": str(caches / "matplotlib"),
    }
    command = ["catheter-prbm", *arguments]
    if arguments[0] == "identify":
        command += ["--out", str(out)]
    clock = time.perf_counter()
    subprocess.run(command, env=env, check=True, capture_output=True, timeout=1800)
    return time.perf_counter() - clock


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--rounds", type=int, default=2)
    parser.add_argument("--skip-identify", action="store_true")
    args = parser.parse_args()
    commands = {"deflect --model rod": DEFLECT}
    if not args.skip_identify:
        commands["identify"] = ["identify"]
    times: dict[str, dict[str, list[float]]] = {
        name: {"first": [], "warm": []} for name in commands
    }
    with tempfile.TemporaryDirectory() as scratch:
        for round_ in range(args.rounds):
            for name, arguments in commands.items():
                caches = Path(scratch) / f"caches-{name.split()[0]}-{round_}"
                out = Path(scratch) / f"out-{round_}"
                times[name]["first"].append(_run(arguments, caches, out))
                times[name]["warm"].append(_run(arguments, caches, out))
                print(
                    f"round {round_ + 1}: {name}: first {times[name]['first'][-1]:.1f} s, "
                    f"warm {times[name]['warm'][-1]:.1f} s",
                    flush=True,
                )
    goals = {"identify": 2.0, "deflect --model rod": 1.5}
    print(f"\nmedians of {args.rounds} rounds")
    print("| command | first (empty caches) [s] | warm [s] | first / warm | goal |")
    print("|---|---|---|---|---|")
    for name, pair in times.items():
        first = statistics.median(pair["first"])
        warm = statistics.median(pair["warm"])
        print(f"| {name} | {first:.1f} | {warm:.1f} | {first / warm:.2f} | {goals[name]:g} |")


if __name__ == "__main__":
    main()
