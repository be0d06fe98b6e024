"""Fuzz the command line with a few hundred generated bad inputs: malformed options, configs,
params files. Each must end with exit status 2, exactly one line on stderr and no traceback.

The command runs in-process (``catheter_prbm.cli.main``), so an uncaught exception fails the
test as a traceback would; every input is invalid by construction (a wrong type, a value out
of range, a missing or unknown key, bytes that are not UTF-8), never a valid variant.
"""

import contextlib
import decimal
import io
import json
import random
import re
from importlib import resources
from pathlib import Path

import pytest

from catheter_prbm.cli import main

ROOT = Path(__file__).resolve().parents[1]
DEFAULT_TOML = resources.files("catheter_prbm").joinpath("data/default.toml").read_text()
# (table, key, kind) of every setting in the default file, kind "number", "vector" or "int"
SETTINGS = [
    ("tube", "youngs_modulus", "positive"),
    ("tube", "poissons_ratio", "number"),
    ("tube", "inner_radius", "number"),
    ("tube", "outer_radius", "positive"),
    ("tube", "length", "positive"),
    ("tube", "density", "positive"),
    ("tube", "joint_damping", "number"),
    ("coils.coil1", "position", "positive"),
    ("coils.coil1", "mass", "number"),
    ("coils.coil1", "turns", "ints"),
    ("coils.coil1", "area", "vector"),
    ("coils.coil1", "max_current", "positive"),
    ("field", "magnitude", "number"),
    ("field", "direction", "unit"),
    ("gravity", "enabled", "bool"),
    ("gravity", "magnitude", "number"),
    ("gravity", "direction", "unit"),
    ("rod", "model", "choice"),
    ("rod", "steps", "count"),
    ("rod", "tolerance", "positive"),
    ("rod", "max_iterations", "count"),
    ("rod", "max_continuation_steps", "count"),
]
BAD = {
    "positive": ['"text"', "[1.0]", "-1.0", "0.0", "nan", "inf", "-inf", "true", "{a = 1}"],
    "number": ['"text"', "[1.0]", "nan", "inf", "true", "{a = 1}"],
    "vector": ['"text"', "1.0", "[1.0, 2.0]", "[nan, 0.0, 0.0]", '["a", "b", "c"]', "[-1.0, 0, 0]"],
    "ints": ['"text"', "[1, 2]", "[1.5, 2, 3]", "[-1, 2, 3]", "[true, 1, 2]", "[1, 2, 3, 4]"],
    "unit": ['"up"', "[0.0, 0.0, 0.0]", "[1.0, 0.0]", "[nan, 1.0, 0.0]", "[inf, 0, 0]"],
    "bool": ['"yes"', "1", "[true]"],
    "choice": ['"elastic"', "1", "[]"],
    "count": ['"many"', "0", "-5", "1.5", "true", "99999999999999999999999", "1000000000"],
}


def run(argv):
    out, err = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        try:
            status = main([str(a) for a in argv])
        except SystemExit as exit_:  # argparse
            status = exit_.code
    return status, err.getvalue()


def assert_rejected(argv):
    status, err = run(argv)
    lines = err.strip().splitlines()
    assert status == 2, (argv, status, err)
    assert len(lines) == 1 and "Traceback" not in err, (argv, err)


def replace_setting(text, table, key, value):
    header = f"[{table}]"
    start = text.index(header)
    pattern = re.compile(rf"^{key} = .*$", re.MULTILINE)
    match = pattern.search(text, start)
    assert match is not None
    return text[: match.start()] + f"{key} = {value}" + text[match.end() :]


def config_cases():
    cases = []
    for table, key, kind in SETTINGS:
        for value in BAD[kind]:
            cases.append(replace_setting(DEFAULT_TOML, table, key, value))
        header = f"[{table}]"
        start = DEFAULT_TOML.index(header) + len(header)
        cases.append(DEFAULT_TOML[:start] + "\nunknown_key = 1" + DEFAULT_TOML[start:])
    for required in (r"^length = .*$", r"^position = 22.5e-3.*$", r"^youngs_modulus = .*$"):
        cases.append(re.sub(required, "", DEFAULT_TOML, flags=re.M))  # a required key missing
    cases += [
        "[tube\n",
        "tube = 1\n",
        "[[tube]]\nlength = 1\n",
        DEFAULT_TOML + "\n[identify]\njoints = 0\n",
        DEFAULT_TOML + "\n[identify]\nstiffness_bounds = [5.0, 1.0]\n",
        DEFAULT_TOML + "\n[identify.pso]\nparticles = 1\n",
        DEFAULT_TOML + "\n[identify]\ntopology = { coil1 = 9, coil2 = 3, tip = 4 }\n",
        DEFAULT_TOML + "\n[nonsense]\na = 1\n",
        DEFAULT_TOML.replace("position = 37.5e-3", "position = 0.5"),
    ]
    return cases


