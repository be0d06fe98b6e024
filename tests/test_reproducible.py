"""The identification as a fact about the catheter: every IPOPT run meets its convergence
test, the parameters do not move with the last bits of the rod reference, the layout is
searched at every n, and the result always respects the topology it was given."""

import dataclasses

import numpy as np
import pytest

from catheter_prbm import ConvergenceError, RodModel
from catheter_prbm.config import IpoptSpec, PsoSpec
from catheter_prbm.identify import identify
from catheter_prbm.identify.layout import topology_of
from catheter_prbm.identify.validate import validate
from catheter_prbm.prbm.chain import check_topology

# What another machine's arithmetic changes in the rod reference, and the agreement the
# parameters must keep under it [relative]: the stages converge to an isolated minimum (to
# ~1e-9 here), so 1e-5 leaves a wide margin and still fails an unconverged stage (~1e-3).
PERTURBATION = 1e-13
AGREEMENT = 1e-5


def with_coil2(config, position):
    """The config with coil 2 at ``position`` [m]."""
    coils = tuple(
        dataclasses.replace(coil, position=position) if coil.name == "coil2" else coil
        for coil in config.coils
    )
    return dataclasses.replace(config, coils=coils)


@pytest.mark.parametrize("coil2", [None, 0.036])
def test_the_last_bits_of_the_reference_do_not_move_the_parameters(config, coil2):
    """The default identification, and that of coil 2 at 36 mm, with the rod reference as
    solved and perturbed by a seeded relative 1e-13: the same layout, parameters equal to
    1e-5 relative, the same validation, and every IPOPT run converged."""
    config = config if coil2 is None else with_coil2(config, coil2)
    rod = RodModel(config)
    first = identify(config, rod=rod)
    second = identify(config, rod=rod, reference_perturbation=PERTURBATION)
    assert first.layout.layout == second.layout.layout
    assert first.topology == second.topology
    np.testing.assert_allclose(
        second.parameters.to_vector(), first.parameters.to_vector(), rtol=AGREEMENT, atol=0
    )
    assert second.stages[-1].objective == pytest.approx(first.stages[-1].objective, rel=1e-4)
    for result in (first, second):
        for stage in result.stages:
            assert stage.ipopt, stage.point
            assert stage.converged == len(stage.ipopt), (stage.point, stage.ipopt)
    ours = validate(config, first.parameters, first.topology, rod).metrics()
    theirs = validate(config, second.parameters, second.topology, rod).metrics()
    for name, row in ours.items():
        assert theirs[name]["position_rms"] == pytest.approx(row["position_rms"], rel=1e-3)


@pytest.mark.parametrize("coil2", [0.033, 0.036, 0.039, 0.042])
def test_nearby_designs_get_a_layout_near_the_best(config, coil2):
    """Coil 2 moved by 1.5 to 4.5 mm: the default identification (the layout searched, here
    every 4-joint layout run in full) validates within 1.3 times the Table IV RMS position
    error of the best layout of that design, at every reference point; a layout chosen by
    rounding alone was five times worse at 36 mm."""
    config = with_coil2(config, coil2)
    rod = RodModel(config)
    result = identify(config, rod=rod)
    assert result.layout.mode == "search"
    assert len(result.layout.parameters) == 3  # (2, 1, 1), (1, 2, 1), (1, 1, 2)
    errors = {}
    for layout, parameters in result.layout.parameters.items():
        metrics = validate(config, parameters, topology_of(config, layout), rod).metrics()
        errors[layout] = {name: row["position_rms"] for name, row in metrics.items()}
    best = min(errors, key=lambda layout: sum(errors[layout].values()))
    chosen = errors[result.layout.layout]
    for name, value in chosen.items():
        assert value <= 1.3 * errors[best][name], (coil2, result.layout.layout, errors)


@pytest.mark.parametrize("candidates", [0, 1])
def test_reduced_settings_never_break_the_topology(config, candidates):
    """With a swarm too small to find a good fit and few or no IPOPT runs, the result still
    meets the topology it was given (or the run fails with a convergence error); it never
    returns joints on the wrong side of a coil."""
    spec = dataclasses.replace(
        config.identify,
        layout="apportioned",
        pso=PsoSpec(particles=3, iterations=2),
        ipopt=IpoptSpec(candidates=candidates, max_iterations=3),
    )
    config = dataclasses.replace(config, identify=spec)
    rod = RodModel(config)
    for seed in range(4):
        try:
            result = identify(config, seed=seed, rod=rod)
        except ConvergenceError:
            continue
        check_topology(result.parameters, config.length, result.chain.points)


def test_a_flat_valley_is_reported_and_its_stage_still_converges(config):
    """Eight joints laid out 3, 2, 3 (apportioned): with three joints between coil 2 and the
    tip, where only the tip is compared, the distal stiffnesses are nearly free (a flat
    valley). The tip stage still converges (the anchor term raised), the probe lists the
    distal parameters with their ranges, and the well-posed first stage has none."""
    spec = dataclasses.replace(config.identify, joints=8, layout="apportioned")
    result = identify(dataclasses.replace(config, identify=spec))
    assert result.layout.layout == (3, 2, 3)
    first, tip = result.stages[0], result.stages[-1]
    assert first.valley["parameters"] == {}
    assert tip.converged == len(tip.ipopt)
    moved = tip.valley["parameters"]
    assert {"k_7", "k_8"} <= set(moved), moved
    for low, high in moved.values():
        assert low < high
    low, high = sorted(tip.valley["objective"])
    assert high <= low * (1 + 1e-2)  # the same minimum to 1 %: a valley, not another basin
