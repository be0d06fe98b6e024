"""PRBM statics: closed forms, convergence to the rod, Euler buckling, stability, batches and
implicit derivatives."""

import math

import numpy as np
import pytest

from catheter_prbm import ConfigError, ConvergenceError, PointLoad, default_config
from catheter_prbm.prbm import LOAD_WIDTH, PrbmModel, PrbmParameters
from catheter_prbm.prbm.joints import RotationVector, joint_model

# A Newton root to |rho| <= 1e-10 of a chain whose tangent eigenvalues are O(1): angles good to
# ~1e-10 rad, so "exact" closed forms are checked to 1e-10 [rad, fraction of L].
EXACT = 1e-10


def tip(config, force=(0, 0, 0), moment=(0, 0, 0), frame="world"):
    return [PointLoad.at(config, "tip", force=force, moment=moment, frame=frame)]


@pytest.mark.parametrize("spatial", [False, True])
def test_end_moment_tip_angle_is_moment_times_compliance(config, spatial):
    """Pure end moment: every joint carries M, so the tip turns by M * sum(1 / k_phys)."""
    parameters = PrbmParameters.table_iii()
    model = PrbmModel(config, parameters, joint=joint_model(spatial, False, "rotation-vector"))
    moment = 1.2e-4  # [N m], ~1.2 rad of bending
    compliance = sum(
        config.length / (k * config.tube.bending_stiffness) for k in parameters.stiffness
    )
    solution = model.solve(tip(config, moment=(0, moment, 0)))
    tangent = solution.tangent("tip")
    angle = math.atan2(tangent[0], tangent[2])
    assert abs(angle - moment * compliance) < EXACT
    # Each joint turns by M / k_j.
    about_y = [d for d, name in enumerate(model.chain.dof_names()) if name.endswith("_y")]
    k_phys = model.chain.physical_stiffness()
    np.testing.assert_allclose(solution.angles[about_y], moment / k_phys[about_y], atol=EXACT)
    others = np.delete(solution.angles, about_y)
    np.testing.assert_allclose(others, 0.0, atol=EXACT)


def test_small_tip_force_matches_linear_beam(config):
    """Hencky chain, small tip force: tip deflection -> P L^3 / (3 E I) as n grows."""
    force = 1e-5  # [N]: P L^2 / (E I) = 6e-3, geometric nonlinearity ~1e-5 relative
    linear = force * config.length**3 / (3 * config.tube.bending_stiffness)
    for n, bound in ((4, 0.02), (16, 1.5e-3)):
        solution = PrbmModel(config, PrbmParameters.hencky(n)).solve(tip(config, (force, 0, 0)))
        assert abs(solution.position("tip")[0] / linear - 1) < bound


def test_hencky_chain_converges_to_rod_at_second_order(config, rod):
    """Tip error of the Hencky PRBM against the rod reference falls like 1/n^2."""
    length = config.length
    for loads in (tip(config, force=(3e-3, 0, 0)), tip(config, moment=(0, 1e-4, 0))):
        reference = rod.solve(loads).position(length)
        errors = []
        for n in (4, 8, 16):
            solution = PrbmModel(config, PrbmParameters.hencky(n)).solve(loads)
            errors.append(np.linalg.norm(solution.position("tip") - reference) / length)
        orders = np.log2(np.array(errors[:-1]) / np.array(errors[1:]))
        # Measured ~2.01-2.03 and ~2.00; rod error (~1e-8 L) is far below the 5e-4 L at n=16.
        assert np.all(np.abs(orders - 2.0) < 0.05), orders
        assert errors[-1] < 1e-3


