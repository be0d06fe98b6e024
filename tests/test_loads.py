"""Point loads and load grids."""

import numpy as np
import pytest

from catheter_prbm import (
    ConfigError,
    LoadGrid,
    LoadRange,
    PointLoad,
    gravity_loads,
    table_ii,
    table_iv,
)


def test_table_ii_expands_each_component_on_its_own(config):
    cases = table_ii(config).cases(config)
    assert len(cases) == 30  # six components, five values each
    first = cases[0][0]
    assert (first.name, first.force) == ("coil1", (3e-3, 0.0, 0.0))
    moments = [case[0].moment[1] for case in cases[5:10]]
    np.testing.assert_allclose(moments, np.arange(1, 6) * 1e-4)  # 0.1 .. 0.5 N mm in N m
    axial = cases[-1]
    assert axial[0].force == pytest.approx((0.0, 0.0, -9e-3))  # compressive
    assert axial[1].force == (1e-3, 0.0, 0.0)  # the paper's constant lateral force


def test_table_iv_values(config):
    cases = table_iv(config).cases(config)
    assert len(cases) == 2 * (3 + 3 + 4 + 4) + 3 * 3
    tip_axial = [case[0].force[2] for case in cases[-3:]]
    np.testing.assert_allclose(tip_axial, [-4.5e-3, -7.5e-3, -10.5e-3])
    np.testing.assert_allclose(
        [c[0].moment[0] for c in cases[6:10]], [0.5e-4, 1.5e-4, 2.5e-4, 3.5e-4]
    )


def test_product_grid(config):
    grid = LoadGrid(
        (
            LoadRange("coil1", "force", "x", 1e-3, 2e-3, 1e-3),
            LoadRange("tip", "moment", "y", 0.0, 2e-4, 1e-4),
        ),
        mode="product",
    )
    cases = grid.cases(config)
    assert len(cases) == 6
    assert all(len(case) == 2 for case in cases)


def test_body_frame_and_scaling(config):
    load = PointLoad.at(config, "coil2", force=(1.0, 2.0, 3.0), frame="body")
    assert load.scaled(0.5).force == (0.5, 1.0, 1.5)
    assert load.scaled(0.5).frame == "body"


def test_gravity_loads(config):
    assert gravity_loads(config) == ()
    weights = gravity_loads(config, force_enabled=True)
    assert [w.name for w in weights] == ["coil1", "coil2"]
    # default gravity: -x, perpendicular to the horizontal bore and the catheter base (+z)
    np.testing.assert_allclose(weights[0].force, [-9.81e-3, 0.0, 0.0])


@pytest.mark.parametrize(
    ("kwargs", "message"),
    [
        ({"s": 0.0}, r"load s = 0\.0: expected an arc length > 0"),
        (
            {"s": 0.01, "force": (1.0, 2.0)},
            r"load force = \[1\.0, 2\.0\]: expected 3 components \[N\]",
        ),
        (
            {"s": 0.01, "moment": (1.0, float("nan"), 0.0)},
            r"load moment\[1\] = nan: expected a finite",
        ),
        ({"s": 0.01, "frame": "tool"}, r"load frame = 'tool': expected one of world, body"),
    ],
)
def test_bad_loads(kwargs, message):
    with pytest.raises(ConfigError, match=message):
        PointLoad(**kwargs)


def test_bad_ranges():
    with pytest.raises(ConfigError, match=r"increment = 0\.0: expected a positive number"):
        LoadRange("tip", "force", "x", 0.0, 1.0, 0.0)
    with pytest.raises(ConfigError, match="axis = 'w'"):
        LoadRange("tip", "force", "w", 0.0, 1.0, 0.1)
    with pytest.raises(ConfigError, match="mode = 'all'"):
        LoadGrid((), mode="all")
