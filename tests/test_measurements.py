"""The measurement file of issue 13 (``catheter_prbm.measurements``): the documented example,
arc lengths and several experiments, and one clear error naming the row for each fault."""

from __future__ import annotations

import importlib.util
import math
from pathlib import Path

import numpy as np
import pytest

from catheter_prbm import ConfigError, RodModel, default_config
from catheter_prbm.measurements import format_measurements, parse_measurements, read_measurements

ROOT = Path(__file__).resolve().parents[1]

HEADER = "experiment,type,at,x,y,z,sigma\n"
EXAMPLE = (
    HEADER + "1,force,tip,0.005,0,0,\n"
    "1,current,coil1,0.1,0,0,\n"
    "1,position,coil1,0.0012,0.0,0.0224,1e-4\n"
    "1,tangent,tip,0.30,0.0,0.954,0.01\n"
)


@pytest.fixture(scope="module")
def config():
    return default_config()


def test_the_documented_example(config):
    (experiment,) = parse_measurements(EXAMPLE, config, "example.csv")
    assert experiment.name == "1" and experiment.rows == (2, 3, 4, 5)
    (load,) = experiment.loads
    assert load.s == config.length and load.force == (0.005, 0.0, 0.0) and load.name == "tip"
    assert experiment.currents == {"coil1": (0.1, 0.0, 0.0)}
    position, tangent = experiment.measurements
    assert position.kind == "position" and position.s == config.named_points["coil1"]
    assert position.value == (0.0012, 0.0, 0.0224) and position.sigma == 1e-4
    assert position.row == 4
    # a tangent printed to three digits is normalised
    assert tangent.kind == "tangent" and tangent.sigma == 0.01
    assert math.isclose(math.hypot(*tangent.value), 1.0, rel_tol=1e-15)
    assert tangent.value[0] == pytest.approx(0.30 / math.hypot(0.30, 0.954), rel=1e-15)


def test_arc_lengths_blank_lines_and_order_of_experiments(config, tmp_path):
    text = (
        "sigma,z,y,x,at,type,experiment\n"  # any column order
        "1e-4,0.03,0,0.001,0.03,position,b\n"
        "\n"
        ",0,2e-4,0,coil2,moment,a\n"
        "1e-4,0.0375,0,0.002,coil2,position,a\n"
        ",0,0,-0.004,0.05,force,b\n"
    )
    path = tmp_path / "data.csv"
    path.write_text(text)
    b, a = read_measurements(path, config)
    assert (b.name, a.name) == ("b", "a")
    assert b.measurements[0].s == 0.03 and b.loads[0].s == 0.05 and b.loads[0].name is None
    assert a.loads[0].moment == (0.0, 2e-4, 0.0) and a.rows == (4, 5)


@pytest.mark.parametrize(
    ("text", "message"),
    [
        ("", r"data\.csv: empty; expected a header"),
        (HEADER, r"no rows after the header"),
        ("experiment,type,at,x,y,z\n1,force,tip,0,0,0\n", r"row 1 \(header\).*missing sigma"),
        (HEADER.replace("at", "where"), r"row 1 \(header\).*missing at.*unknown where"),
        (HEADER + "1,torque,tip,0,0,0,\n", r"row 2: type = 'torque': expected one of force"),
        (HEADER + "1,force,tip,0.005,0,0,\n", r"row 2: experiment '1' has no position or tangent"),
        (HEADER + "1,position,tip,nan,0,0.06,1e-4\n", r"row 2: x = 'nan': expected a finite"),
        (HEADER + "1,position,tip,0,0,,1e-4\n", r"row 2: z is blank; expected a number"),
        (HEADER + "1,position,tip,0,0,0.06,\n", r"row 2: sigma is blank; expected a standard"),
        (HEADER + "1,position,tip,0,0,0.06,-1\n", r"row 2: sigma = '-1': expected a standard"),
        (HEADER + "1,force,tip,0.005,0,0,1e-3\n", r"row 2: sigma = '1e-3' on an applied force"),
        (HEADER + "1,tangent,tip,0.5,0,0.5,0.01\n", r"row 2: tangent .* expected a unit vector"),
        (HEADER + "1,position,coil9,0,0,0.06,1e-4\n", r"row 2: measured point 'coil9'"),
        (HEADER + "1,position,0.07,0,0,0.06,1e-4\n", r"row 2: measured point '0.07'"),
        (HEADER + "1,force,0,0.005,0,0,\n", r"row 2: load s = 0.0: expected an arc length > 0"),
        (HEADER + "1,current,tip,0.1,0,0,\n", r"row 2: current at 'tip': expected a coil set"),
        (HEADER + "1,position,tip,0,0,0.06\n", r"row 2: 6 fields; expected 7"),
        (HEADER + ",position,tip,0,0,0.06,1e-4\n", r"row 2: experiment is empty"),
        (
            HEADER + "1,position,tip,0,0,0.06,1e-4\n1,position,0.06,0,0,0.06,1e-4\n",
            r"row 3: a second position at '0\.06' in experiment '1'",
        ),
        (
            HEADER + "1,current,coil1,0.1,0,0,\n1,current,coil1,0,0.1,0,\n",
            r"row 3: a second current row for 'coil1'",
        ),
    ],
)
def test_malformed_files_name_the_row(config, text, message):
    with pytest.raises(ConfigError, match=message):
        parse_measurements(text, config, "data.csv")


