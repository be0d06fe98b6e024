"""Compile kernels in a background process while the command starts its work.

A first run compiles the PRBM statics' C (seconds per chain structure; the rod's kernels are
built when the package is installed). The command's own process compiles what it needs first;
this process, on the other core, compiles what comes next into the same cache: for
``identify`` and ``validate`` the spatial statics the validation uses. Each process then finds
the other's work in the cache (written whole; a lock per library makes the second process wait
for the first's compile instead of repeating it), so the warm-up only ever saves time. On a
warm cache the process only loads and exits (~2 s of the other core).

Run as ``python -m catheter_prbm._warmup --parent PID [--config FILE] validation``; it dies
with its parent (Linux ``PR_SET_PDEATHSIG``) and prints nothing.
"""

from __future__ import annotations

import argparse
import contextlib
import ctypes
import os
import platform
import signal
import subprocess
import sys
import threading
from collections.abc import Callable, Iterator

# Seconds into a call after which a compile in progress is announced.
NOTICE_AFTER = 3.0
# What the warm-up can compile.
_PARTS = ("validation",)


def start(config: str | None, parts: list[str]) -> subprocess.Popen[bytes] | None:
    """Start the warm-up of ``parts`` (``"validation"``; others are ignored) in the
    background; None if there is nothing to do or it cannot be started (the command then
    compiles everything itself). ``CATHETER_PRBM_WARMUP=0`` turns it off."""
    if os.environ.get("CATHETER_PRBM_WARMUP", "1") == "0":
        return None
    parts = [part for part in parts if part in _PARTS]
    if not parts:
        return None
    command = [sys.executable, "-m", "catheter_prbm._warmup", "--parent", str(os.getpid())]
    if config is not None:
        command += ["--config", str(config)]
    try:
        return subprocess.Popen(
            [*command, *parts],
            stdin=subprocess.DEVNULL,
            stdout=subprocess.DEVNULL,
            stderr=subprocess.DEVNULL,
        )
    except OSError:
        return None


def _compiling() -> bool:
    """Whether this process compiles C now (or waits for another process's compile of a
    library it needs)."""
    from .prbm._compile import compiling

    return compiling()


@contextlib.contextmanager
def compile_notice(
    say: Callable[[str], None], compiling: Callable[[], bool] = _compiling
) -> Iterator[None]:
    """Say once, if the block is still running after :data:`NOTICE_AFTER` seconds and a compile
    is in progress then, that the first run compiles kernels (and that they are cached)."""

    def notice() -> None:
        if compiling():
            say(
                "first run: compiling the PRBM kernels (C: seconds, part of it in a background "
                "process); later runs load them from the cache"
            )

    timer = threading.Timer(NOTICE_AFTER, notice)
    timer.daemon = True
    timer.start()
    try:
        yield
    finally:
        timer.cancel()


def _die_with_parent(parent: int) -> None:
    if platform.system() == "Linux":
        ctypes.CDLL(None, use_errno=True).prctl(1, signal.SIGTERM)  # PR_SET_PDEATHSIG
    if os.getppid() != parent:
        sys.exit(0)


def _validation(config) -> None:  # type: ignore[no-untyped-def]
    """The PRBM statics ``validate`` builds: the spatial chain (world loads) and the actuated
    catheter (torsion, coil dipoles), with both joint models (the report compares them)."""
    from .identify.plan import initial_parameters, topology_for
    from .prbm import PrbmChain, statics_for

    n = config.identify.joints
    topology = topology_for(config, n)
    parameters = initial_parameters(config, topology, n)
    for torsion, layout in ((False, "world"), (True, "magnetic")):
        for joint_type in ("rotation-vector", "gimbal"):
            chain = PrbmChain.from_config(
                config,
                parameters,
                spatial=True,
                torsion=torsion,
                topology=topology,
                joint_type=joint_type,
            )
            statics_for(chain).kernel(layout)


def main() -> None:
    parser = argparse.ArgumentParser(prog="python -m catheter_prbm._warmup")
    parser.add_argument("--parent", type=int, required=True)
    parser.add_argument("--config")
    parser.add_argument("parts", nargs="+", choices=_PARTS)
    args = parser.parse_args()
    _die_with_parent(args.parent)
    from .config import load_config

    config = load_config(args.config)
    for part in args.parts:
        try:
            {"validation": _validation}[part](config)
        except Exception:  # a warm-up failure only costs the time it would have saved
            pass


if __name__ == "__main__":
    main()
