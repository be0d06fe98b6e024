"""The rod reference against closed forms (Kirchhoff mode unless stated)."""

import math

import numpy as np
import pytest

from catheter_prbm import ConvergenceError, PointLoad, RodModel
from references import cantilever_linear, elastica_tip, rotation_z

# RK4 with the default 96 steps: global error ~ (curvature * step)^4; for these loads it is
# below 1e-7 L (measured by the order test below and benchmarks/rod_speed.py).


def test_end_moment_gives_circular_arc(config):
    L, EI = config.length, config.tube.bending_stiffness
    rod = RodModel(config, steps=256)  # curvature * step = 2 / 256: arc error ~ 1e-11 L
    for bend in (0.5, 1.0, 2.0):
        moment = bend * EI / L
        sol = rod.solve([PointLoad.at(config, "tip", moment=(0.0, moment, 0.0))])
        kappa = moment / EI
        for s in np.linspace(0.0, L, 17):
            expected = np.array(
                [(1.0 - math.cos(kappa * s)) / kappa, 0.0, math.sin(kappa * s) / kappa]
            )
            np.testing.assert_allclose(sol.position(float(s)), expected, rtol=0, atol=1e-9 * L)
        np.testing.assert_allclose(
            sol.tangent("tip"), [math.sin(bend), 0.0, math.cos(bend)], rtol=0, atol=1e-9
        )


# P L^2 / E I up to 609: a 1 N lateral tip force on the default tube (multiple shooting from
# P L^2 / E I = 64 on). RK4 with 96 steps across the boundary layer of width sqrt(E I / P) keeps
# the tip within 7e-7 L of the closed form there.
@pytest.mark.parametrize(
    "load_parameter", [0.25, 0.5, 1.0, 2.0, 5.0, 10.0, 20.0, 100.0, 300.0, 609.0]
)
def test_perpendicular_tip_force_matches_bisshopp_drucker(config, rod, load_parameter):
    L, EI = config.length, config.tube.bending_stiffness
    force = load_parameter * EI / L**2
    sol = rod.solve([PointLoad.at(config, "tip", force=(force, 0.0, 0.0))])
    tip, theta = elastica_tip(force, math.pi / 2, EI, L)
    position = sol.position("tip")
    tangent = sol.tangent("tip")
    assert abs(position[0] - tip[0]) / L < 1e-6
    assert abs(position[2] - tip[1]) / L < 1e-6
    assert abs(position[1]) < 1e-15
    assert abs(math.atan2(tangent[0], tangent[2]) - theta) < 1e-6


@pytest.mark.parametrize("point", ["coil1", "tip"])
def test_small_loads_follow_linear_beam_theory(config, rod, point):
    L, EI = config.length, config.tube.bending_stiffness
    force = 1e-4 * EI / L**2  # P L^2 / EI = 1e-4: geometric nonlinearity ~1e-8 relative
    sol = rod.solve([PointLoad.at(config, point, force=(force, 0.0, 0.0))])
    a = config.arc_length(point)
    s = np.linspace(0.0, L, 25)
    expected = cantilever_linear(s, a, force, EI)
    scale = float(cantilever_linear(np.array([L]), a, force, EI)[0])
    np.testing.assert_allclose(sol.positions(s)[:, 0], expected, rtol=0, atol=1e-6 * scale)


@pytest.mark.parametrize("ratio", [1.02, 1.1, 1.5, 2.0, 3.0, 4.0])
def test_post_buckling_returns_the_stable_elastica(config, rod, ratio):
    L, EI = config.length, config.tube.bending_stiffness
    euler = config.tube.euler_load
    assert euler == pytest.approx(math.pi**2 * EI / (4 * L**2))
    seed = 1e-7
    force = ratio * euler
    sol = rod.solve([PointLoad.at(config, "tip", force=(seed, 0.0, -force))])
    assert sol.stability.stable
    position = sol.position("tip")
    # The exact elastica of the load applied (the seed included: an inclined tip force) is the
    # reference; the integrator is good to ~1e-7 L here, so 1e-6 L is asserted (1e-4 L asked).
    exact, _ = elastica_tip(math.hypot(force, seed), math.atan2(seed, -force), EI, L)
    assert np.abs(position[[0, 2]] - exact).max() / L < 1e-6
    # The perfect column's post-buckling elastica differs from it by the seed's own effect,
    # which grows like seed / (P - P_E): 4.5e-4 L at 1.02 P_E, below 1e-4 L from 1.1 P_E on.
    perfect, _ = elastica_tip(force, math.pi, EI, L)
    seed_effect = np.abs(exact - perfect).max() / L
    assert np.abs(position[[0, 2]] - perfect).max() / L < max(1e-4, 1.01 * seed_effect)
    if ratio >= 1.1:
        assert np.abs(position[[0, 2]] - perfect).max() / L < 1e-4


