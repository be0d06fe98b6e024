"""Identification from measured experiments (issue 13, ``identify --data``): the objective as
written, its smooth form, the stages the data allow, and identifications from data made by the
rod (noise-free, noisy with outliers, moments off by 10 %, E off with the model)."""

from __future__ import annotations

import dataclasses
import json
import math
import shutil
import subprocess
import sys
from pathlib import Path

import casadi as ca
import numpy as np
import pytest

from catheter_prbm import ConfigError
from catheter_prbm.identify import identify
from catheter_prbm.identify.data import (
    DataReference,
    DataSet,
    data_objective,
    data_stages,
    model_cases,
    rho,
    smooth_data_objective,
)
from catheter_prbm.identify.objective import rod_reference
from catheter_prbm.identify.plan import stages_for, topology_for
from catheter_prbm.identify.validate import current_cases, validate, validation_cases
from catheter_prbm.loads import PointLoad, table_ii
from catheter_prbm.measurements import simulate_experiments, write_measurements
from catheter_prbm.prbm import PrbmChain

ROOT = Path(__file__).resolve().parents[1]
NOISE = (1e-4, 1e-2)  # the example data's: 0.1 mm per position component, 0.01 rad
OUTLIERS = (0.05, 1e-2, 0.5)  # 5 % bad frames: 10 mm off, or turned by 0.5 rad


def with_data_spec(config, **changes):
    """``config`` with ``identify.data`` (and other ``identify`` fields) changed."""
    data = dataclasses.replace(config.identify.data, **changes.pop("data", {}))
    return dataclasses.replace(
        config, identify=dataclasses.replace(config.identify, data=data, **changes)
    )


# ------------------------------------------------------------------------------------------
# the objective
# ------------------------------------------------------------------------------------------


def test_objective_as_written():
    r_x = np.array([[[0.5, 3.0]]])  # (sets, cases, points) in sigmas
    r_u = np.array([[[1.0, 0.0]]])
    # l2: sqrt(sum r^2)
    assert data_objective(r_x, r_u, "l2", 1.345)[0] == pytest.approx(math.sqrt(0.25 + 9 + 1))
    # Huber, delta 1.345: 3.0 is beyond it, 2 rho = 2 delta (r - delta / 2)
    delta = 1.345
    total = 0.25 + 2 * delta * (3.0 - delta / 2) + 1.0
    assert data_objective(r_x, r_u, "huber", delta)[0] == pytest.approx(math.sqrt(total))
    # Huber's rho is continuous with its slope at delta
    r = np.array([delta - 1e-9, delta + 1e-9])
    assert np.diff(rho(r, "huber", delta))[0] == pytest.approx(delta * 2e-9, rel=1e-6)
    with pytest.raises(ValueError, match="loss"):
        rho(r, "l1", delta)


@pytest.mark.parametrize("loss", ["l2", "huber"])
def test_smooth_objective_matches_the_exact_one(loss):
    rng = np.random.default_rng(3)
    cases, points = 4, 3
    measured_x = rng.normal(scale=0.02, size=(cases, points, 3))
    measured_u = rng.normal(size=(cases, points, 3))
    measured_u /= np.linalg.norm(measured_u, axis=-1, keepdims=True)
    weight_x = np.full((cases, points), 1e4)
    weight_u = np.full((cases, points), 100.0)
    weight_x[1, 2] = weight_u[2, 0] = 0.0  # not measured
    reference = DataReference(measured_x, measured_u, weight_x, weight_u)
    x = measured_x + rng.normal(scale=3e-4, size=measured_x.shape)
    u = measured_u + rng.normal(scale=0.02, size=measured_u.shape)
    u /= np.linalg.norm(u, axis=-1, keepdims=True)
    x[0, 0] += 0.01  # an outlier: Huber's linear part
    delta, eps = 1.345, 1e-9
    px, pu = ca.MX.sym("x", 3, cases * points), ca.MX.sym("u", 3, cases * points)
    smooth = ca.Function(
        "J", [px, pu], [smooth_data_objective(px, pu, reference, loss, delta, eps)]
    )
    value = math.sqrt(float(smooth(x.reshape(-1, 3).T, u.reshape(-1, 3).T)))  # J^2 -> J
    distance = np.linalg.norm(x - measured_x, axis=-1) * weight_x
    angle = np.arccos(np.clip(np.sum(u * measured_u, axis=-1), -1, 1)) * weight_u
    exact = float(data_objective(distance[None], angle[None], loss, delta)[0])
    # eps changes each residual by at most eps, and J by at most sqrt(2 (n + 1) delta eps)
    # under Huber's loss (n residuals of slope <= delta), by eps under l2; J ~ 100 here.
    bound = eps if loss == "l2" else math.sqrt(2 * (2 * cases * points + 1) * delta * eps)
    assert abs(value - exact) <= bound + 1e-12 * exact


