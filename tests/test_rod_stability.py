"""The conjugate-point stability test and the solver's diagnostics."""

import math

import numpy as np
import pytest

from catheter_prbm import ConvergenceError, PointLoad, RodModel
from catheter_prbm.config import RodSolverSpec
from catheter_prbm.rod import _native


def _straight_column(rod, config, ratio):
    """The straight (trivial) equilibrium under an axial compression ratio * P_E."""
    force = ratio * config.tube.euler_load
    layout = rod._layout([PointLoad.at(config, "tip", force=(0.0, 0.0, -force))])
    unknowns = rod._unloaded(layout)
    unknowns.wrenches[:] = [0.0, 0.0, -force, 0.0, 0.0, 0.0]
    status, _, _, states = rod._newton(unknowns, layout, 1.0)
    assert status == 0
    return states, layout, force


@pytest.mark.parametrize("ratio", [0.5, 0.9, 0.99])
def test_straight_column_below_euler_load_is_stable(config, rod, ratio):
    states, layout, _ = _straight_column(rod, config, ratio)
    assert rod.stability(states, layout).stable


@pytest.mark.parametrize("ratio", [1.02, 1.5, 3.0])
def test_straight_column_above_euler_load_has_a_double_conjugate_point(config, rod, ratio):
    # isotropic tube: both bending planes become critical at once, so det Y has a double zero
    # and does not change sign; the Cayley winding still counts two crossings
    states, layout, force = _straight_column(rod, config, ratio)
    stability = rod.stability(states, layout)
    assert not stability.stable
    assert stability.conjugate_points == 2
    # backward Jacobi field cos(k (L - s)), k = sqrt(P / EI): zero at s* = L - pi / (2 k)
    k = math.sqrt(force / config.tube.bending_stiffness)
    s_star = config.length - math.pi / (2 * k)
    spacing = np.max(np.diff(layout.nodes))
    assert abs(stability.first_conjugate_point - s_star) <= spacing


def test_jacobi_frame_is_lagrangian(config, rod):
    # Y^T Z symmetric is what makes the Cayley matrix unitary; it holds to the integration
    # error of the backward pass (O(h^4)), so 1e-6 relative to |Y| |Z| is asserted.
    sol = rod.solve([PointLoad.at(config, "tip", force=(4e-3, 2e-3, -3e-3))])
    layout = rod._layout(sol.loads)
    ys = np.empty((len(layout.nodes), 3, 3))
    zs = np.empty_like(ys)
    _native.jacobi_fields(
        sol.states[-1].copy(),
        layout.nodes,
        layout.load_index,
        *layout.loads(1.0),
        rod._binv,
        rod._cinv,
        False,
        ys,
        zs,
    )
    zs *= config.length / config.tube.bending_stiffness
    for y, z in zip(ys, zs, strict=True):
        gram = y.T @ z
        assert np.abs(gram - gram.T).max() <= 1e-6 * np.abs(y).max() * max(np.abs(z).max(), 1.0)


def test_moments_use_the_divergence_criterion(config, rod):
    sol = rod.solve([PointLoad.at(config, "coil2", moment=(0.0, 5e-4, 0.0))])
    assert sol.stability.criterion == "divergence"
    assert sol.stability.stable
    forces = rod.solve([PointLoad.at(config, "tip", force=(5e-3, 0.0, 0.0))])
    assert forces.stability.criterion == "energy"


def test_non_convergence_raises_with_diagnostics(config):
    from dataclasses import replace

    strict = replace(config, rod=RodSolverSpec(max_continuation_steps=2))
    force = 2.0 * config.tube.euler_load
    with pytest.raises(ConvergenceError, match="continuation step limit") as info:
        RodModel(strict).solve([PointLoad.at(config, "tip", force=(1e-7, 0.0, -force))])
    for key in ("load_fraction", "steps", "last_failure", "residual"):
        assert key in info.value.diagnostics


def test_warm_start_reproduces_the_cold_solution(config, rod):
    loads = [PointLoad.at(config, "tip", force=(6e-3, 0.0, 0.0))]
    cold = rod.solve(loads)
    nearby = rod.solve([PointLoad.at(config, "tip", force=(5.5e-3, 0.0, 0.0))])
    warm = rod.solve(loads, warm_start=nearby)
    assert warm.diagnostics["warm_start"] is True
    np.testing.assert_allclose(warm.states, cold.states, atol=1e-12)


def test_load_beyond_the_tip_is_rejected(config, rod):
    from catheter_prbm import ConfigError

    with pytest.raises(ConfigError, match=r"load s = 0\.07: expected an arc length in \(0, 0\.06"):
        rod.solve([PointLoad(s=0.07, force=(1e-3, 0.0, 0.0))])


def test_overflowing_jacobi_fields_raise_a_convergence_error(config):
    """A tube 350 times softer under Table II's 0.3 N mm coil moment curls up beyond what the
    shooting grid resolves; the stability test's fields overflow, which must end in a
    ConvergenceError with diagnostics, not in numpy's LinAlgError."""
    import dataclasses

    soft = dataclasses.replace(config, tube=dataclasses.replace(config.tube, youngs_modulus=1e6))
    with pytest.raises(ConvergenceError, match="Jacobi fields overflowed") as caught:
        RodModel(soft).solve([PointLoad.at(soft, "coil1", moment=(0.0, 3e-4, 0.0))])
    assert 0.0 < caught.value.diagnostics["load_fraction"] <= 1.0
