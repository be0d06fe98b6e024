"""The exported URDF in other robotics tools, loaded unchanged (issue 11): check_urdf,
Pinocchio, yourdfpy, MuJoCo, PyBullet and Drake; and the same static equilibrium from the
kinematics of MuJoCo (run to rest), PyBullet and Drake (Newton on their Jacobians) as the
statics'; and under gravity, from each tool's own generalized gravity of the file's masses
(tube links, coils), the same equilibrium as the statics with the coil and tube weights.
Tools that are not installed are skipped."""

from __future__ import annotations

import shutil
import subprocess
import xml.etree.ElementTree as ET

import numpy as np
import pytest

from catheter_prbm import PointLoad
from catheter_prbm.prbm import PrbmModel
from catheter_prbm.prbm.joints import Gimbal, joint_model
from test_cli import run

# A tip force in the xz-plane: the URDF's per-revolute springs (the gimbal chain) and the
# rotation-vector model coincide there (docs/prbm.md), so every tool must reproduce deflect.
TIP_FORCE = (4e-3, 0.0, -1e-3)
# The same force turned 37 deg about the tube axis: there the file's springs on its revolutes
# are the gimbal chain, which the tools must reproduce (deflect --joint-type gimbal).
TURNED_FORCE = (*(4e-3 * np.array([np.cos(np.radians(37.0)), np.sin(np.radians(37.0))])), -1e-3)
# Newton on a tool's Jacobian stops at |residual| < 1e-13 N m: angles within ~1e-10 rad.
ANGLE_TOLERANCE = 1e-8
# Gravity: the default -x (in the xz-plane: the rotation-vector chain), and turned 37 deg about
# the tube axis (the file's revolutes: the gimbal chain).
GRAVITY_CASES = [
    ((-1.0, 0.0, 0.0), "rotation-vector"),
    ((-np.cos(np.radians(37.0)), -np.sin(np.radians(37.0)), 0.0), "gimbal"),
]
# Tip under gravity, tool vs statics [m]. The file's marker masses (gimbal links, the tip) are
# taken from their neighbours so that its generalized gravity is the statics' (test_gravity.py:
# to rounding): measured 3e-17 m in Pinocchio, MuJoCo and Drake, 2e-9 m in PyBullet (whose
# inverse dynamics are less exact). The bound is 1e-6 m; this is 1e-8 m.
GRAVITY_TIP_TOLERANCE = 1e-8


@pytest.fixture(scope="module")
def exported(tmp_path_factory):
    """The export in the package's frame (tube along +z), where the tools' loads and gravity
    are set in that frame."""
    path = tmp_path_factory.mktemp("urdf") / "catheter.urdf"
    run("export-urdf", "--frame", "package", "-o", str(path))
    return path


def _statics(force, joint_type="rotation-vector"):
    from catheter_prbm import default_config

    config = default_config()
    model = PrbmModel(config, joint=joint_model(True, False, joint_type))
    solution = model.solve([PointLoad.at(config, "tip", force=force)])
    assert np.abs(solution.angles).max() > 0.1
    return model, solution


@pytest.fixture(scope="module")
def reference():
    return _statics(TIP_FORCE)


CASES = [(TIP_FORCE, "rotation-vector"), (TURNED_FORCE, "gimbal")]


def _springs(path):
    """springStiffness of every revolute, from the file's <gazebo> elements [N m/rad]."""
    root = ET.parse(path).getroot()
    return {
        element.attrib["reference"]: float(element.find("springStiffness").text)
        for element in root.findall("gazebo")
        if element.find("springStiffness") is not None  # not the preserveFixedJoint ones
    }


def _mujoco_spec(mujoco, path, armature=None):
    """The URDF at ``path`` as MuJoCo imports it, with fusestatic off (the tip keeps a body to
    push on) and each revolute's spring set from the file (MuJoCo reads none from URDF)."""
    spec = mujoco.MjSpec.from_file(str(path))
    spec.compiler.fusestatic = False
    springs = _springs(path)
    for joint in spec.joints:
        joint.stiffness = [springs[joint.name], 0.0, 0.0]
        if armature is not None:
            joint.armature = armature
    return spec


def _newton(residual, q0, tolerance=1e-13):
    """Newton with a central-difference Jacobian on a tool's static residual, to |r| <
    ``tolerance`` [N m]."""
    q = np.array(q0, dtype=float)
    for _ in range(50):
        r = residual(q)
        if np.abs(r).max() < tolerance:
            return q
        h = 1e-7
        jacobian = np.column_stack(
            [(residual(q + h * e) - residual(q - h * e)) / (2 * h) for e in np.eye(len(q))]
        )
        q = q - np.linalg.solve(jacobian, r)
    raise AssertionError(f"Newton did not converge: |r| = {np.abs(r).max():.3g}")


