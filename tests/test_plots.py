"""`deflect --plot` and `reach --plot`: PNG files of the stated size whose plotted centreline
is the solution's."""

from __future__ import annotations

import itertools

import numpy as np
import pytest

from catheter_prbm import PointLoad, RodModel
from catheter_prbm.plots import FIGURE_PIXELS, centreline, plot_deflection
from catheter_prbm.prbm import PrbmModel
from catheter_prbm.prbm.joints import RotationVector
from test_cli import run

PNG_MAGIC = b"\x89PNG\r\n\x1a\n"


def _image_shape(path):
    import matplotlib.image

    return matplotlib.image.imread(str(path)).shape[:2]


def test_deflect_plot_writes_a_png_of_the_stated_size(tmp_path):
    out = tmp_path / "tube.png"
    args = ["deflect", "--model", "prbm", "--spatial", "--force", "tip", "3e-3", "2e-3", "0"]
    run(*args, "--plot", str(out), "--compare")
    assert out.read_bytes()[:8] == PNG_MAGIC
    assert _image_shape(out) == (FIGURE_PIXELS[1], FIGURE_PIXELS[0])
    rod = tmp_path / "rod.png"
    run("deflect", "--current", "coil1", "0.2", "0.1", "0", "--plot", str(rod))
    assert _image_shape(rod) == (FIGURE_PIXELS[1], FIGURE_PIXELS[0])


def test_reach_plot_writes_a_png(tmp_path):
    out = tmp_path / "reach.png"
    run("reach", "0.01", "0.005", "0.058", "--plot", str(out))
    assert out.read_bytes()[:8] == PNG_MAGIC and out.stat().st_size > 10_000


@pytest.mark.parametrize(
    ("args", "message"),
    [
        (["deflect", "--compare"], "--compare needs --model prbm and --plot"),
        (["deflect", "--model", "prbm", "--compare"], "--compare needs --model prbm and --plot"),
    ],
)
def test_plot_options_are_checked_first(args, message):
    result = run(*args, check=False)
    assert result.returncode == 2 and message in result.stderr


def test_plot_into_a_directory_is_refused_before_solving(tmp_path):
    result = run("deflect", "--plot", str(tmp_path), check=False)
    assert result.returncode == 2 and "is a directory" in result.stderr


def test_plotted_centrelines_are_the_solutions(config, tmp_path):
    """The figure's lines read back (mm) are the rod's centreline and the PRBM's links, whose
    polyline passes through the PRBM's own reference points (computed by the statics, not by
    the Pinocchio view that gives the joints)."""
    loads = [PointLoad.at(config, "tip", force=(3e-3, -2e-3, 1e-3))]
    prbm = PrbmModel(config, joint=RotationVector()).solve(loads)
    rod = RodModel(config).solve(loads)
    figure = plot_deflection(tmp_path / "x.png", config, [("PRBM", prbm), ("rod", rod)])
    lines = figure.axes[0].lines
    drawn = [np.array(line.get_data_3d()).T / 1e3 for line in lines[:2]]
    np.testing.assert_allclose(drawn[1], rod.positions(np.linspace(0, config.length, 121)))
    polyline = drawn[0]
    np.testing.assert_allclose(polyline, centreline(prbm, config), atol=1e-15)
    for name in ("coil1", "coil2", "tip"):
        point = prbm.position(name)
        distances = [
            np.linalg.norm(np.cross(b - a, point - a)) / np.linalg.norm(b - a)
            + max(0.0, np.dot(point - b, b - a))
            + max(0.0, np.dot(a - point, b - a))
            for a, b in itertools.pairwise(polyline)
        ]
        assert min(distances) < 1e-12, name


def test_reach_plot_draws_the_target_and_the_miss(tmp_path, config):
    from catheter_prbm import Catheter
    from catheter_prbm.plots import plot_deflection

    state = Catheter().solve({"coil1": (0.1, 0.0, 0.0)})
    target = state.tip_position + np.array([0.0, 0.002, 0.0])
    figure = plot_deflection(tmp_path / "r.png", config, [("PRBM", state.solution)], target=target)
    labels = [text.get_text() for text in figure.axes[0].get_legend().get_texts()]
    assert any(label.startswith("target (miss 2 mm)") for label in labels), labels
    assert (tmp_path / "r.png").stat().st_size > 10_000


def test_validation_errors_are_grouped_by_load():
    """errors.png: one tick per point and component, its cases ordered by the load's value."""
    from catheter_prbm.identify.report import _case_positions

    labels = [
        "coil1 f_x = +4.50 mN",
        "coil1 f_x = -4.50 mN",
        "tip f_z = +1.0 mN",
        "coil1 f_x = +9 mN",
    ]
    x, groups = _case_positions(labels)
    assert groups == ["coil1 f_x", "tip f_z"]
    assert x[1] < x[0] < x[3] and abs(x[1] + 0.35) < 1e-12 and abs(x[3] - 0.35) < 1e-12
    assert x[2] == 1.0
