"""Magnetic actuation: m x B by hand, closed-form coil deflection, self-consistency of the
reported loads, the actuation Jacobian, currents_for, PRBM vs rod, and bad input."""

import dataclasses
import math

import numpy as np
import pytest
from scipy.optimize import brentq

from catheter_prbm import Catheter, ConfigError, DipoleLoad, PointLoad, RodModel

# Fixed-load re-solve of the reported world wrenches: the PRBM is solved to |rho| <= 1e-10, the
# rod to its shooting tolerance; both reproduce the poses to far better than 1e-9 m / 1e-9.
SELF_CONSISTENCY = 1e-9


@pytest.fixture(scope="module")
def catheter():
    return Catheter()


@pytest.fixture(scope="module")
def rod_catheter():
    return Catheter(model="rod")


def test_dipole_torque_by_hand():
    """Field along z, one side coil energised: m = N A I e_x, tau = m x B = -N A I B e_y."""
    load = DipoleLoad(0.02, (2e-4, 0.0, 0.0), (0.0, 0.0, 3.0))
    np.testing.assert_allclose(load.world_moment(np.eye(3)), [0.0, -6e-4, 0.0], atol=1e-18)
    # the coil turned by 90 degrees about y: m along -z, parallel to B: no torque
    turned = np.array([[0.0, 0.0, 1.0], [0.0, 1.0, 0.0], [-1.0, 0.0, 0.0]])
    np.testing.assert_allclose(load.world_moment(turned), 0.0, atol=1e-18)


def test_coil_moment_from_windings(catheter):
    config = catheter.config
    coil = config.coil("coil1")
    (dipole,) = catheter.dipoles({"coil1": [0.1, 0.0, -0.2]})
    np.testing.assert_allclose(
        dipole.dipole,
        [coil.turns[0] * coil.area[0] * 0.1, 0.0, -coil.turns[2] * coil.area[2] * 0.2],
        rtol=1e-15,
    )
    assert dipole.field == config.magnetic_field.vector == (0.0, 0.0, 3.0)


@pytest.mark.parametrize("model", ["prbm", "rod"])
def test_side_coil_deflection_closed_form(model, catheter, rod_catheter):
    """One x side coil of coil set 1 in B = 3 T e_z. The coil turns about y by phi; its moment
    m (cos phi, 0, -sin phi) gives tau_y = -m B cos(phi): the bend up to the coil solves
    phi = -m B C cos(phi), with C the bending compliance up to the coil (the rod: s1 / (E I);
    the PRBM: sum of 1 / k_j over the joints before it)."""
    config = catheter.config
    coil = config.coil("coil1")
    current = 0.25
    m = coil.turns[0] * coil.area[0] * current
    B = config.magnetic_field.magnitude
    if model == "rod":
        compliance = coil.position / config.tube.bending_stiffness
        state = rod_catheter.solve({"coil1": [current, 0.0, 0.0]})
    else:
        chain = catheter.prbm.chain
        before = chain.point("coil1").joints_before
        k = chain.physical_stiffness()[
            [
                d
                for d, name in enumerate(chain.dof_names())
                if name.endswith("_y") and int(name.split("_")[1]) <= before
            ]
        ]
        compliance = float(np.sum(1.0 / k))
        state = catheter.solve({"coil1": [current, 0.0, 0.0]})
    phi = brentq(lambda p: p + m * B * compliance * math.cos(p), -math.pi / 2, 0.0)
    tangent = state.rotations["coil1"][:, 2]
    assert math.atan2(tangent[0], tangent[2]) == pytest.approx(phi, abs=1e-8)
    assert abs(tangent[1]) < 1e-12
    # beyond the coil the tube is straight: the tip tangent is the coil's
    np.testing.assert_allclose(state.tip_direction, tangent, atol=1e-8)


@pytest.mark.parametrize("model", ["prbm", "rod"])
def test_reported_loads_reproduce_the_state(model, catheter, rod_catheter):
    """Apply the world wrenches a solve reports as fixed world loads: same poses."""
    source = catheter if model == "prbm" else rod_catheter
    currents = {"coil1": [0.2, -0.1, 0.15], "coil2": [-0.05, 0.2, -0.1]}
    tip_force = PointLoad.at(source.config, "tip", force=(1e-3, 0.0, -1e-3))
    state = source.solve(currents, loads=[tip_force])
    assert len(state.loads) == 3 and {entry["name"] for entry in state.loads} == {
        "coil1",
        "coil2",
        "tip",
    }
    fixed = [
        PointLoad(entry["s"], tuple(entry["force"]), tuple(entry["moment"]), name=entry["name"])
        for entry in state.loads
    ]
    if model == "prbm":
        again = catheter.prbm.solve(fixed)
        for i, point in enumerate(catheter.prbm.chain.points):
            np.testing.assert_allclose(
                again.positions[i], state.positions[point.name], atol=SELF_CONSISTENCY
            )
            np.testing.assert_allclose(
                again.rotations[i], state.rotations[point.name], atol=SELF_CONSISTENCY
            )
    else:
        again = RodModel(source.config).solve(fixed)
        for name, s in source.config.named_points.items():
            np.testing.assert_allclose(
                again.position(s), state.positions[name], atol=SELF_CONSISTENCY
            )


