import os
import sys
from pathlib import Path

import pytest

sys.path.insert(0, str(Path(__file__).parent))

# The CLI's background warm-up compiles on the other core for first runs; in the suite the
# caches are warm after the first tests and every CLI call would start one for nothing
# (test_first_run.py runs the warm-up itself).
os.environ.setdefault("CATHETER_PRBM_WARMUP", "0")
# MuJoCo's off-screen rendering without a display: EGL (Mesa's, installed by .ci/run).
os.environ.setdefault("MUJOCO_GL", "egl")

from catheter_prbm import RodModel, default_config


@pytest.fixture(scope="session")
def config():
    return default_config()


@pytest.fixture(scope="session")
def rod(config):
    return RodModel(config)
