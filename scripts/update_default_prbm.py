"""Regenerate the default catheter's identified PRBM files from the default run.

Run: ``python scripts/update_default_prbm.py``. It runs ``catheter-prbm identify`` (embedded
default catheter, default seed) and copies its outputs to:

- ``urdf/catheter_prbm.urdf`` (spatial chain) and ``urdf/catheter_prbm.params.json``, and the
  packaged copy ``src/catheter_prbm/data/default_params.json``;
- the packaged model files ``src/catheter_prbm/data/catheter_prbm.urdf`` and ``.xml``
  (:mod:`catheter_prbm.descriptions`);
- ``docs/figures/identify_shapes.png``, ``identify_errors.png``, ``identify_azimuth.png`` and
  ``docs/default_report.md`` (the run's report, figure links pointing at docs/figures).

Tests keep the URDF in sync with the params file and the params file with a fresh default run.
"""

from __future__ import annotations

import shutil
import sys
import tempfile
from pathlib import Path

from catheter_prbm.cli import main

ROOT = Path(__file__).resolve().parents[1]


def run() -> int:
    with tempfile.TemporaryDirectory() as scratch:
        out = Path(scratch) / "run"
        status = main(["identify", "--out", str(out)])
        if status:
            return status
        shutil.copyfile(out / "prbm.urdf", ROOT / "urdf" / "catheter_prbm.urdf")
        shutil.copyfile(out / "params.json", ROOT / "urdf" / "catheter_prbm.params.json")
        # the packaged copy: Catheter() and `catheter-prbm reach` use it by default
        shutil.copyfile(
            out / "params.json", ROOT / "src" / "catheter_prbm" / "data" / "default_params.json"
        )
        from catheter_prbm import descriptions

        urdf, mjcf = descriptions.generate()
        data = ROOT / "src" / "catheter_prbm" / "data"
        (data / "catheter_prbm.urdf").write_text(urdf)
        (data / "catheter_prbm.xml").write_text(mjcf)
        figures = ROOT / "docs" / "figures"
        shutil.copyfile(out / "shapes.png", figures / "identify_shapes.png")
        shutil.copyfile(out / "errors.png", figures / "identify_errors.png")
        shutil.copyfile(out / "azimuth.png", figures / "identify_azimuth.png")
        report = (out / "report.md").read_text()
        report = report.replace("(shapes.png)", "(figures/identify_shapes.png)")
        report = report.replace("(errors.png)", "(figures/identify_errors.png)")
        report = report.replace("(azimuth.png)", "(figures/identify_azimuth.png)")
        (ROOT / "docs" / "default_report.md").write_text(report)
    return 0


if __name__ == "__main__":
    sys.exit(run())