def test_buckling_load_of_hencky_chain_tends_to_euler(config):
    """Straight chain under axial compression: the tangent stiffness loses positive
    definiteness at the chain's critical load, which tends to pi^2 E I / (4 L^2) like 1/n^2."""
    euler = config.tube.euler_load
    errors = []
    for n in (4, 8, 16):
        model = PrbmModel(config, PrbmParameters.hencky(n))
        statics = model.statics
        p = model.parameters.to_vector()
        tip_index = model.chain.points.index(model.chain.point("tip"))

        def margin(load, statics=statics, p=p, tip_index=tip_index):
            loads = np.zeros((len(statics.chain.points), LOAD_WIDTH))
            loads[tip_index, 2] = -load
            p_full = np.r_[p, statics.combined_loads(loads)[0]]
            _, tangent = statics.residual_tangent(np.zeros(statics.n_dofs), p_full)
            return np.linalg.eigvalsh(np.array(tangent))[0]

        low, high = 0.5 * euler, 1.5 * euler
        assert margin(low) > 0 > margin(high)
        for _ in range(60):
            mid = 0.5 * (low + high)
            low, high = (mid, high) if margin(mid) > 0 else (low, mid)
        errors.append(abs(low / euler - 1))
    assert errors[-1] < 5e-3
    orders = np.log2(np.array(errors[:-1]) / np.array(errors[1:]))
    assert np.all(np.abs(orders - 2.0) < 0.1), orders


def test_post_buckling_follows_the_stable_branch(config):
    """Compression at twice the Euler load with the paper's 1 mN lateral seed: Newton from the
    straight state finds the unstable near-straight root; continuation returns the bent,
    stable one, which bends towards the seed."""
    model = PrbmModel(config)
    solution = model.solve(tip(config, force=(1e-3, 0, -2 * config.tube.euler_load)))
    assert solution.stability.stable and solution.stability.criterion == "energy"
    assert solution.diagnostics["method"] == "continuation"
    assert solution.position("tip")[0] > 0.3 * config.length


def test_pure_compression_beyond_buckling_raises(config):
    model = PrbmModel(config)
    with pytest.raises(ConvergenceError, match="no stable equilibrium") as info:
        model.solve(tip(config, force=(0, 0, -2 * config.tube.euler_load)))
    assert info.value.diagnostics["load_fraction"] < 1.0


def test_follower_load_is_body_fixed(config):
    """In the plane a body-fixed moment (about y, which never turns) is the world moment, and
    as conservative; a body-fixed (follower) force is not, and bends the tube further."""
    model = PrbmModel(config)
    world = model.solve(tip(config, moment=(0, 1e-4, 0)))
    body = model.solve(tip(config, moment=(0, 1e-4, 0), frame="body"))
    np.testing.assert_allclose(body.angles, world.angles, atol=EXACT)
    assert body.stability.criterion == "energy"
    follower = model.solve(tip(config, force=(2e-3, 0, 0), frame="body"))
    dead = model.solve(tip(config, force=(2e-3, 0, 0)))
    assert follower.stability.criterion == "divergence"
    assert follower.tangent("tip")[2] < dead.tangent("tip")[2]


def test_batch_matches_single_solves_and_reports_failures(config):
    model = PrbmModel(config, joint=RotationVector())
    rng = np.random.default_rng(4)
    # Within the Euler load: proportional loading beyond it can meet a fold (snap-through),
    # where continuation rightly stops.
    cases = [
        tip(config, force=rng.uniform(-3e-3, 3e-3, 3), moment=rng.uniform(-1e-4, 1e-4, 3))
        for _ in range(300)
    ]
    batch = model.solve_batch(cases)
    assert batch.converged.all() and batch.angles.shape == (300, model.chain.n_dofs)
    for index in (0, 137, 299):
        single = model.solve(cases[index])
        np.testing.assert_allclose(batch.angles[index], single.angles, atol=1e-10)
        np.testing.assert_allclose(batch.positions[index], single.positions, atol=1e-12)
        np.testing.assert_allclose(batch.rotations[index], single.rotations, atol=1e-12)
    impossible = tip(config, force=(0, 0, -3 * config.tube.euler_load))
    mixed = [cases[0], impossible, cases[1], impossible]
    result = model.solve_batch(mixed, on_failure="mask")
    assert result.failed.tolist() == [1, 3]
    assert np.isnan(result.angles[1]).all() and np.isfinite(result.angles[[0, 2]]).all()
    with pytest.raises(ConvergenceError, match="2 of 4 load cases") as info:
        model.solve_batch(mixed)
    assert info.value.diagnostics["failed_cases"] == [1, 3]


