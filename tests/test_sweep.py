"""Design sweeps on Dask (issue 14): the sweep file, a 2 x 2 sweep on a 2-worker local cluster
against ``identify``, an interrupted sweep resumed, a failing design recorded, bad files."""

from __future__ import annotations

import csv
import json
import os
import shutil
import signal
import subprocess
import sys
import time
from importlib import resources
from pathlib import Path

import numpy as np
import pytest

from catheter_prbm import ConfigError
from catheter_prbm.config import load_config
from catheter_prbm.identify import identify
from catheter_prbm.sweep import pareto_front, parse_sweep, read_sweep, run_sweep

# A small budget: the sweep's mechanics, not the identification's accuracy, are under test.
# A small budget, and the apportioned layout alone (the sweep's mechanics, not the layout
# search, are under test here): each design identifies in a second or two.
SMALL_BUDGET = """
[identify]
layout = "apportioned"

[identify.pso]
particles = 16
iterations = 20

[identify.ipopt]
candidates = 1
max_iterations = 30
"""


@pytest.fixture
def base(tmp_path):
    text = resources.files("catheter_prbm").joinpath("data/default.toml").read_text()
    path = tmp_path / "small.toml"
    path.write_text(text + SMALL_BUDGET)
    return path


def write_sweep(tmp_path, body, base="small.toml"):
    path = tmp_path / "sweep.toml"
    path.write_text(f'base = "{base}"\n\n[sweep]\n{body}')
    return path


def run(*args):
    command = shutil.which("catheter-prbm")
    argv = [command] if command else [sys.executable, "-m", "catheter_prbm.cli"]
    return subprocess.run([*argv, *args], capture_output=True, text=True, timeout=600)


# ------------------------------------------------------------------------------------------
# the sweep file
# ------------------------------------------------------------------------------------------


def test_product_and_zip_grids_with_stable_ids(tmp_path, base):
    body = '"tube.outer_radius" = [0.5e-3, 0.6e-3]\njoints = [4, 5]\nseeds = [0, 1]\n'
    sweep = read_sweep(write_sweep(tmp_path, body))
    assert sweep.axes == ("tube.outer_radius", "joints", "seeds") and sweep.mode == "product"
    assert len(sweep.designs) == 8
    last = sweep.designs[-1]
    assert last.values == {"tube.outer_radius": 0.6e-3, "joints": 5, "seeds": 1}
    config = last.config
    assert (config.tube.outer_radius, config.identify.joints, config.identify.seed) == (
        0.6e-3,
        5,
        1,
    )
    assert config.identify.pso.iterations == 20  # the base's settings
    # ids hash the values and the base: the same file gives the same ids, another base others
    again = read_sweep(write_sweep(tmp_path, body))
    assert [d.id for d in again.designs] == [d.id for d in sweep.designs]
    assert len({d.id for d in sweep.designs}) == 8
    other = parse_sweep(f'base = "default"\n[sweep]\n{body}', "x.toml", tmp_path)
    assert not {d.id for d in other.designs} & {d.id for d in sweep.designs}
    zipped = read_sweep(write_sweep(tmp_path, 'mode = "zip"\njoints = [4, 5]\nseeds = [3, 4]\n'))
    assert [d.values for d in zipped.designs] == [
        {"joints": 4, "seeds": 3},
        {"joints": 5, "seeds": 4},
    ]


@pytest.mark.parametrize(
    ("body", "message"),
    [
        ('"tube.outer_radiu" = [0.5e-3]\n', "sweep axis 'tube.outer_radiu' = 0.0005: tube"),
        ('"tube.outer_radius" = [0.5e-3, -1.0]\n', "sweep axis 'tube.outer_radius' = -1.0"),
        ('"tube.outer_radius" = 0.5e-3\n', "expected a non-empty list"),
        ('"tube.length.x" = [1]\n', "'length' is a value, not a table"),
        ('mode = "zip"\njoints = [4, 5]\nseeds = [0]\n', "expected equal lengths"),
        ('mode = "grid"\njoints = [4]\n', "sweep.mode = 'grid'"),
        ("joints = [4, 4]\n", "design 2 (joints = 4) repeats design 1"),
        ("joints = [0]\n", "sweep axis 'joints' = 0"),
        ("", "[sweep] is missing or empty"),
        ('joints = [4]\n"identify.joints" = [6]\n', "axes 'joints' and 'identify.joints'"),
        ('mode = "zip"\nseeds = ' + str(list(range(10001))) + "\n", "10001 designs"),
    ],
)
def test_bad_sweep_files_name_the_fault(tmp_path, base, body, message):
    with pytest.raises(ConfigError, match=None) as caught:
        read_sweep(write_sweep(tmp_path, body))
    assert message in str(caught.value)


