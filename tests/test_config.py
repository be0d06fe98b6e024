"""Configuration: the embedded default, derived quantities and validation messages."""

import dataclasses
import math

import pytest

from catheter_prbm import ConfigError, load_config
from catheter_prbm.config import config_from_dict

VALID = {
    "tube": {
        "youngs_modulus": 350e6,
        "poissons_ratio": 0.3,
        "inner_radius": 0.45e-3,
        "outer_radius": 0.50e-3,
        "length": 0.06,
    },
    "coils": {"coil1": {"position": 0.0225, "mass": 1e-3}, "coil2": {"position": 0.0375}},
}


def _with(section, key, value):
    data = {name: dict(table) for name, table in VALID.items()}
    data["coils"] = {name: dict(table) for name, table in VALID["coils"].items()}
    if section == "coils.coil1":
        data["coils"]["coil1"][key] = value
    else:
        data.setdefault(section, {})[key] = value
    return data


def test_default_is_table_i(config):
    tube = config.tube
    assert (tube.youngs_modulus, tube.poissons_ratio) == (350e6, 0.3)
    assert (tube.inner_radius, tube.outer_radius, tube.length) == (0.45e-3, 0.50e-3, 60e-3)
    assert [(c.name, c.position, c.mass) for c in config.coils] == [
        ("coil1", 22.5e-3, 1e-3),
        ("coil2", 37.5e-3, 1e-3),
    ]


def test_derived_quantities_are_computed(config):
    tube = config.tube
    second_moment = math.pi / 4 * (0.5e-3**4 - 0.45e-3**4)
    assert tube.second_moment == pytest.approx(second_moment, rel=1e-15)
    assert tube.bending_stiffness == pytest.approx(350e6 * second_moment, rel=1e-15)
    assert tube.shear_modulus == pytest.approx(350e6 / 2.6, rel=1e-15)
    assert tube.torsional_stiffness == pytest.approx(350e6 / 2.6 * 2 * second_moment, rel=1e-15)
    assert tube.axial_stiffness == pytest.approx(350e6 * math.pi * (0.5e-3**2 - 0.45e-3**2))
    # Cowper's coefficient tends to 2 (1 + nu) / (4 + 3 nu) for a thin tube, 0.531 at nu = 0.3
    assert 0.52 < tube.timoshenko_coefficient < 0.54
    assert tube.euler_load == pytest.approx(4.05e-3, rel=1e-2)


def test_named_points(config):
    assert config.arc_length("coil1") == 22.5e-3
    assert config.arc_length("tip") == 60e-3
    assert config.arc_length("0.01") == 0.01
    with pytest.raises(ConfigError, match=r"'nose'.*coil1, coil2, tip"):
        config.arc_length("nose")
    with pytest.raises(ConfigError, match=r"0\.07.*\[0, 0\.06\]"):
        config.arc_length(0.07)


