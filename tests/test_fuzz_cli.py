"""Fuzz the command line with a few hundred generated bad inputs: malformed options, configs,
params files. Each must end with exit status 2, exactly one line on stderr and no traceback.

The command runs in-process (``catheter_prbm.cli.main``), so an uncaught exception fails the
test as a traceback would; every input is invalid by construction (a wrong type, a value out
of range, a missing or unknown key, bytes that are not UTF-8), never a valid variant.
"""

import contextlib
import io
import json
import random
import re
from importlib import resources

import pytest

from catheter_prbm.cli import main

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