def test_actuation_jacobian_matches_finite_differences(catheter):
    currents = np.array([0.2, -0.1, 0.15, -0.05, 0.2, -0.1])
    state = catheter.solve(currents)
    jacobian = catheter.actuation_jacobian(state)
    assert jacobian.shape == (6, 6)
    h = 1e-6  # [A]: truncation ~1e-12 relative, rounding ~1e-16 / 1e-6
    for j in range(6):
        plus, minus = currents.copy(), currents.copy()
        plus[j] += h
        minus[j] -= h
        a, b = catheter.solve(plus), catheter.solve(minus)
        np.testing.assert_allclose(
            jacobian[:3, j], (a.tip_position - b.tip_position) / (2 * h), rtol=0, atol=1e-8
        )
        # angular rows: d(tip tangent)/dI = omega x tangent
        d_tangent = (a.tip_direction - b.tip_direction) / (2 * h)
        np.testing.assert_allclose(
            np.cross(jacobian[3:, j], state.tip_direction), d_tangent, rtol=0, atol=1e-7
        )


def test_currents_for_reproduces_a_forward_target(catheter):
    truth = {"coil1": [0.15, 0.05, -0.1], "coil2": [-0.1, 0.12, 0.05]}
    target = catheter.solve(truth).tip_position
    reach = catheter.currents_for(target)
    assert reach.reached and reach.error <= 1e-8
    again = catheter.solve(reach.currents)
    assert np.linalg.norm(again.tip_position - target) <= 1e-8
    for name, values in reach.currents.items():
        assert np.all(np.abs(values) <= catheter.config.coil(name).max_current + 1e-12)


def test_currents_for_with_direction(catheter):
    truth = catheter.solve({"coil1": [0.1, -0.1, 0.0], "coil2": [0.05, 0.1, 0.1]})
    reach = catheter.currents_for(truth.tip_position, target_direction=truth.tip_direction)
    assert reach.error <= 1e-8 and reach.direction_error <= 1e-6 and reach.reached


def test_unreachable_target_reports_its_error(catheter):
    reach = catheter.currents_for([0.05, 0.05, 0.0])  # far outside the workspace
    assert not reach.reached
    assert reach.error == pytest.approx(np.linalg.norm(reach.state.tip_position - [0.05, 0.05, 0]))
    assert reach.error > 0.01
    limited = catheter.currents_for([0.0, 0.01, 0.058], limits={"coil1": 0.0, "coil2": 0.0})
    assert all(np.all(v == 0.0) for v in limited.currents.values()) and not limited.reached


def test_prbm_and_rod_agree_within_validation_accuracy(catheter, rod_catheter):
    """One side coil at its limit at a time, both signs (moments like Table IV's, now following
    the coil): PRBM vs rod position errors within the validation maxima of the identified
    parameters (~1 mm, urdf/catheter_prbm.params.json), with a factor 1.5 for the torque's
    dependence on the coil orientation, which the validation's dead moments lack."""
    import json
    from pathlib import Path

    document = json.loads(
        (Path(__file__).resolve().parents[1] / "urdf" / "catheter_prbm.params.json").read_text()
    )
    limit = {name: 1.5 * row["position_max"] for name, row in document["validation"].items()}
    for c, coil in enumerate(catheter.coils):
        for axis in (0, 1):
            for sign in (1.0, -1.0):
                currents = np.zeros(6)
                currents[3 * c + axis] = sign * catheter.config.coil(coil).max_current
                ours, theirs = catheter.solve(currents), rod_catheter.solve(currents)
                for name in ("coil1", "coil2", "tip"):
                    error = np.linalg.norm(ours.positions[name] - theirs.positions[name])
                    assert error <= limit[name], (coil, axis, sign, name, error)


@pytest.mark.parametrize(
    ("currents", "message"),
    [
        ({"coil9": [0, 0, 0]}, "unknown coil set 'coil9'"),
        ({"coil1": [0.1, 0.2]}, "expected 3 real numbers"),
        ({"coil1": [float("nan"), 0, 0]}, r"currents\['coil1'\]\[x\] = nan: expected a finite"),
        ({"coil1": [0, 0.31, 0]}, r"\[y\] = 0.31: beyond the limit 0.3 A of coil set coil1"),
        (np.zeros(5), r"array of shape \(5,\)"),
    ],
)
def test_bad_currents(catheter, currents, message):
    with pytest.raises(ConfigError, match=message):
        catheter.solve(currents)


def test_bad_targets_and_models(catheter, rod_catheter):
    with pytest.raises(ConfigError, match="target_tip_position"):
        catheter.currents_for([0.0, float("inf"), 0.05])
    with pytest.raises(ConfigError, match="target_direction"):
        catheter.currents_for([0.0, 0.0, 0.05], target_direction=[0, 0, 0])
    with pytest.raises(ConfigError, match="limits"):
        catheter.currents_for([0.0, 0.0, 0.05], limits={"coil1": -1.0})
    with pytest.raises(ConfigError, match="uses the PRBM"):
        rod_catheter.currents_for([0.0, 0.0, 0.05])
    with pytest.raises(ConfigError, match="needs a PRBM state"):
        catheter.actuation_jacobian(rod_catheter.solve())
    with pytest.raises(ConfigError, match="model = 'fem'"):
        Catheter(model="fem")


