"""Hardening (issue 10): interrupts, output paths, unreadable inputs, limits, bad API arguments,
remote branches. Every user error ends in one stderr line, exit status 2, no traceback."""

import json
import os
import re
import shutil
import signal
import subprocess
import sys
import time

import numpy as np
import pytest

from catheter_prbm.prbm.joints import Planar, RotationVector

# the installed command, next to this interpreter first (a venv that is not activated), or its
# entry point module
COMMAND = (
    shutil.which("catheter-prbm", path=os.path.dirname(sys.executable))
    or shutil.which("catheter-prbm")
    or sys.executable + " -m catheter_prbm_launch"
)


def cli(*args, timeout=300, **kwargs):
    return subprocess.run(
        [*COMMAND.split(), *map(str, args)],
        capture_output=True,
        text=True,
        timeout=timeout,
        **kwargs,
    )


def assert_one_line_error(result, status=2, match=None):
    assert result.returncode == status, (result.returncode, result.stderr)
    lines = result.stderr.strip().splitlines()
    assert len(lines) == 1, result.stderr
    assert "Traceback" not in result.stderr
    if match is not None:
        assert match in lines[0], lines[0]


def snapshot(directory):
    return {p.name: p.read_bytes() for p in sorted(directory.iterdir())}


@pytest.mark.parametrize(("signum", "status"), [(signal.SIGINT, 130), (signal.SIGTERM, 143)])
def test_interrupted_identify_leaves_out_as_it_was(tmp_path, signum, status):
    """Ctrl-C (swallowed by CasADi inside IPOPT before) and SIGTERM stop the run, leave --out
    and its directory as they were (no staging folder) and exit 130 / 143."""
    out = tmp_path / "result"
    out.mkdir()
    (out / "params.json").write_text("earlier run\n")
    before = snapshot(out)
    process = subprocess.Popen(
        [*COMMAND.split(), "identify", "--out", str(out)],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    # Wait for the first stage (the handlers are installed by then), then a little into it.
    deadline = time.monotonic() + 120
    for line in process.stderr:
        if line.startswith("[1/") or time.monotonic() > deadline:
            break
    time.sleep(0.5)
    process.send_signal(signum)
    _, stderr = process.communicate(timeout=120)
    assert process.returncode == status, stderr
    assert "Traceback" not in stderr
    assert snapshot(out) == before
    assert sorted(p.name for p in tmp_path.iterdir()) == ["result"]


@pytest.mark.parametrize("delay", [round(0.05 * k, 2) for k in range(1, 15)])
@pytest.mark.parametrize("signum", [signal.SIGINT, signal.SIGTERM])
def test_a_signal_at_startup_ends_with_one_line(tmp_path, delay, signum):
    """A Ctrl-C or SIGTERM at any moment of a command's start (the imports of NumPy, CasADi and
    Pinocchio take a few tenths of a second): Ctrl-C exits 130 with one line, SIGTERM 143
    quietly, never a traceback; or the command ends normally if it was done first."""
    process = subprocess.Popen(
        [*COMMAND.split(), "deflect", "--force", "tip", "0.001", "0", "0", "--json"],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    time.sleep(delay)
    process.send_signal(signum)
    _, stderr = process.communicate(timeout=120)
    assert "Traceback" not in stderr, (delay, stderr)
    if process.returncode == 0:  # done before the signal
        return
    if signum == signal.SIGINT:
        assert process.returncode == 130, (delay, process.returncode, stderr)
        assert stderr.strip().splitlines() == [
            "catheter-prbm: interrupted; outputs left as they were"
        ], (delay, stderr)
    else:  # quietly, as the CLI ends on SIGTERM (or by the signal's default action)
        assert process.returncode in (143, -signal.SIGTERM), (delay, process.returncode)
        assert not stderr.strip(), (delay, stderr)


@pytest.mark.skipif(not hasattr(os, "mkfifo"), reason="needs FIFOs")
def test_export_urdf_refuses_special_files_and_writes_through_links(tmp_path):
    fifo = tmp_path / "pipe"
    os.mkfifo(fifo)
    assert_one_line_error(cli("export-urdf", "-o", fifo), match="special file")
    assert fifo.exists() and not fifo.is_file()
    assert_one_line_error(cli("export-urdf", "-o", tmp_path), match="is a directory")
    target = tmp_path / "real.urdf"
    target.write_text("old")
    link = tmp_path / "link.urdf"
    link.symlink_to(target)
    result = cli("export-urdf", "-o", link)
    assert result.returncode == 0, result.stderr
    assert link.is_symlink() and "<robot" in target.read_text()
    assert oct(target.stat().st_mode & 0o777) == oct(0o644 & ~_umask())


def _umask():
    mask = os.umask(0o022)
    os.umask(mask)
    return mask


def test_identify_refuses_bad_out_before_any_work(tmp_path):
    file = tmp_path / "file"
    file.write_text("x")
    start = time.monotonic()
    assert_one_line_error(cli("identify", "--out", file), match="not a directory")
    crowded = tmp_path / "crowded"
    crowded.mkdir()
    (crowded / "notes.txt").write_text("mine")
    assert_one_line_error(cli("identify", "--out", crowded), match="does not write")
    assert time.monotonic() - start < 60  # refused up front, not after the identification
    assert (crowded / "notes.txt").read_text() == "mine"


@pytest.mark.parametrize(
    ("content", "message"),
    [
        (b"\xff\xfe[\x00t\x00u\x00b\x00e\x00]\x00", "not UTF-8"),
        (b"[tube]\nlength = 0.06\xe9\n", "not UTF-8"),
        (b"a = " + b"[" * 100000 + b"]" * 100000, "nested too deeply"),
    ],
)
def test_unreadable_configs_give_one_line(tmp_path, content, message):
    path = tmp_path / "bad.toml"
    path.write_bytes(content)
    assert_one_line_error(cli("deflect", "--config", path), match=message)


def identify_small(tmp_path, text, particles, iterations):
    """``identify`` on the config ``text`` with a small PSO budget, into tmp_path / "out"."""
    budget = f"particles = {particles}\niterations = {iterations}\n"
    path = tmp_path / "small.toml"
    path.write_text(text + "\n[identify.pso]\n" + budget + "[identify.ipopt]\ncandidates = 1\n")
    return cli("identify", "--config", path, "--out", tmp_path / "out")


def default_toml():
    from importlib import resources

    return resources.files("catheter_prbm").joinpath("data/default.toml").read_text()


@pytest.mark.parametrize(
    ("old", "new", "message"),
    [
        ("steps = 96", "steps = 99999999999999999999", "rod.steps"),
        ("steps = 96", "steps = 1000000000", "rod.steps"),
        ("max_current = 0.3", "max_current = 1e400", "max_current"),
    ],
)
def test_unbounded_config_values_are_refused_at_load(tmp_path, old, new, message):
    path = tmp_path / "big.toml"
    assert old in default_toml()
    path.write_text(default_toml().replace(old, new, 1))
    start = time.monotonic()
    assert_one_line_error(cli("deflect", "--config", path), match=message)
    assert time.monotonic() - start < 60


@pytest.mark.parametrize(
    ("content", "message"),
    [
        (b'{"n_joints": 1, "a": ' + b"[" * 100000 + b"]" * 100000 + b"}", "nested too deeply"),
        (b'{"n_joints": ' + b"9" * 5000 + b"}", "not valid JSON"),
        (b"\x80\x81", "not UTF-8"),
    ],
)
def test_unreadable_params_give_one_line(tmp_path, content, message):
    path = tmp_path / "bad.json"
    path.write_bytes(content)
    assert_one_line_error(cli("validate", "--params", path), match=message)


def test_inputs_that_are_not_regular_files(tmp_path):
    assert_one_line_error(cli("deflect", "--config", "/dev/zero"), match="not a regular file")
    assert_one_line_error(cli("deflect", "--config", tmp_path), match="is a directory")


# ----------------------------------------------------------------------------------------------
# remote branches and stability
# ----------------------------------------------------------------------------------------------


@pytest.mark.parametrize("parameters", ["table-iii", None])
@pytest.mark.parametrize("phi", [0.0, 135.0])
def test_prbm_post_buckling_follows_the_imperfection(config, parameters, phi):
    """The issue's repro: compression just above the chain's buckling load with a 1e-4 N seed
    used to land on the mirror branch (tip x = -40 mm, the rod +39.9 mm). Turned to any side,
    the tip bends towards the seed, as the rod does."""
    import math

    import numpy as np

    from catheter_prbm import PointLoad, RodModel
    from catheter_prbm.prbm import PrbmModel

    c, s = math.cos(math.radians(phi)), math.sin(math.radians(phi))
    force = (1e-4 * c, 1e-4 * s, -0.00485946678727121)
    loads = [PointLoad.at(config, "tip", force=force)]
    prbm = (
        PrbmModel(config, parameters, joint=RotationVector() if phi != 0.0 else Planar())
        .solve(loads)
        .position("tip")
    )
    rod = RodModel(config).solve(loads).position("tip")
    seed = np.array([c, s, 0.0])
    assert prbm @ seed > 0.03 and rod @ seed > 0.03
    assert np.linalg.norm(prbm - rod) < 0.1 * config.length


def test_rod_follows_the_loading_path_under_torque_and_compression(config, rod):
    """Coil torques with strong compression used to be solved in one step onto a branch not
    connected to the unloaded tube (16 of 60 random cases here, tip up to 95 mm away), or along
    the straight branch beyond buckling (the double root that det Y(0) cannot see). Each
    accepted step now turns no cross-section by more than 0.5 rad and passes no eigenvalue of
    Y(0) through zero, so every direct solve agrees with a 20-step warm-started path; a case
    whose stable branch ends before the full load (a fold: the tube snaps through) raises, and
    says so, and the path fails there too."""
    import numpy as np

    from catheter_prbm import ConvergenceError, PointLoad

    rng = np.random.default_rng(0)
    euler = config.tube.euler_load
    compared = folds = 0
    for _ in range(30):
        moment = rng.uniform(-3e-4, 3e-4, 3)
        fz = -rng.uniform(1, 4) * euler
        lateral = rng.uniform(-1e-3, 1e-3, 2)

        def case(fraction, moment=moment, fz=fz, lateral=lateral):
            return [
                PointLoad.at(config, "coil1", moment=tuple(fraction * moment)),
                PointLoad.at(config, "tip", force=(*(fraction * lateral), fraction * fz)),
            ]

        try:
            direct = rod.solve(case(1.0))
        except ConvergenceError as error:
            assert "a fold" in str(error) and error.diagnostics["last_margin"] < 1e-4
            with pytest.raises(ConvergenceError):
                path = None
                for fraction in np.linspace(0.05, 1.0, 20):
                    path = rod.solve(case(fraction), warm_start=path)
            folds += 1
            continue
        path = None
        for fraction in np.linspace(0.05, 1.0, 20):
            path = rod.solve(case(fraction), warm_start=path)
        distance = np.linalg.norm(direct.position(config.length) - path.position(config.length))
        assert distance < 1e-6
        compared += 1
    assert compared >= 20 and folds <= 10


@pytest.mark.parametrize(
    "force",
    [
        (0, 0, 1.0),
        (0, 0, 100.0),
        (0.1, 0, 0),
        (0.3, 0, 0),
        (0.1, 0.15, 0.3),
        (1.0, 0, 0),
        (0, -1.0, 0),
        (0.6, -0.8, 0),
        (0.5, 0.5, 0.5),
        (0.7, 0.0, -0.7),
    ],
)
def test_rod_large_benign_loads_are_stable(config, rod, force):
    """Tension and strong lateral forces used to fail the phase test ("conjugate point"), and
    lateral forces beyond 0.34 N did not converge (single shooting stalled at 1e-9; multiple
    shooting now). Up to 1 N in any direction that does not buckle the tube."""
    from catheter_prbm import PointLoad

    solution = rod.solve([PointLoad.at(config, "tip", force=force)])
    assert solution.stability.stable and solution.stability.conjugate_points == 0


# ----------------------------------------------------------------------------------------------
# defaults, points, caches, files
# ----------------------------------------------------------------------------------------------


def test_one_default_prbm_everywhere(config):
    """deflect --model prbm, export-urdf, Catheter() and reach use the identified PRBM; the
    paper's set is --params table-iii."""
    import json

    import numpy as np

    from catheter_prbm import Catheter

    args = ["deflect", "--model", "prbm", "--spatial", "--torsion", "--current", "coil1"]
    out = cli(*args, "0.2", "0.1", "0", "--json")
    assert out.returncode == 0, out.stderr
    tip = json.loads(out.stdout)["points"][-1]["position"]
    state = Catheter().solve({"coil1": [0.2, 0.1, 0.0]})
    np.testing.assert_allclose(tip, state.tip_position, atol=1e-12)
    paper = cli(
        "deflect",
        "--model",
        "prbm",
        "--params",
        "table-iii",
        "--force",
        "tip",
        "1e-3",
        "0",
        "0",
        "--json",
    )
    ours = cli("deflect", "--model", "prbm", "--force", "tip", "1e-3", "0", "0", "--json")
    assert paper.returncode == ours.returncode == 0
    assert paper.stdout != ours.stdout


def test_gravity_on_the_default_catheter(tmp_path):
    result = cli("deflect", "--gravity", "--json")
    assert result.returncode == 0, result.stderr
    result = cli("deflect", "--gravity", "--model", "prbm", "--json")
    assert result.returncode == 0, result.stderr


def test_points_on_the_base_link_and_coil_at_the_tip(tmp_path):
    result = cli("deflect", "--model", "prbm", "--at", "0", "--at", "0.001")
    assert result.returncode == 0, result.stderr
    text = default_toml().replace("position = 37.5e-3", "position = 60.0e-3")
    result = identify_small(tmp_path, text, particles=6, iterations=3)
    assert result.returncode == 0, result.stderr


def test_corrupt_compile_cache_is_rebuilt(tmp_path):
    cache = tmp_path / "cache"
    env = {**os.environ, "CATHETER_PRBM_CACHE": str(cache)}
    args = ["deflect", "--model", "prbm", "--force", "tip", "2e-3", "0", "0", "--json"]
    first = cli(*args, env=env)
    assert first.returncode == 0, first.stderr
    libraries = sorted(cache.glob("*.so"))
    assert libraries
    libraries[0].write_bytes(libraries[0].read_bytes()[:100])  # truncated
    if len(libraries) > 1:
        libraries[1].write_bytes(os.urandom(4096))  # random bytes
    again = cli(*args, env=env)
    assert again.returncode == 0, again.stderr
    assert again.stdout == first.stdout
    libraries[0].unlink()
    libraries[0].mkdir()  # a directory in its place
    third = cli(*args, env=env)
    assert third.returncode == 0, third.stderr
    assert third.stdout == first.stdout


def test_a_cache_entry_swapped_for_another_is_rebuilt(tmp_path):
    """Another entry's library copied over one (a whole, valid library, but not the one its
    name promises): it lacks the cache key of its name, so it is rebuilt, not loaded."""
    cache = tmp_path / "cache"
    env = {**os.environ, "CATHETER_PRBM_CACHE": str(cache)}
    args = ["deflect", "--model", "prbm", "--force", "tip", "2e-3", "0", "0", "--json"]
    first = cli(*args, env=env)
    assert first.returncode == 0, first.stderr
    libraries = sorted(cache.glob("*.so"), key=lambda p: p.stat().st_size)
    assert len(libraries) >= 2, libraries
    victim, other = libraries[-1], libraries[0]  # the largest entry gets a small one's bytes
    original = victim.read_bytes()
    assert victim.stem.rpartition("_")[2].encode() in original  # its key is in it
    victim.write_bytes(other.read_bytes())
    again = cli(*args, env=env)
    assert again.returncode == 0, again.stderr
    assert again.stdout == first.stdout
    assert victim.read_bytes() != other.read_bytes()  # rebuilt
    assert victim.stem.rpartition("_")[2].encode() in victim.read_bytes()


def test_malformed_urdf_raises_config_errors_only():
    """Random mutations of a valid URDF (attributes deleted or garbled, elements removed or
    renamed): chain_from_urdf raises ConfigError, never another exception."""
    import random
    import xml.etree.ElementTree as ET

    from catheter_prbm import ConfigError, default_config
    from catheter_prbm.prbm import PrbmChain, chain_from_urdf, urdf_from_chain

    base = urdf_from_chain(
        PrbmChain.from_config(default_config(), joint=RotationVector(torsion=True))
    )
    rng = random.Random(0)
    values = ["", "x", "nan", "-1", "0", "1e999", "1 2", "0 0 0 0", "true", "1e-300"]
    for _ in range(800):
        root = ET.fromstring(base)
        for _ in range(rng.randrange(1, 4)):
            elements = list(root.iter())
            element = rng.choice(elements)
            operation = rng.randrange(5)
            if operation == 0 and element.attrib:
                del element.attrib[rng.choice(list(element.attrib))]
            elif operation == 1 and element.attrib:
                element.attrib[rng.choice(list(element.attrib))] = rng.choice(values)
            elif operation == 2:
                for parent in root.iter():
                    if element in list(parent):
                        parent.remove(element)
                        break
            elif operation == 3:
                element.text = rng.choice(values)
            else:
                element.tag = rng.choice(["joint", "link", "gazebo", "foo"])
        try:
            chain_from_urdf(ET.tostring(root, encoding="unicode"))
        except ConfigError:
            pass


@pytest.mark.parametrize(
    ("call", "message"),
    [
        (lambda c: c.solve(currents=[0.1]), "shape (1,)"),
        (lambda c: c.solve(currents=[0.1j] * 6), "complex"),
        (lambda c: c.solve(currents={"coil1": [0.1j, 0, 0]}), "real numbers"),
        (lambda c: c.solve(currents="abc"), "expected a mapping"),
        (lambda c: c.currents_for([0.01, 0, 0.05], [0, 0, 1], direction_weight=-1), "weight"),
        (
            lambda c: c.currents_for([0.01, 0, 0.05], [0, 0, 1], direction_weight=float("nan")),
            "weight",
        ),
        (lambda c: c.currents_for([0.01, 0, 0.05], limits={"coil1": True}), "limits['coil1']"),
        (lambda c: c.currents_for([0.01, 0, 0.05], limits=[1]), "limits = [1]"),
        (lambda c: c.currents_for([1j, 0, 0]), "target_tip_position"),
    ],
)
def test_catheter_arguments_are_checked(call, message):
    from catheter_prbm import Catheter, CatheterPrbmError

    with pytest.raises(CatheterPrbmError, match=re.escape(message)):
        call(Catheter())


def test_catheter_accepts_a_sequence_and_numpy_scalars():
    import numpy as np

    from catheter_prbm import Catheter

    catheter = Catheter()
    a = catheter.solve(currents=[0.1, 0, 0, 0, 0, 0]).tip_position
    b = catheter.solve(currents={"coil1": [0.1, 0, 0]}).tip_position
    np.testing.assert_array_equal(a, b)
    catheter.currents_for([0.01, 0, 0.055], limits={"coil1": np.float32(0.2)})


def test_infeasible_identify_settings_fail_at_load(tmp_path):
    cases = [
        ("[identify]\nlink_length_bounds = [0.3, 0.9]\n", "cannot sum to 1"),
        ("[identify]\nseed = 4294967296\n", "identify.seed"),
        ("[identify]\njoints = 100\n", "identify.joints"),
        (
            '[[identify.training]]\nat = "coil1"\nquantity = "force"\naxis = "x"\n'
            "start = 0.0\nstop = 1.0\nincrement = 1e-9\n",
            "load cases",
        ),
        (
            '[[identify.training]]\nat = "coil9"\nquantity = "force"\naxis = "x"\n'
            "start = 0.0\nstop = 1.0\nincrement = 0.1\n",
            "coil9",
        ),
    ]
    for extra, message in cases:
        path = tmp_path / "bad.toml"
        path.write_text(default_toml() + extra)
        assert_one_line_error(cli("deflect", "--config", path), match=message)
    text = default_toml().replace("position = 37.5e-3", "position = 22.5e-3")
    path.write_text(text)
    assert_one_line_error(cli("deflect", "--config", path), match="distinct coil positions")


def test_reach_on_the_axis_breaks_the_symmetry():
    """Zero currents are stationary for targets on the axis; the answer must not be them, and
    the JSON says how IPOPT ended and how many starts were made."""
    import json

    result = cli("reach", "0", "0", "0", "--json")
    assert result.returncode == 0, result.stderr
    document = json.loads(result.stdout)
    assert document["error"] < 0.059  # zero currents leave the tip 0.06 m from the origin
    assert any(abs(v) > 0 for values in document["currents"].values() for v in values)
    assert document["solver"]["starts"] == 5 and document["solver"]["return_status"]
    assert "closest of 5 local solutions" in result.stderr


def test_identify_with_gravity_on_the_default(tmp_path):
    """The coil weights (perpendicular to the bore by default) enter the PRBM's training loads
    as they enter the rod reference."""
    import json

    text = default_toml().replace("enabled = false", "enabled = true")
    result = identify_small(tmp_path, text, particles=12, iterations=20)
    assert result.returncode == 0, result.stderr
    validation = json.loads((tmp_path / "out" / "params.json").read_text())["validation"]
    assert validation["tip"]["position_rms"] < 2e-3  # [m]; without the weights in the PRBM: 47 mm


def test_validate_takes_the_paper_parameters_by_name_and_survives_a_closed_pipe():
    import json

    result = cli("validate", "--params", "table-iii", "--json")
    assert result.returncode == 0, result.stderr
    assert json.loads(result.stdout)["points"]["tip"]["position_rms"] > 1e-3  # Table III: 1.45 mm
    shell = subprocess.run(
        f"{COMMAND} validate --params table-iii | head -1",
        shell=True,
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert shell.returncode == 0 and "Traceback" not in shell.stderr, shell.stderr


def test_an_unusable_cache_warns_once_naming_what_runs_instead(tmp_path):
    """A cache path that cannot be a directory: the rod needs no cache (its kernels come with
    the package: no warning), the PRBM says it runs in CasADi's virtual machine (one warning),
    and both answer as with a working cache."""
    (tmp_path / "file").write_text("")
    broken = {**os.environ, "CATHETER_PRBM_CACHE": str(tmp_path / "file" / "cache")}
    working = {**os.environ, "CATHETER_PRBM_CACHE": str(tmp_path / "cache")}
    for model, fallback in (("rod", None), ("prbm", "CasADi's virtual machine")):
        args = ["deflect", "--model", model, "--force", "tip", "2e-3", "0", "0", "--json"]
        result = cli(*args, env=broken)
        assert result.returncode == 0, result.stderr
        warnings = [line for line in result.stderr.splitlines() if "failed" in line]
        if fallback is None:
            assert warnings == [], result.stderr
        else:
            assert len(warnings) == 1 and fallback in warnings[0], result.stderr
        reference = cli(*args, env=working)
        for got, want in zip(
            json.loads(result.stdout)["points"], json.loads(reference.stdout)["points"], strict=True
        ):  # the same equilibrium (to the solvers' tolerances, not to the last bit)
            error = np.abs(np.subtract(got["position"], want["position"])).max()
            assert error < 1e-12, (model, got, want)