def test_a_missing_file_is_a_clear_error(config, tmp_path):
    with pytest.raises(ConfigError, match="measurement file"):
        read_measurements(tmp_path / "absent.csv", config)


def test_format_reads_back_the_same_values(config):
    experiments = parse_measurements(EXAMPLE, config, "example.csv")
    text = format_measurements(experiments, config)
    again = parse_measurements(text, config, "again.csv")
    assert [e.loads for e in again] == [e.loads for e in experiments]
    assert [e.currents for e in again] == [e.currents for e in experiments]
    for first, second in zip(experiments[0].measurements, again[0].measurements, strict=True):
        assert (first.kind, first.s, first.value, first.sigma) == (
            second.kind,
            second.s,
            second.value,
            second.sigma,
        )


def _example_module():
    spec = importlib.util.spec_from_file_location(
        "make_example_data", ROOT / "scripts" / "make_example_data.py"
    )
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def test_example_data_is_the_rod_plus_the_stated_noise(config):
    """scripts/make_example_data.py: noise-free it writes the rod's poses; the committed
    docs/data file is its seed-0 output (to the rod's rounding across machines, 1e-12 m), with
    errors of the stated size and a few outliers."""
    module = _example_module()
    rod = RodModel(config)
    clean = module.experiments(config, False, 0)
    committed = read_measurements(ROOT / "docs" / "data" / "example_measurements.csv", config)
    noisy = module.experiments(config, True, 0)
    assert len(clean) == len(committed) == len(noisy) == 30
    position_errors, angle_errors = [], []
    for exact, stored, drawn in zip(clean, committed, noisy, strict=True):
        assert stored.loads == exact.loads == drawn.loads
        solution = rod.solve(list(exact.loads))
        for truth, seen, fresh in zip(
            exact.measurements, stored.measurements, drawn.measurements, strict=True
        ):
            expected = solution.position(truth.s) if truth.kind == "position" else None
            if expected is not None:
                np.testing.assert_array_equal(truth.value, expected)
                position_errors.append(np.linalg.norm(np.subtract(seen.value, truth.value)))
            else:
                np.testing.assert_array_equal(truth.value, solution.tangent(truth.s))
                cosine = np.clip(np.dot(seen.value, truth.value), -1.0, 1.0)
                angle_errors.append(np.arccos(cosine))
            np.testing.assert_allclose(seen.value, fresh.value, rtol=0, atol=1e-12)
    position_errors, angle_errors = np.array(position_errors), np.array(angle_errors)
    inliers = position_errors < 1e-3
    # 0.1 mm per component: the norm's RMS is sqrt(3) x 0.1 mm (within sampling, 90 draws)
    rms = np.sqrt(np.mean(position_errors[inliers] ** 2))
    assert 0.13e-3 < rms < 0.22e-3
    assert 1 <= np.count_nonzero(~inliers) <= 10  # 5 % of 90, drawn
    assert 1 <= np.count_nonzero(angle_errors > 0.1) <= 10


def test_the_packaged_example_is_the_documented_one():
    """The README's library example reads the measurement file shipped with the package: the
    same bytes as docs/data/example_measurements.csv."""
    from importlib.resources import files
    from pathlib import Path

    packaged = (files("catheter_prbm") / "data" / "example_measurements.csv").read_bytes()
    documented = Path(__file__).resolve().parents[1] / "docs" / "data" / "example_measurements.csv"
    assert packaged == documented.read_bytes()
