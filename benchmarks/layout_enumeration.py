"""Does the layout descent find the best layout? Every layout of n joints with at least one joint
per interval, each identified in full (``identify.topology``), against the descent's choice.

Run: ``python benchmarks/layout_enumeration.py [--joints 8]``.

Prints every layout's final-stage (2a) (the training objective, Table II) and its Table IV RMS
position errors (xz-plane), best first, then the layout the search (``identify.layout =
"search"``) chose and its rank in the enumeration.
"""

from __future__ import annotations

import argparse
import dataclasses
import itertools
import time

from catheter_prbm import RodModel, default_config
from catheter_prbm.identify import identify
from catheter_prbm.identify.layout import topology_of
from catheter_prbm.identify.validate import validate


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--joints", type=int, default=8)
    args = parser.parse_args()
    config = default_config()
    rod = RodModel(config)
    n = args.joints
    layouts = [
        (a, b, n - a - b) for a, b in itertools.product(range(1, n), repeat=2) if n - a - b >= 1
    ]
    rows = []
    start = time.perf_counter()
    for layout in layouts:
        topology = tuple(topology_of(config, layout).items())
        spec = dataclasses.replace(config.identify, topology=topology, layout="auto")
        result = identify(dataclasses.replace(config, identify=spec), joints=n, rod=rod)
        metrics = validate(config, result.parameters, result.topology, rod).metrics()
        table_iv = [1e3 * m["position_rms"] for m in metrics.values()]
        rows.append((result.stages[-1].objective, layout, table_iv))
        print(f"{layout}: (2a) {rows[-1][0]:.5f}", flush=True)
    enumeration = time.perf_counter() - start
    rows.sort()
    print(f"\n{len(layouts)} layouts of n = {n} in full, {enumeration:.0f} s; best first:")
    for objective, layout, table_iv in rows:
        errors = " / ".join(f"{v:.3f}" for v in table_iv)
        print(f"  {layout}: (2a) {objective:.5f}, Table IV RMS [mm] {errors}")
    start = time.perf_counter()
    spec = dataclasses.replace(config.identify, layout="search")
    searched = identify(dataclasses.replace(config, identify=spec), joints=n, rod=rod)
    seconds = time.perf_counter() - start
    chosen = searched.layout.layout
    rank = [layout for _, layout, _ in rows].index(chosen) + 1
    print(
        f"search: {chosen}, (2a) {searched.stages[-1].objective:.5f}, rank {rank} of "
        f"{len(rows)}, {len(searched.layout.trials)} layouts screened, {seconds:.0f} s"
    )


if __name__ == "__main__":
    main()