def _mujoco_rest(mujoco, compiled, data, wrenches, max_steps=400_000):
    """Run MuJoCo until |qdot| < 1e-12 rad/s under ``wrenches()``: (body, world force, world
    moment) at each body's origin, evaluated at every step's kinematics."""
    for step in range(max_steps):
        mujoco.mj_step1(compiled, data)
        data.qfrc_applied[:] = 0.0
        for body, force, moment in wrenches():
            mujoco.mj_applyFT(
                compiled, data, force, moment, data.xpos[body].copy(), body, data.qfrc_applied
            )
        mujoco.mj_step2(compiled, data)
        if step > 100 and np.abs(data.qvel).max() < 1e-12:
            return
    raise AssertionError("MuJoCo did not come to rest")


def test_check_urdf_parses_it(exported):
    if shutil.which("check_urdf") is None:
        pytest.skip("check_urdf (liburdfdom-tools) not installed")
    result = subprocess.run(["check_urdf", str(exported)], capture_output=True, text=True)
    assert result.returncode == 0, result.stderr
    assert "root Link: world" in result.stdout


def test_pinocchio_and_yourdfpy_load_it(exported):
    import pinocchio as pin
    import yourdfpy

    model = pin.buildModelFromUrdf(str(exported))
    assert model.nq == 8 and model.existFrame("tip")
    urdf = yourdfpy.URDF.load(str(exported))
    assert len(urdf.actuated_joints) == 8


def test_mujoco_loads_it_and_rests_at_the_statics(exported, reference):
    """MuJoCo reads no springs from URDF: they are set from the file; nothing else is edited
    (fusestatic off only so that the tip keeps a body to push on)."""
    mujoco = pytest.importorskip("mujoco")
    model, solution = reference
    compiled = mujoco.MjModel.from_xml_path(str(exported))  # loads unchanged
    assert compiled.nq == 8
    spec = _mujoco_spec(mujoco, exported, armature=1e-10)
    spec.option.gravity = [0.0, 0.0, 0.0]
    spec.option.integrator = mujoco.mjtIntegrator.mjINT_IMPLICIT
    compiled = spec.compile()
    data = mujoco.MjData(compiled)
    tip = mujoco.mj_name2id(compiled, mujoco.mjtObj.mjOBJ_BODY, "tip")
    _mujoco_rest(mujoco, compiled, data, lambda: [(tip, np.array(TIP_FORCE), np.zeros(3))])
    order = [
        compiled.jnt_qposadr[mujoco.mj_name2id(compiled, mujoco.mjtObj.mjOBJ_JOINT, n)]
        for n in model.chain.dof_names()
    ]
    np.testing.assert_allclose(data.qpos[order], solution.angles, atol=ANGLE_TOLERANCE)
    np.testing.assert_allclose(data.xpos[tip], solution.position("tip"), atol=1e-9)
    assert data.ncon == 0  # the collision cylinders leave the bent joints free


@pytest.mark.parametrize(("force", "joint_type"), CASES, ids=["xz", "turned-37deg"])
def test_pybullet_loads_it_with_the_files_masses_and_its_kinematics_give_the_statics(
    exported, force, joint_type
):
    pybullet = pytest.importorskip("pybullet")
    model, solution = _statics(force, joint_type)
    client = pybullet.connect(pybullet.DIRECT)
    try:
        body = pybullet.loadURDF(
            str(exported), flags=pybullet.URDF_USE_INERTIA_FROM_FILE, physicsClientId=client
        )
        root = ET.parse(exported).getroot()
        masses = {
            link.attrib["name"]: float(link.find("inertial/mass").attrib["value"])
            for link in root.findall("link")
            if link.find("inertial/mass") is not None
        }
        info = [
            pybullet.getJointInfo(body, i, physicsClientId=client)
            for i in range(pybullet.getNumJoints(body, physicsClientId=client))
        ]
        for i, joint in enumerate(info):
            link = joint[12].decode()
            assert pybullet.getDynamicsInfo(body, i, physicsClientId=client)[0] == pytest.approx(
                masses[link], rel=1e-12
            ), link  # no 1 kg default for any link
        assert pybullet.getDynamicsInfo(body, -1, physicsClientId=client)[0] == 0.0  # static
        index = {joint[1].decode(): i for i, joint in enumerate(info)}
        revolutes = [index[name] for name in model.chain.dof_names()]
        tip = next(i for i, joint in enumerate(info) if joint[12].decode() == "tip")
        springs = _springs(exported)
        stiffness = np.array([springs[name] for name in model.chain.dof_names()])
        movable = [i for i, joint in enumerate(info) if joint[2] != pybullet.JOINT_FIXED]

        def residual(q):
            for i, angle in zip(revolutes, q, strict=True):
                pybullet.resetJointState(body, i, angle, physicsClientId=client)
            jacobian = _pybullet_jacobian(pybullet, client, body, tip, movable, q, revolutes)
            return stiffness * q - np.asarray(jacobian).T @ np.array(force)

        angles = _newton(residual, solution.angles + 0.01)
        np.testing.assert_allclose(angles, solution.angles, atol=ANGLE_TOLERANCE)
    finally:
        pybullet.disconnect(client)