# ------------------------------------------------------------------------------------------
# stages
# ------------------------------------------------------------------------------------------


def test_stages_follow_the_data(config):
    """A stage no experiment serves merges into the next; the final one needs data."""
    n = 4
    topology = topology_for(config, n)
    stages = stages_for(config, n, topology)
    tip_only = [case for case in table_ii(config, 1e-3).cases(config) if case[0].name == "tip"]
    experiments = simulate_experiments(config, tip_only[:3])
    data = DataSet.from_experiments(experiments, config, "tip.csv")
    ((stage, rows),) = data_stages(config, stages, data)
    assert stage.point == "tip" and stage.joints == n and stage.new_joints == n
    assert rows == [0, 1, 2]
    coil1 = [case for case in table_ii(config, 1e-3).cases(config) if case[0].name == "coil1"]
    # coil1 loads measured at coil1 only: no experiment measures up to the tip
    only_coil1 = [
        dataclasses.replace(e, measurements=e.measurements[:2])
        for e in simulate_experiments(config, coil1[:2])
    ]
    data = DataSet.from_experiments(only_coil1, config, "coil1.csv")
    with pytest.raises(
        ConfigError, match=r"coil1.csv: no experiment measures the catheter between 22.5 mm and tip"
    ):
        data_stages(config, stages, data)


def test_a_measurement_between_named_points_is_refused(config):
    case = (PointLoad.at(config, "tip", force=(1e-3, 0.0, 0.0)),)
    (experiment,) = simulate_experiments(config, [case])
    between = dataclasses.replace(experiment.measurements[0], s=0.03, row=7)
    experiment = dataclasses.replace(experiment, measurements=(between,))
    with pytest.raises(ConfigError, match=r"x.csv: row 7: a position at s = 0.03 m"):
        DataSet.from_experiments([experiment], config, "x.csv")


def test_a_load_between_named_points_is_refused(config):
    load = PointLoad(0.03, (1e-3, 0.0, 0.0), (0.0, 0.0, 0.0))
    (experiment,) = simulate_experiments(config, [(load,)])
    experiment = dataclasses.replace(experiment, rows=(5, 6))
    with pytest.raises(ConfigError, match=r"x.csv: experiment '1' \(row 5\): a load at s = 0.03"):
        DataSet.from_experiments([experiment], config, "x.csv")


def test_a_stage_error_names_the_file(config):
    """Nothing measured beyond coil1: the error from inside the identification names the
    file."""
    case = (PointLoad.at(config, "coil1", force=(3e-3, 0.0, 0.0)),)
    (experiment,) = simulate_experiments(config, [case])
    experiment = dataclasses.replace(experiment, measurements=experiment.measurements[:2])
    data = DataSet.from_experiments([experiment], config, "coil1-only.csv")
    with pytest.raises(ConfigError, match=r"^coil1-only.csv: no experiment measures"):
        identify(config, data=data)


def test_experiment_names_with_commas_and_bars_stay_in_their_cells(config, rod):
    from catheter_prbm.identify.data import DataResiduals, Residual
    from catheter_prbm.identify.report import residuals_csv

    item = Residual('run 1, a|b "x"', 3, "position", "tip", (0, 0, 1), (0, 0, 1), 0.0, 1e-4)
    text = residuals_csv(DataResiduals([item], 5.0, []))
    import csv as csv_module
    import io

    header, row = list(csv_module.reader(io.StringIO(text)))
    assert len(row) == len(header) and row[0] == 'run 1, a|b "x"'


