"""A look at the tube: the deflected centreline in 3D with the coils and the loads.

``deflect --plot FILE.png`` and ``reach --plot FILE.png`` draw with :func:`plot_deflection`:
the centreline (the rod's, sampled every L / 120, or the PRBM's links through its joints),
for ``--model prbm --compare`` the rod under the same loads alongside, the coils as markers,
the applied loads as arrows at their points (forces and moments, world frame, each kind scaled
to its largest), axes in mm with equal aspect, and a legend. The figure is
:data:`FIGURE_PIXELS` (width, height) at :data:`DPI` and is written whole or not at all.
"""

from __future__ import annotations

import io
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from ._io import write_bytes_atomic
from .config import CatheterConfig

FIGURE_PIXELS = (1200, 900)
DPI = 150
_ROD_SAMPLES = 121


def centreline(solution: Any, config: CatheterConfig) -> np.ndarray:
    """Points of a solution's centreline [m], shape (M, 3): the rod sampled every L / 120, or
    a PRBM's base, joints and tip (its links are straight)."""
    if hasattr(solution, "chain"):  # PrbmSolution
        from .prbm.pinocchio_view import PinocchioChain

        joints = PinocchioChain(solution.chain).joint_positions(solution.angles)
        return np.vstack([np.zeros(3), joints, solution.position(config.length)])
    return solution.positions(np.linspace(0.0, config.length, _ROD_SAMPLES))