def _pybullet_layout(pybullet, client, body, names, path):
    """PyBullet's joints of a loaded chain: (joint infos, movable joint indices, link name ->
    index, the columns of ``names`` among the movable joints, their springs from the file
    [N m/rad], and a function from the chain's angles to all movable joints' positions)."""
    info = [
        pybullet.getJointInfo(body, i, physicsClientId=client)
        for i in range(pybullet.getNumJoints(body, physicsClientId=client))
    ]
    movable = [i for i, joint in enumerate(info) if joint[2] != pybullet.JOINT_FIXED]
    index = {joint[1].decode(): i for i, joint in enumerate(info)}
    links = {joint[12].decode(): i for i, joint in enumerate(info)}
    columns = [movable.index(index[name]) for name in names]
    springs = _springs(path)
    stiffness = np.array([springs[name] for name in names])

    def positions(q):
        full = [0.0] * len(movable)
        for column, angle in zip(columns, q, strict=True):
            full[column] = float(angle)
        return full

    return info, movable, links, columns, stiffness, positions


def _pybullet_jacobian(pybullet, client, body, link, movable, q, revolutes):
    """Translational Jacobian (3, n_revolutes) of ``link``'s origin at angles q."""
    positions = [0.0] * len(movable)
    for i, angle in zip(revolutes, q, strict=True):
        positions[movable.index(i)] = float(angle)
    translational, _ = pybullet.calculateJacobian(
        body,
        link,
        [0.0, 0.0, 0.0],
        positions,
        [0.0] * len(movable),
        [0.0] * len(movable),
        physicsClientId=client,
    )
    translational = np.asarray(translational)
    return translational[:, [movable.index(i) for i in revolutes]]


@pytest.mark.parametrize(("force", "joint_type"), CASES, ids=["xz", "turned-37deg"])
def test_drake_welds_it_to_the_world_and_its_kinematics_give_the_statics(
    exported, force, joint_type
):
    pytest.importorskip("pydrake")
    from pydrake.multibody.parsing import Parser
    from pydrake.multibody.plant import MultibodyPlant
    from pydrake.multibody.tree import JacobianWrtVariable

    model, solution = _statics(force, joint_type)
    plant = MultibodyPlant(0.0)
    Parser(plant).AddModels(str(exported))
    plant.Finalize()
    assert plant.num_positions() == 8  # welded: no floating base
    context = plant.CreateDefaultContext()
    names = model.chain.dof_names()
    addresses = [plant.GetJointByName(name).position_start() for name in names]
    springs = _springs(exported)
    stiffness = np.array([springs[name] for name in names])
    tip = plant.GetFrameByName("tip")
    world = plant.world_frame()

    def residual(q):
        positions = np.zeros(plant.num_positions())
        positions[addresses] = q
        plant.SetPositions(context, positions)
        jacobian = plant.CalcJacobianTranslationalVelocity(
            context, JacobianWrtVariable.kQDot, tip, np.zeros(3), world, world
        )[:, addresses]
        return stiffness * q - jacobian.T @ np.array(force)

    angles = _newton(residual, solution.angles + 0.01)
    np.testing.assert_allclose(angles, solution.angles, atol=ANGLE_TOLERANCE)


def _drake_setter(plant, context, addresses):
    """Set a Drake plant's positions: the chain's revolute angles at ``addresses``, others 0."""

    def configure(q):
        positions = np.zeros(plant.num_positions())
        positions[addresses] = q
        plant.SetPositions(context, positions)

    return configure


def _gravity_statics(direction, joint_type):
    """deflect --gravity: the coil weights and the tube's weight, with gravity along
    ``direction``."""
    import dataclasses

    from catheter_prbm import default_config

    config = default_config()
    gravity = dataclasses.replace(config.gravity, enabled=True, direction=direction)
    config = dataclasses.replace(config, gravity=gravity)
    assert config.gravity.tube  # the default: the file's tube masses weigh too
    model = PrbmModel(config, joint=joint_model(True, False, joint_type))
    solution = model.solve([])
    assert np.abs(solution.angles).max() > 0.1
    return model, solution, np.array(config.gravity.acceleration)