def test_scales_the_data_cannot_identify_are_refused(config):
    case = (PointLoad.at(config, "tip", force=(1e-3, 0.0, 0.0)),)
    experiments = simulate_experiments(config, [case])
    moment = with_data_spec(config, data={"moment_scale_bounds": (0.8, 1.2)})
    with pytest.raises(ConfigError, match="no current rows"):
        identify(moment, data=DataSet.from_experiments(experiments, moment, "x.csv"))
    modulus = with_data_spec(config, data={"modulus_scale_bounds": (0.8, 1.2)})
    with pytest.raises(ConfigError, match="needs --with-model"):
        identify(modulus, data=DataSet.from_experiments(experiments, modulus, "x.csv"))
    with pytest.raises(ConfigError, match="only with data"):
        identify(config, with_model=True)


# ------------------------------------------------------------------------------------------
# identification from data made by the rod
# ------------------------------------------------------------------------------------------


@pytest.fixture(scope="module")
def table_ii_cases(config):
    return table_ii(config, config.identify.lateral_seed_force).cases(config)


@pytest.fixture(scope="module")
def validation_of(config, rod):
    """Table IV RMS position errors [m] per point of identified parameters (one rod
    reference)."""
    cases, _ = validation_cases(config)
    points = PrbmChain.from_config(config).points
    reference = rod_reference(rod, cases, [point.s for point in points])

    def errors(result):
        metrics = validate(config, result.parameters, result.topology, rod, reference).metrics()
        return np.array([metrics[name]["position_rms"] for name in ("coil1", "coil2", "tip")])

    return errors


def test_noise_free_data_give_the_parameters_of_identify(config, rod, table_ii_cases):
    """With sigma = L for positions and pi for tangents, the l2 data objective is (2a) in the
    l2 norm with every alpha and beta 1: the same stages, cases and objective."""
    config = with_data_spec(
        config, norm="l2", positions="all", angle_weight=1.0, data={"loss": "l2"}
    )
    reference = identify(config, rod=rod)
    experiments = simulate_experiments(
        config, table_ii_cases, sigma=(config.length, math.pi), rod=rod
    )
    fitted = identify(config, rod=rod, data=DataSet.from_experiments(experiments, config, "x"))
    assert [s.point for s in fitted.stages] == [s.point for s in reference.stages]
    assert [s.cases for s in fitted.stages] == [s.cases for s in reference.stages]
    for ours, theirs in zip(fitted.stages, reference.stages, strict=True):
        assert ours.objective == pytest.approx(theirs.objective, rel=1e-5)
    # The objective is flat along a valley: IPOPT's tolerance leaves the stiffnesses
    # about 4e-4 apart (relative) between the two runs, whose PSO paths part in the last
    # bits of the sums; 3e-3 is the tolerance.
    np.testing.assert_allclose(
        fitted.parameters.stiffness, reference.parameters.stiffness, rtol=3e-3
    )
    np.testing.assert_allclose(
        fitted.parameters.link_lengths, reference.parameters.link_lengths, atol=3e-4
    )
    assert fitted.settings["data"]["loss"] == "l2" and fitted.scales == {}


def test_data_in_another_bending_plane_give_the_same_fit(config, rod, table_ii_cases):
    """The same experiments with every load turned 45 deg about the tube axis: the fit runs on
    the spatial chain (rotation-vector joints) and must find the planar fit's parameters, as
    an axisymmetric model does (measured: k within 8e-5, stage objectives within 3e-8 relative;
    the PSO paths part in the last bits, so the tolerance is that of the flat valley, 3e-3)."""
    from catheter_prbm.identify.plan import turned

    fit_config = config  # the default 3 IPOPT candidates: with 1, the planar run's last stage
    # ended in another local minimum (J 20.76 against 20.54)
    flat = simulate_experiments(fit_config, table_ii_cases, sigma=NOISE, rod=rod)
    tilted_cases = [tuple(turned(case, 45.0)) for case in table_ii_cases]
    tilted = simulate_experiments(fit_config, tilted_cases, sigma=NOISE, rod=rod)
    planar = DataSet.from_experiments(flat, fit_config, "flat")
    spatial = DataSet.from_experiments(tilted, fit_config, "tilted")
    assert not planar.spatial and spatial.spatial
    a = identify(fit_config, rod=rod, data=planar)
    b = identify(fit_config, rod=rod, data=spatial)
    for ours, theirs in zip(b.stages, a.stages, strict=True):
        assert ours.objective == pytest.approx(theirs.objective, rel=1e-5)
        assert len(ours.variables["stiffness"]) == len(ours.variables["link_lengths"])
    np.testing.assert_allclose(b.parameters.stiffness, a.parameters.stiffness, rtol=3e-3)
    np.testing.assert_allclose(b.parameters.link_lengths, a.parameters.link_lengths, atol=3e-4)