def test_warm_start_reaches_the_same_equilibrium(config):
    model = PrbmModel(config, joint=RotationVector())
    loads = tip(config, force=(4e-3, -2e-3, -1e-3))
    cold = model.solve(loads)
    warm = model.solve(loads, warm_start=cold.angles + 0.01)
    np.testing.assert_allclose(warm.angles, cold.angles, atol=EXACT)


def test_planar_chain_rejects_out_of_plane_loads(config):
    with pytest.raises(ConfigError, match="out-of-plane"):
        PrbmModel(config).solve(tip(config, force=(0, 1e-3, 0)))
    with pytest.raises(ConfigError, match="no reference point of the chain"):
        PrbmModel(config).solve([PointLoad.at(config, 0.01, force=(1e-3, 0, 0))])
    extra = PrbmModel(config, extra_points=[0.01]).solve([PointLoad.at(config, 0.01, (1e-3, 0, 0))])
    assert extra.position(0.01)[0] > 0


@pytest.mark.parametrize(("spatial", "torsion"), [(False, False), (True, False), (True, True)])
def test_implicit_derivatives_match_finite_differences(config, spatial, torsion):
    """d theta / d (r, k, loads) through the rootfinder vs central differences of full solves.

    Step 1e-6 (relative for r, k; absolute in N and N m scaled to the loads): truncation
    ~1e-12, rounding ~1e-10 / 1e-6 = 1e-4 of a unit derivative at worst; tolerance 1e-5 rel."""
    parameters = PrbmParameters.table_iii()
    model = PrbmModel(config, parameters, joint=joint_model(spatial, torsion, "rotation-vector"))
    loads = [
        PointLoad.at(config, "tip", force=(3e-3, 1e-3 if spatial else 0, -1e-3)),
        PointLoad.at(config, "coil1", moment=(2e-5 if spatial else 0, -5e-5, 0)),
    ]
    solution = model.solve(loads)
    derivative = model.derivatives(solution, loads)
    statics = model.statics
    array = model.loads_array(loads).ravel()
    p = parameters.to_vector()

    def angles(p_vector, load_vector):
        return statics.solve(load_vector, p_vector, solution.angles)[0]

    n = parameters.n_joints
    analytic = np.hstack(
        [
            derivative["link_lengths"],
            derivative["stiffness"],
            derivative["loads"].reshape(model.chain.n_dofs, -1),
        ]
    )
    columns = list(range(2 * n + 1)) + [
        2 * n + 1 + i for i in np.flatnonzero(array)
    ]  # loaded components
    for column in columns:
        if column < 2 * n + 1:
            h = 1e-6 * p[column]
            plus, minus = p.copy(), p.copy()
            plus[column] += h
            minus[column] -= h
            # r need not sum to 1 here: the statics take any lengths; the derivative is partial.
            fd = (angles(plus, array) - angles(minus, array)) / (2 * h)
        else:
            index = column - 2 * n - 1
            h = 1e-6 * abs(array[index])
            plus, minus = array.copy(), array.copy()
            plus[index] += h
            minus[index] -= h
            fd = (angles(p, plus) - angles(p, minus)) / (2 * h)
        scale = np.abs(analytic[:, column]).max()
        np.testing.assert_allclose(analytic[:, column], fd, rtol=0, atol=1e-5 * scale)