@pytest.mark.parametrize("index", range(len(config_cases())))
def test_bad_config(tmp_path, index):
    path = tmp_path / "bad.toml"
    path.write_text(config_cases()[index])
    assert_rejected(["deflect", "--config", path])


def params_cases():
    good = {
        "n_joints": 2,
        "link_lengths": [0.25, 0.5, 0.25],
        "stiffness": [2.0, 2.0],
        "topology": {"coil1": 1, "coil2": 1, "tip": 2},
    }
    rng = random.Random(1)
    garbage = ["x", None, [], {}, -1, 0, 1e308, float("nan"), True, [1, "a"], 10**50]
    cases = []
    for key in good:
        for value in garbage:
            if key == "topology" and value == {}:
                continue  # an empty topology is valid (the parameters place the points)
            document = dict(good)
            document[key] = value
            cases.append(json.dumps(document))
        document = dict(good)
        del document[key]
        if key != "topology":
            cases.append(json.dumps(document))
    for _ in range(30):
        document = json.loads(json.dumps(good))
        document["link_lengths"] = [rng.uniform(-1, 1) for _ in range(3)]
        cases.append(json.dumps(document))
    for value in ["1", None, [], 0, -1, 1.0, True, 2, 10**50]:
        cases.append(json.dumps({**good, "format_version": value}))
    cases += ["[]", "1", '"text"', "{", "", "\x00"]
    return cases


@pytest.mark.parametrize("index", range(len(params_cases())))
def test_bad_params(tmp_path, index):
    path = tmp_path / "params.json"
    path.write_text(params_cases()[index])
    assert_rejected(["deflect", "--model", "prbm", "--params", path])


OPTIONS = [
    ["deflect", "--force", "tip", "x", "0", "0"],
    ["deflect", "--force", "tip", "nan", "0", "0"],
    ["deflect", "--force", "tip", "-inf", "0", "0"],
    ["deflect", "--force", "tip", "1e999", "0", "0"],
    ["deflect", "--force", "nowhere", "0", "0", "0"],
    ["deflect", "--force", "0.5", "0", "0", "0"],
    ["deflect", "--force", "0", "1e-3", "0", "0"],
    ["deflect", "--force", "-0.01", "1e-3", "0", "0"],
    ["deflect", "--force", "tip", "0", "0"],
    ["deflect", "--moment", "coil1", "a", "b", "c"],
    ["deflect", "--at", "x"],
    ["deflect", "--at", "1.0"],
    ["deflect", "--at", "-0.01"],
    ["deflect", "--model", "beam"],
    ["deflect", "--model", "rod", "--spatial"],
    ["deflect", "--model", "rod", "--params", "table-iii"],
    ["deflect", "--model", "prbm", "--torsion"],
    ["deflect", "--model", "prbm", "--force", "tip", "0", "1e-3", "0"],
    ["deflect", "--current", "coil9", "0.1", "0", "0"],
    ["deflect", "--current", "coil1", "5", "0", "0"],
    ["deflect", "--current", "coil1", "x", "0", "0"],
    ["deflect", "--joint-type", "ball"],
    ["deflect", "--config", "/nonexistent/file.toml"],
    ["deflect", "--unknown"],
    ["export-urdf"],
    ["export-urdf", "-o", "/nonexistent/dir/x.urdf"],
    ["export-urdf", "--planar", "--torsion", "-o", "x.urdf"],
    ["export-urdf", "--params", "/nonexistent.json", "-o", "x.urdf"],
    ["export-mjcf"],
    ["export-mjcf", "-o", "/nonexistent/dir/x.xml"],
    ["export-mjcf", "-o", "."],
    ["export-mjcf", "--planar", "--torsion", "-o", "x.xml"],
    ["export-mjcf", "--params", "/nonexistent.json", "-o", "x.xml"],
    ["export-mjcf", "--joint-type", "ball", "-o", "x.xml"],
    ["deflect", "--plot", "/nonexistent/dir/x.png"],
    ["deflect", "--plot", "."],
    ["deflect", "--compare"],
    ["deflect", "--model", "prbm", "--compare"],
    ["reach", "0", "0", "0.05", "--plot", "/nonexistent/dir/x.png"],
    ["reach", "a", "0", "0"],
    ["reach", "0", "0", "nan"],
    ["reach", "0", "0", "0.05", "--direction", "0", "0", "0"],
    ["reach", "0", "0", "0.05", "--direction", "x", "0", "1"],
    ["identify", "--joints", "0"],
    ["identify", "--joints", "21"],
    ["identify", "--joints", "1" * 50],
    ["identify", "--seed", "-1"],
    ["identify", "--seed", "4294967296"],
    ["identify", "--seed", "one"],
    ["validate"],
    ["validate", "--params", "/nonexistent.json"],
    ["validate", "--params", "table-iii", "--joint-type", "ball"],
    [],
    ["nonsense"],
]