def test_huber_resists_outliers_and_l2_does_not(config, rod, table_ii_cases, validation_of):
    """Noisy data with 5 % bad frames: Huber's fit validates within 1.3x of the noise-free
    fit at every point; the l2 fit is worse (mean over the points)."""
    clean = simulate_experiments(config, table_ii_cases, sigma=NOISE, rod=rod)
    noisy = simulate_experiments(
        config, table_ii_cases, noise=NOISE, sigma=NOISE, outliers=OUTLIERS, seed=0, rod=rod
    )
    errors = {}
    for name, experiments, loss in [
        ("clean", clean, "huber"),
        ("huber", noisy, "huber"),
        ("l2", noisy, "l2"),
    ]:
        fit_config = with_data_spec(config, data={"loss": loss})
        data = DataSet.from_experiments(experiments, fit_config, name)
        errors[name] = validation_of(identify(fit_config, rod=rod, data=data))
    assert np.all(errors["huber"] <= 1.3 * errors["clean"]), errors
    assert errors["l2"].mean() > 1.05 * errors["huber"].mean(), errors


def test_coil_moments_off_by_ten_percent_are_identified(config, rod, table_ii_cases):
    """The rod's coil moments are 0.9 of the config's: the identified scales are 0.9 within
    2 % (the issue's tolerance; measured 0.2 %)."""
    names = [coil.name for coil in config.coils]
    currents = [
        {name: tuple(float(v) for v in row[3 * i : 3 * i + 3]) for i, name in enumerate(names)}
        for row in current_cases(config, 6, seed=1)
    ]
    experiments = simulate_experiments(
        config, table_ii_cases, currents, sigma=NOISE, moment_scale=0.9, rod=rod
    )
    fit_config = with_data_spec(
        config,
        data={"moment_scale_bounds": (0.5, 1.5)},
        ipopt=dataclasses.replace(config.identify.ipopt, candidates=1),
    )
    result = identify(
        fit_config, rod=rod, data=DataSet.from_experiments(experiments, fit_config, "m")
    )
    assert set(result.scales) == {"moment:coil1", "moment:coil2"}
    final = result.stages[-1]  # the stage's stiffnesses, without the scales after them
    assert final.variables["stiffness"] == pytest.approx(list(result.parameters.stiffness))
    for value in result.scales.values():
        assert value == pytest.approx(0.9, rel=0.02)


def test_with_the_model_the_scale_on_e_is_identified(config, rod, table_ii_cases):
    """Data from a tube 10 % stiffer than configured, fitted with the rod reference of the
    configured one: the scale on E comes out near 1.1."""
    from catheter_prbm import RodModel

    stiffer = dataclasses.replace(
        config,
        tube=dataclasses.replace(config.tube, youngs_modulus=1.1 * config.tube.youngs_modulus),
    )
    experiments = simulate_experiments(stiffer, table_ii_cases, sigma=NOISE, rod=RodModel(stiffer))
    fit_config = with_data_spec(config, data={"modulus_scale_bounds": (0.5, 2.0)})
    data = DataSet.from_experiments(experiments, fit_config, "stiffer")
    result = identify(fit_config, rod=rod, data=data, with_model=True)
    assert set(result.scales) == {"modulus"}
    assert result.scales["modulus"] == pytest.approx(1.1, rel=0.01)
    assert result.settings["data"]["with_model"] is True


def test_model_cases_carry_the_model_sigmas(config):
    case = (PointLoad.at(config, "tip", force=(1e-3, 0.0, 0.0)),)
    positions = np.zeros((1, 2, 3))
    tangents = np.tile([0.0, 0.0, 1.0], (1, 2, 1))
    (item,) = model_cases([case], positions, tangents, [0.0225, 0.06], config.identify.data)
    assert (
        not item.measured and item.positions[0.06][1] == config.identify.data.model_position_sigma
    )
    assert item.tangents[0.0225] == ((0.0, 0.0, 1.0), config.identify.data.model_angle_sigma)


# ------------------------------------------------------------------------------------------
# the command
# ------------------------------------------------------------------------------------------


