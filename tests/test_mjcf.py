"""The MJCF export (`export-mjcf`) in MuJoCo: its rest state under point loads and gravity
against the PRBM statics (`deflect --model prbm`)."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from catheter_prbm import PointLoad
from catheter_prbm.prbm import PrbmModel
from catheter_prbm.prbm.joints import Gimbal, RotationVector, joint_model
from catheter_prbm.prbm.mjcf import chain_mjcf
from test_cli import run

mujoco = pytest.importorskip("mujoco")

# Rest is declared when |qdot| < 1e-12 rad/s, within ~1e-12 rad of equilibrium (measured
# 4e-13 rad); the bound is 1e-8 rad.
ANGLE_TOLERANCE = 1e-8


def _rest(compiled, loads, start=None, max_steps=200_000):
    """Damped run of the exported model under world point loads applied at its sites
    (``mj_applyFT`` every step) until |qdot| < 1e-12 rad/s."""
    data = mujoco.MjData(compiled)
    if start is not None:
        data.qpos[:] = start
    sites = [mujoco.mj_name2id(compiled, mujoco.mjtObj.mjOBJ_SITE, load[0]) for load in loads]
    for step in range(max_steps):
        mujoco.mj_step1(compiled, data)
        data.qfrc_applied[:] = 0.0
        for (_, force, moment), site in zip(loads, sites, strict=True):
            mujoco.mj_applyFT(
                compiled,
                data,
                np.asarray(force, dtype=float),
                np.asarray(moment, dtype=float),
                data.site_xpos[site].copy(),
                compiled.site_bodyid[site],
                data.qfrc_applied,
            )
        mujoco.mj_step2(compiled, data)
        if step > 100 and np.abs(data.qvel).max() < 1e-12:
            return data
    raise AssertionError("MuJoCo did not come to rest")


def _rotation_vectors(compiled, data, chain):
    """Each PRBM joint's rotation vector from the ball joints' quaternions, shape
    (n_joints, 3)."""
    result = np.zeros((chain.n_joints, 3))
    for j in range(chain.n_joints):
        ball = mujoco.mj_name2id(compiled, mujoco.mjtObj.mjOBJ_JOINT, f"joint_{j + 1}")
        address = compiled.jnt_qposadr[ball]
        quat = data.qpos[address : address + 4].copy()
        mujoco.mju_quat2Vel(result[j], quat, 1.0)
    return result


@pytest.fixture
def gravity_config(config):
    return dataclasses.replace(config, gravity=dataclasses.replace(config.gravity, enabled=True))


def test_export_mjcf_writes_a_model_mujoco_loads(tmp_path):
    out = tmp_path / "catheter.xml"
    result = run("export-mjcf", "-o", str(out))
    assert "ball joints" in result.stdout
    compiled = mujoco.MjModel.from_xml_path(str(out))
    names = {
        mujoco.mj_id2name(compiled, mujoco.mjtObj.mjOBJ_SITE, i) for i in range(compiled.nsite)
    }
    assert names == {"coil1", "coil2", "tip"}
    assert compiled.njnt == 4 and compiled.nq == 16  # four ball joints, no twist
    planar = tmp_path / "planar.xml"
    run("export-mjcf", "--planar", "-o", str(planar))
    assert mujoco.MjModel.from_xml_path(str(planar)).nq == 4
    bad = run("export-mjcf", "--planar", "--torsion", "-o", str(tmp_path / "x.xml"), check=False)
    assert bad.returncode == 2 and not (tmp_path / "x.xml").exists()


@pytest.mark.parametrize(
    ("spatial", "joint_type", "force"),
    [
        (False, "gimbal", (4e-3, 0.0, -1e-3)),
        (True, "gimbal", (4e-3, 2e-3, -1e-3)),
        (True, "rotation-vector", (4e-3, 0.0, -1e-3)),
        # the same load turned 37 deg about the tube axis: the ball chain is axisymmetric
        (
            True,
            "rotation-vector",
            (*(4e-3 * np.array([np.cos(np.radians(37.0)), np.sin(np.radians(37.0))])), -1e-3),
        ),
    ],
    ids=["planar", "gimbal-3d", "rotation-vector-xz", "rotation-vector-37deg"],
)
def test_mjcf_rest_matches_the_statics_under_a_tip_force_and_gravity(
    gravity_config, spatial, joint_type, force
):
    """Hinges (planar, gimbal: R_x R_y) and ball joints express those models exactly; the
    ball's twist is not excited by loads in a plane through the axis, whichever plane."""
    config = gravity_config
    model = PrbmModel(config, joint=joint_model(spatial, False, joint_type))
    ours = model.solve([PointLoad.at(config, "tip", force=force)])  # with the coil weights
    assert np.abs(ours.angles).max() > 0.1
    compiled = mujoco.MjModel.from_xml_string(chain_mjcf(model.chain, config))
    data = _rest(compiled, [("tip", force, (0.0, 0.0, 0.0))])
    if joint_type == "rotation-vector":
        theirs = _rotation_vectors(compiled, data, model.chain)
        np.testing.assert_allclose(theirs[:, 2], 0.0, atol=ANGLE_TOLERANCE)
        theirs = theirs[:, :2].ravel()
    else:
        theirs = data.qpos.copy()
    np.testing.assert_allclose(theirs, ours.angles, rtol=0, atol=ANGLE_TOLERANCE)
    tip = mujoco.mj_name2id(compiled, mujoco.mjtObj.mjOBJ_SITE, "tip")
    np.testing.assert_allclose(data.site_xpos[tip], ours.position("tip"), atol=1e-9)


