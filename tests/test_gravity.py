"""The tube's own weight under gravity (``gravity.tube``): the PRBM's link weights against
Pinocchio's generalized gravity of the exported URDF's masses, the PRBM against the rod in
every bending plane, and the paper's loads (coil weights only) when it is off. The rod's
distributed load is checked against closed forms in test_rod_closed_forms.py."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from catheter_prbm import ConfigError, GravitySpec, PointLoad, default_config, load_config
from catheter_prbm.prbm import PrbmModel
from catheter_prbm.prbm.joints import RotationVector, joint_model
from catheter_prbm.prbm.statics import coordinate_stiffness
from catheter_prbm.prbm.urdf import urdf_from_chain
from catheter_prbm.rod import RodModel

# A gravity direction off every axis and out of the xz-plane.
OBLIQUE = (-0.6, 0.8, -0.3)


def _with_gravity(config, direction=OBLIQUE, magnitude=9.81, tube=True, coil_mass=None):
    gravity = GravitySpec(enabled=True, magnitude=magnitude, direction=direction, tube=tube)
    coils = config.coils
    if coil_mass is not None:
        coils = tuple(dataclasses.replace(coil, mass=coil_mass) for coil in coils)
    return dataclasses.replace(config, gravity=gravity, coils=coils)


@pytest.mark.parametrize(
    ("spatial", "torsion"),
    [(False, False), (True, False), (True, True)],
    ids=["planar", "gimbal", "gimbal-torsion"],
)
def test_link_weights_equal_pinocchios_generalized_gravity_of_the_urdf(spatial, torsion):
    """rho(q) = (L / E I) (K q - tau_ext) with only weights applied must equal (L / E I)
    (K q + g(q)), g Pinocchio's generalized gravity of the simulator-ready URDF's masses (tube
    links, coils, and the marker masses taken from their neighbours), at random
    configurations: to rounding (1e-13 of the largest torque)."""
    import pinocchio as pin

    direction = OBLIQUE if spatial else (-0.8, 0.0, -0.6)
    config = _with_gravity(default_config(), direction)
    model = PrbmModel(config, joint=joint_model(spatial, torsion, "gimbal"))
    robot = pin.buildModelFromXML(urdf_from_chain(model.chain, config))
    robot.gravity.linear = np.array(config.gravity.acceleration)
    data = robot.createData()
    names = model.chain.dof_names()
    index = [robot.joints[robot.getJointId(name)].idx_q for name in names]
    statics = model.statics
    p = np.r_[
        model.parameters.to_vector(),
        statics.combined_loads(model.loads_array([], True), model.distributed(True))[0],
    ]
    scale = model.chain.bending_stiffness / model.chain.length
    stiffness = scale * np.array(coordinate_stiffness(model.chain, model.parameters.stiffness))
    rng = np.random.default_rng(7)
    for _ in range(4):
        q = rng.normal(scale=0.5, size=model.chain.n_dofs)
        full = np.zeros(robot.nq)
        full[index] = q
        gravity = pin.computeGeneralizedGravity(robot, data, full)[index]
        ours = scale * np.asarray(statics.residual(q, p)).ravel()
        theirs = stiffness * q + gravity
        assert np.abs(ours - theirs).max() <= 1e-13 * np.abs(gravity).max()


def test_tube_weight_is_axisymmetric_and_matches_the_rod_in_every_plane():
    """Massless coils, the tube's weight alone across the tube in three planes: the
    rotation-vector chain's tip turns with the load (to 1e-12 L) and is within 5e-6 L of the
    rod's (measured with the default identified parameters: 2.65e-6 L, 0.036 % of the 0.44 mm
    deflection; 9.8e-7 L with those of an earlier, unconverged fit: the bound depends on the
    identified parameters, and 5e-6 L leaves room for them)."""
    config = default_config()
    tips = {}
    for azimuth in (0.0, 45.0, 77.0):
        a = np.radians(azimuth)
        heavy = _with_gravity(config, (-np.cos(a), -np.sin(a), 0.0), coil_mass=0.0)
        rod = RodModel(heavy).solve([]).position("tip")
        prbm = PrbmModel(heavy, joint=RotationVector()).solve([]).position("tip")
        assert np.linalg.norm(prbm - rod) < 5e-6 * config.tube.length
        tips[azimuth] = prbm
    for azimuth, tip in tips.items():
        a = np.radians(azimuth)
        turn = np.array([[np.cos(a), -np.sin(a), 0], [np.sin(a), np.cos(a), 0], [0, 0, 1]])
        np.testing.assert_allclose(tip, turn @ tips[0.0], atol=1e-12 * config.tube.length)


def test_tube_false_gives_the_papers_loads_and_true_adds_the_link_weights():
    config = default_config()
    g = 9.81 * np.array(OBLIQUE) / np.linalg.norm(OBLIQUE)
    paper = PrbmModel(_with_gravity(config, tube=False), joint=RotationVector())
    assert paper.distributed() is None
    weights = [PointLoad.at(config, coil.name, force=tuple(coil.mass * g)) for coil in config.coils]
    explicit = PrbmModel(config, joint=RotationVector()).solve(weights)
    np.testing.assert_allclose(paper.solve([]).angles, explicit.angles, atol=1e-14)
    heavy = PrbmModel(_with_gravity(config), joint=RotationVector())
    tube = config.tube
    np.testing.assert_allclose(heavy.distributed(), tube.density * tube.area * g, rtol=1e-15)
    assert np.abs(heavy.solve([]).angles - explicit.angles).max() > 1e-3


def test_batch_and_derivatives_carry_the_tube_weight():
    model = PrbmModel(_with_gravity(default_config()), joint=RotationVector())
    single = model.solve([])
    batch = model.solve_batch([[], []])
    np.testing.assert_allclose(batch.angles[1], single.angles, atol=1e-12)
    # d theta / d f against a central difference of the distributed force
    jac = model.derivatives(single)["distributed"]
    statics = model.statics
    loads = model.loads_array([], True)
    f = model.distributed()
    h = 1e-6 * np.abs(f).max()
    columns = []
    for e in np.eye(3):
        plus = statics.solve(loads, model.parameters.to_vector(), distributed=f + h * e)[0]
        minus = statics.solve(loads, model.parameters.to_vector(), distributed=f - h * e)[0]
        columns.append((plus - minus) / (2 * h))
    np.testing.assert_allclose(jac, np.column_stack(columns), rtol=1e-6, atol=1e-6)


def test_gravity_tube_must_be_a_boolean(tmp_path):
    from importlib import resources

    default = resources.files("catheter_prbm.data").joinpath("default.toml").read_text()
    path = tmp_path / "catheter.toml"
    assert "\ntube = true" in default
    path.write_text(default.replace("\ntube = true", '\ntube = "yes"', 1))
    with pytest.raises(ConfigError, match=r"gravity\.tube"):
        load_config(path)
