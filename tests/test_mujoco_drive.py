"""Coil actuation in MuJoCo (catheter_prbm.mujoco): the exported MJCF, driven by currents, rests
where the package's statics put the catheter (Catheter.solve), in any bending plane, with
gravity, in a z-up world; also through MuJoCo's passive-force callback (what mujoco.viewer
runs), and with clear errors for models and currents it cannot drive."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from catheter_prbm import PointLoad, default_config
from catheter_prbm.actuation import Catheter
from catheter_prbm.errors import ConfigError
from catheter_prbm.prbm.joints import RotationVector
from catheter_prbm.prbm.mjcf import chain_mjcf

mujoco = pytest.importorskip("mujoco")
from catheter_prbm.mujoco import CoilDrive  # noqa: E402

# The rest is declared at |qdot| < 1e-12 rad/s: the tip within ~1e-14 m of the statics'
# equilibrium (measured 5e-15 to 1.6e-14 m with torsion joints); the bound is 1e-8 m.
TIP_TOLERANCE = 1e-8
# Without torsion joints the model cannot twist; the MJCF's ball twists against the lock
# TWIST_LOCK k, which leaves the tip 2.4e-7 to 4.9e-7 m from the statics under the loads
# below (an axial coil moment of 2e-5 N m included): bound 1e-6 m, 75 times below the PRBM's
# own tip error against the rod.
LOCKED_TIP_TOLERANCE = 1e-6


def _turn(degrees):
    a = np.radians(degrees)
    return np.array([[np.cos(a), -np.sin(a), 0.0], [np.sin(a), np.cos(a), 0.0], [0.0, 0.0, 1.0]])


@pytest.fixture(scope="module")
def gravity_config():
    config = default_config()
    return dataclasses.replace(config, gravity=dataclasses.replace(config.gravity, enabled=True))


@pytest.fixture(scope="module")
def torsion_catheter(gravity_config):
    return Catheter(gravity_config, joint=RotationVector(torsion=True))


def _case(degrees):
    """A tip force and coil currents turned by ``degrees`` about the tube axis."""
    turn = _turn(degrees)
    force = turn @ np.array([3e-3, 0.0, -1e-3])
    currents = {
        "coil1": np.r_[turn[:2, :2] @ [0.2, 0.1], 0.3],
        "coil2": np.r_[turn[:2, :2] @ [-0.1, 0.2], 0.0],
    }
    return force, currents


@pytest.mark.parametrize("degrees", [0.0, 45.0, 77.0])
def test_driven_mjcf_rests_at_the_statics_in_a_z_up_world(
    gravity_config, torsion_catheter, degrees
):
    config = gravity_config
    model = mujoco.MjModel.from_xml_string(
        chain_mjcf(torsion_catheter.prbm.chain, config, frame="z-up")
    )
    drive = CoilDrive(model)
    rotation = drive.world_from_package
    np.testing.assert_allclose(rotation @ config.gravity.direction, [0.0, 0.0, -1.0], atol=1e-15)
    np.testing.assert_allclose(model.opt.gravity, [0.0, 0.0, -config.gravity.magnitude])
    force, currents = _case(degrees)
    ours = torsion_catheter.solve(currents, loads=[PointLoad.at(config, "tip", force=force)])
    assert np.linalg.norm(ours.tip_position - [0, 0, config.tube.length]) > 5e-3  # large
    data = mujoco.MjData(model)
    drive.rest(data, currents, point_loads=[("tip", rotation @ force, (0.0, 0.0, 0.0))])
    for name in ("coil1", "coil2", "tip"):
        site = data.site(name)
        assert np.linalg.norm(site.xpos - rotation @ ours.positions[name]) < TIP_TOLERANCE
        np.testing.assert_allclose(
            site.xmat.reshape(3, 3), rotation @ ours.rotations[name], atol=1e-8
        )


def test_chain_without_torsion_has_a_locked_twist(gravity_config):
    """The torsion-free model cannot twist: MuJoCo's balls twist against TWIST_LOCK k (with
    the drive), under an axial coil moment that MuJoCo's bare ball would let twist."""
    config = gravity_config
    catheter = Catheter(config, joint=RotationVector())
    model = mujoco.MjModel.from_xml_string(chain_mjcf(catheter.prbm.chain, config, frame="z-up"))
    drive = CoilDrive(model)
    rotation = drive.world_from_package
    force, currents = _case(45.0)
    axial = _turn(45.0) @ np.array([0.0, 0.0, 2e-5])
    ours = catheter.solve(
        currents,
        loads=[
            PointLoad.at(config, "tip", force=force),
            PointLoad.at(config, "coil2", moment=axial),
        ],
    )
    point_loads = [
        ("tip", rotation @ force, (0.0, 0.0, 0.0)),
        ("coil2", (0, 0, 0), rotation @ axial),
    ]
    data = mujoco.MjData(model)
    drive.rest(data, currents, point_loads=point_loads)
    error = np.linalg.norm(data.site("tip").xpos - rotation @ ours.tip_position)
    assert error < LOCKED_TIP_TOLERANCE
    for j in range(1, catheter.prbm.chain.n_joints + 1):
        address = model.joint(f"joint_{j}").qposadr[0]
        theta = np.zeros(3)
        mujoco.mju_quat2Vel(theta, data.qpos[address : address + 4], 1.0)
        assert abs(theta[2]) < 1e-4  # the lock's twist, against 0.15 rad for the bare ball