@pytest.mark.parametrize(
    ("section", "key", "value", "message"),
    [
        (
            "tube",
            "youngs_modulus",
            -1.0,
            r"tube\.youngs_modulus = -1\.0: expected a positive number \[Pa\]",
        ),
        (
            "tube",
            "inner_radius",
            0.6e-3,
            r"tube\.inner_radius = 0\.0006: expected less than tube\.outer_radius",
        ),
        ("tube", "length", "long", r"tube\.length = 'long': expected a number \[m\]"),
        (
            "tube",
            "poissons_ratio",
            0.7,
            r"tube\.poissons_ratio = 0\.7: expected a number in \(-1, 0\.5\)",
        ),
        ("tube", "youngs_modulos", 1.0, r"tube\.youngs_modulos: unknown key; expected one of"),
        (
            "coils.coil1",
            "position",
            0.07,
            r"coils\.coil1\.position = 0\.07: expected at most tube\.length",
        ),
        (
            "coils.coil1",
            "mass",
            -1e-3,
            r"coils\.coil1\.mass = -0\.001: expected a number >= 0 \[kg\]",
        ),
        (
            "rod",
            "model",
            "timoshenko",
            r"rod\.model = 'timoshenko': expected one of kirchhoff, cosserat",
        ),
        ("rod", "steps", 2.5, r"rod\.steps = 2\.5: expected an integer >= 8"),
        (
            "gravity",
            "direction",
            [0, 0, 0],
            r"gravity\.direction = \[0, 0, 0\]: expected a nonzero",
        ),
        ("gravity", "enabled", "yes", r"gravity\.enabled = 'yes': expected true or false"),
        (
            "identify",
            "positions",
            "some",
            r"identify\.positions = 'some': expected one of auto, stage, all",
        ),
        (
            "identify",
            "norm",
            "l3",
            r"identify\.norm = 'l3': expected one of auto, l1, l2",
        ),
        (
            "identify",
            "angle_weight",
            "light",
            r"identify\.angle_weight = 'light': expected 'auto' or a finite number >= 0",
        ),
        (
            "identify",
            "angle_weight",
            -0.5,
            r"identify\.angle_weight = -0\.5: expected 'auto' or a finite number >= 0",
        ),
        (
            "identify",
            "combined",
            {"cases": 4, "components": 1},
            r"identify\.combined\.components = 1: expected an integer >= 2",
        ),
        (
            "identify",
            "combined",
            {"cases": 4, "planes": "yes"},
            r"identify\.combined\.planes = 'yes': expected true or false",
        ),
        (
            "identify",
            "combined",
            {"count": 4},
            r"identify\.combined\.count: unknown key; expected one of cases, components",
        ),
    ],
)
def test_bad_fields_give_one_clear_error(section, key, value, message):
    with pytest.raises(ConfigError, match=message):
        config_from_dict(_with(section, key, value))


def test_unknown_top_level_table():
    with pytest.raises(ConfigError, match=r"^prbm: unknown key"):
        config_from_dict({**VALID, "prbm": {}})


def test_toml_round_trip(tmp_path):
    path = tmp_path / "catheter.toml"
    path.write_text(
        "[tube]\nyoungs_modulus = 2e8\npoissons_ratio = 0.4\ninner_radius = 0.0\n"
        "outer_radius = 1e-3\nlength = 0.1\n[coils.magnet]\nposition = 0.05\nmass = 2e-3\n"
    )
    config = load_config(path)
    assert config.tube.youngs_modulus == 2e8
    assert config.named_points == {"magnet": 0.05, "tip": 0.1}
    assert config == load_config(path)  # frozen dataclasses compare by value
    with pytest.raises(AttributeError):
        config.tube.length = 1.0  # type: ignore[misc]


def test_unreadable_and_malformed_files(tmp_path):
    with pytest.raises(ConfigError, match="cannot be read"):
        load_config(tmp_path / "missing.toml")
    bad = tmp_path / "bad.toml"
    bad.write_text("[tube\n")
    with pytest.raises(ConfigError, match="not valid TOML"):
        load_config(bad)


def test_combined_training_cases_are_seeded_and_sit_in_their_stages():
    from catheter_prbm.config import CombinedSpec
    from catheter_prbm.identify.plan import combined_cases, stages_for, topology_for

    base = load_config(None)

    def with_combined(**kwargs):
        spec = dataclasses.replace(base.identify, combined=CombinedSpec(**kwargs))
        return dataclasses.replace(base, identify=spec)

    planar = with_combined(cases=12, components=3)
    cases = combined_cases(planar)
    assert cases == combined_cases(planar)  # the same seed, the same cases
    assert cases != combined_cases(with_combined(cases=12, components=3, seed=1))
    assert len(cases) == 12
    for case in cases:
        # three components (a compressive tip range brings its lateral seed force along)
        assert 3 <= len(case) <= 4
        for load in case:  # in the xz-plane: no f_y, m_x, m_z
            assert load.force[1] == 0.0 and load.moment[0] == 0.0 and load.moment[2] == 0.0
    turned = combined_cases(with_combined(cases=12, planes=True))
    assert any(load.force[1] != 0.0 or load.moment[0] != 0.0 for c in turned for load in c)
    # each case joins the stages at or beyond its most distal load
    stages = stages_for(planar, 4, topology_for(planar, 4))
    assert sum(len(stage.combined) for stage in stages[-1:]) == 12
    for stage in stages:
        s = planar.named_points[stage.point]
        assert all(max(load.s for load in case) <= s for case in stage.combined)
    with pytest.raises(ConfigError, match="components = 20: expected at most 6"):
        combined_cases(with_combined(cases=1, components=20))