@pytest.mark.parametrize("seed", [1e-7, 1e-10])
def test_straight_column_is_never_returned_above_the_euler_load(config, rod, seed):
    L = config.length
    force = 1.5 * config.tube.euler_load
    sol = rod.solve([PointLoad.at(config, "tip", force=(seed, 0.0, -force))])
    assert sol.position("tip")[0] > 0.3 * L  # buckled towards the seed


def test_unseeded_column_above_euler_load_raises(config):
    rod = RodModel(config)
    force = 1.5 * config.tube.euler_load
    with pytest.raises(ConvergenceError, match="no stable solution") as info:
        rod.solve([PointLoad.at(config, "tip", force=(0.0, 0.0, -force))])
    assert "unstable" in str(info.value.diagnostics["last_failure"])


def test_axial_moment_twists_tip_by_ml_over_gj(config, rod):
    L, GJ = config.length, config.tube.torsional_stiffness
    moment = 0.1 * GJ / L
    sol = rod.solve([PointLoad.at(config, "tip", moment=(0.0, 0.0, moment))])
    np.testing.assert_allclose(sol.rotation("tip"), rotation_z(moment * L / GJ), atol=1e-12)
    np.testing.assert_allclose(sol.position("tip"), [0.0, 0.0, L], atol=1e-15)


def test_load_out_of_the_plane_gives_rotated_copy(config, rod):
    force, moment = 6e-3, 1e-4
    planar = rod.solve(
        [
            PointLoad.at(config, "tip", force=(force, 0.0, -2e-3)),
            PointLoad.at(config, "coil1", moment=(0.0, moment, 0.0)),
        ]
    )
    for angle in (0.3, 2.0, -2.5):
        turn = rotation_z(angle)
        turned = rod.solve(
            [
                PointLoad.at(config, "tip", force=turn @ [force, 0.0, -2e-3]),
                PointLoad.at(config, "coil1", moment=turn @ [0.0, moment, 0.0]),
            ]
        )
        for point in ("coil1", "coil2", "tip", 0.01, 0.05):
            np.testing.assert_allclose(
                turned.position(point), turn @ planar.position(point), atol=1e-12 * config.length
            )
            np.testing.assert_allclose(
                turned.rotation(point), turn @ planar.rotation(point) @ turn.T, atol=1e-12
            )


def test_rk4_error_falls_at_fourth_order(config):
    L, EI = config.length, config.tube.bending_stiffness
    force = 5.0 * EI / L**2
    tip, _ = elastica_tip(force, math.pi / 2, EI, L)
    errors = []
    for steps in (24, 48, 96):
        sol = RodModel(config, steps=steps).solve(
            [PointLoad.at(config, "tip", force=(force, 0, 0))]
        )
        errors.append(np.hypot(*(sol.position("tip")[[0, 2]] - tip)))
    orders = np.log2(np.array(errors[:-1]) / np.array(errors[1:]))
    assert np.all((orders > 3.7) & (orders < 4.3)), orders


def test_base_wrench_balances_the_loads(config, rod):
    loads = [
        PointLoad.at(config, "coil1", force=(2e-3, -1e-3, 0.5e-3), moment=(1e-5, 2e-5, 0.0)),
        PointLoad.at(config, "tip", force=(1e-3, 3e-3, -2e-3)),
    ]
    sol = rod.solve(loads)
    force = sol.base_wrench[:3] + sum(np.array(load.force) for load in loads)
    moment = sol.base_wrench[3:] + sum(
        np.cross(sol.position(load.s), load.force) + np.array(load.moment) for load in loads
    )
    np.testing.assert_allclose(force, 0.0, atol=1e-15)
    np.testing.assert_allclose(moment, 0.0, atol=1e-15)


