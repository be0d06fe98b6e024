"""No compiler process outlives the process that started it (issue 10: "a killed run leaves no
compiler child behind")."""

from __future__ import annotations

import os
import platform
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

pytestmark = pytest.mark.skipif(
    platform.system() != "Linux" or shutil.which("cc") is None,
    reason="the guard uses Linux's parent-death signal; needs a C compiler",
)

# A spatial chain with torsion compiles for several seconds: time to catch the compiler.
_BUILD = (
    "from catheter_prbm import PointLoad, default_config\n"
    "from catheter_prbm.prbm import PrbmModel\n"
    "config = default_config()\n"
    "model = PrbmModel(config, spatial=True, torsion=True)\n"
    "model.solve([PointLoad.at(config, 'tip', force=(1e-3, 0.0, 0.0))])\n"
)


def _compilers(marker: Path) -> list[int]:
    """Processes whose command line mentions ``marker`` (the TMPDIR given to the run, which the
    guard, the compiler driver, cc1 and as all name in their arguments)."""
    found = []
    for entry in Path("/proc").iterdir():
        if not entry.name.isdigit():
            continue
        try:
            command = (entry / "cmdline").read_bytes()
            state = (entry / "stat").read_text().rsplit(")", 1)[1].split()[0]
        except OSError:
            continue
        if str(marker).encode() in command and state != "Z":
            found.append(int(entry.name))
    return found


def _wait(condition, seconds: float) -> bool:
    deadline = time.monotonic() + seconds
    while time.monotonic() < deadline:
        if condition():
            return True
        time.sleep(0.02)
    return condition()


@pytest.mark.parametrize("how", [signal.SIGKILL, signal.SIGINT])
def test_a_killed_run_leaves_no_compiler_behind(tmp_path, how):
    marker = tmp_path / "scratch"
    marker.mkdir()
    environment = {
        **os.environ,
        "TMPDIR": str(marker),
        "CATHETER_PRBM_CACHE": str(tmp_path / "cache"),
        "CATHETER_PRBM_COMPILE": "1",
    }
    run = subprocess.Popen(
        [sys.executable, "-c", _BUILD],
        env=environment,
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
    )
    cache = tmp_path / "cache"
    try:
        # The small pose kernel is built first; kill during the equilibrium kernel's build,
        # which takes seconds (3.5 s on the 2-core machine), so a compiler left running would
        # still be there when the test looks, 1 s later.
        assert _wait(lambda: any(cache.glob("*_poses_*.so")), 300), "no pose kernel built"
        assert _wait(lambda: len(_compilers(marker)) >= 2, 60), "no compiler started"
        time.sleep(0.3)
        assert _compilers(marker), "the compile ended too soon to test"
        run.send_signal(how)
        run.wait(timeout=60)
        assert _wait(lambda: not _compilers(marker), 1.0), _compilers(marker)
    finally:
        if run.poll() is None:
            run.kill()
            run.wait()


_LOGGED_BUILD = (
    "import sys\n"
    "from catheter_prbm.prbm import _compile\n"
    "original = _compile._run_compiler\n"
    "def logged(command):\n"
    "    source = [part for part in command if part.endswith('.c')][0]\n"
    "    with open(sys.argv[1], 'a') as log:\n"
    "        log.write(source.rsplit('/', 1)[-1] + '\\n')\n"
    "    original(command)\n"
    "_compile._run_compiler = logged\n"
    "from catheter_prbm import PointLoad, default_config\n"
    "from catheter_prbm.prbm import PrbmModel\n"
    "config = default_config()\n"
    "model = PrbmModel(config)\n"
    "print(model.solve([PointLoad.at(config, 'tip', force=(1e-3, 0.0, 0.0))]).angles.tolist())\n"
)


def test_processes_sharing_the_cache_compile_each_library_once(tmp_path):
    """Two processes started together on an empty cache (a sweep's workers): each library is
    compiled by one of them, the other waits for it and loads it; both solve alike."""
    environment = {**os.environ, "CATHETER_PRBM_CACHE": str(tmp_path / "cache")}
    log = tmp_path / "compiled.txt"
    processes = [
        subprocess.Popen(
            [sys.executable, "-c", _LOGGED_BUILD, str(log)],
            env=environment,
            stdout=subprocess.PIPE,
            text=True,
        )
        for _ in range(2)
    ]
    outputs = [process.communicate(timeout=300)[0] for process in processes]
    assert all(process.returncode == 0 for process in processes)
    assert outputs[0] == outputs[1]
    compiled = log.read_text().split()
    assert compiled and len(compiled) == len(set(compiled)), compiled


def test_a_long_compile_is_announced(tmp_path, monkeypatch):
    """A compile still running after ANNOUNCE_AFTER seconds gets a line; a library from the
    cache, none."""
    import casadi as ca

    from catheter_prbm.prbm import _compile

    monkeypatch.setenv("CATHETER_PRBM_CACHE", str(tmp_path))
    monkeypatch.setattr(_compile, "ANNOUNCE_AFTER", 0.05)
    compiler = _compile._run_compiler

    def slow(command):  # a compile that outlasts ANNOUNCE_AFTER, on any machine
        time.sleep(0.5)
        compiler(command)

    monkeypatch.setattr(_compile, "_run_compiler", slow)
    heard = []
    monkeypatch.setattr(_compile, "_LISTENERS", [])
    _compile.announce_builds(heard.append)
    x = ca.SX.sym("x")
    function = ca.Function("announced_square", [x], [x * x + 0.5])
    _compile.compile_buffers("announced_square", [function])
    assert len(heard) == 1 and "compiling announced_square" in heard[0], heard
    _compile.compile_buffers("announced_square", [function])  # from the cache: silent
    assert len(heard) == 1