def test_pivot_stability_test_agrees_with_eigenvalues():
    """The compiled LDL^T pivot test (used in batches) decides like the eigenvalue test."""
    import casadi as ca

    from catheter_prbm.prbm.statics import ldl_pivots, stability_from_pivots, stability_of

    n = 6
    t = ca.SX.sym("t", n, n)
    pivots = ca.Function("pivots", [t], [ldl_pivots(t)])
    rng = np.random.default_rng(7)
    matrices = []
    for shift in np.linspace(-1.0, 1.0, 40):
        a = rng.normal(size=(n, n))
        sym = a @ a.T / n + shift * np.eye(n) - 0.3 * np.eye(n)
        matrices += [sym, sym + 0.4 * (a - a.T)]  # symmetric, and with a skew part
    matrices = np.array(matrices)
    piv = np.array([np.array(pivots(m)).ravel() for m in matrices])
    asym = np.abs(matrices - np.swapaxes(matrices, 1, 2)).max(axis=(1, 2))
    fast, _, fast_sym = stability_from_pivots(matrices, piv, asym)
    slow, _, slow_sym = stability_of(matrices)
    assert (fast == slow).all() and (fast_sym == slow_sym).all()
    assert 10 < fast.sum() < len(fast) - 10  # both outcomes occur


def test_virtual_machine_fallback_gives_the_same_equilibria(config, tmp_path):
    """Without a C compiler (CATHETER_PRBM_COMPILE=0) the same CasADi functions run in the
    virtual machine: same roots, including a case that needs continuation."""
    import json
    import os
    import subprocess
    import sys

    script = (
        "import json, numpy as np\n"
        "from catheter_prbm import default_config, PointLoad\n"
        "from catheter_prbm.prbm import PrbmModel\n"
        "from catheter_prbm.prbm.joints import RotationVector\n"
        "c = default_config()\n"
        "m = PrbmModel(c, joint=RotationVector())\n"
        "cases = [[PointLoad.at(c, 'tip', force=(3e-3, 1e-3, -1e-3))],\n"
        "         [PointLoad.at(c, 'tip', force=(1e-3, 0, -8e-3))]]\n"
        "b = m.solve_batch(cases)\n"
        "print(json.dumps([b.angles.tolist(), b.continued.tolist()]))\n"
    )
    env = {**os.environ, "CATHETER_PRBM_COMPILE": "0"}
    out = subprocess.run(
        [sys.executable, "-c", script], capture_output=True, text=True, env=env, check=True
    )
    angles, continued = json.loads(out.stdout)
    model = PrbmModel(config, joint=RotationVector())
    compiled = model.solve_batch(
        [
            [PointLoad.at(config, "tip", force=(3e-3, 1e-3, -1e-3))],
            [PointLoad.at(config, "tip", force=(1e-3, 0, -8e-3))],
        ]
    )
    np.testing.assert_allclose(angles, compiled.angles, atol=1e-10)
    assert continued == compiled.continued.tolist() == [False, True]
    assert "virtual machine" in out.stderr  # the one warning