def test_passive_callback_drives_plain_mj_step(torsion_catheter):
    """Inside ``installed()``, plain ``mj_step`` (as mujoco.viewer calls it) simulates the
    actuated catheter; on exit the previous callback is back."""
    config = default_config()
    catheter = Catheter(config, joint=RotationVector(torsion=True))
    model = mujoco.MjModel.from_xml_string(chain_mjcf(catheter.prbm.chain, config))
    drive = CoilDrive(model)
    currents = {"coil1": (0.2, -0.1, 0.3), "coil2": (0.0, 0.3, 0.0)}
    ours = catheter.solve(currents)
    data = mujoco.MjData(model)
    before = mujoco.get_mjcb_passive()
    with drive.installed(currents) as handle:
        for _ in range(30_000):
            mujoco.mj_step(model, data)
            if np.abs(data.qvel).max() < 1e-12:
                break
        assert np.linalg.norm(data.site("tip").xpos - ours.tip_position) < TIP_TOLERANCE
        handle.currents = None  # switched off: back to straight
        with pytest.raises(ConfigError, match="beyond the limit"):
            handle.currents = {"coil1": (0.0, 0.0, 100.0)}
    assert mujoco.get_mjcb_passive() is before


def test_current_schedule_is_a_function_of_time():
    config = default_config()
    catheter = Catheter(config, joint=RotationVector(torsion=True))
    model = mujoco.MjModel.from_xml_string(chain_mjcf(catheter.prbm.chain, config))
    drive = CoilDrive(model)
    data = mujoco.MjData(model)
    drive.step(data, lambda t: {"coil1": (0.3 if t >= 0.05 else 0.0, 0.0, 0.0)}, nstep=50)
    np.testing.assert_allclose(data.site("tip").xpos, [0, 0, config.tube.length], atol=1e-12)
    drive.step(data, lambda t: {"coil1": (0.3 if t >= 0.05 else 0.0, 0.0, 0.0)}, nstep=200)
    assert np.linalg.norm(data.site("tip").xpos[:2]) > 1e-4
    assert not data.qfrc_applied.any()  # the drive's forces are not left behind