def test_body_fixed_moment_about_the_bending_axis_equals_world_moment(config, rod):
    moment = (0.0, 2e-4, 0.0)
    world = rod.solve([PointLoad.at(config, "tip", moment=moment)])
    body = rod.solve([PointLoad.at(config, "tip", moment=moment, frame="body")])
    np.testing.assert_allclose(body.states, world.states, atol=1e-12)


def test_gravity_adds_coil_weights(config):
    from dataclasses import replace

    from catheter_prbm import GravitySpec

    heavy = replace(config, gravity=GravitySpec(enabled=True, direction=(1.0, 0.0, 0.0)))
    sol = RodModel(heavy).solve([])
    weight = [PointLoad.at(config, c.name, force=(c.mass * 9.81, 0, 0)) for c in config.coils]
    explicit = RodModel(config).solve(weight)
    np.testing.assert_allclose(sol.states, explicit.states, atol=1e-15)
    assert sol.position("tip")[0] > 0.0


def test_cosserat_axial_extension_is_pl_over_ea(config):
    L, EA = config.length, config.tube.axial_stiffness
    force = 5e-3
    cosserat = RodModel(config, model="cosserat").solve(
        [PointLoad.at(config, "tip", force=(0, 0, force))]
    )
    kirchhoff = RodModel(config).solve([PointLoad.at(config, "tip", force=(0, 0, force))])
    assert kirchhoff.position("tip")[2] == pytest.approx(L, abs=1e-15)
    assert cosserat.position("tip")[2] - L == pytest.approx(force * L / EA, rel=1e-9)


def test_cosserat_shear_adds_timoshenko_deflection(config):
    L, EI = config.length, config.tube.bending_stiffness
    shear = config.tube.shear_stiffness
    force = 1e-4 * EI / L**2  # linear range: relative corrections ~ P L^2 / EI
    load = [PointLoad.at(config, "tip", force=(force, 0.0, 0.0))]
    difference = (
        RodModel(config, model="cosserat").solve(load).position("tip")[0]
        - RodModel(config).solve(load).position("tip")[0]
    )
    # Timoshenko cantilever: the shear part of the tip deflection is P L / (kappa G A)
    assert difference == pytest.approx(force * L / shear, rel=1e-3)
    # of the order P / (E A) relative to the tube length, as expected
    assert 0.1 < (difference / L) / (force / config.tube.axial_stiffness) < 10.0


@pytest.mark.parametrize("force", [(0.1, 0.0, 0.0), (0.06, -0.05, 0.04), (-0.02, 0.03, -0.001)])
def test_multiple_shooting_agrees_with_single_shooting(config, monkeypatch, force):
    """Where single shooting is well conditioned (sum of forces' P L^2 / E I up to 61 here),
    splitting the rod into 2 to 8 segments gives the same equilibrium to the integrator's
    accuracy: positions within 1e-6 L (measured: up to 3e-7 L; each segment restarts from an
    orthonormal frame, which removes part of RK4's drift of R off SO(3)) and internal wrenches
    within 1e-9 N (measured: 3e-11 N)."""
    from catheter_prbm.rod import model as rod_model

    half = tuple(0.5 * value for value in force)
    load = [PointLoad.at(config, "tip", force=half), PointLoad.at(config, "coil1", force=half)]
    single = RodModel(config).solve(load)
    assert single.diagnostics.get("segments", 1) == 1
    for growth in (4.0, 1.0):
        monkeypatch.setattr(rod_model, "_SINGLE_SHOOTING_GROWTH", 0.0)
        monkeypatch.setattr(rod_model, "_SEGMENT_GROWTH", growth)
        split = RodModel(config).solve(load)
        assert split.diagnostics["segments"] > 1
        np.testing.assert_allclose(
            split.states[:, :3], single.states[:, :3], rtol=0, atol=1e-6 * config.length
        )
        np.testing.assert_allclose(split.states[:, 12:], single.states[:, 12:], rtol=0, atol=1e-9)
        assert split.stability.stable