@pytest.mark.parametrize("argv", OPTIONS, ids=[" ".join(a) or "-" for a in OPTIONS])
def test_bad_options(tmp_path, monkeypatch, argv):
    monkeypatch.chdir(tmp_path)
    assert_rejected(argv)
    assert not list(tmp_path.iterdir())  # nothing written


# ----------------------------------------------------------------------------------------------
# inputs that are valid but extreme, or valid files as other programs write them
# ----------------------------------------------------------------------------------------------


@pytest.mark.parametrize("index", range(40))
def test_directions_of_any_magnitude_are_normalised(index):
    """A direction is only a direction: any finite nonzero vector, from 5e-324 to 1.7e308 in
    magnitude, gives the unit vector of its components (no overflow to zero, no underflow)."""
    import numpy as np

    from catheter_prbm.config import config_from_dict

    rng = random.Random(index)
    # components 0 or of magnitude 0.5 to 1 (at least one nonzero), times 1e-323 to 1e307, or
    # the smallest subnormal or nearly the largest float
    components = [rng.choice([0.0, rng.choice([-1, 1]) * rng.uniform(0.5, 1)]) for _ in range(3)]
    components[rng.randrange(3)] = rng.choice([-1.0, 1.0]) * rng.uniform(0.5, 1)
    scale = 10.0 ** rng.uniform(-323, 307) if index % 4 else rng.choice([5e-324, 1.7e308])
    scaled = [c * scale for c in components]
    assert any(scaled) and all(np.isfinite(scaled))
    text = tomllib_loads(DEFAULT_TOML)
    text["field"]["direction"] = scaled
    text["gravity"]["direction"] = [-c for c in scaled]
    config = config_from_dict(text)
    # the unit vector of the values as written, in exact decimal arithmetic
    with decimal.localcontext() as context:
        context.prec = 60
        exact = [decimal.Decimal(v) for v in scaled]
        norm = sum(v * v for v in exact).sqrt()
        expected = np.array([float(v / norm) for v in exact])
    np.testing.assert_allclose(config.magnetic_field.direction, expected, rtol=0, atol=4e-16)
    np.testing.assert_allclose(config.gravity.direction, -expected, rtol=0, atol=4e-16)
    assert all(str(v) != "-0.0" for v in config.magnetic_field.direction + config.gravity.direction)


def tomllib_loads(text):
    try:
        import tomllib
    except ModuleNotFoundError:  # Python 3.10
        import tomli as tomllib
    return tomllib.loads(text)