@pytest.mark.parametrize(
    ("spatial", "torsion", "kind"),
    [(False, False, "forces"), (True, False, "forces"), (True, True, "moments")],
    ids=["planar", "spatial", "spatial-torsion-moments"],
)
def test_c_driver_gives_the_python_loop(config, spatial, torsion, kind, monkeypatch):
    """The direct solve and continuation loop in C (prbm/_driver.py) against the same rules in
    Python (the path without a compiler, and for deferred cases): the same acceptance, the same
    continued cases and failures, the same angles to 1e-12 rad, on random loads that need
    continuation (compressions beyond buckling with a seed, large moments), batched and one by
    one."""
    model = PrbmModel(config, joint=joint_model(spatial, torsion, "rotation-vector"))
    statics = model.statics
    rng = np.random.default_rng(11)
    cases = []
    for _ in range(40):
        if kind == "forces":
            lateral = rng.uniform(-1, 1, 3) * np.array([8e-3, 8e-3 if spatial else 0.0, 0.0])
            axial = rng.uniform(-2.0, 0.5) * config.tube.euler_load
            force = (lateral[0] + 1e-3, lateral[1], axial)
            cases.append([PointLoad.at(config, "tip", force=force)])
        else:
            moment = rng.uniform(-1, 1, 3) * np.array([6e-4, 6e-4, 2e-4])
            cases.append([PointLoad.at(config, "coil2", moment=tuple(moment))])
    arrays = np.array([model.loads_array(case).ravel() for case in cases])
    p = model.parameters.to_vector()
    kernel = statics.kernel_for(statics.combined_loads(arrays, None, len(arrays)))
    assert kernel.driver is not None
    driven = statics.solve_batch(arrays, p)
    assert driven.continued.sum() >= 5
    singles = [
        model.solve(case) if ok else None for case, ok in zip(cases, driven.converged, strict=True)
    ]
    monkeypatch.setattr(kernel, "driver", None)
    python = statics.solve_batch(arrays, p)
    np.testing.assert_array_equal(driven.converged, python.converged)
    np.testing.assert_array_equal(driven.continued, python.continued)
    ok = python.converged
    np.testing.assert_allclose(driven.angles[ok], python.angles[ok], atol=1e-12)
    np.testing.assert_allclose(driven.margin[ok], python.margin[ok], atol=1e-12)
    for index in np.flatnonzero(ok):
        solution = model.solve(cases[index])
        np.testing.assert_allclose(singles[index].angles, solution.angles, atol=1e-12)
        for key in ("method", "continuation_steps", "load_fraction"):
            assert singles[index].diagnostics.get(key) == solution.diagnostics.get(key)


def test_one_solve_and_one_batch_surface_and_the_deprecated_names():
    """``solve`` returns a named CaseSolution and ``solve_batch`` a BatchResult that agree on the
    same case; the earlier names still answer alike, with a deprecation warning."""
    from catheter_prbm.errors import CatheterPrbmDeprecationWarning
    from catheter_prbm.prbm.statics import CaseSolution, loads_array

    config = default_config()
    model = PrbmModel(config, joint=RotationVector(torsion=True))
    statics, p = model.statics, model.parameters.to_vector()
    loads = loads_array(model.chain, [PointLoad.at(config, "tip", force=(3e-3, 1e-3, -1e-3))])
    one = statics.solve(loads, p)
    assert isinstance(one, CaseSolution) and one.stability.stable
    batch = statics.solve_batch(loads[None], p)
    np.testing.assert_allclose(one.angles, batch.angles[0], rtol=0, atol=1e-12)
    np.testing.assert_allclose(one.positions, batch.positions[0], rtol=0, atol=1e-12)
    np.testing.assert_allclose(one.rotations, batch.rotations[0], rtol=0, atol=1e-12)
    assert one.residual <= 1e-10 and one.diagnostics["method"] == "newton"
    with pytest.warns(CatheterPrbmDeprecationWarning, match="use PrbmStatics.solve$"):
        pose = statics.solve_pose(loads, p)
    with pytest.warns(CatheterPrbmDeprecationWarning, match="use PrbmStatics.solve$"):
        case = statics.solve_case(loads, p)
    with pytest.warns(CatheterPrbmDeprecationWarning, match="use PrbmStatics.solve_batch$"):
        arrays = statics.solve_arrays(loads[None], p)
    np.testing.assert_array_equal(pose.angles, one.angles)
    np.testing.assert_array_equal(case[0], one.angles)
    np.testing.assert_array_equal(arrays.angles, batch.angles)
    with pytest.warns(CatheterPrbmDeprecationWarning, match="use PrbmStatics.solve$"):
        raw = statics.solve_one(np.zeros(statics.n_dofs), p, loads)
    np.testing.assert_array_equal(
        raw[0], statics.newton_pass(np.zeros(statics.n_dofs), p, loads)[0]
    )
    with pytest.warns(CatheterPrbmDeprecationWarning, match="use PrbmStatics.solve$"):
        statics.solve_output(statics.combined_loads(loads)[0], p)
