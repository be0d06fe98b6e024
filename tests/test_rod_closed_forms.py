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

    heavy = replace(
        config, gravity=GravitySpec(enabled=True, direction=(1.0, 0.0, 0.0), tube=False)
    )
    sol = RodModel(heavy).solve([])
    weight = [PointLoad.at(config, c.name, force=(c.mass * 9.81, 0, 0)) for c in config.coils]
    explicit = RodModel(config).solve(weight)
    np.testing.assert_allclose(sol.states, explicit.states, atol=1e-15)
    assert sol.position("tip")[0] > 0.0
    # with the tube's weight (the default), the clamp's reaction balances the whole weight
    full = RodModel(replace(heavy, gravity=replace(heavy.gravity, tube=True))).solve([])
    total = sum(c.mass for c in config.coils) + config.tube.density * config.tube.area * (
        config.tube.length
    )
    np.testing.assert_allclose(-full.base_wrench[:3], (total * 9.81, 0.0, 0.0), rtol=1e-12)
    assert full.position("tip")[0] > sol.position("tip")[0]


def _tube_weight_only(config, magnitude, direction):
    """The catheter with massless coils under gravity: the tube's own weight alone."""
    from dataclasses import replace

    from catheter_prbm import GravitySpec

    coils = tuple(replace(coil, mass=0.0) for coil in config.coils)
    gravity = GravitySpec(enabled=True, magnitude=magnitude, direction=direction)
    return replace(config, coils=coils, gravity=gravity)


def test_tube_weight_small_deflection_is_the_uniform_load_cantilever(config):
    """A uniform load w per length on a cantilever: tip deflection w L^4 / (8 E I), tip slope
    w L^3 / (6 E I) (Timoshenko & Gere). g is scaled down to 0.01 g: the slope is then 1e-4
    rad, and the linear theory is good to ~slope^2 = 1e-8 (test: 1e-7, over RK4's ~1e-10)."""
    heavy = _tube_weight_only(config, 0.0981, (-1.0, 0.0, 0.0))
    tube = config.tube
    w = tube.density * tube.area * 0.0981
    EI, L = tube.bending_stiffness, tube.length
    sol = RodModel(heavy).solve([])
    np.testing.assert_allclose(sol.distributed, (-w, 0.0, 0.0), rtol=1e-15)
    assert sol.position("tip")[0] == pytest.approx(-w * L**4 / (8 * EI), rel=1e-7)
    assert sol.tangent("tip")[0] == pytest.approx(-w * L**3 / (6 * EI), rel=1e-7)
    # between nodes the state is integrated with the same distributed force
    s = 0.5 * (sol.nodes[10] + sol.nodes[11])
    x = s / L
    expected = -w * L**4 / (24 * EI) * (x**4 - 4 * x**3 + 6 * x**2)
    assert sol.position(s)[0] == pytest.approx(expected, rel=1e-7)


def test_heavy_column_buckles_at_greenhill_load(config):
    """An upright cantilever under its own weight buckles at q L^3 / (E I) = 7.837 (Greenhill
    1881; Timoshenko & Gere, Theory of Elastic Stability, 2.10): stable straight below it, and
    beyond it the straight column is no longer stable (the solver refuses the path through
    the bifurcation, or with a lateral seed follows the bent branch)."""
    tube = config.tube
    critical = 7.837 * tube.bending_stiffness / tube.length**3  # [N/m]
    per_g = tube.density * tube.area
    below = _tube_weight_only(config, 0.97 * critical / per_g, (0.0, 0.0, -1.0))
    sol = RodModel(below).solve([])
    assert sol.stability.stable
    assert abs(sol.position("tip")[0]) < 1e-12  # straight
    above = _tube_weight_only(config, 1.03 * critical / per_g, (0.0, 0.0, -1.0))
    with pytest.raises(ConvergenceError):
        RodModel(above).solve([])
    seeded = RodModel(above).solve([PointLoad.at(config, "tip", force=(1e-6, 0.0, 0.0))])
    assert seeded.stability.stable and seeded.position("tip")[0] > 1e-3  # bent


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
