import sys
from pathlib import Path

import pytest

sys.path.insert(0, str(Path(__file__).parent))

from catheter_prbm import RodModel, default_config


@pytest.fixture(scope="session")
def config():
    return default_config()


@pytest.fixture(scope="session")
def rod(config):
    return RodModel(config)