GRAVITY_IDS = ["xz", "turned-37deg"]


@pytest.mark.parametrize(("direction", "joint_type"), GRAVITY_CASES, ids=GRAVITY_IDS)
def test_pinocchio_gravity_of_the_files_masses_gives_the_statics(exported, direction, joint_type):
    import pinocchio as pin

    model, solution, acceleration = _gravity_statics(direction, joint_type)
    robot = pin.buildModelFromUrdf(str(exported))
    robot.gravity.linear = acceleration
    data = robot.createData()
    names = model.chain.dof_names()
    index = [robot.joints[robot.getJointId(name)].idx_q for name in names]
    springs = _springs(exported)
    stiffness = np.array([springs[name] for name in names])

    def configuration(q):
        full = np.zeros(robot.nq)
        full[index] = q
        return full

    def residual(q):
        return stiffness * q + pin.computeGeneralizedGravity(robot, data, configuration(q))[index]

    angles = _newton(residual, solution.angles + 0.01)
    pin.framesForwardKinematics(robot, data, configuration(angles))
    tip = data.oMf[robot.getFrameId("tip")].translation
    assert np.linalg.norm(tip - solution.position("tip")) < GRAVITY_TIP_TOLERANCE


@pytest.mark.parametrize(("direction", "joint_type"), GRAVITY_CASES, ids=GRAVITY_IDS)
def test_mujoco_gravity_of_the_files_masses_gives_the_statics(exported, direction, joint_type):
    """Newton on MuJoCo's own static balance, qfrc_bias (gravity at rest) = qfrc_passive (its
    springs, set from the file); fusestatic off only so that the tip keeps a body."""
    mujoco = pytest.importorskip("mujoco")
    model, solution, acceleration = _gravity_statics(direction, joint_type)
    spec = _mujoco_spec(mujoco, exported)
    spec.option.gravity = acceleration.tolist()
    compiled = spec.compile()
    data = mujoco.MjData(compiled)
    order = [
        compiled.jnt_qposadr[mujoco.mj_name2id(compiled, mujoco.mjtObj.mjOBJ_JOINT, n)]
        for n in model.chain.dof_names()
    ]

    def residual(q):
        data.qpos[:] = 0.0
        data.qpos[order] = q
        data.qvel[:] = 0.0
        mujoco.mj_forward(compiled, data)
        return (data.qfrc_bias - data.qfrc_passive)[order]

    angles = _newton(residual, solution.angles + 0.01)
    residual(angles)
    tip = mujoco.mj_name2id(compiled, mujoco.mjtObj.mjOBJ_BODY, "tip")
    assert np.linalg.norm(data.xpos[tip] - solution.position("tip")) < GRAVITY_TIP_TOLERANCE


@pytest.mark.parametrize(("direction", "joint_type"), GRAVITY_CASES, ids=GRAVITY_IDS)
def test_pybullet_gravity_of_the_files_masses_gives_the_statics(exported, direction, joint_type):
    pybullet = pytest.importorskip("pybullet")
    model, solution, acceleration = _gravity_statics(direction, joint_type)
    client = pybullet.connect(pybullet.DIRECT)
    try:
        body = pybullet.loadURDF(
            str(exported), flags=pybullet.URDF_USE_INERTIA_FROM_FILE, physicsClientId=client
        )
        pybullet.setGravity(*acceleration, physicsClientId=client)
        info, movable, _, columns, stiffness, positions = _pybullet_layout(
            pybullet, client, body, model.chain.dof_names(), exported
        )

        def residual(q):
            zero = [0.0] * len(movable)
            torque = pybullet.calculateInverseDynamics(
                body, positions(q), zero, zero, physicsClientId=client
            )
            return stiffness * q + np.asarray(torque)[columns]

        angles = _newton(residual, solution.angles + 0.01)
        for i, angle in zip(movable, positions(angles), strict=True):
            pybullet.resetJointState(body, i, angle, physicsClientId=client)
        tip = next(i for i, joint in enumerate(info) if joint[12].decode() == "tip")
        state = pybullet.getLinkState(
            body, tip, computeForwardKinematics=True, physicsClientId=client
        )
        position = np.asarray(state[4])  # the link frame's origin (the tip point)
        assert np.linalg.norm(position - solution.position("tip")) < GRAVITY_TIP_TOLERANCE
    finally:
        pybullet.disconnect(client)