def test_a_bad_sweep_file_exits_2_with_one_line(tmp_path, base):
    path = write_sweep(tmp_path, '"coils.coil3.position" = [0.03]\n')
    result = run("sweep", str(path), "--out", str(tmp_path / "out"))
    assert result.returncode == 2
    lines = result.stderr.strip().splitlines()
    assert len(lines) == 1 and "sweep axis 'coils.coil3.position'" in lines[0], result.stderr
    assert "Traceback" not in result.stderr and not (tmp_path / "out").exists()
    missing = run("sweep", str(tmp_path / "none.toml"), "--out", str(tmp_path / "out"))
    assert missing.returncode == 2 and "cannot be read" in missing.stderr


def test_a_bad_base_is_named_as_the_base(tmp_path):
    (tmp_path / "bad.toml").write_text("[tubez]\nlength = 0.06\n")
    with pytest.raises(ConfigError, match=r"sweep\.toml: base: "):
        read_sweep(write_sweep(tmp_path, "seeds = [0]\n", base="bad.toml"))


def test_an_unreachable_scheduler_exits_2_with_one_line(tmp_path, base):
    path = write_sweep(tmp_path, "seeds = [0]\n")
    out = tmp_path / "out"
    result = run("sweep", str(path), "--out", str(out), "--scheduler", "tcp://127.0.0.1:9")
    assert result.returncode == 2, result.stderr
    lines = result.stderr.strip().splitlines()
    assert "--scheduler 'tcp://127.0.0.1:9': cannot connect" in lines[-1]
    assert "Traceback" not in result.stderr and not out.exists()
    both = run("sweep", str(path), "--out", str(out), "--scheduler", "x:1", "--workers", "2")
    assert both.returncode == 2 and "--workers: for the local cluster only" in both.stderr


def test_rows_of_another_sweep_keep_their_columns(tmp_path, base):
    from catheter_prbm.sweep import results_csv

    sweep = read_sweep(write_sweep(tmp_path, "seeds = [0]\n"))
    rows = {
        sweep.designs[0].id: {"id": sweep.designs[0].id, "status": "done", "axis:seeds": 0},
        "dother": {"id": "dother", "status": "done", "axis:joints": 6},
    }
    header, *lines = list(csv.reader(results_csv(sweep, rows).splitlines()))
    assert header[:4] == ["id", "status", "axis:seeds", "axis:joints"]
    assert lines[1][:4] == ["dother", "done", "", "6"]


def test_pareto_front():
    points = [(4, 0.3), (6, 0.1), (6, 0.2), (8, 0.15), (8, 0.05), (10, 0.05)]
    assert pareto_front(points) == [(4, 0.3), (6, 0.1), (8, 0.05)]


# ------------------------------------------------------------------------------------------
# running
# ------------------------------------------------------------------------------------------


def test_a_2x2_sweep_on_2_workers_gives_the_parameters_of_identify(tmp_path, base):
    sweep = read_sweep(
        write_sweep(tmp_path, 'seeds = [0, 1]\n"identify.bound_width" = [0.3, 0.2]\n')
    )
    out = tmp_path / "out"
    result = run_sweep(sweep, out, workers=2, progress=False)
    assert result.ran == 4 and not result.failed
    workers = {row["worker"] for row in result.rows.values()}
    assert len(workers) == 2  # both workers took designs
    rows = list(csv.DictReader((out / "results.csv").open()))
    assert [row["id"] for row in rows] == [d.id for d in sweep.designs]
    assert (out / "summary.png").stat().st_size > 0
    for design in sweep.designs:
        config = design.config
        expected = identify(config, seed=config.identify.seed)
        document = json.loads((out / "designs" / design.id / "params.json").read_text())
        # the same parameters to what the identification determines (a worker process may
        # differ from this one in the last bits; with the small settings here IPOPT does not
        # always converge, so not to the 1e-5 of a default run)
        for key in ("link_lengths", "stiffness"):
            got, want = document[key], list(getattr(expected.parameters, key))
            np.testing.assert_allclose(got, want, rtol=1e-4, atol=0)
        row = result.rows[design.id]
        lengths = [float(v) for v in row["link_lengths"].split()]
        np.testing.assert_allclose(lengths, document["link_lengths"], rtol=1e-15, atol=0)
        assert float(row["tip_position_rms"]) > 0


