import os
import sys
from pathlib import Path

import pytest

sys.path.insert(0, str(Path(__file__).parent))

# MuJoCo's off-screen rendering without a display: EGL (Mesa's, installed by .ci/run).
os.environ.setdefault("MUJOCO_GL", "egl")

from catheter_prbm import RodModel, default_config


@pytest.fixture(scope="session")
def config():
    return default_config()


@pytest.fixture(scope="session")
def rod(config):
    return RodModel(config)