@pytest.mark.parametrize(("direction", "joint_type"), GRAVITY_CASES, ids=GRAVITY_IDS)
def test_drake_gravity_of_the_files_masses_gives_the_statics(exported, direction, joint_type):
    pytest.importorskip("pydrake")
    from pydrake.multibody.parsing import Parser
    from pydrake.multibody.plant import MultibodyPlant

    model, solution, acceleration = _gravity_statics(direction, joint_type)
    plant = MultibodyPlant(0.0)
    Parser(plant).AddModels(str(exported))
    plant.mutable_gravity_field().set_gravity_vector(acceleration)
    plant.Finalize()
    context = plant.CreateDefaultContext()
    names = model.chain.dof_names()
    addresses = [plant.GetJointByName(name).position_start() for name in names]
    springs = _springs(exported)
    stiffness = np.array([springs[name] for name in names])

    configure = _drake_setter(plant, context, addresses)

    def residual(q):
        configure(q)
        return stiffness * q - plant.CalcGravityGeneralizedForces(context)[addresses]

    angles = _newton(residual, solution.angles + 0.01)
    configure(angles)
    tip = plant.GetFrameByName("tip").CalcPoseInWorld(context).translation()
    assert np.linalg.norm(tip - solution.position("tip")) < GRAVITY_TIP_TOLERANCE


def _sdformat(path, tmp_path):
    """The SDF that sdformat's URDF conversion (Gazebo's reading of URDF) makes of ``path``."""
    if shutil.which("ign") is None:
        pytest.skip("sdformat's converter (ign sdf: ignition-tools, libsdformat-dev) not installed")
    result = subprocess.run(["ign", "sdf", "-p", str(path)], capture_output=True, text=True)
    assert result.returncode == 0, result.stderr
    out = tmp_path / "catheter.sdf"
    out.write_text(result.stdout)
    check = subprocess.run(["ign", "sdf", "-k", str(out)], capture_output=True, text=True)
    assert "Valid." in check.stdout, check.stdout + check.stderr
    return out


def test_sdformat_conversion_keeps_every_link_and_spring(exported, tmp_path):
    """sdformat 12 drops a link of 1e-6 kg or less and everything after it; every moving link
    weighs more, and the reference points (kept by preserveFixedJoint, each above the cut-off)
    stay links on fixed joints: Gazebo's coil1, coil2 and tip frames."""
    sdf = ET.parse(_sdformat(exported, tmp_path)).getroot()
    urdf = ET.parse(exported).getroot()
    model = sdf.find("model")
    moving = {
        joint.find("child").attrib["link"]
        for joint in urdf.findall("joint")
        if joint.attrib["type"] == "revolute"
    }
    links = {link.attrib["name"] for link in model.findall("link")}
    assert links == moving | {"link_0", "coil1", "coil2", "tip"}
    fixed = {
        joint.attrib["name"]: joint.find("child").text
        for joint in model.findall("joint")
        if joint.attrib["type"] == "fixed"
    }
    assert {fixed[f"{name}_joint"] for name in ("coil1", "coil2", "tip")} == {
        "coil1",
        "coil2",
        "tip",
    }
    springs = _springs(exported)
    converted = {
        joint.attrib["name"]: float(joint.find("axis/dynamics/spring_stiffness").text)
        for joint in model.findall("joint")
        if joint.attrib["type"] == "revolute"
    }
    assert converted == pytest.approx(springs, rel=1e-15)
    total = sum(float(m.attrib["value"]) for m in urdf.iter("mass"))
    assert sum(float(m.text) for m in model.iter("mass")) == pytest.approx(total, rel=1e-12)


def test_drake_rests_the_sdformat_conversion_at_the_statics(exported, tmp_path):
    """The converted SDF in Drake, which reads its springs (spring_stiffness) itself: under
    gravity and a tip force, Newton on Drake's generalized forces (gravity, springs, the force
    through its Jacobian) comes to the statics' tip, at the offset of the URDF's tip_joint on
    link_n and at the SDF's own tip frame."""
    pytest.importorskip("pydrake")
    from pydrake.multibody.parsing import Parser
    from pydrake.multibody.plant import MultibodyPlant
    from pydrake.multibody.tree import JacobianWrtVariable, MultibodyForces

    sdf = _sdformat(exported, tmp_path)
    direction, joint_type = GRAVITY_CASES[1]
    model, _, acceleration = _gravity_statics(direction, joint_type)
    config = model.config
    force = np.array(TURNED_FORCE)
    solution = model.solve([PointLoad.at(config, "tip", force=tuple(force))])
    plant = MultibodyPlant(0.0)
    Parser(plant).AddModels(str(sdf))
    plant.mutable_gravity_field().set_gravity_vector(acceleration)
    plant.Finalize()
    assert plant.num_positions() == 8
    context = plant.CreateDefaultContext()
    addresses = [plant.GetJointByName(n).position_start() for n in model.chain.dof_names()]
    tip_joint = ET.parse(exported).getroot().find("joint[@name='tip_joint']")
    offset = np.array([float(v) for v in tip_joint.find("origin").attrib["xyz"].split()])
    last = plant.GetFrameByName(tip_joint.find("parent").attrib["link"])
    world = plant.world_frame()
    forces = MultibodyForces(plant)

    configure = _drake_setter(plant, context, addresses)

    def residual(q):
        configure(q)
        plant.CalcForceElementsContribution(context, forces)  # the SDF's springs
        jacobian = plant.CalcJacobianTranslationalVelocity(
            context, JacobianWrtVariable.kQDot, last, offset, world, world
        )
        total = (
            forces.generalized_forces()
            + plant.CalcGravityGeneralizedForces(context)
            + jacobian.T @ force
        )
        return -total[addresses]

    angles = _newton(residual, solution.angles + 0.01)
    configure(angles)
    tip = plant.CalcPointsPositions(context, last, offset, world).ravel()
    assert np.linalg.norm(tip - solution.position("tip")) < GRAVITY_TIP_TOLERANCE
    own = plant.GetFrameByName("tip").CalcPoseInWorld(context).translation()
    assert np.linalg.norm(own - solution.position("tip")) < GRAVITY_TIP_TOLERANCE