def run(*args):
    command = shutil.which("catheter-prbm")
    argv = [command] if command else [sys.executable, "-m", "catheter_prbm.cli"]
    return subprocess.run([*argv, *args], capture_output=True, text=True, timeout=300)


def test_identify_data_writes_residuals_and_the_parity_plot(tmp_path):
    out = tmp_path / "result"
    example = ROOT / "docs" / "data" / "example_measurements.csv"
    result = run("identify", "--data", str(example), "--out", str(out))
    assert result.returncode == 0, result.stderr
    assert "fitted 30 measured experiments (huber loss)" in result.stdout
    for name in ("parity.png", "residuals.csv", "report.md", "params.json", "prbm.urdf"):
        assert (out / name).stat().st_size > 0
    document = json.loads((out / "params.json").read_text())
    assert set(document["objective_data"]) == {"coil1", "coil2", "tip"}
    assert document["settings"]["data"]["experiments"] == 30 and document["scales"] == {}
    report = (out / "report.md").read_text()
    assert "## Measured data" in report and "Outliers flagged:" in report
    rows = (out / "residuals.csv").read_text().splitlines()
    assert len(rows) == 1 + 180
    # the example's bad frames are 10 mm off: every one beyond 5 sigmas is flagged
    flagged = [row for row in rows[1:] if row.endswith(",true")]
    assert flagged and all(float(row.split(",")[-2]) > 5 for row in flagged)


@pytest.mark.parametrize(
    ("text", "message"),
    [
        ("experiment,type,at,x,y,z\n1,force,tip,0,0,0\n", "missing sigma"),
        ("experiment,type,at,x,y,z,sigma\n1,torque,tip,0,0,0,\n", "row 2: type = 'torque'"),
        ("experiment,type,at,x,y,z,sigma\n1,force,tip,1e-3,0,0,\n", "experiment '1' has no"),
        (
            "experiment,type,at,x,y,z,sigma\n1,force,tip,1e-3,0,0,\n"
            "1,position,tip,nan,0,0.06,1e-4\n",
            "row 3: x = 'nan'",
        ),
    ],
)
def test_malformed_files_exit_2_with_one_line(tmp_path, text, message):
    path = tmp_path / "bad.csv"
    path.write_text(text)
    result = run("identify", "--data", str(path), "--out", str(tmp_path / "out"))
    assert result.returncode == 2
    lines = result.stderr.strip().splitlines()
    assert len(lines) == 1 and message in lines[0] and "Traceback" not in result.stderr
    assert not (tmp_path / "out").exists()


def test_data_options_need_data(tmp_path):
    result = run("identify", "--loss", "l2", "--out", str(tmp_path / "out"))
    assert result.returncode == 2 and "--loss: only with --data FILE" in result.stderr


def test_a_data_file_round_trips_into_the_same_fit(config, tmp_path, table_ii_cases, rod):
    """A file written by write_measurements reads back into the same data set."""
    experiments = simulate_experiments(config, table_ii_cases[:4], sigma=NOISE, rod=rod)
    path = tmp_path / "data.csv"
    write_measurements(path, experiments, config)
    direct = DataSet.from_experiments(experiments, config, "direct")
    read = DataSet.read(str(path), config)
    for a, b in zip(direct.cases, read.cases, strict=True):
        assert a.positions == b.positions and a.tangents == b.tangents
        assert a.loads == b.loads


def test_figures_are_drawn_when_the_prbm_fails_some_loads(config, rod, tmp_path):
    """A poor fit (three experiments, one per stage) has no stable equilibrium under some
    validation loads; the outputs are still written, the failures listed."""
    from catheter_prbm.identify.report import draw_figures
    from catheter_prbm.prbm import PrbmParameters

    parameters = PrbmParameters(
        (0.005697735042588015, 0.3693015753888006, 0.23636596615630748, 0.06120115465907732,
         0.3274335687532266),
        (10.41949010462319, 0.844999983938036, 24.94037458383496, 27.211814514129674),
    )  # fmt: skip
    topology = {"coil1": 2, "coil2": 3, "tip": 4}
    validation = validate(config, parameters, topology, rod)
    assert validation.failed
    draw_figures(tmp_path, config, parameters, topology, validation, rod)
    assert (tmp_path / "shapes.png").stat().st_size > 0
