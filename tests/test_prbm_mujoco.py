"""Cross-check against MuJoCo: the same point loads applied at their points with ``mj_applyFT``
every step, integrated with heavy damping until at rest. MuJoCo's kinematics, Jacobians, force
mapping and (ball) joint springs are independent of ours (and of Pinocchio's).

Revolute chains (planar, gimbal): the exported URDF loaded by ``mujoco``, joint springs set from
the chain. Rotation-vector chains: MuJoCo ball joints, whose spring is ``-k theta`` in the
rotation vector theta of the joint's quaternion (isotropic, twist included), which is the
rotation-vector joint's energy when its torsion stiffness equals its bending stiffness; the
chain is built with G J = E I for that test.
"""

import dataclasses

import numpy as np
import pytest

from catheter_prbm import PointLoad
from catheter_prbm.prbm import PrbmChain, PrbmModel, PrbmParameters, statics_for
from catheter_prbm.prbm.joints import RotationVector, joint_model
from catheter_prbm.prbm.statics import loads_array

mujoco = pytest.importorskip("mujoco")

# MuJoCo at rest vs our Newton root. The damped run stops when |qdot| < 1e-12 rad/s, leaving
# the angles ~1e-12 rad from equilibrium (measured 7e-13); the bound is 1e-8 rad.
ANGLE_TOLERANCE = 1e-8


def mujoco_rest(model, loads, max_steps=200_000):
    """Joint angles [rad] at which the MuJoCo model of ``model``'s URDF comes to rest."""
    chain = model.chain
    spec = mujoco.MjSpec.from_string(model.urdf())
    spec.compiler.fusestatic = False  # keep coil and tip bodies: loads act at their origins
    spec.option.gravity = [0.0, 0.0, 0.0]
    spec.option.integrator = mujoco.mjtIntegrator.mjINT_IMPLICIT
    spec.option.timestep = 1e-3
    # The URDF's massless links cannot move in MuJoCo; mass and inertia only set the dynamics
    # of the approach to rest, not the rest state.
    for body in spec.bodies[1:]:
        body.explicitinertial = True
        body.mass = 1e-3
        body.inertia = [1e-8, 1e-8, 1e-8]
        body.ipos = [0.0, 0.0, 0.0]
    stiffness = dict(zip(chain.dof_names(), chain.physical_stiffness(), strict=True))
    for joint in spec.joints:  # MuJoCo reads no stiffness from URDF
        joint.stiffness = [stiffness[joint.name], 0.0, 0.0]
        joint.damping = [2e-4, 0.0, 0.0]
        joint.springref = 0.0
    compiled = spec.compile()
    data = run_to_rest(compiled, chain, loads, max_steps)
    addresses = [
        compiled.jnt_qposadr[mujoco.mj_name2id(compiled, mujoco.mjtObj.mjOBJ_JOINT, name)]
        for name in chain.dof_names()
    ]
    return data.qpos[addresses].copy()


def run_to_rest(compiled, chain, loads, max_steps=200_000):
    """Damped MuJoCo run under the point loads (``mj_applyFT`` at the reference bodies'
    origins every step) until |qdot| < 1e-12 rad/s; returns the MjData at rest."""
    data = mujoco.MjData(compiled)
    bodies = [
        mujoco.mj_name2id(
            compiled, mujoco.mjtObj.mjOBJ_BODY, chain.points[chain.point_index(load.s)].name
        )
        for load in loads
    ]
    for step in range(max_steps):
        mujoco.mj_step1(compiled, data)  # kinematics at the current state
        data.qfrc_applied[:] = 0.0
        for load, body in zip(loads, bodies, strict=True):
            mujoco.mj_applyFT(
                compiled,
                data,
                np.asarray(load.force, dtype=float),
                np.asarray(load.moment, dtype=float),
                data.xpos[body].copy(),  # the reference frame's origin, in world
                body,
                data.qfrc_applied,
            )
        mujoco.mj_step2(compiled, data)
        if step > 100 and np.abs(data.qvel).max() < 1e-12:
            return data
    raise AssertionError("MuJoCo did not come to rest")