def test_mjcf_without_the_tube_weight_compensates_it(gravity_config):
    """gravity.tube = false (the paper's loads, coil weights only): the link bodies get
    gravcomp and MuJoCo's rest is again the statics'; with the tube's weight it differs."""
    force = (4e-3, 2e-3, -1e-3)
    for tube in (False, True):
        gravity = dataclasses.replace(gravity_config.gravity, tube=tube)
        config = dataclasses.replace(gravity_config, gravity=gravity)
        model = PrbmModel(config, joint=Gimbal())
        text = chain_mjcf(model.chain, config)
        assert ('gravcomp="1"' in text) is not tube
        ours = model.solve([PointLoad.at(config, "tip", force=force)])
        compiled = mujoco.MjModel.from_xml_string(text)
        data = _rest(compiled, [("tip", force, (0.0, 0.0, 0.0))])
        np.testing.assert_allclose(data.qpos, ours.angles, rtol=0, atol=ANGLE_TOLERANCE)
        if not tube:
            coils_only = ours.angles
    assert np.abs(ours.angles - coils_only).max() > 1e-4


def test_mjcf_with_the_drive_gives_the_torsion_stiffness(config):
    """With torsion, MuJoCo's ball plus the drive's twist correction make the twist stiffness
    k G J / L: an axial tip moment twists the tip as the statics do."""
    from catheter_prbm.mujoco import CoilDrive

    model = PrbmModel(config, joint=RotationVector(torsion=True))
    moment = (0.0, 0.0, 2e-5)
    ours = model.solve([PointLoad.at(config, "tip", moment=moment)])
    compiled = mujoco.MjModel.from_xml_string(chain_mjcf(model.chain, config))
    data = mujoco.MjData(compiled)
    CoilDrive(compiled).rest(data, point_loads=[("tip", (0.0, 0.0, 0.0), moment)])
    np.testing.assert_allclose(
        data.site("tip").xmat.reshape(3, 3), ours.rotation("tip"), atol=ANGLE_TOLERANCE
    )


def test_mjcf_rotation_vector_with_torsion_under_combined_loads(config):
    """Under combined 3D loads at 30 % of Table IV's extremes the driven MJCF rests at the
    rotation-vector statics with torsion (the drive's correction is exact, not second order)."""
    from catheter_prbm.mujoco import CoilDrive

    model = PrbmModel(config, joint=RotationVector(torsion=True))
    rng = np.random.default_rng(1)
    compiled = mujoco.MjModel.from_xml_string(chain_mjcf(model.chain, config))
    drive = CoilDrive(compiled)
    for _ in range(3):
        loads = [
            ("coil1", (0.0, 0.0, 0.0), (*(0.3 * rng.uniform(-3.5e-4, 3.5e-4, 2)), 0.0)),
            ("coil2", (0.0, 0.0, 0.0), (*(0.3 * rng.uniform(-3.5e-4, 3.5e-4, 2)), 0.0)),
            (
                "tip",
                (*(0.3 * rng.uniform(-1e-2, 1e-2, 2)), 0.3 * rng.uniform(-2e-3, 2e-3)),
                (0.0, 0.0, 0.0),
            ),
        ]
        ours = model.solve([PointLoad.at(config, name, force=f, moment=m) for name, f, m in loads])
        data = mujoco.MjData(compiled)
        drive.rest(data, point_loads=loads)
        assert np.linalg.norm(data.site("tip").xpos - ours.position("tip")) < 1e-8
