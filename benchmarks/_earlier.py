"""The ``src`` tree of an earlier commit, for benchmarks that time it against this one."""

from __future__ import annotations

import io
import subprocess
import tarfile
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def earlier_source(revision: str, directory: Path) -> Path:
    """Extract ``src`` of ``revision`` (``git archive``) into ``directory``/before and return
    the path of its ``src``."""
    archive = subprocess.run(
        ["git", "-C", str(ROOT), "archive", revision, "src"], check=True, capture_output=True
    ).stdout
    with tarfile.open(fileobj=io.BytesIO(archive)) as tar:
        tar.extractall(directory / "before", filter="data")
    return directory / "before" / "src"