@pytest.mark.parametrize("index", range(12))
def test_byte_order_marks_and_blank_lines_are_accepted(tmp_path, index):
    """A UTF-8 byte-order mark (a spreadsheet's "CSV UTF-8", some editors) and blank lines
    before a measurement file's header are no content: the config and the measurements read
    the same with them as without."""
    from catheter_prbm.config import load_config
    from catheter_prbm.measurements import read_measurements

    rng = random.Random(index)
    bom = "\ufeff" if index % 2 == 0 else ""
    blank = "".join(rng.choice(["\n", "  \n", ",,\n", "\r\n"]) for _ in range(rng.randrange(4)))
    plain_config, marked_config = tmp_path / "plain.toml", tmp_path / "marked.toml"
    plain_config.write_text(DEFAULT_TOML)
    marked_config.write_text(bom + DEFAULT_TOML)
    assert load_config(marked_config) == load_config(plain_config)
    config = load_config(plain_config)
    source = ROOT / "docs" / "data" / "example_measurements.csv"
    csv_text = source.read_text()
    plain_csv, marked_csv = tmp_path / "plain.csv", tmp_path / "marked.csv"
    plain_csv.write_text(csv_text)
    marked_csv.write_text(bom + blank + csv_text, newline="")
    marked, plain = (read_measurements(path, config) for path in (marked_csv, plain_csv))

    def content(experiments):
        return [
            (e.name, e.loads, e.currents, [(m.kind, m.s, m.value, m.sigma) for m in e.measurements])
            for e in experiments
        ]

    assert content(marked) == content(plain)
    # rows are the file's: shifted by the blank lines before the header
    shift = blank.count("\n")
    rows = [[m.row for m in e.measurements] for e in plain]
    assert [[m.row for m in e.measurements] for e in marked] == [
        [row + shift for row in group] for group in rows
    ]


@pytest.mark.parametrize("index", range(16))
def test_loads_beyond_the_representable_range_are_refused_by_name(index):
    """Finite loads whose load number (L^2 |f| / (E I), L |m| / (E I)) exceeds 1e150, the
    largest the solvers represent, given to the rod or the PRBM: exit 2 with one line naming
    the load and the limit, never a traceback or a solver's failure."""
    rng = random.Random(index)
    # the default tube: L^2 / (E I) = 611 1/N, L / (E I) = 10 1/(N m); 1e150 / 611 = 1.6e147
    value = f"{rng.uniform(1, 9):.3f}e{rng.randint(149, 308)}"
    point = rng.choice(["tip", "coil1", "coil2", "0.03"])
    option = rng.choice(["--force", "--moment"])
    vector = [value, rng.choice(["0", "1e-3", value]), "0"]
    rng.shuffle(vector)
    model = rng.choice([[], ["--model", "prbm", "--spatial", "--torsion"]])
    status, err = run(["deflect", *model, option, point, *vector])
    lines = err.strip().splitlines()
    assert status == 2, (vector, status, err)
    assert len(lines) == 1 and "Traceback" not in err, (vector, err)
    assert "the load number" in err and "at most 1e+150" in err, err


# (table, key, value) of settings whose derived quantities leave the representable range
OUT_OF_RANGE = [
    ("tube", "youngs_modulus", "1e-300"),
    ("tube", "youngs_modulus", "1e-140"),
    ("tube", "youngs_modulus", "1e300"),
    ("tube", "length", "1e308"),
    ("tube", "length", "1e100"),
    ("tube", "outer_radius", "1e308"),
    ("tube", "outer_radius", "1e80"),
    ("tube", "inner_radius", "0.0"),  # with a tiny outer radius (below)
    ("tube", "density", "1e308"),
    ("gravity", "magnitude", "1e308"),
    ("gravity", "magnitude", "1e160"),
    ("field", "magnitude", "1e308"),
    ("field", "magnitude", "1e155"),
    ("coils.coil1", "mass", "1e200"),
    ("coils.coil2", "max_current", "1e200"),
]