# --------------------------------------------------------------------------------------------
# The default export: a z-up world (gravity along -z, each tool's default), under tip forces and
# coil currents turned about the tube axis. The tools simulate the gimbal chain (what the file
# and export-urdf say); each rests where the package's gimbal statics put it.
# --------------------------------------------------------------------------------------------

TURNS = [0.0, 45.0, 77.0]
# PyBullet returns link poses rounded to single precision (positions ~3e-9 m here, orientations
# ~6e-8, which also turn the coil torques): measured 1.6e-8 m at 77 deg; the other tools 1e-8 m.
PYBULLET_TIP_TOLERANCE = 5e-8


@pytest.fixture(scope="module")
def exported_z_up(tmp_path_factory):
    path = tmp_path_factory.mktemp("urdf_z_up") / "catheter.urdf"
    result = run("export-urdf", "-o", str(path))
    assert "gimbal chain" in result.stderr and "z-up" in result.stdout
    return path


@pytest.fixture(scope="module")
def gimbal_catheter():
    import dataclasses

    from catheter_prbm import default_config
    from catheter_prbm.actuation import Catheter

    config = default_config()
    config = dataclasses.replace(config, gravity=dataclasses.replace(config.gravity, enabled=True))
    return Catheter(config, joint=Gimbal())


def _turned_case(catheter, degrees):
    """World (z-up) loads, the statics' tip in that world, and the coils' moments per frame:
    a tip force and currents turned by ``degrees`` about the tube axis."""
    from catheter_prbm.prbm.frames import world_from_package

    config = catheter.config
    a = np.radians(degrees)
    turn = np.array([[np.cos(a), -np.sin(a), 0.0], [np.sin(a), np.cos(a), 0.0], [0, 0, 1.0]])
    force = turn @ np.array([3e-3, 0.0, -1e-3])
    currents = {
        "coil1": np.r_[turn[:2, :2] @ [0.2, 0.1], 0.3],
        "coil2": np.r_[turn[:2, :2] @ [-0.1, 0.2], 0.0],
    }
    state = catheter.solve(currents, loads=[PointLoad.at(config, "tip", force=force)])
    rotation = world_from_package(config, "z-up")
    moments = {
        coil.name: np.asarray(coil.moment_per_ampere) * currents[coil.name] for coil in config.coils
    }
    field = rotation @ np.asarray(config.magnetic_field.vector)
    return {
        "force": rotation @ force,
        "moments": moments,  # coil frame [A m^2]
        "field": field,  # world [T]
        "tip": rotation @ state.tip_position,
        "angles": state.angles,
        "gravity": np.array([0.0, 0.0, -config.gravity.magnitude]),
    }


