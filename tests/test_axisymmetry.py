"""Axisymmetry of the spatial PRBM (rotation-vector joints) and of the rod: loads turned about
the base axis turn the solution, errors against the rod are the same in every bending plane,
closed forms hold in any plane, planar loads give the planar chain's answer."""

import math

import numpy as np
import pytest

from catheter_prbm import Catheter, PointLoad
from catheter_prbm.actuation import default_parameters
from catheter_prbm.identify.validate import turned, validate
from catheter_prbm.loads import table_ii
from catheter_prbm.prbm import PrbmModel, PrbmParameters
from catheter_prbm.prbm.joints import Gimbal, RotationVector, joint_model

# Turned solutions: both are Newton roots to |rho| <= 1e-12 of O(1)-conditioned tangents, so
# their poses agree to ~1e-13 m; 1e-9 m is the bound.
TURN_TOLERANCE = 1e-9
# Planar chain vs spatial chain under planar loads: the same equations with exact zeros in the
# out-of-plane entries; both Newton roots are good to ~1e-15 rad.
PLANAR_TOLERANCE = 1e-12
ANGLES = [10.0, 45.0, 77.0]


def rz(degrees):
    c, s = math.cos(math.radians(degrees)), math.sin(math.radians(degrees))
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def loads_3d(config):
    return [
        PointLoad.at(config, "tip", force=(4e-3, -1.5e-3, -1e-3)),
        PointLoad.at(config, "coil1", moment=(-6e-5, 1.2e-4, 2e-5)),
        PointLoad.at(config, "coil2", force=(-1e-3, 2e-3, 0.5e-3), moment=(0, 0, -1e-5)),
    ]


def assert_turned(poses, turned_poses, rotation):
    for (p, r), (p2, r2) in zip(poses, turned_poses, strict=True):
        np.testing.assert_allclose(p2, rotation @ p, rtol=0, atol=TURN_TOLERANCE)
        # The material frame turns too: R' = R_z R R_z^T (the base frame is R_z's image).
        np.testing.assert_allclose(r2, rotation @ r @ rotation.T, rtol=0, atol=TURN_TOLERANCE)


@pytest.mark.parametrize("torsion", [False, True])
@pytest.mark.parametrize("phi", ANGLES)
def test_turned_loads_turn_the_prbm_solution(config, phi, torsion):
    parameters, topology = default_parameters()
    model = PrbmModel(
        config, parameters, joint=joint_model(True, torsion, "rotation-vector"), topology=topology
    )
    base = model.solve(loads_3d(config))
    other = model.solve(turned(loads_3d(config), phi))
    names = [p.name for p in model.chain.points]
    assert_turned(
        [(base.position(n), base.rotation(n)) for n in names],
        [(other.position(n), other.rotation(n)) for n in names],
        rz(phi),
    )


@pytest.fixture(scope="module")
def catheters():
    return {"prbm": Catheter(), "rod": Catheter(model="rod")}


@pytest.mark.parametrize("model", ["prbm", "rod"])
@pytest.mark.parametrize("phi", ANGLES)
def test_turned_currents_turn_the_catheter(catheters, model, phi):
    """Currents of the side coils turned by phi (the field along the axis): m turns with them,
    m x B turns, and so does the solution; the axial coil's current is unchanged."""
    catheter = catheters[model]
    currents = np.array([0.21, -0.12, 0.15, -0.05, 0.25, -0.2])
    turned_currents = currents.copy()
    for c in range(2):
        turned_currents[3 * c : 3 * c + 3] = rz(phi) @ currents[3 * c : 3 * c + 3]
    base, other = catheter.solve(currents), catheter.solve(turned_currents)
    assert_turned(
        [(base.positions[n], base.rotations[n]) for n in base.positions],
        [(other.positions[n], other.rotations[n]) for n in other.positions],
        rz(phi),
    )


@pytest.mark.parametrize("phi", ANGLES)
def test_turned_loads_turn_the_rod_solution(config, rod, phi):
    points = list(config.named_points.values())
    base = rod.solve(loads_3d(config))
    other = rod.solve(turned(loads_3d(config), phi))
    assert_turned(
        [(base.position(s), base.rotation(s)) for s in points],
        [(other.position(s), other.rotation(s)) for s in points],
        rz(phi),
    )


def test_table_iv_errors_are_the_same_at_45_and_0_degrees(config, rod):
    parameters, topology = default_parameters()
    flat = validate(config, parameters, topology, rod).metrics()
    diagonal = validate(config, parameters, topology, rod, azimuth=45.0).metrics()
    for name, row in flat.items():
        for key in ("position_rms", "position_max", "angle_rms"):
            assert abs(diagonal[name][key] / row[key] - 1) < 0.05, (name, key)


def test_gimbal_chain_is_not_axisymmetric(config, rod):
    """The earlier gimbal joints: at 45 deg the tip's RMS error is several times that at 0."""
    parameters, topology = default_parameters()
    flat = validate(config, parameters, topology, rod, joint=Gimbal()).metrics()
    diagonal = validate(config, parameters, topology, rod, joint=Gimbal(), azimuth=45.0).metrics()
    assert diagonal["tip"]["position_rms"] > 5 * flat["tip"]["position_rms"]