@pytest.mark.parametrize("index", range(24))
def test_settings_beyond_the_representable_range_are_refused_by_name(tmp_path, index):
    """A setting whose derived quantities (A, I, E I, the rod's scales, the weights' and the
    coils' load numbers) leave [1e-150, 1e150]: refused when the config is read, exit 2 with
    one line naming the setting and the range; the same for a training range."""
    rng = random.Random(index)
    if index < len(OUT_OF_RANGE):
        table, key, value = OUT_OF_RANGE[index]
        text = replace_setting(DEFAULT_TOML, table, key, value)
        if key == "inner_radius":
            text = replace_setting(text, "tube", "outer_radius", "1e-40")
        named = f"{table}.{key}" if key != "inner_radius" else "tube.outer_radius"
    else:
        quantity = rng.choice(["force", "moment"])
        value = f"{rng.uniform(1, 9):.2f}e{rng.randint(152, 300)}"
        start, stop = rng.choice([("0.0", value), (value, "0.0"), (f"-{value}", "0.0")])
        range_ = rng.choice(["training", "validation"])
        text = DEFAULT_TOML + (
            f'\n[[identify.{range_}]]\nat = "{rng.choice(["coil1", "coil2", "tip"])}"\n'
            f'quantity = "{quantity}"\naxis = "{rng.choice("xyz")}"\n'
            f"start = {start}\nstop = {stop}\nincrement = {value}\n"
        )
        named = f"identify.{range_}[0]."
    path = tmp_path / "catheter.toml"
    path.write_text(text)
    command = rng.choice([["deflect"], ["identify", "--out", tmp_path / "out"]])
    status, err = run([*command, "--config", path])
    assert status == 2, (index, status, err)
    assert len(err.strip().splitlines()) == 1 and "Traceback" not in err, err
    assert named in err and "1e+150" in err and "the range the solvers represent" in err, err
    assert not (tmp_path / "out").exists()


@pytest.mark.parametrize("index", range(8))
def test_a_catheter_scaled_within_the_range_deflects_alike(tmp_path, index):
    """Within the representable range the answer is right: E scaled by 10^a, every force by
    10^a / 10^(2b) and the length (and coil positions) by 10^b leave the load numbers, so the
    shape, alike: the tip moves to 10^b times the default's tip, to 1e-9 of L (the shooting's
    tolerance is 1e-11 on scaled residuals)."""
    rng = random.Random(index)
    a, b = rng.randint(-120, 120), rng.randint(-25, 25)
    while abs(a + 4 * b) > 130 or abs(a + 2 * b) > 130:  # E I and the coils' weight numbers
        a, b = rng.randint(-120, 120), rng.randint(-25, 25)
    text = DEFAULT_TOML
    scaled = {
        ("tube", "youngs_modulus"): 350e6 * 10.0**a,
        ("tube", "length"): 60e-3 * 10.0**b,
        ("tube", "inner_radius"): 0.45e-3 * 10.0**b,
        ("tube", "outer_radius"): 0.50e-3 * 10.0**b,
        ("coils.coil1", "position"): 22.5e-3 * 10.0**b,
        ("coils.coil2", "position"): 37.5e-3 * 10.0**b,
    }
    for (table, key), value in scaled.items():
        text = replace_setting(text, table, key, repr(value))
    path = tmp_path / "scaled.toml"
    path.write_text(text)
    # E I scales by 10^(a + 4b), L^2 by 10^(2b): forces by 10^(a + 2b), moments by 10^(a + 3b)
    force = [
        f * 10.0 ** (a + 2 * b) for f in (rng.uniform(-8e-3, 8e-3), rng.uniform(-8e-3, 8e-3), 0.0)
    ]
    moment = [m * 10.0 ** (a + 3 * b) for m in (0.0, rng.uniform(-3e-5, 3e-5), 0.0)]
    point = rng.choice(["tip", "coil2"])

    def tip(config, f, m):
        out, err = io.StringIO(), io.StringIO()
        argv = ["deflect", "--json", "--force", point, *map(repr, f), "--moment", "coil1"]
        argv += [*map(repr, m), *(["--config", str(config)] if config else [])]
        with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
            status = main(argv)
        assert status == 0, err.getvalue()
        points = json.loads(out.getvalue())["points"]
        return next(p["position"] for p in points if p["name"] == "tip")

    reference = tip(
        None, [f / 10.0 ** (a + 2 * b) for f in force], [m / 10.0 ** (a + 3 * b) for m in moment]
    )
    got = tip(path, force, moment)
    for g, r in zip(got, reference, strict=True):
        assert abs(g / 10.0**b - r) <= 1e-9 * 60e-3, (a, b, got, reference)


