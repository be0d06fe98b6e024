"""Hardening (issue 10): interrupts, output paths, unreadable inputs, limits, bad API arguments,
remote branches. Every user error ends in one stderr line, exit status 2, no traceback."""

import os
import shutil
import signal
import subprocess
import sys
import time

import pytest

COMMAND = shutil.which("catheter-prbm") or sys.executable + " -m catheter_prbm.cli"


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
