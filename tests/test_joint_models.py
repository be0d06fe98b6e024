"""Joint models as types (catheter_prbm.prbm.joints): each owns its coordinates, CasADi
kinematics, Pinocchio joint and MJCF joints; the deprecated spatial / torsion / joint_type
arguments still give the same chains, with a warning naming the replacement."""

from __future__ import annotations

import re

import casadi as ca
import numpy as np
import pytest

from catheter_prbm import ConfigError, PointLoad, default_config
from catheter_prbm.errors import CatheterPrbmDeprecationWarning
from catheter_prbm.prbm import PrbmChain, PrbmModel, chain_from_urdf, urdf_from_chain
from catheter_prbm.prbm.joints import (
    Gimbal,
    JointModel,
    Planar,
    RotationVector,
    joint_model,
    joint_named,
)

MODELS = [Planar(), RotationVector(), RotationVector(torsion=True), Gimbal(), Gimbal(torsion=True)]


@pytest.mark.parametrize("joint", MODELS, ids=repr)
def test_each_model_states_its_coordinates_and_round_trips_by_name(joint):
    expected = {False: (1,), True: (0, 1, 2) if joint.torsion else (0, 1)}[joint.spatial]
    assert joint.coordinates == expected and joint.n_coordinates == len(expected)
    assert joint_named(joint.name, joint.torsion) == joint
    assert eval(repr(joint)) == joint  # the repr is the constructor call
    config = default_config()
    chain = PrbmChain.from_config(config, joint=joint)
    assert chain.joint is chain.joint_model is joint
    assert (chain.spatial, chain.torsion, chain.joint_type) == (
        joint.spatial,
        joint.torsion,
        joint.name,
    )
    assert chain.n_dofs == chain.n_joints * joint.n_coordinates
    assert chain_from_urdf(urdf_from_chain(chain)).joint == joint


def test_models_are_distinct_values():
    assert RotationVector() != Gimbal() and RotationVector(torsion=True) != RotationVector()
    assert len(set(MODELS)) == len(MODELS)
    assert RotationVector().structure_name == "rotvec_xy"
    assert Gimbal(torsion=True).structure_name == "gimbal_xyz"
    assert Planar().structure_name == "planar"


def test_bad_models_are_refused():
    with pytest.raises(TypeError, match="abstract"):
        JointModel()
    with pytest.raises(ConfigError, match="planar joint has no twist"):
        Planar(torsion=True)
    with pytest.raises(ConfigError, match="expected True or False"):
        RotationVector(torsion=1)  # type: ignore[arg-type]
    with pytest.raises(ConfigError, match="joint model 'ball'"):
        joint_named("ball")
    with pytest.raises(ConfigError, match="expected a joint model"):
        PrbmChain.from_config(default_config(), joint="gimbal")  # type: ignore[arg-type]


def test_rotation_and_axes_of_each_model_at_a_small_rotation():
    """Rotation-vector joints turn by exp(theta^) with axes J_l(theta); revolutes by the
    product of their rotations with the running axes (checked against closed forms)."""
    theta = np.array([0.3, -0.2, 0.1])
    for joint in MODELS:
        q = ca.SX.sym("q", joint.n_coordinates)
        rotation, axes = joint.rotation_and_axes(q)
        f = ca.Function("f", [q], [rotation, axes])
        values = theta[list(joint.coordinates)]
        r, a = (np.asarray(v) for v in f(values))
        np.testing.assert_allclose(r.T @ r, np.eye(3), atol=1e-14)
        # the axes are the angular velocity per coordinate rate: d R / d q_c R^T = a_c^
        step = 1e-6
        for c in range(joint.n_coordinates):
            shifted = values.copy()
            shifted[c] += step
            spin = (np.asarray(f(shifted)[0]) - r) / step @ r.T
            omega = np.array([spin[2, 1], spin[0, 2], spin[1, 0]])
            np.testing.assert_allclose(omega, a[:, c], atol=1e-5)