@pytest.mark.parametrize("index", range(8))
def test_training_that_cannot_determine_the_parameters_is_refused_at_load(tmp_path, index):
    """Training ranges whose every load is zero, or a subproblem with all weights zero, make
    (2a) zero for any parameters: refused when the config is read, one line, exit 2."""
    rng = random.Random(index)
    if index % 2 == 0:
        ranges = []
        for count in range(rng.randint(1, 3)):
            point = "coil1" if count == 0 else rng.choice(["coil1", "coil2", "tip"])
            quantity = rng.choice(["force", "moment"])
            axis = rng.choice(["x", "y", "z"])
            ranges.append(
                f'[[identify.training]]\nat = "{point}"\nquantity = "{quantity}"\n'
                f'axis = "{axis}"\nstart = 0.0\nstop = 0.0\nincrement = 1e-3\n'
            )
        extra = "\n".join(ranges)
        message = "every load at or before"
    else:
        points = ["coil1", "coil2", "tip"]
        rows = []
        for i, point in enumerate(points):
            zero = i == len(points) - 1 or rng.random() < 0.5
            weights = ", ".join("0.0" if zero else "1.0" for _ in range(i + 1))
            rows.append(
                f'[[identify.subproblem]]\npoint = "{point}"\nalpha = [{weights}]\n'
                f"beta = [{weights}]\n"
            )
        extra = "\n".join(rows)
        message = "expected a nonzero weight"
    path = tmp_path / "catheter.toml"
    path.write_text(DEFAULT_TOML + "\n" + extra)
    status, err = run(["identify", "--config", path, "--out", tmp_path / "out"])
    assert status == 2 and message in err, err
    assert len(err.strip().splitlines()) == 1 and "Traceback" not in err
    assert not (tmp_path / "out").exists()


@pytest.mark.parametrize("index", range(8))
def test_measurement_sigmas_too_small_to_weigh_are_refused(tmp_path, index):
    """A sigma below 1e-12 (m or rad) is refused with its row, one line, exit 2, before any
    work (a sigma of 1e-300 passed and overflowed in the report after the whole fit)."""
    rng = random.Random(index)
    sigma = rng.choice(
        ["1e-300", "5e-324", "0", "-1e-3", "9.99e-13", f"{rng.uniform(1, 9):.2f}e-20"]
    )
    lines = (ROOT / "docs" / "data" / "example_measurements.csv").read_text().splitlines()
    header = lines[0].split(",")
    column = header.index("sigma")
    rows = [i for i, line in enumerate(lines) if i and line.split(",")[column].strip()]
    target = rng.choice(rows)
    fields = lines[target].split(",")
    fields[column] = sigma
    lines[target] = ",".join(fields)
    path = tmp_path / "data.csv"
    path.write_text("\n".join(lines) + "\n")
    status, err = run(["identify", "--data", path, "--out", tmp_path / "out"])
    assert status == 2 and f"row {target + 1}" in err and "sigma" in err, err
    assert len(err.strip().splitlines()) == 1 and "Traceback" not in err
    assert not (tmp_path / "out").exists()


@pytest.mark.parametrize("index", range(8))
def test_measured_currents_beyond_the_limit_and_huge_loads_are_refused(tmp_path, index):
    """A measurement file's coil current beyond its set's max_current (which the catheter's own
    solve refuses), or a load beyond the representable load numbers: refused with its row, one
    line, exit 2, before any work."""
    rng = random.Random(index)
    limit = 0.3  # coils.coil1.max_current of the default catheter
    if index % 2 == 0:
        value = rng.choice([limit * (1 + 1e-9), 0.31, 1.0, 1e200]) * rng.choice([1, -1])
        row = f"9,current,coil1,{rng.choice(['0', repr(value)])},{value!r},0,"
        message = "beyond the limit coils.coil1.max_current"
    else:
        value = f"{rng.uniform(1, 9):.2f}e{rng.randint(152, 300)}"
        row = f"9,{rng.choice(['force', 'moment'])},{rng.choice(['tip', 'coil2'])},{value},0,0,"
        message = "the load number"
    lines = (ROOT / "docs" / "data" / "example_measurements.csv").read_text().splitlines()
    lines += [row, "9,position,tip,0.01,0,0.05,1e-4"]
    path = tmp_path / "data.csv"
    path.write_text("\n".join(lines) + "\n")
    status, err = run(["identify", "--data", path, "--out", tmp_path / "out"])
    assert status == 2 and f"row {len(lines) - 1}" in err and message in err, err
    assert len(err.strip().splitlines()) == 1 and "Traceback" not in err
    assert not (tmp_path / "out").exists()


