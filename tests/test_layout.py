"""The joint layout search (identify.layout): the layouts it walks, and on a small case that it
finds the best layout an exhaustive enumeration finds, keeps the least selection objective
among its full runs, never does worse than the apportioned layout, and is reproducible."""

from __future__ import annotations

import dataclasses
import itertools
from importlib import resources

import numpy as np
import pytest
import tomllib

from catheter_prbm import RodModel, default_config
from catheter_prbm.config import CatheterConfig, config_from_dict
from catheter_prbm.errors import ConfigError
from catheter_prbm.identify import identify
from catheter_prbm.identify.algorithm import SELECTION_CANDIDATES, _Runner, selection_objective
from catheter_prbm.identify.layout import (
    layout_of,
    minimum_counts,
    neighbours,
    search_layout,
    topology_of,
)
from catheter_prbm.identify.plan import layout_mode


def _identify_settings(config: CatheterConfig, **changes: object) -> CatheterConfig:
    return dataclasses.replace(config, identify=dataclasses.replace(config.identify, **changes))


def test_layout_and_topology_are_inverse() -> None:
    config = default_config()
    assert topology_of(config, (2, 1, 1)) == {"coil1": 2, "coil2": 3, "tip": 4}
    assert layout_of(config, {"coil1": 4, "coil2": 6, "tip": 8}) == (4, 2, 2)
    assert minimum_counts(config, 8) == (1, 1, 1)
    assert minimum_counts(config, 2) == (0, 0, 0)  # fewer joints than intervals


def test_neighbours_move_one_joint_and_respect_the_minimum() -> None:
    found = neighbours((2, 1, 2), (1, 1, 1))
    assert found == [(1, 2, 2), (1, 1, 3), (3, 1, 1), (2, 2, 1)]
    for layout in found:
        assert sum(layout) == 5 and min(layout) >= 1
    # a closed interval (zero length) never receives a joint
    assert all(layout[2] == 0 for layout in neighbours((2, 2, 0), (1, 1, 0), (False, False, True)))


def test_search_reaches_the_minimum_of_a_separable_score_and_scores_each_layout_once() -> None:
    target = np.array([5, 2, 1])
    calls: list[tuple[int, ...]] = []

    def score(layout: tuple[int, ...]) -> float:
        calls.append(layout)
        return float(np.sum((np.array(layout) - target) ** 2))

    best, trials = search_layout((3, 2, 3), (1, 1, 1), score)
    assert best == (5, 2, 1)
    assert len(calls) == len(set(calls)) == len(trials)
    assert trials[0].layout == (3, 2, 3) and trials[0].step == 0


def _config_with_identify(**identify: object) -> CatheterConfig:
    text = resources.files("catheter_prbm").joinpath("data/default.toml").read_text("utf-8")
    data = tomllib.loads(text)
    data.setdefault("identify", {}).update(identify)
    return config_from_dict(data)


def test_layout_settings() -> None:
    spec = default_config().identify
    assert spec.layout == "auto"
    assert all(layout_mode(spec, n) == "search" for n in (1, 3, 4, 5, 10))  # at every n
    assert _config_with_identify(layout="search", joints=6).identify.layout == "search"
    fixed = _config_with_identify(topology={"coil1": 2, "coil2": 3, "tip": 4})
    assert layout_mode(fixed.identify, 4) == "given"
    with pytest.raises(ConfigError, match=r"identify\.layout = 'free'.*auto, apportioned, search"):
        _config_with_identify(layout="free")
    with pytest.raises(ConfigError, match="topology fixes the layout"):
        _config_with_identify(layout="search", topology={"coil1": 2, "coil2": 3, "tip": 4})


# A cheaper identification for the integration tests (the layout ranking at n = 5 does not
# depend on it: every layout is compared under the same settings).
def _small(config: CatheterConfig) -> CatheterConfig:
    spec = config.identify
    return _identify_settings(
        config,
        joints=5,
        pso=dataclasses.replace(spec.pso, particles=24, iterations=40),
        ipopt=dataclasses.replace(spec.ipopt, candidates=2, max_iterations=80),
    )


@pytest.fixture(scope="module")
def small_case() -> tuple[CatheterConfig, RodModel]:
    config = _small(default_config())
    return config, RodModel(config)


def test_search_finds_the_best_layout_of_five_joints(
    small_case: tuple[CatheterConfig, RodModel],
) -> None:
    """n = 5 on the default catheter: the apportioned layout is 2, 1, 2; an exhaustive
    enumeration of the six layouts with at least one joint per interval (each a full Algorithm 1
    run) ranks 2, 2, 1 first by a wide margin. The search must find it, and its result must be
    no worse than the apportioned layout's full run on the training objective."""
    config, rod = small_case
    exhaustive = {}
    for layout in itertools.product(range(1, 4), repeat=3):
        if sum(layout) != 5:
            continue
        fixed = _identify_settings(config, topology=tuple(topology_of(config, layout).items()))
        exhaustive[layout] = identify(fixed, rod=rod).stages[-1].objective
    best = min(exhaustive, key=exhaustive.__getitem__)
    assert best == (2, 2, 1)
    found = identify(_identify_settings(config, layout="search"), rod=rod)
    assert found.layout.mode == "search"
    assert found.layout.layout == best
    assert found.topology == topology_of(config, best)
    apportioned = exhaustive[(2, 1, 2)]
    assert found.stages[-1].objective <= apportioned
    assert found.layout.full[(2, 1, 2)] == pytest.approx(apportioned, rel=1e-12)
    # the kept layout: the least selection objective ((2a) in l1) of the full runs, which are
    # the apportioned layout, the descent's end and the two screened layouts of least l1
    choice = found.layout
    screened = sorted(choice.screened_selection, key=choice.screened_selection.__getitem__)
    assert set(choice.full) == {(2, 1, 2), best, *screened[:SELECTION_CANDIDATES]}
    assert set(choice.selection) == set(choice.full)
    assert choice.selection[best] == min(choice.selection.values())


def test_the_selection_objective_is_the_l1_sum_of_the_fit() -> None:
    """With identify.norm = "l1" the fit minimises what layouts are compared on: a run's
    selection objective equals its (2a); with l2 it is the l1 sum of the same errors, which
    the l2 value bounds: sqrt(sum t^2) <= sum t <= sqrt(count) sqrt(sum t^2) for the terms t."""
    config = _small(default_config())
    rod = RodModel(config)
    for norm in ("l1", "l2"):
        runner = _Runner(_identify_settings(config, norm=norm), 5, 0, rod, lambda line: None)
        run = runner.run(topology_of(config, (2, 2, 1)), config.identify.ipopt, False)
        value = selection_objective(run)
        if norm == "l1":
            assert value == pytest.approx(run.objective, rel=1e-12)
        else:
            count = run.problem.count * 3 * 2  # cases x points x (position, angle) terms
            assert run.objective <= value <= np.sqrt(count) * run.objective


def test_search_is_reproducible(small_case: tuple[CatheterConfig, RodModel]) -> None:
    config, rod = small_case
    searching = _identify_settings(config, layout="search")
    first = identify(searching, seed=3, rod=rod)
    second = identify(searching, seed=3, rod=rod)
    assert first.layout.layout == second.layout.layout
    assert [t.layout for t in first.layout.trials] == [t.layout for t in second.layout.trials]
    assert first.parameters == second.parameters