@pytest.mark.parametrize("degrees", TURNS)
def test_pinocchio_rests_the_z_up_export_at_the_gimbal_statics(
    exported_z_up, gimbal_catheter, degrees
):
    import pinocchio as pin

    case = _turned_case(gimbal_catheter, degrees)
    robot = pin.buildModelFromUrdf(str(exported_z_up))
    np.testing.assert_allclose(robot.gravity.linear, case["gravity"])  # its default
    data = robot.createData()
    names = gimbal_catheter.prbm.chain.dof_names()
    index = [robot.joints[robot.getJointId(name)].idx_q for name in names]
    springs = _springs(exported_z_up)
    stiffness = np.array([springs[name] for name in names])
    frames = {name: robot.getFrameId(name) for name in ("tip", "coil1", "coil2")}
    world = pin.ReferenceFrame.LOCAL_WORLD_ALIGNED

    def configuration(q):
        full = np.zeros(robot.nq)
        full[index] = q
        return full

    def residual(q):
        full = configuration(q)
        pin.computeJointJacobians(robot, data, full)
        pin.framesForwardKinematics(robot, data, full)
        generalized = -pin.computeGeneralizedGravity(robot, data, full)
        tip = pin.getFrameJacobian(robot, data, frames["tip"], world)
        generalized += tip[:3].T @ case["force"]
        for coil, moment in case["moments"].items():
            rotation = data.oMf[frames[coil]].rotation
            torque = np.cross(rotation @ moment, case["field"])
            jacobian = pin.getFrameJacobian(robot, data, frames[coil], world)
            generalized += jacobian[3:].T @ torque
        return stiffness * q - generalized[index]

    angles = _newton(residual, case["angles"] + 0.01)
    pin.framesForwardKinematics(robot, data, configuration(angles))
    assert np.linalg.norm(data.oMf[frames["tip"]].translation - case["tip"]) < 1e-8


@pytest.mark.parametrize("degrees", TURNS)
def test_mujoco_rests_the_z_up_export_at_the_gimbal_statics(
    exported_z_up, gimbal_catheter, degrees
):
    """MuJoCo's URDF import, run to rest with its own gravity (default -z), the file's springs
    (MuJoCo reads none from URDF) and the coil torques from its bodies' orientations."""
    mujoco = pytest.importorskip("mujoco")
    case = _turned_case(gimbal_catheter, degrees)
    spec = _mujoco_spec(mujoco, exported_z_up, armature=1e-8)
    spec.option.integrator = mujoco.mjtIntegrator.mjINT_IMPLICIT
    compiled = spec.compile()
    np.testing.assert_allclose(compiled.opt.gravity, case["gravity"])
    data = mujoco.MjData(compiled)
    tip = compiled.body("tip").id
    coils = {name: compiled.body(name).id for name in case["moments"]}

    def wrenches():
        coil_torques = [
            (
                body,
                np.zeros(3),
                np.cross(data.xmat[body].reshape(3, 3) @ case["moments"][name], case["field"]),
            )
            for name, body in coils.items()
        ]
        return [(tip, case["force"], np.zeros(3)), *coil_torques]

    _mujoco_rest(mujoco, compiled, data, wrenches)
    assert np.linalg.norm(data.xpos[tip] - case["tip"]) < 1e-8


@pytest.mark.parametrize("degrees", TURNS)
def test_pybullet_rests_the_z_up_export_at_the_gimbal_statics(
    exported_z_up, gimbal_catheter, degrees
):
    pybullet = pytest.importorskip("pybullet")
    case = _turned_case(gimbal_catheter, degrees)
    client = pybullet.connect(pybullet.DIRECT)
    try:
        body = pybullet.loadURDF(
            str(exported_z_up),
            useFixedBase=True,
            flags=pybullet.URDF_USE_INERTIA_FROM_FILE,
            physicsClientId=client,
        )
        pybullet.setGravity(*case["gravity"], physicsClientId=client)
        _, movable, links, columns, stiffness, positions = _pybullet_layout(
            pybullet, client, body, gimbal_catheter.prbm.chain.dof_names(), exported_z_up
        )

        def jacobians(link, q):
            zero = [0.0] * len(movable)
            linear, angular = pybullet.calculateJacobian(
                body, link, [0.0, 0.0, 0.0], positions(q), zero, zero, physicsClientId=client
            )
            return np.asarray(linear)[:, columns], np.asarray(angular)[:, columns]

        def residual(q):
            for i, angle in zip(movable, positions(q), strict=True):
                pybullet.resetJointState(body, i, angle, physicsClientId=client)
            zero = [0.0] * len(movable)
            gravity = np.asarray(
                pybullet.calculateInverseDynamics(
                    body, positions(q), zero, zero, physicsClientId=client
                )
            )[columns]
            generalized = -gravity + jacobians(links["tip"], q)[0].T @ case["force"]
            for coil, moment in case["moments"].items():
                state = pybullet.getLinkState(
                    body, links[coil], computeForwardKinematics=True, physicsClientId=client
                )
                rotation = np.asarray(pybullet.getMatrixFromQuaternion(state[5])).reshape(3, 3)
                torque = np.cross(rotation @ moment, case["field"])
                generalized += jacobians(links[coil], q)[1].T @ torque
            return stiffness * q - generalized

        # PyBullet's inverse dynamics and Jacobians leave a floor of ~3e-12 N m in the balance
        # (1e-10 N m moves the tip by ~1e-9 m at these stiffnesses)
        angles = _newton(residual, case["angles"] + 0.01, tolerance=1e-10)
        residual(angles)
        state = pybullet.getLinkState(
            body, links["tip"], computeForwardKinematics=True, physicsClientId=client
        )
        assert np.linalg.norm(np.asarray(state[4]) - case["tip"]) < PYBULLET_TIP_TOLERANCE
    finally:
        pybullet.disconnect(client)


