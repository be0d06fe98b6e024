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
    try:
        assert _wait(lambda: len(_compilers(marker)) >= 2, 300), "no compiler started"
        run.send_signal(how)
        run.wait(timeout=60)
        # the guard's session is killed at once; allow for a loaded machine
        assert _wait(lambda: not _compilers(marker), 10), _compilers(marker)
    finally:
        if run.poll() is None:
            run.kill()
            run.wait()
