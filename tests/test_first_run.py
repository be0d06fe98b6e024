"""First runs (issue 12): kernels are built once, into their caches, and reused by later
processes (the PRBM statics' C, the rod's C, and the rod's numba kernels where there is no
compiler); the background warm-up compiles the rod's later numba kernels for the command's
process; a compile in progress is announced. Each check runs fresh processes on temporary
caches."""

from __future__ import annotations

import json
import os
import subprocess
import sys
import time

import pytest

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

ROD_PROBE = """
import json
from catheter_prbm import PointLoad, RodModel, default_config
from catheter_prbm.rod import _kernels as K
config = default_config()
RodModel(config).solve([PointLoad.at(config, "tip", force=(1e-3, 0.0, 0.0))])
stats = {name: [getattr(K, name).stats.cache_hits, getattr(K, name).stats.cache_misses]
         for name in ("newton", "jacobi_fields", "cayley_phase")}
print(json.dumps({name: [sum(v[0].values()), sum(v[1].values())] for name, v in stats.items()}))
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


ROD_C_PROBE = """
import json
import catheter_prbm.prbm._compile as C
calls = []
original = C._run_compiler
C._run_compiler = lambda command: (calls.append(command[-2].split("/")[-1]), original(command))[1]
import sys
from catheter_prbm import PointLoad, RodModel, default_config
from catheter_prbm.rod import _native
config = default_config()
solution = RodModel(config).solve([PointLoad.at(config, "tip", force=(1e-3, 0.0, -1e-3))])
print(json.dumps({"compiled": calls, "numba": "numba" in sys.modules,
                  "backend": _native.backend().__name__, "tip": solution.states[-1].tolist()}))
"""


def test_rod_c_kernels_are_compiled_once_and_reused_without_numba(tmp_path):
    """The rod's C library is built into the cache once; a second process loads it; neither
    imports numba; both give the same bits."""
    cache = str(tmp_path / "prbm")
    first = _run(ROD_C_PROBE, CATHETER_PRBM_CACHE=cache)
    second = _run(ROD_C_PROBE, CATHETER_PRBM_CACHE=cache)
    assert first["backend"] == "catheter_prbm.rod._native"
    assert [name.startswith("rod_kernels") for name in first["compiled"]] == [True]
    assert second["compiled"] == []
    assert not first["numba"] and not second["numba"]
    assert first["tip"] == second["tip"]


def test_warmup_skips_the_rod_when_it_runs_on_c(monkeypatch):
    monkeypatch.setenv("CATHETER_PRBM_WARMUP", "1")
    monkeypatch.delenv("CATHETER_PRBM_ROD_KERNELS", raising=False)
    from catheter_prbm.rod import _native

    if _native.uses_numba():
        pytest.skip("no C compiler: the rod runs on numba and is warmed up")
    assert _warmup.start(None, ["rod", "segments"]) is None  # nothing left to warm up


def test_warmup_compiles_the_rods_later_kernels_for_the_next_process(tmp_path):
    """Rod on numba (no compiler, or asked for): `python -m catheter_prbm._warmup rod` on an
    empty numba cache: a later process loads the stability kernels from the cache and compiles
    only its own Newton; a third loads all."""
    env = {"NUMBA_CACHE_DIR": str(tmp_path / "numba"), "CATHETER_PRBM_ROD_KERNELS": "numba"}
    subprocess.run(
        [sys.executable, "-m", "catheter_prbm._warmup", "--parent", str(os.getpid()), "rod"],
        env={**os.environ, **env},
        check=True,
        timeout=600,
    )
    second = _run(ROD_PROBE, **env)
    assert second["jacobi_fields"] == [1, 0] and second["cayley_phase"] == [1, 0]
    assert second["newton"] == [0, 1]  # the warm-up leaves the first solve's own kernel
    third = _run(ROD_PROBE, **env)
    assert all(value == [1, 0] for value in third.values())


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


def test_a_compile_is_seen_from_another_thread():
    """The notice's test: numba's compiler lock held by one thread (a compile) is seen from the
    timer's thread, and not when it is free."""
    import threading

    from numba.core.compiler_lock import global_compiler_lock

    seen: list[bool] = []

    def look() -> None:
        seen.append(_warmup._numba_compiling())

    with global_compiler_lock:
        thread = threading.Thread(target=look)
        thread.start()
        thread.join()
    thread = threading.Thread(target=look)
    thread.start()
    thread.join()
    assert seen == [True, False]


def test_warmup_starts_quietly_and_can_be_turned_off(monkeypatch):
    monkeypatch.setenv("CATHETER_PRBM_WARMUP", "1")
    monkeypatch.setenv("CATHETER_PRBM_ROD_KERNELS", "numba")
    process = _warmup.start(None, ["rod"])
    assert process is not None
    assert process.wait(timeout=600) == 0  # warm caches here: loads and exits
    monkeypatch.setenv("CATHETER_PRBM_WARMUP", "0")
    assert _warmup.start(None, ["rod"]) is None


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
