"""End to end through the installed command."""

import json
import shutil
import subprocess
import sys

import numpy as np
import pytest


def run(*args, check=True):
    command = shutil.which("catheter-prbm")
    argv = [command] if command else [sys.executable, "-m", "catheter_prbm.cli"]
    result = subprocess.run([*argv, *args], capture_output=True, text=True, timeout=300)
    if check:
        assert result.returncode == 0, result.stderr
    return result


def test_console_script_is_installed():
    assert shutil.which("catheter-prbm") is not None


def test_version_prints_the_package_version():
    from catheter_prbm import __version__

    out = run("--version")
    assert out.stdout.strip() == f"catheter-prbm {__version__}"


def test_json_outputs_name_their_format(tmp_path):
    deflect = json.loads(run("deflect", "--force", "tip", "1e-3", "0", "0", "--json").stdout)
    assert (deflect["format"], deflect["format_version"]) == ("catheter-prbm/deflect", 1)
    from catheter_prbm import default_config
    from catheter_prbm.prbm.chain import PrbmChain, params_from_dict, params_to_dict

    params = params_to_dict(PrbmChain.from_config(default_config()))
    assert (params["format"], params["format_version"]) == ("catheter-prbm/params", 1)
    params_from_dict(json.loads(json.dumps(params)))  # reads back


def test_deflect_json(config):
    out = run(
        "deflect",
        "--model",
        "rod",
        "--force",
        "tip",
        "5e-3",
        "0",
        "0",
        "--moment",
        "coil1",
        "0",
        "1e-4",
        "0",
        "--at",
        "tip",
        "--at",
        "0.03",
        "--json",
    )
    data = json.loads(out.stdout)
    assert data["model"] == "rod"
    assert [p["s"] for p in data["points"]] == [0.06, 0.03]
    tip = data["points"][0]
    assert tip["name"] == "tip"
    assert data["points"][1]["name"] is None
    rotation = np.array(tip["rotation"])
    np.testing.assert_allclose(rotation @ rotation.T, np.eye(3), atol=1e-12)
    np.testing.assert_allclose(rotation[:, 2], tip["tangent"])
    # same answer as the library
    from catheter_prbm import PointLoad, RodModel

    sol = RodModel(config).solve(
        [
            PointLoad.at(config, "tip", force=(5e-3, 0, 0)),
            PointLoad.at(config, "coil1", moment=(0, 1e-4, 0)),
        ]
    )
    np.testing.assert_allclose(tip["position"], sol.position("tip"), atol=1e-15)


def test_deflect_table_defaults_to_named_points():
    out = run("deflect", "--force", "coil2", "0", "4e-3", "0")
    lines = out.stdout.strip().splitlines()
    assert lines[0] == "model: rod"
    assert "[mm]" in lines[1] and "[deg]" in lines[1]
    assert [line.split()[0] for line in lines[2:]] == ["coil1", "coil2", "tip"]


@pytest.mark.parametrize(
    ("args", "message"),
    [
        (["--force", "nose", "1", "0", "0"], "--force AT 'nose'"),
        (["--force", "tip", "x", "0", "0"], "--force: FX 'x' is not a number"),
        (["--moment", "tip", "0", "inf", "0"], "--moment: MY 'inf' is not finite"),
        (["--force", "tip", "1", "0"], "argument --force: expected 4 arguments"),
        (["--force", "0", "1", "0", "0"], "expected an arc length > 0"),
        (["--at", "0.08"], "--at '0.08'"),
        (["--model", "beam"], "invalid choice: 'beam'"),
        (["--config", "/nonexistent/catheter.toml"], "cannot be read"),
    ],
)
def test_bad_options_exit_nonzero_with_one_line(args, message):
    result = run("deflect", *args, check=False)
    assert result.returncode != 0
    lines = result.stderr.strip().splitlines()
    assert len(lines) == 1, result.stderr
    assert message in lines[0]
    assert "Traceback" not in result.stderr


