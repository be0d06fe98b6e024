"""First runs: the PRBM statics' C is built once, into its cache, and reused by later
processes; the rod's kernels come built with the package (no compile, no numba, no run-time
compiler); the background warm-up compiles the validation's statics; a compile in progress is
announced. Each check runs fresh processes on temporary caches."""

from __future__ import annotations

import json
import os
import subprocess
import sys
import time

from catheter_prbm import _warmup

PRBM_PROBE = """
import json
import catheter_prbm.prbm._compile as C
calls = []
original = C._run_compiler
C._run_compiler = lambda command: (calls.append(command[-3]), original(command))[1]
from catheter_prbm import PointLoad, default_config
from catheter_prbm.prbm import PrbmModel
config = default_config()
model = PrbmModel(config, spatial=False)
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


def test_warmup_has_nothing_to_do_for_the_rod(monkeypatch):
    monkeypatch.setenv("CATHETER_PRBM_WARMUP", "1")
    assert _warmup.start(None, ["rod", "segments"]) is None  # built at install time


def test_compile_notice_speaks_only_while_compiling(monkeypatch):
    monkeypatch.setattr(_warmup, "NOTICE_AFTER", 0.05)
    said: list[str] = []
    with _warmup.compile_notice(said.append, compiling=lambda: True):
        time.sleep(0.3)
    assert len(said) == 1 and "first run" in said[0]
    said.clear()
    with _warmup.compile_notice(said.append, compiling=lambda: False):
        time.sleep(0.3)
    with _warmup.compile_notice(said.append, compiling=lambda: True):
        pass  # done before the notice is due
    time.sleep(0.2)
    assert said == []


def test_warmup_compiles_the_validation_statics_and_can_be_turned_off(tmp_path, monkeypatch):
    """The background warm-up builds the validation's statics into an empty cache (so the
    command's process loads them) and exits 0; CATHETER_PRBM_WARMUP=0 starts nothing."""
    monkeypatch.setenv("CATHETER_PRBM_WARMUP", "1")
    monkeypatch.setenv("CATHETER_PRBM_CACHE", str(tmp_path))
    process = _warmup.start(None, ["validation"])
    assert process is not None
    assert process.wait(timeout=600) == 0
    assert len(list(tmp_path.glob("prbm_*.so"))) >= 4  # spatial chains, two joint models
    monkeypatch.setenv("CATHETER_PRBM_WARMUP", "0")
    assert _warmup.start(None, ["validation"]) is None


def test_a_c_compile_counts_as_compiling_for_the_notice(tmp_path, monkeypatch):
    """While this process compiles a library (or waits on another's compile), the notice's
    default test says so; before and after, it does not."""
    from catheter_prbm.prbm import _compile

    monkeypatch.setenv("CATHETER_PRBM_CACHE", str(tmp_path))
    seen: list[bool] = []
    original = _compile._run_compiler
    monkeypatch.setattr(
        _compile,
        "_run_compiler",
        lambda command: (seen.append(_warmup._compiling()), original(command))[1],
    )
    source = tmp_path / "probe.c"
    source.write_text("double probe(double x) { return 2.0 * x; }\n")
    assert not _warmup._compiling()
    compiler = _compile._compiler()
    assert compiler is not None
    assert _compile._cached_library("probe", source, compiler, _compile._PORTABLE_FLAGS)
    assert seen == [True] and not _warmup._compiling()