def test_drive_refuses_foreign_models_and_bad_currents():
    with pytest.raises(ConfigError, match="catheter_prbm"):
        CoilDrive(mujoco.MjModel.from_xml_string("<mujoco><worldbody/></mujoco>"))
    config = default_config()
    catheter = Catheter(config, joint=RotationVector(torsion=True))
    drive = CoilDrive(mujoco.MjModel.from_xml_string(chain_mjcf(catheter.prbm.chain, config)))
    for bad, match in [
        ({"coil9": (0, 0, 0)}, "unknown coil set"),
        ({"coil1": (0, 0)}, "3 real numbers"),
        ({"coil1": (0, 0, float("nan"))}, "finite"),
        ({"coil1": (0, 0, 2.0)}, "beyond the limit"),
        (np.zeros(5), r"expected \(6,\)"),
        ("0.3", "6 real numbers"),
    ]:
        with pytest.raises(ConfigError, match=match):
            drive.current_vector(bad)


def test_mjcf_renders_off_screen_at_its_buffer_size():
    config = default_config()
    catheter = Catheter(config, joint=RotationVector(torsion=True))
    model = mujoco.MjModel.from_xml_string(chain_mjcf(catheter.prbm.chain, config))
    assert (model.vis.global_.offwidth, model.vis.global_.offheight) == (1280, 960)
    assert model.nlight >= 1
    assert set(model.site_group) == {3} and model.site_size[:, 0].max() < 1e-3
    try:
        renderer = mujoco.Renderer(model, 960, 1280)
    except Exception as error:  # no OpenGL context on this machine (MUJOCO_GL)
        pytest.skip(f"no off-screen OpenGL: {error}")
    data = mujoco.MjData(model)
    mujoco.mj_forward(model, data)
    renderer.update_scene(data)
    image = renderer.render()
    assert image.shape == (960, 1280, 3) and image.std() > 1.0  # not a blank frame
    renderer.close()


@pytest.mark.parametrize("torsion", [False, True], ids=["no-torsion", "torsion"])
def test_deflect_json_joint_values_pose_the_exported_files(tmp_path, torsion):
    """deflect --json's joint values, set as MuJoCo's qpos (MJCF) and as the URDF's revolute
    angles (Pinocchio; with torsion, where they exist), put the tip where deflect does."""
    import json

    import pinocchio as pin

    from test_cli import run

    flags = ["--torsion"] if torsion else []
    args = ["deflect", "--model", "prbm", "--spatial", *flags, "--force", "tip", "3e-3", "2e-3"]
    document = json.loads(run(*args, "0", "--moment", "tip", "0", "0", "1e-5", "--json").stdout)
    tip = np.array(document["points"][-1]["position"])
    rotation = np.array(document["points"][-1]["rotation"])
    w, x, y, z = document["points"][-1]["quaternion"]
    quat = np.zeros(9)
    mujoco.mju_quat2Mat(quat, np.array([w, x, y, z]))
    np.testing.assert_allclose(quat.reshape(3, 3), rotation, atol=1e-15)
    joints = document["joints"]
    mjcf = tmp_path / "catheter.xml"
    run("export-mjcf", "--frame", "package", *flags, "-o", str(mjcf))
    model = mujoco.MjModel.from_xml_path(str(mjcf))
    data = mujoco.MjData(model)
    data.qpos[:] = joints["qpos"]
    mujoco.mj_kinematics(model, data)
    np.testing.assert_allclose(data.site("tip").xpos, tip, atol=1e-15)
    for name, value in joints["mjcf"].items():
        address = model.joint(name).qposadr[0]
        np.testing.assert_array_equal(data.qpos[address : address + len(value)], value)
    if not torsion:
        assert joints["urdf"] is None  # R_x R_y cannot express exp(theta^) with theta_z = 0
        return
    urdf = tmp_path / "catheter.urdf"
    run("export-urdf", "--frame", "package", "--torsion", "-o", str(urdf))
    robot = pin.buildModelFromUrdf(str(urdf))
    pose = robot.createData()
    q = np.zeros(robot.nq)
    for name, value in joints["urdf"].items():
        q[robot.joints[robot.getJointId(name)].idx_q] = value
    pin.framesForwardKinematics(robot, pose, q)
    np.testing.assert_allclose(pose.oMf[robot.getFrameId("tip")].translation, tip, atol=1e-14)