def test_bad_config_file(tmp_path):
    path = tmp_path / "bad.toml"
    path.write_text(
        "[tube]\nyoungs_modulus = -350e6\npoissons_ratio = 0.3\ninner_radius = 4.5e-4\n"
        "outer_radius = 5e-4\nlength = 0.06\n"
    )
    result = run("deflect", "--config", str(path), check=False)
    assert result.returncode == 2
    assert result.stderr.strip() == (
        "catheter-prbm: error: tube.youngs_modulus = -350000000.0: expected a positive number [Pa]"
    )


def test_negative_numbers_in_scientific_notation_are_values():
    out = run("deflect", "--force", "tip", "-2e-3", "0", "-1e-3", "--json")
    assert json.loads(out.stdout)["points"][-1]["position"][0] < 0.0


def test_solver_failure_exit_code():
    # compression above the Euler load with no lateral seed: no stable solution exists nearby
    result = run("deflect", "--force", "tip", "0", "0", "-8e-3", check=False)
    assert result.returncode == 3
    assert result.stderr.startswith("catheter-prbm: solver failed:")
    assert len(result.stderr.strip().splitlines()) == 1


# --------------------------------------------------------------------------------------------
# PRBM
# --------------------------------------------------------------------------------------------

LOADS = ["--force", "tip", "4e-3", "0", "-1e-3", "--moment", "coil1", "0", "-5e-5", "0"]


def test_deflect_prbm_has_the_rod_json_layout(config):
    rod = json.loads(run("deflect", "--model", "rod", *LOADS, "--at", "0.03", "--json").stdout)
    prbm = json.loads(run("deflect", "--model", "prbm", *LOADS, "--at", "0.03", "--json").stdout)
    assert prbm["model"] == "prbm"
    # the same layout; the rod adds its steps and error estimate ("rod"), the PRBM its joint
    # values under the exported files' names ("joints")
    assert prbm.keys() - {"joints"} == rod.keys() - {"rod"}
    assert prbm["joints"]["qpos"] and len(prbm["joints"]["urdf"]) == 4  # planar: joint_j_y
    assert rod["rod"] == {"steps": config.rod.steps, "error_estimate": None}
    for a, b in zip(prbm["points"], rod["points"], strict=True):
        assert a.keys() == b.keys() and a["s"] == b["s"] and a["name"] == b["name"]
        # Table III PRBM vs rod: the paper's accuracy, a few tenths of a millimetre.
        assert np.linalg.norm(np.subtract(a["position"], b["position"])) < 1e-3
    from catheter_prbm import PointLoad
    from catheter_prbm.prbm import PrbmModel

    solution = PrbmModel(config, extra_points=[0.03]).solve(
        [
            PointLoad.at(config, "tip", force=(4e-3, 0, -1e-3)),
            PointLoad.at(config, "coil1", moment=(0, -5e-5, 0)),
        ]
    )
    np.testing.assert_allclose(prbm["points"][-1]["position"], solution.position(0.03), atol=1e-15)


def test_deflect_prbm_with_params_and_spatial(tmp_path, config):
    from catheter_prbm.prbm import PrbmChain, PrbmParameters, params_to_dict

    params = tmp_path / "params.json"
    chain = PrbmChain.from_config(config, PrbmParameters.hencky(6))
    params.write_text(json.dumps(params_to_dict(chain)))
    out = run(
        "deflect",
        "--model",
        "prbm",
        "--params",
        str(params),
        "--spatial",
        "--force",
        "tip",
        "0",
        "3e-3",
        "0",
        "--json",
    )
    tip = json.loads(out.stdout)["points"][-1]
    assert tip["position"][1] > 0.01 and abs(tip["position"][0]) < 1e-15
    planar = run("deflect", "--model", "prbm", "--force", "tip", "0", "3e-3", "0", check=False)
    assert planar.returncode == 2 and "out-of-plane" in planar.stderr