@pytest.mark.parametrize("index", range(10))
def test_malformed_scheduler_addresses_are_refused_at_once(tmp_path, index):
    """`sweep --scheduler` with an address that cannot be one: exit 2 with one line naming it,
    before any line about a cluster, any connection attempt or any output."""
    rng = random.Random(index)
    fixed = ["", "not an address", "xyz://127.0.0.1:8786", "tcp://host", "tcp://host:0"]
    if index < len(fixed):
        address = fixed[index]
    else:
        host = rng.choice(["127.0.0.1", "sched", "[::1]"])
        port = rng.choice(["70000", "-1", "", "port", "8786x"])
        address = f"{rng.choice(['tcp://', 'tls://', 'http://', ''])}{host}:{port}"
    (tmp_path / "base.toml").write_text(DEFAULT_TOML)
    sweep = tmp_path / "sweep.toml"
    sweep.write_text('base = "base.toml"\n\n[sweep]\nseeds = [0]\n')
    status, err = run(["sweep", sweep, "--out", tmp_path / "out", "--scheduler", address])
    # refused by its form ("expected an address"), not after a connection attempt
    assert status == 2 and f"--scheduler {address!r}: expected an address" in err, err
    assert len(err.strip().splitlines()) == 1 and "Traceback" not in err
    assert not (tmp_path / "out").exists()


@pytest.mark.parametrize("index", range(8))
def test_empty_paths_other_formats_and_units_in_messages(tmp_path, index):
    """An empty file or directory option is refused by name (it read as '.', or was ignored);
    a JSON of another format is not read as parameters; identify.lateral_seed_force's error
    names its unit, N."""
    rng = random.Random(index)
    commands = [
        ["deflect", "--plot", ""],
        ["deflect", "--config", ""],
        ["export-urdf", "-o", ""],
        ["export-mjcf", "--params", "", "-o", tmp_path / "x.xml"],
        ["reach", "0.01", "0", "0.05", "--params", ""],
        ["reach", "0.01", "0", "0.05", "--plot", ""],
        ["identify", "--out", ""],
        ["validate", "--params", ""],
    ]
    argv = commands[index]
    status, err = run(argv)
    assert status == 2 and "'': expected a file or directory name" in err, (argv, err)
    assert len(err.strip().splitlines()) == 1
    document = json.loads((ROOT / "urdf" / "catheter_prbm.params.json").read_text())
    document["format"] = rng.choice(["catheter-prbm/deflect", "other/params", 3, None])
    path = tmp_path / "params.json"
    path.write_text(json.dumps(document))
    assert_rejected(["validate", "--params", path])
    config = tmp_path / "c.toml"
    config.write_text(
        DEFAULT_TOML + f"\n[identify]\nlateral_seed_force = {rng.choice(['-1e-3', 'nan'])}\n"
    )
    status, err = run(["identify", "--config", config])
    assert status == 2 and "identify.lateral_seed_force" in err and "[N]" in err, err


@pytest.mark.parametrize("index", range(8))
def test_reach_targets_and_directions_of_any_finite_magnitude(index):
    """A reach target beyond 1e150 L from the base is refused naming the target (its squared
    error overflowed into NaN currents, which were blamed); a direction of any magnitude is
    scaled before its norm, so 1e200 and 1e-300 give the direction they point in."""
    rng = random.Random(index)
    value = f"{rng.uniform(1, 9):.2f}e{rng.randint(149, 308)}"
    target = [value, rng.choice(["0", value]), "0.05"]
    rng.shuffle(target)
    status, err = run(["reach", *target])
    assert status == 2 and "target_tip_position" in err and "1e+150" in err, (target, err)
    assert len(err.strip().splitlines()) == 1 and "Traceback" not in err
    scale = rng.choice(["1e200", "1e-300", "1e300", "5e-320"])
    out = io.StringIO()
    argv = ["reach", "0.01", "0", "0.05", "--json", "--direction"]
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(io.StringIO()):
        assert main([*argv, scale, "0", scale]) == 0
    reference = io.StringIO()
    with contextlib.redirect_stdout(reference), contextlib.redirect_stderr(io.StringIO()):
        assert main([*argv, "1", "0", "1"]) == 0
    assert json.loads(out.getvalue())["currents"] == json.loads(reference.getvalue())["currents"]