@pytest.mark.parametrize(
    ("spatial", "torsion"),
    [(False, False), (True, False), (True, True)],
    ids=["planar", "gimbal", "gimbal-torsion"],
)
def test_mujoco_rest_state_matches_our_statics(config, spatial, torsion):
    model = PrbmModel(config, joint=joint_model(spatial, torsion, "gimbal"))
    out = 1.0 if spatial else 0.0
    loads = [
        PointLoad.at(config, "tip", force=(3e-3, 2e-3 * out, -1e-3)),
        PointLoad.at(config, "coil1", moment=(4e-5 * out, -5e-5, 3e-5 * out)),
        PointLoad.at(config, "coil2", force=(-1e-3, 1e-3 * out, 0.0)),
    ]
    ours = model.solve(loads).angles
    assert np.abs(ours).max() > 0.1  # a large deflection, not a linear check
    theirs = mujoco_rest(model, loads)
    np.testing.assert_allclose(theirs, ours, rtol=0, atol=ANGLE_TOLERANCE)


def ball_chain_mjcf(chain):
    """MJCF of a rotation-vector chain with ball joints (stiffness k_j E I / L, damped)."""
    lengths = chain.physical_link_lengths()
    stiffness = np.asarray(chain.parameters.stiffness) * chain.bending_stiffness / chain.length
    inertial = '<inertial pos="0 0 0" mass="1e-3" diaginertia="1e-8 1e-8 1e-8"/>'
    starts = [0.0, *np.cumsum(lengths)[:-1]]
    points = {m: [] for m in range(chain.n_joints + 1)}
    for point in chain.points:
        offset = point.s - starts[point.joints_before]
        points[point.joints_before].append(
            f'<body name="{point.name}" pos="0 0 {float(offset)!r}">{inertial}</body>'
        )
    body = ""
    for j in range(chain.n_joints, 0, -1):
        body = (
            f'<body name="link_{j}" pos="0 0 {float(lengths[j - 1])!r}">'
            f'<joint name="joint_{j}" type="ball" stiffness="{float(stiffness[j - 1])!r}" '
            f'damping="2e-4"/>{inertial}{"".join(points[j])}{body}</body>'
        )
    return (
        '<mujoco><option gravity="0 0 0" timestep="1e-3" integrator="implicit"/>'
        f'<worldbody><body name="link_0">{inertial}{"".join(points[0])}{body}</body>'
        "</worldbody></mujoco>"
    )


def test_mujoco_ball_joints_match_the_rotation_vector_statics(config):
    """A large 3D load on a rotation-vector chain with torsion and G J = E I: MuJoCo's ball
    joints come to rest at our joints' rotation vectors."""
    rng = np.random.default_rng(5)
    r = rng.uniform(0.1, 1.0, 5)
    parameters = PrbmParameters(tuple(r / r.sum()), tuple(rng.uniform(3.0, 6.0, 4)))
    chain = PrbmChain.from_config(config, parameters, joint=RotationVector(torsion=True))
    chain = dataclasses.replace(chain, torsional_stiffness=chain.bending_stiffness)
    loads = [
        PointLoad.at(config, "tip", force=(3e-3, 2e-3, -1e-3)),
        PointLoad.at(config, "coil1", moment=(4e-5, -5e-5, 3e-5)),
        PointLoad.at(config, "coil2", force=(-1e-3, 1e-3, 0.0), moment=(0, 0, 2e-5)),
    ]
    statics = statics_for(chain)
    ours, *_ = statics.solve(loads_array(chain, loads), parameters.to_vector())
    assert np.abs(ours).max() > 0.1
    compiled = mujoco.MjModel.from_xml_string(ball_chain_mjcf(chain))
    data = run_to_rest(compiled, chain, loads)
    theirs = np.zeros(chain.n_dofs)
    for j in range(chain.n_joints):
        address = compiled.jnt_qposadr[j]
        mujoco.mju_quat2Vel(theirs[3 * j : 3 * j + 3], data.qpos[address : address + 4], 1.0)
    np.testing.assert_allclose(theirs, ours, rtol=0, atol=ANGLE_TOLERANCE)