@pytest.mark.parametrize(
    ("content", "message"),
    [
        ('{"n_joints": 1, "link_lengths": [0.5, 0.6], "stiffness": [1]}', "sum to 1.1"),
        ('{"n_joints": 1, "link_lengths": [0.5, 0.5], "stiffness": [-1]}', "expected > 0"),
        ('{"n_joints": 2, "link_lengths": [0.5, 0.5], "stiffness": [1]}', "n_joints = 2 but"),
        ('{"n_joints": 1, "link_lengths": [0.5, 0.5]}', "missing 'stiffness'"),
        ("{nope", "not valid JSON"),
        (
            '{"n_joints": 2, "link_lengths": [0.1, 0.2, 0.7], "stiffness": [1, 1],'
            ' "topology": {"coil1": 1}}',
            "joint 2 at s = 0.018 m is before coil1",
        ),
        (
            '{"format_version": 2, "n_joints": 1, "link_lengths": [0.5, 0.5], "stiffness": [1]}',
            "reads versions up to 1; upgrade",
        ),
        (
            '{"format_version": "1", "n_joints": 1, "link_lengths": [0.5, 0.5], "stiffness": [1]}',
            "format_version = '1': expected an integer >= 1",
        ),
    ],
)
def test_bad_params_file_exits_2_with_one_line(tmp_path, content, message):
    params = tmp_path / "params.json"
    params.write_text(content)
    for command in (["deflect", "--model", "prbm"], ["export-urdf", "-o", str(tmp_path / "x")]):
        result = run(*command, "--params", str(params), check=False)
        assert result.returncode == 2
        assert message in result.stderr and len(result.stderr.strip().splitlines()) == 1
    assert not (tmp_path / "x").exists()


def test_export_urdf(tmp_path, config):
    from catheter_prbm.prbm import chain_from_urdf

    for flags, dofs in (([], 8), (["--planar"], 4), (["--spatial", "--torsion"], 12)):
        path = tmp_path / "out.urdf"
        out = run("export-urdf", *flags, "-o", str(path))
        assert f"{dofs} revolutes" in out.stdout
        assert chain_from_urdf(path.read_text()).n_dofs == dofs
    result = run("export-urdf", "--planar", "--torsion", "-o", str(tmp_path / "y"), check=False)
    assert result.returncode == 2 and "--torsion needs --spatial" in result.stderr
    result = run("export-urdf", "-o", str(tmp_path / "missing" / "z.urdf"), check=False)
    assert result.returncode == 2 and "cannot be written" in result.stderr
    result = run("deflect", "--model", "rod", "--spatial", check=False)
    assert result.returncode == 2 and "--model prbm only" in result.stderr


# --------------------------------------------------------------------------------------------
# identify / validate
# --------------------------------------------------------------------------------------------

SMALL_BUDGET = """
[identify.pso]
particles = 8
iterations = 5

[identify.ipopt]
candidates = 1
max_iterations = 10
"""


def small_config(tmp_path):
    from importlib import resources

    text = resources.files("catheter_prbm").joinpath("data/default.toml").read_text()
    path = tmp_path / "small.toml"
    path.write_text(text + SMALL_BUDGET)
    return path


