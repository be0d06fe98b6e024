"""First runs: the PRBM statics' C is built once, into its cache, and reused by later
processes; the rod's kernels come built with the package (no compile, no numba, no run-time
compiler); `catheter-prbm compile` builds the statics ahead. Each check runs fresh processes on
temporary caches."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

PRBM_PROBE = """
import json
import catheter_prbm.prbm._compile as C
calls = []
original = C._run_compiler
C._run_compiler = lambda command: (calls.append(command[-3]), original(command))[1]
from catheter_prbm import PointLoad, default_config
from catheter_prbm.prbm import PrbmModel
from catheter_prbm.prbm.joints import Planar
config = default_config()
model = PrbmModel(config, joint=Planar())
angles = model.solve([PointLoad.at(config, "tip", force=(5e-3, 0.0, -2e-3))]).angles
print(json.dumps({"compiled": len(calls), "angles": angles.tolist()}))
"""


def _run(script, **env):
    result = subprocess.run(
        [sys.executable, "-c", script],
        capture_output=True,
        text=True,
        env={**os.environ, **env},
        check=True,
        timeout=600,
    )
    return json.loads(result.stdout.strip().splitlines()[-1])


def test_prbm_kernels_are_compiled_once_and_reused(tmp_path):
    cache = str(tmp_path / "prbm")
    first = _run(PRBM_PROBE, CATHETER_PRBM_CACHE=cache)
    second = _run(PRBM_PROBE, CATHETER_PRBM_CACHE=cache)
    assert first["compiled"] >= 2  # the poses and the world kernel (with the C driver)
    assert second["compiled"] == 0  # loaded from the cache
    assert first["angles"] == second["angles"]
    assert len(list((tmp_path / "prbm").glob("*.so"))) == first["compiled"]


ROD_PROBE = """
import json
import catheter_prbm.prbm._compile as C
calls = []
original = C._run_compiler
C._run_compiler = lambda command: (calls.append(command), original(command))[1]
import sys
from catheter_prbm import PointLoad, RodModel, default_config
from catheter_prbm.rod import _native
config = default_config()
solution = RodModel(config).solve([PointLoad.at(config, "tip", force=(1e-3, 0.0, -1e-3))])
print(json.dumps({"compiled": len(calls), "numba": "numba" in sys.modules,
                  "casadi": "casadi" in sys.modules, "tip": solution.states[-1].tolist()}))
"""


def test_the_rod_runs_on_the_installed_kernels_without_a_compiler(tmp_path):
    """An empty cache and no compiler on PATH: the rod solves at once on the kernels the
    installation built (nothing compiled, numba not imported), the same bits as
    with a compiler at hand."""
    cache = str(tmp_path / "cache")
    bare = _run(ROD_PROBE, CATHETER_PRBM_CACHE=cache, PATH=str(tmp_path), CC="")
    usual = _run(ROD_PROBE, CATHETER_PRBM_CACHE=cache)
    assert bare["compiled"] == usual["compiled"] == 0
    assert not bare["numba"]
    assert bare["tip"] == usual["tip"]
    assert not list((tmp_path / "cache").glob("rod_*"))


def test_compile_builds_ahead_what_the_commands_then_load(tmp_path):
    """`catheter-prbm compile` on an empty cache builds the statics; `validate` afterwards
    compiles nothing (its kernels are in the cache)."""
    import shutil

    env = {**os.environ, "CATHETER_PRBM_CACHE": str(tmp_path)}
    command = shutil.which("catheter-prbm")
    argv = [command] if command else [sys.executable, "-m", "catheter_prbm.cli"]
    built = subprocess.run([*argv, "compile"], env=env, capture_output=True, text=True, timeout=900)
    assert built.returncode == 0, built.stderr
    assert "compiled" in built.stdout and "statics of 4 joints (planar)" in built.stderr
    libraries = sorted(p.name for p in tmp_path.glob("prbm_*.so"))
    assert len(libraries) >= 8
    probe = """
import json
import catheter_prbm.prbm._compile as C
from catheter_prbm import default_config
from catheter_prbm.identify.validate import validate_currents, validate_planes
from catheter_prbm.prbm import load_params
from catheter_prbm.rod import RodModel
config = default_config()
parameters, topology = load_params("%s")
rod = RodModel(config)
validate_planes(config, parameters, topology, rod)
validate_currents(config, parameters, topology, rod, "rotation-vector")
print(json.dumps({"compiled": len(C.builds())}))
""" % (Path(__file__).resolve().parents[1] / "urdf" / "catheter_prbm.params.json")
    assert _run(probe, CATHETER_PRBM_CACHE=str(tmp_path))["compiled"] == 0