@pytest.mark.parametrize("gravity", [False, True], ids=["no-gravity", "gravity"])
def test_solve_batch_gives_the_single_solves(gravity):
    """Catheter.solve_batch on the batched statics: the answers of N solve() calls to 1e-12
    rad (random currents within the limits, some large enough to need continuation)."""
    import dataclasses

    from catheter_prbm import default_config

    config = default_config()
    if gravity:
        config = dataclasses.replace(
            config, gravity=dataclasses.replace(config.gravity, enabled=True)
        )
    catheter = Catheter(config)
    rng = np.random.default_rng(3)
    limits = np.repeat([coil.max_current for coil in config.coils], 3)
    currents = rng.uniform(-1.0, 1.0, size=(24, len(limits))) * limits * 0.8
    currents[0] = 0.0
    batch = catheter.solve_batch(currents)
    assert batch.converged.all()
    for i, vector in enumerate(currents):
        state = catheter.solve(vector)
        np.testing.assert_allclose(batch.angles[i], state.angles, atol=1e-12)
        np.testing.assert_allclose(batch.tip_position[i], state.tip_position, atol=1e-14)
        np.testing.assert_allclose(batch.rotations[i, -1], state.rotations["tip"], atol=1e-12)
    with pytest.raises(ConfigError, match=r"expected \(N, 6\)"):
        catheter.solve_batch(currents[:, :5])
    with pytest.raises(ConfigError, match="beyond the limit"):
        catheter.solve_batch(currents * 2.0)
    with pytest.raises(ConfigError, match="model = 'prbm'"):
        Catheter(model="rod").solve_batch(currents)


def test_currents_for_from_previous_reaches_what_a_cold_solve_reaches(catheter):
    """Tracking (previous=): Gauss-Newton from the previous Reach reaches each nearby target to
    1e-8 m, as a cold solve does, and its state is a cold forward solve of its currents. The
    currents are redundant (6 for 3 coordinates; even one set's 3 are nearly singular, its
    axial coil hardly moving the tip), so they are not unique: tracking keeps the previous
    currents' share of the null space (minimum-norm steps), and they stay within the
    mA-scale drift of that share (measured 0.6 to 2.5 mA over six 0.1 mm steps)."""
    rng = np.random.default_rng(0)
    limits = np.repeat([coil.max_current for coil in catheter.config.coils], 3)
    vector = rng.uniform(-0.6, 0.6, 6) * limits
    previous = catheter.currents_for(catheter.solve(vector).tip_position)
    assert previous.reached
    for step in range(1, 4):
        # reachable by construction: the tips of currents moved by a few mA
        shift = np.array([3e-3, -2e-3, 1e-3, -1e-3, 2e-3, 0.0]) * step
        moved = catheter.solve(vector + shift).tip_position
        cold = catheter.currents_for(moved)
        tracked = catheter.currents_for(moved, previous=previous)
        assert cold.reached and tracked.reached
        assert tracked.diagnostics["method"] == "tracking"
        assert tracked.diagnostics["iterations"] <= 6
        assert np.linalg.norm(tracked.state.tip_position - moved) <= 1e-8
        currents = np.concatenate([tracked.currents[n] for n in catheter.coils])
        again = catheter.solve(currents)  # the returned state is a cold solve of them
        np.testing.assert_allclose(again.tip_position, tracked.state.tip_position, atol=1e-15)
        cold_currents = np.concatenate([cold.currents[n] for n in catheter.coils])
        assert np.abs(currents - cold_currents).max() < 1e-2  # the null-space drift (see above)
        previous = tracked
    far = catheter.currents_for(moved + 0.02, previous=previous)  # out of reach: IPOPT
    assert far.diagnostics["method"] == "ipopt" and not far.reached
    with pytest.raises(ConfigError, match="previous"):
        catheter.currents_for(moved, previous="last")
    other = dataclasses.replace(previous, currents={"coil9": np.zeros(3)})
    with pytest.raises(ConfigError, match="this PRBM catheter"):
        catheter.currents_for(moved, previous=other)


def test_currents_come_back_as_arrays_too():
    """``ActuatedState.current_vector`` and ``Reach.current_vector``: the (3 n_coils,) layout
    that ``solve`` takes, so a result feeds the next call without a dictionary."""
    from catheter_prbm import Catheter

    catheter = Catheter()
    vector = np.array([0.1, -0.05, 0.02, 0.0, 0.08, 0.0])
    state = catheter.solve(vector)
    np.testing.assert_array_equal(state.current_vector, vector)
    reach = catheter.currents_for(state.tip_position)
    again = catheter.solve(reach.current_vector)
    np.testing.assert_array_equal(again.tip_position, reach.state.tip_position)
    assert reach.current_vector.shape == (3 * len(catheter.coils),)