def test_identify_writes_every_output_and_validate_reads_it(tmp_path):
    from catheter_prbm.prbm import chain_from_urdf, load_params

    out = tmp_path / "result"
    result = run(
        "identify",
        "--config",
        str(small_config(tmp_path)),
        "--out",
        str(out),
        "--seed",
        "2",
        "--joints",
        "4",
        "--layout",
        "search",
    )
    assert "[1/3] coil1" in result.stderr and "[3/3] tip" in result.stderr
    # three 4-joint layouts: each is run in full, no screening
    for layout in ("2, 1, 1", "1, 2, 1", "1, 1, 2"):
        assert f"layout {layout}: full run" in result.stderr
    assert "IPOPT runs converged:" in result.stdout
    assert "joints per interval between reference points" in result.stdout
    assert "validation (3D" in result.stdout
    names = sorted(path.name for path in out.iterdir())
    assert names == [
        "azimuth.png",
        "errors.png",
        "params.json",
        "prbm.urdf",
        "report.md",
        "shapes.png",
    ]
    parameters, topology = load_params(out / "params.json")
    document = json.loads((out / "params.json").read_text())
    assert document["seed"] == 2 and document["settings"]["pso"]["particles"] == 8
    assert set(document["objective_2a"]) == {"coil1", "coil2", "tip"}
    layout = document["layout"]
    assert layout["mode"] == "search" and layout["screened"] == []  # all three in full
    assert {tuple(row["layout"]) for row in layout["full"]} == {(2, 1, 1), (1, 2, 1), (1, 1, 2)}
    counts = layout["joints_per_interval"]
    assert topology == {"coil1": counts[0], "coil2": sum(counts[:2]), "tip": 4}
    chain = chain_from_urdf((out / "prbm.urdf").read_text())
    assert chain.spatial and chain.parameters.stiffness == pytest.approx(parameters.stiffness)
    report = (out / "report.md").read_text()
    assert "## Validation" in report and "## Every bending plane" in report
    assert "Objective: (2a) in the l1 norm; subproblems coil1 alpha [1.0] beta [1.0]" in report
    settings = document["settings"]
    assert settings["norm"] == settings["angle_weight"] == "auto"  # as configured
    assert settings["objective_norm"] == "l1"  # as run
    check = run("validate", "--params", str(out / "params.json"), "--json")
    checked = json.loads(check.stdout)
    metrics = checked["points"]
    assert set(metrics) == {"coil1", "coil2", "tip"}
    for name, row in metrics.items():
        assert row["position_rms"] == pytest.approx(document["validation"][name]["position_rms"])
        # rotation-vector joints: the same RMS error in every bending plane
        planes = checked["planes"]["position_rms"][name]
        assert max(planes) == pytest.approx(min(planes), rel=1e-6)
    assert checked["planes"]["azimuths_deg"] == [0, 15, 30, 45, 60, 75, 90]
    assert checked["currents"]["cases"] == 24 and not checked["currents"]["failed_cases"]
    table = run("validate", "--params", str(out / "params.json"))
    assert "RMS pos [mm]" in table.stdout and "turned about the base axis" in table.stdout


@pytest.mark.parametrize(
    ("args", "message"),
    [
        (["--joints", "0"], "--joints '0': expected an integer >= 1 and <= 20"),
        (["--joints", "100"], "--joints '100': expected an integer >= 1 and <= 20"),
        (["--seed", str(2**32)], "expected an integer >= 0 and <= 4294967295"),
        (["--seed", "-1"], "--seed '-1': expected an integer >= 0 and <= 4294967295"),
        (["--seed", "x"], "--seed 'x': expected an integer"),
        (["--config", "missing.toml"], "cannot be read"),
        (["--layout", "free"], "argument --layout: invalid choice: 'free'"),
    ],
)
def test_identify_bad_input_exits_2_and_writes_nothing(tmp_path, args, message):
    out = tmp_path / "never"
    result = run("identify", "--out", str(out), *args, check=False)
    assert result.returncode == 2
    assert message in result.stderr and len(result.stderr.strip().splitlines()) == 1
    assert not out.exists()


def test_identify_failure_leaves_no_partial_output(tmp_path, monkeypatch):
    from catheter_prbm import cli
    from catheter_prbm.identify import report

    def broken(*args, **kwargs):
        raise RuntimeError("figure backend exploded")

    monkeypatch.setattr(report, "draw_figures", broken)
    out = tmp_path / "result"
    with pytest.raises(RuntimeError, match="exploded"):
        cli.main(["identify", "--config", str(small_config(tmp_path)), "--out", str(out)])
    assert not out.exists()
    assert [p.name for p in tmp_path.iterdir()] == ["small.toml"]  # staging removed too


def test_validate_bad_params_exits_2(tmp_path):
    result = run("validate", "--params", str(tmp_path / "none.json"), check=False)
    assert result.returncode == 2 and "cannot be read" in result.stderr


# --------------------------------------------------------------------------------------------
# currents and reach
# --------------------------------------------------------------------------------------------