def plot_deflection(
    path: str | Path,
    config: CatheterConfig,
    curves: Sequence[tuple[str, Any]],
    wrenches: Sequence[dict[str, Any]] = (),
    title: str = "",
    target: Sequence[float] | None = None,
) -> Any:
    """Draw solutions and loads and write the PNG; returns the matplotlib figure.

    Parameters
    ----------
    path : str or Path
        PNG file to write.
    config : CatheterConfig
        The catheter (length, coil positions).
    curves : sequence of (label, solution)
        Solutions (``RodSolution`` or ``PrbmSolution``) to draw; the first one places the coils
        and loads.
    wrenches : sequence of dict
        Applied loads as world wrenches, ``{"s", "name", "force", "moment"}`` [m, -, N, N m]
        (:func:`catheter_prbm.actuation.world_wrenches`).
    title : str
        Figure title.
    target : sequence of 3 float, optional
        A tip target [m] (``reach``): drawn as a star, with the remaining miss from the first
        solution's tip as a dotted line.
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    width, height = FIGURE_PIXELS
    figure = plt.figure(figsize=(width / DPI, height / DPI), dpi=DPI)
    axes = figure.add_subplot(projection="3d")
    drawn = [np.zeros((1, 3))]
    if target is not None:
        goal = np.asarray(target, dtype=float)
        tip = np.asarray(curves[0][1].position(config.length), dtype=float)
        miss = float(np.linalg.norm(tip - goal))
        axes.scatter(
            *(1e3 * goal),
            s=140,
            marker="*",
            c="tab:purple",
            depthshade=False,
            label=f"target (miss {1e3 * miss:.3g} mm)",
        )
        axes.plot(*(1e3 * np.vstack([tip, goal]).T), ":", color="tab:purple", lw=1.5)
        drawn.append(goal[None])
    styles = ({"color": "tab:blue", "lw": 2.0}, {"color": "tab:gray", "lw": 1.5, "ls": "--"})
    for index, (label, solution) in enumerate(curves):
        points = centreline(solution, config)
        style = styles[min(index, len(styles) - 1)]
        marker = "o" if hasattr(solution, "chain") else None
        mm = 1e3 * points
        axes.plot(mm[:, 0], mm[:, 1], mm[:, 2], label=label, marker=marker, ms=3, **style)
        drawn.append(points)
    first = curves[0][1]
    coils = [name for name in config.named_points if name != "tip"]
    if coils:
        where = 1e3 * np.array([first.position(name) for name in coils])
        axes.scatter(
            where[:, 0],
            where[:, 1],
            where[:, 2],
            s=60,
            c="tab:orange",
            label="coils",
            depthshade=False,
        )
    scale = 0.25 * config.length
    for key, colour in (("force", "tab:red"), ("moment", "tab:green")):
        vectors = [np.asarray(w[key], dtype=float) for w in wrenches]
        largest = max((float(np.linalg.norm(v)) for v in vectors), default=0.0)
        if largest == 0.0:
            continue
        labelled = False
        for wrench, vector in zip(wrenches, vectors, strict=True):
            if not np.any(vector):
                continue
            origin = first.position(float(wrench["s"]))
            arrow = scale * vector / largest
            drawn.append(np.array([origin + arrow]))
            axes.quiver(
                *(1e3 * origin),
                *(1e3 * arrow),
                color=colour,
                arrow_length_ratio=0.2,
                label=None
                if labelled
                else f"{key}s (largest {largest:.3g} {'N' if key == 'force' else 'N m'})",
            )
            labelled = True
    return _finish(path, figure, axes, 1e3 * np.vstack(drawn), title)


def plot_workspace(path: str | Path, config: CatheterConfig, result: Any, title: str = "") -> Any:
    """Draw a design's reachable tip positions in 3D with the straight tube and write the PNG;
    returns the matplotlib figure.

    Parameters
    ----------
    path : str or Path
        PNG file to write.
    config : CatheterConfig
        The catheter (length, coil positions).
    result : catheter_prbm.workspace.Workspace
        The sampled workspace: its tips are drawn as points coloured by the tip's bend angle,
        the samples compared with the rod as rings.
    title : str
        Figure title.
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    width, height = FIGURE_PIXELS
    figure = plt.figure(figsize=(width / DPI, height / DPI), dpi=DPI)
    axes = figure.add_subplot(projection="3d")
    tips = 1e3 * result.tips[result.converged]
    bend = np.degrees(np.arccos(np.clip(result.directions[result.converged, 2], -1.0, 1.0)))
    cloud = axes.scatter(
        tips[:, 0],
        tips[:, 1],
        tips[:, 2],
        c=bend,
        cmap="viridis",
        s=2,
        alpha=0.6,
        label=f"reachable tip positions ({len(tips)})",
    )
    figure.colorbar(cloud, ax=axes, shrink=0.6, pad=0.1, label="tip bend angle [deg]")
    length = 1e3 * config.length
    axes.plot([0, 0], [0, 0], [0, length], color="tab:blue", lw=2.5, label="straight tube")
    coils = [s for name, s in config.named_points.items() if name != "tip"]
    axes.scatter(
        [0] * len(coils),
        [0] * len(coils),
        1e3 * np.asarray(coils),
        s=50,
        c="tab:orange",
        label="coils (straight)",
        depthshade=False,
    )
    if len(result.rod_cases):
        rod = 1e3 * result.tips[result.rod_cases]
        axes.scatter(
            rod[:, 0],
            rod[:, 1],
            rod[:, 2],
            s=40,
            facecolors="none",
            edgecolors="tab:red",
            label="compared with the rod",
            depthshade=False,
        )
    everything = np.vstack([tips, [[0, 0, 0], [0, 0, length]]])
    return _finish(path, figure, axes, everything, title)


def _finish(path: str | Path, figure: Any, axes: Any, cloud_mm: np.ndarray, title: str) -> Any:
    """Equal axes around the drawn points ``cloud_mm`` (M, 3) [mm], labels, legend and title;
    the PNG written whole; the figure closed and returned."""
    import matplotlib.pyplot as plt

    centre = 0.5 * (cloud_mm.max(axis=0) + cloud_mm.min(axis=0))
    half = max(0.5 * float((cloud_mm.max(axis=0) - cloud_mm.min(axis=0)).max()), 1.0)
    for setter, c in zip((axes.set_xlim, axes.set_ylim, axes.set_zlim), centre, strict=True):
        setter(c - half, c + half)
    axes.set_box_aspect((1.0, 1.0, 1.0))
    axes.set_xlabel("x [mm]")
    axes.set_ylabel("y [mm]")
    axes.set_zlabel("z [mm]")
    axes.legend(loc="upper left", fontsize=8)
    if title:
        axes.set_title(title, fontsize=10)
    buffer = io.BytesIO()
    figure.savefig(buffer, format="png", dpi=DPI)
    plt.close(figure)
    write_bytes_atomic(path, buffer.getvalue(), "plot")
    return figure