def test_pinocchio_and_mjcf_joints_of_each_model():
    import pinocchio as pin

    assert isinstance(RotationVector().pinocchio_joint(), pin.JointModelSpherical)
    assert Planar().pinocchio_joint() is None and Gimbal().pinocchio_joint() is None
    ball = RotationVector().mjcf_joints(3, [2.0, 2.0], twist_lock=1e4)
    assert ball == [{"name": "joint_3", "type": "ball", "stiffness": 2.0, "twist_stiffness": 2e4}]
    twist = RotationVector(torsion=True).mjcf_joints(1, [2.0, 2.0, 1.5], twist_lock=1e4)
    assert twist[0]["twist_stiffness"] == 1.5
    hinges = Gimbal(torsion=True).mjcf_joints(2, [2.0, 2.0, 1.5], twist_lock=1e4)
    assert [h["name"] for h in hinges] == ["joint_2_x", "joint_2_y", "joint_2_z"]
    quaternion = RotationVector().mjcf_values(1, [0.3, -0.4])["joint_1"]
    np.testing.assert_allclose(np.linalg.norm(quaternion), 1.0, rtol=1e-15)
    turned = pin.Quaternion(quaternion[0], *quaternion[1:]).toRotationMatrix()
    np.testing.assert_allclose(turned, pin.exp3(np.array([0.3, -0.4, 0.0])), atol=1e-15)


DEPRECATED = [
    (dict(spatial=True), RotationVector()),
    (dict(spatial=True, torsion=True), RotationVector(torsion=True)),
    (dict(spatial=True, joint_type="gimbal"), Gimbal()),
    (dict(spatial=False), Planar()),
]


@pytest.mark.parametrize(("flags", "joint"), DEPRECATED)
def test_deprecated_flags_give_the_same_chain_with_a_warning(flags, joint):
    config = default_config()
    with pytest.warns(CatheterPrbmDeprecationWarning, match=re.escape(f"pass joint={joint!r}")):
        legacy = PrbmChain.from_config(config, **flags)
    assert legacy == PrbmChain.from_config(config, joint=joint)
    with pytest.warns(CatheterPrbmDeprecationWarning):
        model = PrbmModel(config, **flags)
    assert model.chain.joint == joint
    assert (
        joint_model(
            flags.get("spatial", False),
            flags.get("torsion", False),
            flags.get("joint_type", "rotation-vector"),
        )
        == joint
    )


def test_deprecated_positional_flags_and_the_catheters_torsion():
    from catheter_prbm import Catheter

    config = default_config()
    with pytest.warns(CatheterPrbmDeprecationWarning):
        chain = PrbmChain.from_config(config, None, True, True)
    assert chain.joint == RotationVector(torsion=True)
    with pytest.warns(CatheterPrbmDeprecationWarning, match="torsion="):
        catheter = Catheter(config, torsion=False)
    assert catheter.prbm.chain.joint == RotationVector()
    assert Catheter(config).prbm.chain.joint == RotationVector(torsion=True)
    tip = PointLoad.at(config, "tip", force=(2e-3, 1e-3, 0.0))
    np.testing.assert_array_equal(
        catheter.prbm.solve([tip]).position("tip"),
        PrbmModel(config, joint=RotationVector()).solve([tip]).position("tip"),
    )
    with pytest.raises(ConfigError, match="expected a spatial joint model"):
        Catheter(config, joint=Planar())
    with pytest.raises(ConfigError, match="give joint only"):  # refused: no warning needed
        PrbmChain.from_config(config, spatial=True, joint=RotationVector())


def test_deprecated_joint_types_of_the_plane_validation():
    from catheter_prbm.identify.validate import validate_planes
    from catheter_prbm.prbm import PrbmParameters

    config = default_config()
    parameters = PrbmParameters.table_iii()
    with pytest.warns(CatheterPrbmDeprecationWarning):
        legacy = validate_planes(config, parameters, joint_types=("gimbal",), azimuths=(45.0,))
    new = validate_planes(config, parameters, joints=(Gimbal(),), azimuths=(45.0,))
    assert list(legacy.validations) == list(new.validations) == ["gimbal"]
    assert legacy.rms("gimbal").tolist() == new.rms("gimbal").tolist()


def test_a_joint_type_without_spatial_is_said_to_be_ignored():
    """As before the types, a planar chain ignores joint_type; the warning says so rather than
    only naming Planar()."""
    with pytest.warns(CatheterPrbmDeprecationWarning, match="it was ignored"):
        model = PrbmModel(default_config(), joint_type="gimbal")
    assert model.chain.joint == Planar()
    with pytest.raises(ConfigError, match=re.escape("RotationVector(torsion=True)")):
        PrbmModel(default_config(), torsion=True)
