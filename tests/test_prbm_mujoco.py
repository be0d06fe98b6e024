"""Cross-check against MuJoCo: the exported URDF loaded by ``mujoco``, joint springs set from the
chain, the same point loads applied at their points with ``mj_applyFT`` every step, integrated
with heavy damping until at rest. MuJoCo's kinematics, Jacobians and force mapping are
independent of ours (and of Pinocchio's)."""

import numpy as np
import pytest

from catheter_prbm import PointLoad
from catheter_prbm.prbm import PrbmModel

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
    data = mujoco.MjData(compiled)
    bodies = [
        mujoco.mj_name2id(
            compiled, mujoco.mjtObj.mjOBJ_BODY, chain.points[chain.point_index(load.s)].name
        )
        for load in loads
    ]
    addresses = [
        compiled.jnt_qposadr[mujoco.mj_name2id(compiled, mujoco.mjtObj.mjOBJ_JOINT, name)]
        for name in chain.dof_names()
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
            return data.qpos[addresses].copy()
    raise AssertionError("MuJoCo did not come to rest")


@pytest.mark.parametrize(
    ("spatial", "torsion"),
    [(False, False), (True, False), (True, True)],
    ids=["planar", "spatial", "torsion"],
)
def test_mujoco_rest_state_matches_our_statics(config, spatial, torsion):
    model = PrbmModel(config, spatial=spatial, torsion=torsion)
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