@pytest.mark.parametrize("model", ["prbm", "rod"])
def test_deflect_with_currents_reports_field_and_loads(model):
    out = run(
        "deflect",
        "--model",
        model,
        "--current",
        "coil1",
        "0.2",
        "0",
        "0",
        "--current",
        "coil2",
        "0",
        "-0.1",
        "0.05",
        "--force",
        "tip",
        "1e-3",
        "0",
        "0",
        "--json",
    )
    data = json.loads(out.stdout)
    assert data["field"] == [0.0, 0.0, 3.0]
    names = [entry["name"] for entry in data["loads"]]
    assert sorted(names) == ["coil1", "coil2", "tip"]
    for entry in data["loads"]:
        if entry["name"].startswith("coil"):
            assert entry["force"] == [0.0, 0.0, 0.0]
            assert abs(entry["moment"][2]) < 1e-15  # (R m) x B is perpendicular to B = B e_z
        else:
            assert entry["force"] == [1e-3, 0.0, 0.0]
    from catheter_prbm import Catheter

    # one default everywhere: deflect --model prbm and Catheter() use the identified PRBM
    catheter = Catheter() if model == "prbm" else Catheter(model="rod")
    from catheter_prbm import PointLoad

    state = catheter.solve(
        {"coil1": [0.2, 0, 0], "coil2": [0, -0.1, 0.05]},
        loads=[PointLoad.at(catheter.config, "tip", force=(1e-3, 0, 0))],
    )
    np.testing.assert_allclose(data["points"][-1]["position"], state.tip_position, atol=1e-12)


def test_deflect_without_currents_also_lists_loads():
    data = json.loads(
        run(
            "deflect", "--model", "rod", "--force", "tip", "1e-3", "0", "0", "--gravity", "--json"
        ).stdout
    )
    assert len(data["loads"]) == 3  # the tip force and two coil weights
    assert data["loads"][0]["force"] == [1e-3, 0.0, 0.0]
    # the tube's weight along the body, rho A g along the default gravity (-x)
    from catheter_prbm import default_config

    tube = default_config().tube
    expected = [-tube.density * tube.area * 9.81, 0.0, 0.0]
    np.testing.assert_allclose(data["distributed_force"], expected, rtol=1e-15)
    plain = json.loads(run("deflect", "--model", "rod", "--json").stdout)
    assert plain["distributed_force"] == [0.0, 0.0, 0.0]


def test_reach_json(tmp_path):
    from catheter_prbm import Catheter

    target = Catheter().solve({"coil1": [0.1, 0.05, 0.0], "coil2": [-0.05, 0.1, 0.0]})
    x, y, z = (repr(float(v)) for v in target.tip_position)
    data = json.loads(run("reach", x, y, z, "--json").stdout)
    assert set(data) == {
        "format",
        "format_version",
        "currents",
        "tip_position",
        "error",
        "reached",
        "solver",
    }
    assert (data["format"], data["format_version"]) == ("catheter-prbm/reach", 1)
    solver = data["solver"]
    assert solver["method"] == "gauss-newton" and solver["iterations"] >= 1
    assert data["reached"] and data["error"] <= 1e-8
    assert set(data["currents"]) == {"coil1", "coil2"}
    far = run("reach", "0.05", "0.05", "0", check=False)
    assert far.returncode == 0 and "NOT reached" in far.stdout and "not reached" in far.stderr


@pytest.mark.parametrize(
    ("args", "message"),
    [
        (["deflect", "--current", "coil3", "0", "0", "0"], "unknown coil set 'coil3'"),
        (["deflect", "--current", "coil1", "1", "0", "0"], "beyond the limit 0.3 A"),
        (["deflect", "--current", "coil1", "x", "0", "0"], "IX 'x' is not a number"),
        (["deflect", "--current", "coil1", "nan", "0", "0"], "is not finite"),
        (["reach", "0", "0", "abc"], "Z 'abc' is not a number"),
        (["reach", "0", "0", "0.05", "--direction", "0", "0", "0"], "target_direction"),
    ],
)
def test_bad_currents_and_targets_exit_2(args, message):
    result = run(*args, check=False)
    assert result.returncode == 2
    assert message in result.stderr and len(result.stderr.strip().splitlines()) == 1


def test_an_axial_compressive_load_that_fails_suggests_a_lateral_force():
    for model in ("rod", "prbm"):
        result = run("deflect", "--model", model, "--force", "tip", "0", "0", "-0.01", check=False)
        assert result.returncode == 3, result.stderr
        lines = result.stderr.strip().splitlines()
        assert len(lines) == 1 and "add a small lateral force" in lines[0], lines
    # with the suggested lateral force it solves
    run("deflect", "--model", "prbm", "--force", "tip", "1e-5", "0", "-0.01")
