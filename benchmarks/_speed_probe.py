"""Measure one package tree (the one on ``sys.path``) for ``before_after.py``; prints JSON.

Uses only calls that the code before the axisymmetric joints also has, on the same parameters
(the packaged default identification of this tree, passed to both) and the same seeded cases,
so the two trees do the same work.
"""

from __future__ import annotations

import dataclasses
import json
import math
import statistics
import sys
import time
from pathlib import Path

import numpy as np

from catheter_prbm import Catheter, default_config, table_iv
from catheter_prbm.prbm import PrbmModel

try:  # joint models as types (this tree)
    from catheter_prbm.prbm import RotationVector

    def spatial_model(config, parameters, topology, torsion):  # type: ignore[no-untyped-def]
        joint = RotationVector(torsion=torsion)
        return PrbmModel(config, parameters, topology=topology, joint=joint)

except ImportError:  # the code before them: flags

    def spatial_model(config, parameters, topology, torsion):  # type: ignore[no-untyped-def]
        return PrbmModel(config, parameters, True, torsion, topology)


try:  # where the code before the axisymmetric joints kept it
    from catheter_prbm.actuation import params_from_dict  # type: ignore[attr-defined]
except ImportError:
    from catheter_prbm.prbm.chain import params_from_dict

sys.path.insert(0, str(Path(__file__).parent))
from prbm_speed import random_cases


def turned(case, azimuth):
    c, s = math.cos(math.radians(azimuth)), math.sin(math.radians(azimuth))
    rotation = np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])
    return [
        dataclasses.replace(
            load,
            force=tuple(float(v) for v in rotation @ np.asarray(load.force)),
            moment=tuple(float(v) for v in rotation @ np.asarray(load.moment)),
        )
        for load in case
    ]


def main() -> None:
    parameters_file, count, repeats = sys.argv[1], int(sys.argv[2]), int(sys.argv[3])
    parameters, topology = params_from_dict(json.loads(Path(parameters_file).read_text()), "x")
    config = default_config()
    rng = np.random.default_rng(4)
    cases = [
        turned(case, rng.uniform(0.0, 360.0))
        for case in random_cases(config, table_iv(config), count, True, 1, 1e-3)
    ]
    currents = [rng.uniform(-0.3, 0.3, 6) for _ in range(200)]
    figures = {}
    for torsion in (False, True):
        model = spatial_model(config, parameters, topology, torsion)
        arrays = np.array([model.loads_array(case).ravel() for case in cases])
        p = model.parameters.to_vector()
        # the batch solve (named solve_arrays in the code before the typed results)
        batch = getattr(model.statics, "solve_batch", None) or model.statics.solve_arrays
        batch(arrays[:64], p)  # compile or load first
        times = []
        for _ in range(repeats):
            start = time.perf_counter()
            batch(arrays, p)
            times.append((time.perf_counter() - start) / len(cases))
        figures[f"batched spatial statics{' + torsion' if torsion else ''}"] = statistics.median(
            times
        )
    catheter = Catheter(parameters=parameters, topology=topology)
    catheter.solve(currents[0])
    times = []
    for _ in range(repeats):
        start = time.perf_counter()
        for vector in currents:
            catheter.solve(vector)
        times.append((time.perf_counter() - start) / len(currents))
    figures["Catheter.solve"] = statistics.median(times)
    print(json.dumps(figures))


if __name__ == "__main__":
    main()
