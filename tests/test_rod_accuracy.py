"""``rod.accuracy`` (issue 12): the rod chooses its RK4 steps per solve from a stated error.

The reference is the same rod on 768 steps (its own error is below 1e-10 L on these cases,
RK4's N^-4 from the 96-step figures). The Richardson estimate is asymptotic, so the true error
is allowed 1.5 times the target; the estimate must be within a factor of 2 of the true error
(measured: within 2 % on Tables II and IV)."""

from __future__ import annotations

import dataclasses
import math
from importlib import resources

import numpy as np
import pytest

from catheter_prbm import PointLoad, RodModel, default_config
from catheter_prbm._io import parse_toml
from catheter_prbm.config import config_from_dict
from catheter_prbm.errors import ConfigError

BASE = default_config()
CASES = [
    [PointLoad.at(BASE, "tip", force=(7e-3, 0.0, 0.0))],
    [PointLoad.at(BASE, "coil1", moment=(0.0, 3e-4, 0.0))],
    [PointLoad.at(BASE, "tip", force=(1e-3, 0.0, -6e-3))],  # compressive: continuation
    [
        PointLoad.at(BASE, "coil1", force=(3e-3, -2e-3, 1e-3), moment=(1e-4, 0.5e-4, 0.2e-4)),
        PointLoad.at(BASE, "tip", force=(2e-3, 4e-3, -3e-3)),
    ],
]


def _from_toml(rod_line):
    text = resources.files("catheter_prbm").joinpath("data/default.toml").read_text("utf-8")
    data = parse_toml(text, "default")
    data.setdefault("rod", {}).update(parse_toml(rod_line, "test"))
    return config_from_dict(data)


def _with_accuracy(accuracy):
    return dataclasses.replace(BASE, rod=dataclasses.replace(BASE.rod, accuracy=accuracy))


@pytest.mark.parametrize("accuracy", [1e-5, 1e-7])
def test_the_chosen_steps_meet_the_stated_accuracy(accuracy):
    reference = RodModel(BASE, steps=768)
    rod = RodModel(_with_accuracy(accuracy))
    for loads in CASES:
        solution = rod.solve(loads)
        exact = reference.solve(loads)
        error = (
            max(
                np.linalg.norm(solution.position(p) - exact.position(p))
                for p in ("coil1", "coil2", "tip")
            )
            / BASE.length
        )
        estimate = solution.diagnostics["error_estimate"]
        assert error <= 1.5 * accuracy
        assert estimate <= accuracy
        assert 0.5 * error <= estimate <= 2.0 * error + 1e-12
        assert solution.nodes.size - 1 >= solution.diagnostics["rod_steps"]
        assert solution.stability.stable


def test_a_looser_target_takes_fewer_steps_and_the_same_seed_the_same_bits():
    loose = RodModel(_with_accuracy(1e-4)).solve(CASES[0])
    tight = RodModel(_with_accuracy(1e-8)).solve(CASES[0])
    again = RodModel(_with_accuracy(1e-4)).solve(CASES[0])
    assert loose.diagnostics["rod_steps"] < tight.diagnostics["rod_steps"]
    assert np.array_equal(loose.states, again.states)


def test_steps_given_to_the_model_are_fixed():
    rod = RodModel(_with_accuracy(1e-6), steps=40)
    solution = rod.solve(CASES[0])
    assert "rod_steps" not in solution.diagnostics
    assert len(solution.nodes) == len(RodModel(BASE, steps=40).solve(CASES[0]).nodes)


@pytest.mark.parametrize("value", ["0.0", "-1e-6", "0.1", "1e-12", '"fine"', "true"])
def test_bad_accuracy_is_refused_with_the_field(value):
    with pytest.raises(ConfigError, match=r"rod\.accuracy"):
        _from_toml(f"accuracy = {value}")


def test_accuracy_reads_from_toml():
    assert _from_toml("accuracy = 1e-6").rod.accuracy == 1e-6


def test_deflect_json_reports_the_steps_and_the_estimate(tmp_path, capsys):
    import json

    from catheter_prbm import cli

    text = resources.files("catheter_prbm").joinpath("data/default.toml").read_text("utf-8")
    fixed = tmp_path / "fixed.toml"
    fixed.write_text(text)
    chosen = tmp_path / "accuracy.toml"
    chosen.write_text(text.replace("[rod]\n", "[rod]\naccuracy = 1e-6\n", 1))
    documents = []
    for path in (fixed, chosen):
        argv = [
            "deflect",
            "--config",
            str(path),
            "--model",
            "rod",
            "--force",
            "tip",
            "0.005",
            "0",
            "0",
        ]
        assert cli.main([*argv, "--json"]) == 0
        documents.append(json.loads(capsys.readouterr().out))
    assert documents[0]["rod"] == {"steps": BASE.rod.steps, "error_estimate": None}
    from catheter_prbm.rod.model import _ACCURACY_AT, _ACCURACY_STEPS

    first = math.ceil(_ACCURACY_STEPS * (_ACCURACY_AT / 1e-6) ** 0.25)  # the first guess
    assert documents[1]["rod"]["steps"] >= first
    assert 0.0 < documents[1]["rod"]["error_estimate"] <= 1e-6


def test_gravity_and_a_turned_plane_keep_the_target():
    """With gravity (coil weights and the tube's weight along the body) and a 3D load turned
    37 deg about the tube axis, the chosen steps still meet the target against 768 steps, and
    the refinement keeps the distributed weight (its tip differs from the weightless one)."""
    c, s = np.cos(np.radians(37.0)), np.sin(np.radians(37.0))
    loads = [PointLoad.at(BASE, "tip", force=(4e-3 * c, 4e-3 * s, -1e-3))]
    rod = RodModel(_with_accuracy(1e-6))
    reference = RodModel(BASE, steps=768)
    heavy = rod.solve(loads, gravity=True)
    exact = reference.solve(loads, gravity=True)
    error = max(
        np.linalg.norm(heavy.position(p) - exact.position(p)) for p in ("coil1", "coil2", "tip")
    )
    assert error / BASE.length <= 1.5e-6
    assert np.any(heavy.distributed)
    light = rod.solve(loads, gravity=False)
    assert np.linalg.norm(heavy.position("tip") - light.position("tip")) > 1e-5
