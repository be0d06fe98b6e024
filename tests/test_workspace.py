"""The workspace of a design (catheter_prbm.workspace, `catheter-prbm workspace`): its extremes
are equilibria of the statics and close to the rod, and it responds to the design as physics
says: a stiffer tube reaches less, stronger coils more."""

from __future__ import annotations

import dataclasses
import json
import math
from importlib.resources import files

import numpy as np
import pytest

from catheter_prbm import Catheter, default_config
from catheter_prbm.errors import ConfigError
from catheter_prbm.workspace import current_samples, workspace
from test_cli import run

# Solve of one sample vs the batch: the same Newton to |rho| < 1e-13 (normalised), tips within
# ~1e-15 m; bound 1e-9 m.
SAME_EQUILIBRIUM = 1e-9
# The default PRBM's largest tip error against the rod on Table IV's validation loads is
# 0.96 mm (docs/default_report.md); the workspace's extremes must be within it (measured
# 0.22 mm at most).
PRBM_ERROR = 1e-3
PARAMS = str(files("catheter_prbm") / "data" / "default_params.json")


@pytest.fixture(scope="module")
def default_workspace():
    catheter = Catheter()
    return catheter, workspace(catheter, samples=600, rod_samples=4)


def test_extremes_are_the_statics_and_near_the_rod(default_workspace):
    catheter, result = default_workspace
    rod = Catheter(catheter.config, model="rod")
    for figure in ("lateral_reach", "max_bend_angle"):
        case = result.extreme(figure)
        assert case in result.rod_cases
        ours = catheter.solve(result.currents[case]).tip_position
        assert np.linalg.norm(ours - result.tips[case]) < SAME_EQUILIBRIUM
        theirs = rod.solve(result.currents[case]).tip_position
        assert np.linalg.norm(theirs - result.tips[case]) < PRBM_ERROR
    figures = result.figures
    assert figures["converged"] == figures["samples"] == 600
    assert figures["rod_error_max"] < PRBM_ERROR
    reach = np.hypot(result.tips[:, 0], result.tips[:, 1]).max()
    assert figures["lateral_reach"] == pytest.approx(reach)
    assert 0.0 < figures["volume"] < (2 * reach) ** 2 * catheter.config.tube.length


def test_lateral_stiffness_is_the_cantilevers():
    """Small deflection of the straight tube: 3 E I / L^3 for a tip force; the identified PRBM's
    compliance matches the rod's (its training loads), here to 1 %."""
    catheter = Catheter()
    result = workspace(catheter, samples=50, rod_samples=0)
    tube = catheter.config.tube
    assert result.figures["lateral_stiffness"] == pytest.approx(
        3 * tube.bending_stiffness / tube.length**3, rel=0.01
    )
    assert math.isnan(result.figures["rod_error_rms"])


def _design(factor_e=1.0, factor_turns=1):
    config = default_config()
    tube = dataclasses.replace(config.tube, youngs_modulus=factor_e * config.tube.youngs_modulus)
    coils = tuple(
        dataclasses.replace(c, turns=tuple(factor_turns * t for t in c.turns)) for c in config.coils
    )
    return Catheter.from_params(PARAMS, dataclasses.replace(config, tube=tube, coils=coils))


def test_stiffer_tube_reaches_less_and_stronger_coils_more(default_workspace):
    _, base = default_workspace
    stiff = workspace(_design(factor_e=2.0), samples=600, rod_samples=0).figures
    strong = workspace(_design(factor_turns=2), samples=600, rod_samples=0).figures
    figures = base.figures
    for key in ("volume", "lateral_reach", "max_bend_angle", "deflection_per_ampere"):
        assert stiff[key] < figures[key] < strong[key], key
    assert stiff["lateral_stiffness"] == pytest.approx(2 * figures["lateral_stiffness"], rel=1e-9)
    # linear at the straight pose: twice E halves, twice N A doubles the deflection per ampere
    assert stiff["deflection_per_ampere"] == pytest.approx(
        0.5 * figures["deflection_per_ampere"], rel=1e-6
    )
    assert strong["deflection_per_ampere"] == pytest.approx(
        2 * figures["deflection_per_ampere"], rel=1e-6
    )


def test_samples_cover_the_box_and_are_seeded():
    limits = np.array([1.0, 1.0, 0.5, 2.0, 2.0, 2.0])
    samples = current_samples(limits, 300, seed=3)
    assert samples.shape == (300, 6)
    assert (np.abs(samples) <= limits).all()
    on_a_face = (np.abs(np.abs(samples) - limits) < 1e-15).any(axis=1)
    assert on_a_face.mean() > 0.6  # corners and faces: two thirds
    np.testing.assert_array_equal(samples, current_samples(limits, 300, seed=3))
    assert not np.array_equal(samples, current_samples(limits, 300, seed=4))


def test_bad_arguments_are_refused():
    catheter = Catheter()
    for kwargs, match in [
        ({"samples": 5}, "samples"),
        ({"samples": 2.5}, "samples"),
        ({"samples": 20, "rod_samples": 30}, "rod_samples"),
        ({"seed": -1}, "seed"),
    ]:
        with pytest.raises(ConfigError, match=match):
            workspace(catheter, **kwargs)
    with pytest.raises(ConfigError, match="PRBM"):
        workspace(Catheter(model="rod"))


def test_command_prints_json_and_draws(tmp_path):
    plot = tmp_path / "workspace.png"
    result = run(
        "workspace", "--samples", "300", "--rod-samples", "3", "--json", "--plot", str(plot)
    )
    document = json.loads(result.stdout)
    assert (document["format"], document["format_version"]) == ("catheter-prbm/workspace", 1)
    figures = document["figures"]
    assert set(figures) >= {
        "max_bend_angle",
        "lateral_reach",
        "volume",
        "deflection_per_ampere",
        "lateral_stiffness",
        "rod_error_rms",
        "rod_error_max",
    }
    assert document["units"]["volume"] == "m^3"
    assert set(document["deflection_per_ampere"]) == {"coil1", "coil2"}
    assert plot.stat().st_size > 20_000 and "solving 300 current samples" in result.stderr
    table = run("workspace", "--samples", "100", "--rod-samples", "0").stdout
    assert "lateral reach" in table and "mm" in table
    for bad in (
        ["--samples", "5"],
        ["--samples", "x"],
        ["--seed", "-3"],
        ["--samples", "20", "--rod-samples", "30"],
    ):
        failed = run("workspace", *bad, check=False)
        assert failed.returncode == 2 and "Traceback" not in failed.stderr
        assert len(failed.stderr.strip().splitlines()) == 1
