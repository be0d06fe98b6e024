"""The default catheter's model files shipped in the package (catheter_prbm.descriptions)."""

from __future__ import annotations

import fnmatch
import json
import subprocess
import sys
import zipfile
from pathlib import Path

import numpy as np
import pytest

from catheter_prbm import default_config, descriptions
from catheter_prbm.prbm import chain_from_urdf, read_urdf

ROOT = Path(__file__).resolve().parents[1]


def test_packaged_files_are_the_generators_output():
    urdf, mjcf = descriptions.generate()
    assert Path(descriptions.URDF_PATH).read_text() == urdf
    assert Path(descriptions.MJCF_PATH).read_text() == mjcf
    # the same chain as the repository's urdf/ (identify's prbm.urdf of the default run)
    assert (ROOT / "urdf" / "catheter_prbm.urdf").read_text() == urdf


def test_loaders_give_the_default_catheter():
    chain = chain_from_urdf(read_urdf(descriptions.URDF_PATH))
    assert chain.n_joints == 4 and chain.spatial and not chain.torsion
    robot = descriptions.load_pinocchio()
    assert robot.nq == 8 and robot.existFrame("tip")
    assert len(descriptions.load_yourdfpy().actuated_joints) == 8
    mujoco = pytest.importorskip("mujoco")
    from catheter_prbm.mujoco import CoilDrive

    model = descriptions.load_mujoco()
    drive = CoilDrive(model)
    assert drive.metadata["torsion"] and drive.metadata["frame"] == "z-up"
    data = mujoco.MjData(model)
    mujoco.mj_kinematics(model, data)
    length = default_config().tube.length
    np.testing.assert_allclose(
        data.site("tip").xpos, drive.world_from_package @ [0, 0, length], atol=1e-15
    )


def test_wheel_ships_the_model_files(tmp_path):
    """The built wheel holds both files (pyproject's package-data); pip builds it as the
    install does, in an isolated environment with the backend pyproject.toml names."""
    result = subprocess.run(
        [
            sys.executable,
            "-m",
            "pip",
            "wheel",
            "--no-deps",
            "-q",
            "-w",
            str(tmp_path),
            str(ROOT),
        ],
        capture_output=True,
        text=True,
    )
    assert result.returncode == 0, result.stderr
    (wheel,) = tmp_path.glob("*.whl")
    names = zipfile.ZipFile(wheel).namelist()
    for name in ("catheter_prbm/data/catheter_prbm.urdf", "catheter_prbm/data/catheter_prbm.xml"):
        assert name in names
    assert any(fnmatch.fnmatch(n, "catheter_prbm/descriptions.py") for n in names)
    # the rod's kernels, built with the wheel: the unpacked wheel solves the rod with no
    # compiler on PATH and an empty cache (its dependencies from this environment)
    assert any(fnmatch.fnmatch(n, "catheter_prbm/rod/_rodlib*.so") for n in names)
    unpacked = tmp_path / "unpacked"
    zipfile.ZipFile(wheel).extractall(unpacked)
    probe = (
        "import catheter_prbm, json\n"
        "from catheter_prbm import PointLoad, RodModel, default_config\n"
        "c = default_config()\n"
        "s = RodModel(c).solve([PointLoad.at(c, 'tip', force=(1e-3, 0.0, 0.0))])\n"
        "print(json.dumps([catheter_prbm.__file__, s.position(c.length).tolist()]))\n"
    )
    environment = {
        "PYTHONPATH": str(unpacked),
        "PATH": str(tmp_path),  # no compiler
        "CATHETER_PRBM_CACHE": str(tmp_path / "empty-cache"),
        "HOME": str(tmp_path),
    }
    solved = subprocess.run(
        [sys.executable, "-c", probe], capture_output=True, text=True, env=environment
    )
    assert solved.returncode == 0, solved.stderr
    where, tip = json.loads(solved.stdout.strip().splitlines()[-1])
    assert where.startswith(str(unpacked))
    assert 0.0 < tip[0] < 0.02 and tip[2] > 0.05