def test_an_interrupted_sweep_resumes_and_a_failing_design_is_recorded(tmp_path, base):
    """E = 1e6 Pa makes the rod reference fail (the tube curls up): those designs are recorded
    as failed while the others complete; SIGTERM after the first rows, then the same command
    finishes the rest without redoing what was done."""
    path = write_sweep(tmp_path, 'seeds = [0, 1, 2]\n"tube.youngs_modulus" = [3.5e8, 1e6]\n')
    out = tmp_path / "out"
    command = shutil.which("catheter-prbm") or "catheter-prbm"
    args = [command, "sweep", str(path), "--out", str(out), "--workers", "1"]
    process = subprocess.Popen(args, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    results = out / "results.csv"
    deadline = time.monotonic() + 300
    first: list[dict[str, str]] = []
    while time.monotonic() < deadline and process.poll() is None:
        if results.exists():
            first = list(csv.DictReader(results.open()))
            if sum(row["status"] == "done" for row in first) >= 1 and len(first) >= 2:
                break
        time.sleep(0.2)
    assert process.poll() is None, "the sweep ended before it could be interrupted"
    process.send_signal(signal.SIGTERM)
    process.communicate(timeout=120)
    first = list(csv.DictReader(results.open()))  # as it was left
    assert 2 <= len(first) < 6
    done_before = {row["id"]: row for row in first if row["status"] == "done"}
    assert done_before

    # a design directory without its params.json (emptied by hand) is not done
    emptied = next(iter(done_before))
    for item in (out / "designs" / emptied).iterdir():
        item.unlink()
    del done_before[emptied]
    result = run("sweep", str(path), "--out", str(out), "--workers", "1")
    assert result.returncode == 0, result.stderr
    rows = {row["id"]: row for row in csv.DictReader(results.open())}
    assert len(rows) == 6
    for identifier, row in done_before.items():  # not redone: the same row, the same outputs
        assert rows[identifier] == row
    done = [row for row in rows.values() if row["status"] == "done"]
    failed = [row for row in rows.values() if row["status"] == "failed"]
    assert len(done) == 3 and len(failed) == 3
    assert all(row["axis:tube.youngs_modulus"] == "1000000.0" for row in failed)
    assert all("Jacobi fields overflowed" in row["error"] for row in failed)
    assert f"{len(done_before)} from an earlier run" in result.stdout
    assert "3 failed" in result.stdout
    for row in done:
        assert (out / "designs" / row["id"] / "params.json").is_file()


def test_the_base_may_be_the_embedded_catheter(tmp_path):
    sweep = parse_sweep("[sweep]\njoints = [4]\n", "s.toml", tmp_path)
    assert sweep.designs[0].config == load_config(None)


@pytest.mark.parametrize("delay", [0.0, 0.2, 0.4, 0.6, 0.8, 1.0, 1.3, 1.6])
def test_a_ctrl_c_while_the_local_cluster_starts_ends_with_one_line(tmp_path, base, delay):
    """SIGINT at moments of the local cluster's start (about a second after the first line):
    exit 130 with the interrupted line last, no traceback (Dask's exit hook could not close
    workers that were interrupted half started), and no results file."""
    path = write_sweep(tmp_path, "seeds = [0, 1]\n")
    out = tmp_path / "out"
    command = shutil.which("catheter-prbm", path=os.path.dirname(sys.executable))
    process = subprocess.Popen(
        [command or "catheter-prbm", "sweep", str(path), "--out", str(out)],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    assert process.stderr is not None
    first = process.stderr.readline()
    assert "local cluster" in first, first
    time.sleep(delay)
    process.send_signal(signal.SIGINT)
    _, stderr = process.communicate(timeout=120)
    stderr = first + stderr
    lines = [line for line in stderr.replace("\r", "\n").splitlines() if "design/s" not in line]
    assert "Traceback" not in stderr, (delay, stderr)
    if process.returncode == 0:  # done before the signal (a fast machine)
        return
    assert process.returncode == 130, (delay, process.returncode, stderr)
    assert [line for line in lines if line.strip()][-1] == (
        "catheter-prbm: interrupted; outputs left as they were"
    ), (delay, stderr)


def _start(argv, log):
    """A background process of the venv's ``dask`` command (its own process group)."""
    dask = shutil.which("dask") or str(Path(sys.executable).with_name("dask"))
    return subprocess.Popen(
        [dask, *argv], stdout=log, stderr=subprocess.STDOUT, start_new_session=True
    )


def test_a_sweep_on_a_loopback_dask_cluster_gives_the_rows_of_the_local_one(tmp_path, base):
    """docs/sweeps.md's cluster commands on 127.0.0.1: `dask scheduler`, two `dask worker`
    processes, `catheter-prbm sweep --scheduler`; every row as the local cluster's (the same
    machine: the same identification, to the bit)."""
    from distributed import Client

    sweep = write_sweep(tmp_path, "seeds = [0, 1]\n")
    scheduler_file = tmp_path / "scheduler.json"
    log = (tmp_path / "dask.log").open("w")
    processes = [
        _start(
            [
                "scheduler",
                "--host",
                "127.0.0.1",
                "--port",
                "0",
                "--no-dashboard",
                "--scheduler-file",
                str(scheduler_file),
            ],
            log,
        )
    ]
    try:
        deadline = time.monotonic() + 60
        while not scheduler_file.exists() and time.monotonic() < deadline:
            time.sleep(0.2)
        assert scheduler_file.exists(), (tmp_path / "dask.log").read_text()
        address = json.loads(scheduler_file.read_text())["address"]
        assert address.startswith("tcp://127.0.0.1:")
        for _ in range(2):
            processes.append(
                _start(
                    ["worker", address, "--nthreads", "1", "--no-dashboard", "--host", "127.0.0.1"],
                    log,
                )
            )
        with Client(address, timeout=60) as client:
            client.wait_for_workers(2, timeout=120)
        remote = run(
            "sweep", str(sweep), "--out", str(tmp_path / "cluster"), "--scheduler", address
        )
        assert remote.returncode == 0, remote.stderr
    finally:
        for process in processes:
            try:
                os.killpg(process.pid, signal.SIGTERM)
            except ProcessLookupError:
                pass
        for process in processes:
            process.wait(timeout=60)
        log.close()
    local = run("sweep", str(sweep), "--out", str(tmp_path / "local"), "--workers", "2")
    assert local.returncode == 0, local.stderr

    def rows(directory):
        with (tmp_path / directory / "results.csv").open() as stream:
            return {
                row["id"]: {k: v for k, v in row.items() if k not in ("seconds", "worker")}
                for row in csv.DictReader(stream)
            }

    cluster_rows, local_rows = rows("cluster"), rows("local")
    assert len(cluster_rows) == 2 and cluster_rows == local_rows
    workers = {
        row["worker"] for row in csv.DictReader((tmp_path / "cluster" / "results.csv").open())
    }
    assert all("127.0.0.1" in worker for worker in workers)


def test_light_outputs_write_params_alone_and_rows_carry_the_workspace(tmp_path, base):
    """--outputs light: each design's directory holds params.json only; its row holds the
    workspace figures beside the validation errors, as the workspace of its parameters gives
    them."""
    from catheter_prbm import Catheter
    from catheter_prbm.prbm import load_params
    from catheter_prbm.sweep import WORKSPACE_COLUMNS
    from catheter_prbm.workspace import workspace

    sweep = read_sweep(write_sweep(tmp_path, '"coils.coil2.position" = [0.039]\n'))
    out = tmp_path / "out"
    result = run_sweep(sweep, out, workers=1, progress=False, outputs="light")
    assert result.ran == 1 and not result.failed
    (design,) = sweep.designs
    assert sorted(p.name for p in (out / "designs" / design.id).iterdir()) == ["params.json"]
    (row,) = csv.DictReader((out / "results.csv").open())
    parameters, topology = load_params(out / "designs" / design.id / "params.json")
    expected = workspace(Catheter(design.config, parameters, topology)).figures
    for key in (*WORKSPACE_COLUMNS, "rod_error_max"):
        assert float(row[f"workspace_{key}"]) == pytest.approx(expected[key], rel=1e-9), key
    assert float(row["tip_position_rms"]) > 0
    assert (out / "summary.png").stat().st_size > 0
    with pytest.raises(ConfigError, match="--outputs"):
        run_sweep(sweep, tmp_path / "other", outputs="none")