@pytest.mark.parametrize("degrees", TURNS)
def test_drake_rests_the_z_up_export_at_the_gimbal_statics(exported_z_up, gimbal_catheter, degrees):
    pytest.importorskip("pydrake")
    from pydrake.multibody.parsing import Parser
    from pydrake.multibody.plant import MultibodyPlant
    from pydrake.multibody.tree import JacobianWrtVariable

    case = _turned_case(gimbal_catheter, degrees)
    plant = MultibodyPlant(0.0)
    Parser(plant).AddModels(str(exported_z_up))
    plant.Finalize()
    np.testing.assert_allclose(plant.gravity_field().gravity_vector(), case["gravity"])
    context = plant.CreateDefaultContext()
    names = gimbal_catheter.prbm.chain.dof_names()
    addresses = [plant.GetJointByName(name).position_start() for name in names]
    springs = _springs(exported_z_up)
    stiffness = np.array([springs[name] for name in names])
    world = plant.world_frame()
    configure = _drake_setter(plant, context, addresses)

    def residual(q):
        configure(q)
        generalized = plant.CalcGravityGeneralizedForces(context).copy()
        tip = plant.CalcJacobianTranslationalVelocity(
            context,
            JacobianWrtVariable.kQDot,
            plant.GetFrameByName("tip"),
            np.zeros(3),
            world,
            world,
        )
        generalized += tip.T @ case["force"]
        for coil, moment in case["moments"].items():
            frame = plant.GetFrameByName(coil)
            rotation = frame.CalcPoseInWorld(context).rotation().matrix()
            torque = np.cross(rotation @ moment, case["field"])
            spatial = plant.CalcJacobianSpatialVelocity(
                context, JacobianWrtVariable.kQDot, frame, np.zeros(3), world, world
            )
            generalized += spatial[:3].T @ torque
        return stiffness * q - generalized[addresses]

    angles = _newton(residual, case["angles"] + 0.01)
    configure(angles)
    tip = plant.GetFrameByName("tip").CalcPoseInWorld(context).translation()
    assert np.linalg.norm(tip - case["tip"]) < 1e-8


def test_gazebo_conversion_of_the_z_up_export_keeps_named_frames(exported_z_up, tmp_path):
    """``ign sdf -p`` of the default export: the coil and tip frames are links of their own,
    where the model puts them in the z-up world (Drake reads the SDF: straight pose)."""
    pytest.importorskip("pydrake")
    from pydrake.multibody.parsing import Parser
    from pydrake.multibody.plant import MultibodyPlant

    from catheter_prbm import default_config
    from catheter_prbm.prbm.frames import world_from_package

    config = default_config()
    sdf = _sdformat(exported_z_up, tmp_path)
    plant = MultibodyPlant(0.0)
    Parser(plant).AddModels(str(sdf))
    plant.Finalize()
    context = plant.CreateDefaultContext()
    rotation = world_from_package(config, "z-up")
    arc = {coil.name: coil.position for coil in config.coils} | {"tip": config.tube.length}
    for name, s in arc.items():
        pose = plant.GetBodyByName(name).EvalPoseInWorld(context)
        np.testing.assert_allclose(pose.translation(), rotation @ [0.0, 0.0, s], atol=1e-15)
        np.testing.assert_allclose(pose.rotation().matrix(), rotation, atol=1e-15)


def test_the_stated_gimbal_gap_is_the_default_catheters():
    """The export's notice gives the gap between the rotation-vector model and the gimbal chain
    URDF tools simulate, for the default catheter (5 mN tip force at 45 deg): it must stay
    true when the default parameters change."""
    from catheter_prbm import default_config
    from catheter_prbm.prbm.urdf import GIMBAL_NOTICE

    config = default_config()
    force = 5e-3 * np.array([np.cos(np.pi / 4), np.sin(np.pi / 4), 0.0])
    tips = [
        PrbmModel(config, joint=joint_model(True, False, kind))
        .solve([PointLoad.at(config, "tip", force=tuple(force))])
        .position("tip")
        for kind in ("rotation-vector", "gimbal")
    ]
    assert f"{1e3 * np.linalg.norm(tips[0] - tips[1]):.2f} mm" in GIMBAL_NOTICE