def test_prefixed_exports_read_back_and_drive(tmp_path):
    """--prefix: every name carries it; the URDF reads back as the same chain, and the drive
    finds a prefixed MJCF's record and names."""
    from catheter_prbm.prbm import chain_from_urdf, read_urdf
    from test_cli import run

    urdf, mjcf = tmp_path / "a.urdf", tmp_path / "a.xml"
    run("export-urdf", "--prefix", "left_", "-o", str(urdf))
    run("export-urdf", "-o", str(tmp_path / "plain.urdf"))
    ours = chain_from_urdf(read_urdf(urdf))
    assert ours == chain_from_urdf(read_urdf(tmp_path / "plain.urdf"))
    assert 'name="link_' not in urdf.read_text() and 'name="left_link_0"' in urdf.read_text()
    run("export-mjcf", "--torsion", "--prefix", "left_", "-o", str(mjcf))
    model = mujoco.MjModel.from_xml_path(str(mjcf))
    assert all(
        (mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_BODY, i) or "world").startswith(
            ("left_", "world")
        )
        for i in range(model.nbody)
    )
    drive = CoilDrive(model)
    assert drive.prefix == "left_"
    data = mujoco.MjData(model)
    drive.step(
        data, {"coil1": (0.3, 0.0, 0.0)}, nstep=300, point_loads=[("tip", (0, 0, 0), (0, 0, 0))]
    )
    assert (
        np.linalg.norm(data.site("left_tip").xpos - drive.world_from_package @ [0, 0, 0.06]) > 1e-4
    )
    bad = run("export-mjcf", "--prefix", "a b", "-o", str(tmp_path / "x.xml"), check=False)
    assert bad.returncode == 2 and "prefix" in bad.stderr and not (tmp_path / "x.xml").exists()


def test_documented_current_step_example_runs(tmp_path):
    """docs/examples/mujoco_current_step.py (docs/simulators.md) writes its plot and its
    rendering, and ends at the statics' equilibrium."""
    import subprocess
    import sys
    from pathlib import Path

    script = Path(__file__).resolve().parents[1] / "docs" / "examples" / "mujoco_current_step.py"
    result = subprocess.run(
        [sys.executable, str(script), "--out", str(tmp_path), "--duration", "4"],
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert result.returncode == 0, result.stderr
    gap = float(result.stdout.split("distance to the static equilibrium:")[1].split()[0])
    assert gap < 1e-6  # 4 s of the decaying oscillation (6 s: 6e-11 m)
    assert (tmp_path / "mujoco_current_step.png").stat().st_size > 10_000
    assert (tmp_path / "mujoco_render.png").stat().st_size > 10_000


def test_exports_write_to_stdout_with_dash(tmp_path, monkeypatch):
    """-o -: the document on stdout (the file's exact text), the summary on stderr, and no
    file named '-'."""
    from test_cli import run

    monkeypatch.chdir(tmp_path)
    urdf = run("export-urdf", "-o", "-")
    assert urdf.stdout.startswith("<?xml") and urdf.stdout.rstrip().endswith("</robot>")
    assert "wrote stdout" in urdf.stderr and "gimbal chain" in urdf.stderr
    run("export-urdf", "-o", "file.urdf")
    assert urdf.stdout == (tmp_path / "file.urdf").read_text()
    mjcf = run("export-mjcf", "--torsion", "-o", "-")
    assert mujoco.MjModel.from_xml_string(mjcf.stdout).nq == 16
    assert "wrote stdout" in mjcf.stderr
    assert not (tmp_path / "-").exists()