@pytest.mark.parametrize("torsion", [False, True])
def test_planar_loads_give_the_planar_chain(config, torsion):
    parameters = PrbmParameters.table_iii()
    planar = PrbmModel(config, parameters)
    spatial = PrbmModel(config, parameters, joint=joint_model(True, torsion, "rotation-vector"))
    cases = table_ii(config).cases(config)
    flat = planar.solve_batch(cases)
    full = spatial.solve_batch(cases)
    width = len(spatial.chain.axes)
    angles = full.angles.reshape(len(cases), -1, width)
    np.testing.assert_allclose(angles[:, :, 1], flat.angles, rtol=0, atol=PLANAR_TOLERANCE)
    np.testing.assert_allclose(np.delete(angles, 1, axis=2), 0.0, rtol=0, atol=PLANAR_TOLERANCE)
    np.testing.assert_allclose(full.positions, flat.positions, rtol=0, atol=PLANAR_TOLERANCE)


@pytest.mark.parametrize("phi", [0.0, 30.0, 45.0, 77.0])
def test_end_moment_bends_a_circular_arc_in_any_plane(config, phi):
    """Tip moment M about the in-plane axis (-sin phi, cos phi, 0): every joint turns by M / k_j
    about that axis, so the tip turns by M sum(1 / k_j) in the plane at azimuth phi."""
    parameters = PrbmParameters.table_iii()
    model = PrbmModel(config, parameters, joint=RotationVector())
    moment = 1.2e-4  # [N m], ~1.2 rad of bending
    axis = np.array([-math.sin(math.radians(phi)), math.cos(math.radians(phi)), 0.0])
    solution = model.solve([PointLoad.at(config, "tip", moment=tuple(moment * axis))])
    k = model.chain.physical_stiffness().reshape(-1, 2)[:, 0]
    np.testing.assert_allclose(
        solution.angles.reshape(-1, 2), np.outer(moment / k, axis[:2]), rtol=0, atol=1e-10
    )
    tangent = solution.tangent("tip")
    bend = math.atan2(math.hypot(tangent[0], tangent[1]), tangent[2])
    assert abs(bend - moment * np.sum(1 / k)) < 1e-10
    assert abs(math.degrees(math.atan2(tangent[1], tangent[0])) - phi) < 1e-8


@pytest.mark.parametrize("phi", [0.0, 45.0, 77.0])
def test_euler_buckling_in_any_plane(config, phi):
    """Compression at twice the Euler load with a lateral seed at azimuth phi: the solution is
    the planar post-buckled one turned to phi, stable by the energy test, and the straight
    chain's critical load does not depend on the plane."""
    model = PrbmModel(config, PrbmParameters.hencky(8), joint=RotationVector())
    euler = config.tube.euler_load
    seed = 1e-3 * np.array([math.cos(math.radians(phi)), math.sin(math.radians(phi)), 0.0])
    force = tuple(seed + np.array([0.0, 0.0, -2 * euler]))
    solution = model.solve([PointLoad.at(config, "tip", force=force)])
    assert solution.stability.stable and solution.stability.criterion == "energy"
    assert solution.stability.margin > 1e-6
    planar = PrbmModel(config, PrbmParameters.hencky(8)).solve(
        [PointLoad.at(config, "tip", force=(1e-3, 0.0, -2 * euler))]
    )
    np.testing.assert_allclose(
        solution.position("tip"), rz(phi) @ planar.position("tip"), rtol=0, atol=TURN_TOLERANCE
    )
    assert solution.position("tip") @ seed > 0.3 * config.length * 1e-3  # towards the seed
    # Straight chain: the two smallest tangent eigenvalues (x and y bending) cross zero together.
    statics, p = model.statics, model.parameters.to_vector()
    tip = model.chain.points.index(model.chain.point("tip"))
    for load, sign in ((0.99 * euler, 1), (1.01 * euler, -1)):
        loads = np.zeros((len(model.chain.points), 18))
        loads[tip, 2] = -load
        p_full = np.r_[p, statics.combined_loads(loads)[0]]
        _, tangent = statics.residual_tangent(np.zeros(statics.n_dofs), p_full)
        low = np.linalg.eigvalsh(np.array(tangent))[:2]
        assert np.all(np.sign(low) == sign)
        assert abs(low[0] - low[1]) < 1e-12


def test_torsion_stiffness_twists_the_tip_by_t_sum_l_over_k_gj(config):
    """End torque T about the axis: joint j twists by T L / (k_j G J) (the joint's bending and
    twist stiffness in the tube's ratio E I : G J)."""
    parameters, topology = default_parameters()
    model = PrbmModel(config, parameters, joint=RotationVector(torsion=True), topology=topology)
    torque = 2e-5  # [N m]
    solution = model.solve([PointLoad.at(config, "tip", moment=(0.0, 0.0, torque))])
    twist = solution.angles.reshape(-1, 3)
    gj = config.tube.torsional_stiffness
    expected = torque * config.length / (np.asarray(parameters.stiffness) * gj)
    np.testing.assert_allclose(twist[:, 2], expected, rtol=0, atol=1e-12)
    np.testing.assert_allclose(twist[:, :2], 0.0, atol=1e-15)
