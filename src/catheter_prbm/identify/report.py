"""Outputs of ``catheter-prbm identify``: params.json, the spatial URDF, a Markdown report and
figures, all written into a staging directory first and moved into place only when every file
is complete (never a half-written output)."""

from __future__ import annotations

import csv
import io
import json
from pathlib import Path
from typing import Any, cast

import numpy as np

from .._io import write_directory
from ..config import CatheterConfig
from ..errors import ConvergenceError
from ..loads import PointLoad
from ..prbm import PrbmChain, PrbmModel, PrbmParameters, params_to_dict, urdf_from_chain
from ..prbm.joints import RotationVector, joint_named
from ..rod import RodModel
from .algorithm import Identification, LayoutChoice
from .data import DataResiduals, Residual, data_residuals
from .stage import REGULARISATION_STEPS
from .validate import (
    PAPER_TABLE_V,
    PlaneSweep,
    Validation,
    validate_currents,
    validate_planes,
)


def searched(choice: LayoutChoice) -> str:
    """How many layouts a layout search screened and ran in full, in words (the report's and
    the CLI's summary)."""
    if not choice.trials:
        return f"every layout run in full: {len(choice.full)}"
    return f"{len(choice.trials)} layouts screened, {len(choice.full)} run in full"


def _ipopt_status(item: dict[str, object]) -> str:
    """One IPOPT run's status for the report, in words, with its iteration count."""
    status = str(item.get("return_status"))
    count = item.get("iter_count", "?")
    usable = item.get("usable", "usable")
    if usable != "usable":
        return f"set aside, {usable} ({count})"
    weight = item.get("regularisation")
    if status == "Solve_Succeeded" and weight not in (None, REGULARISATION_STEPS[0]):
        return f"converged ({count}, anchor weight {weight:g})"
    if status == "Solve_Succeeded":
        return f"converged ({count})"
    if status == "Maximum_Iterations_Exceeded":
        return f"iteration limit ({count})"
    return f"{status} ({count})"


def _valley_lines(result: Identification) -> list[str]:
    """The flat-valley probe of every stage, for the report."""
    lines = [
        "Parameters the objective leaves undetermined: IPOPT is run again from each stage's "
        "result with the anchor term moved from the evenly spaced chain to the middle of the "
        "stage's bounds; a parameter that moves by more than 1e-5 relative lies in a flat "
        "valley of the objective, and is listed with both values (a lower bound on the "
        "valley's extent).",
        "",
    ]
    for stage in result.stages:
        valley = stage.valley
        moved = valley.get("parameters")
        weight = valley.get("weight")
        anchor = f" (anchor weight {weight:g})" if isinstance(weight, float) else ""
        if not isinstance(moved, dict):
            lines.append(f"- {stage.point}: not probed, {valley.get('reason', 'no result')}")
        elif not moved:
            lines.append(f"- {stage.point}: every parameter determined to 1e-5 relative{anchor}")
        else:
            ranges = ", ".join(
                f"{name} {low:.5g} to {high:.5g}" for name, (low, high) in moved.items()
            )
            objective = cast(list, valley.get("objective", [float("nan")] * 2))
            lines.append(
                f"- {stage.point}: flat valley{anchor}, {ranges} (objective {objective[0]:.8g} "
                f"and {objective[1]:.8g})"
            )
    return lines


def params_document(
    result: Identification, validation: Validation, baseline: Validation | None
) -> dict[str, Any]:
    """The params.json content: parameters (normalised and physical), objective values per
    stage, validation metrics, and the settings."""
    extra = {
        "source": "catheter-prbm identify",
        "seed": result.seed,
        # (2a) on the rod reference, or J of the measured data (identify --data)
        "objective_2a" if result.data is None else "objective_data": {
            stage.point: {"pso": stage.pso_objective, "final": stage.objective}
            for stage in result.stages
        },
        # each stage's IPOPT runs and its flat-valley probe (docs/identification.md)
        "stages": {
            stage.point: {
                "ipopt": [
                    {
                        "status": str(item.get("return_status")),
                        "converged": bool(item.get("converged")),
                        "iterations": item.get("iter_count"),
                    }
                    for item in stage.ipopt
                ],
                "valley": stage.valley,
            }
            for stage in result.stages
        },
        "validation": validation.metrics(),
        "baseline_table_iii_validation": None if baseline is None else baseline.metrics(),
        "settings": result.settings,
        "layout": layout_document(result),
        "seconds": result.seconds,
    }
    if result.data is not None:
        extra["scales"] = dict(result.scales)  # the data fit's (empty: none fitted)
    return params_to_dict(result.chain, extra)


def layout_document(result: Identification) -> dict[str, Any]:
    """How the layout was chosen, for params.json: the rule, the joints per interval, every
    screened layout with its (2a), and the full runs."""
    choice = result.layout
    key = "objective_2a" if result.data is None else "objective_data"
    picked = "selection_2a_l1" if result.data is None else "selection_data"

    def selected(values: dict[tuple[int, ...], float], layout: tuple[int, ...]) -> dict[str, float]:
        return {picked: values[layout]} if layout in values else {}

    return {
        "mode": choice.mode,
        "joints_per_interval": list(choice.layout),
        "screened": [
            {
                "layout": list(t.layout),
                key: t.objective,
                **selected(choice.screened_selection, t.layout),
                "step": t.step,
            }
            for t in choice.trials
        ],
        "full": [
            {"layout": list(k), key: v, **selected(choice.selection, k)}
            for k, v in choice.full.items()
        ],
        "seconds": choice.seconds,
    }


def _objective_line(result: Identification) -> str:
    """The plan's norm and weights (or the data fit's loss), as identified."""
    if result.data is not None:
        spec = result.data.spec
        loss = (
            f"Huber's (quadratic up to {spec.huber_threshold:g} sigmas)"
            if spec.loss == "huber"
            else "the squared residual (l2)"
        )
        stages = ", ".join(stage.point for stage in result.stages)
        model = " and the rod reference under the training loads" if _with_model(result) else ""
        return (
            f"Objective: the measured experiments of `{result.data.source}`{model}, J = "
            f"sqrt(2 sum rho(r)) over residuals r in sigmas with rho {loss}; stages {stages}."
        )
    norm = result.settings["objective_norm"]
    subproblems = cast(list[dict[str, object]], result.settings["subproblems"])
    plan = "; ".join(
        f"{item['point']} alpha {item['alpha']} beta {item['beta']}" for item in subproblems
    )
    squares = " (root of the sum of squares)" if norm == "l2" else ""
    return f"Objective: (2a) in the {norm} norm{squares}; subproblems {plan}."


def _with_model(result: Identification) -> bool:
    data = cast(dict[str, object], result.settings.get("data", {}))
    return bool(data.get("with_model"))


def data_markdown(result: Identification, residuals: DataResiduals) -> str:
    """The report's section on the measured data: the scales identified, residuals per point,
    the outliers, and every experiment's residuals."""
    assert result.data is not None
    spec = result.data.spec
    fitted = ", ".join(f"{name} = {value:.4f}" for name, value in result.scales.items())
    fitted = fitted or "none (moments and E as configured)"
    lines = [
        "## Measured data",
        "",
        f"{result.data.measured_count} measured experiments from `{result.data.source}`"
        + (" with the rod reference under the training loads" if _with_model(result) else "")
        + f"; loss {spec.loss}. Scales identified: {fitted}."
        + f" Experiments without a stable PRBM equilibrium: {residuals.failed or 'none'}.",
        "",
        f"Residuals of the identified PRBM (outliers: beyond {residuals.threshold:g} sigmas):",
        "",
        "| point | measured | count | RMS | RMS of inliers | RMS [sigmas] | outliers |",
        "|---|---|---|---|---|---|---|",
    ]
    for (point, kind), row in residuals.summary().items():
        scale, unit = (1e3, "mm") if kind == "position" else (1e3, "mrad")
        lines.append(
            f"| {point} | {kind} | {row['count']:g} | {scale * row['rms']:.4f} {unit} | "
            f"{scale * row['rms_inliers']:.4f} {unit} | {row['rms_sigmas']:.3g} | "
            f"{row['outliers']:g} |"
        )
    outliers = residuals.outliers()
    lines += ["", f"Outliers flagged: {len(outliers)}.", ""]
    if outliers:
        lines += [
            "| experiment | row | point | measured | residual | sigmas |",
            "|---|---|---|---|---|---|",
        ]
        for item in outliers:
            unit = "mm" if item.kind == "position" else "mrad"
            lines.append(
                f"| {_cell(item.experiment)} | {item.row} | {item.point} | {item.kind} | "
                f"{1e3 * item.residual:.3f} {unit} | {item.sigmas:.1f} |"
            )
        lines.append("")
    points = list(dict.fromkeys(item.point for item in residuals.items))
    lines += [
        "Residual per experiment and point (position [mm] / tangent [mrad]; * an outlier):",
        "",
        "| experiment | " + " | ".join(points) + " |",
        "|---|" + "---|" * len(points),
    ]
    by_experiment: dict[str, dict[tuple[str, str], Residual]] = {}
    for item in residuals.items:
        by_experiment.setdefault(item.experiment, {})[(item.point, item.kind)] = item
    for name, found in by_experiment.items():
        cells = []
        for point in points:
            parts = []
            for kind in ("position", "tangent"):
                entry = found.get((point, kind))
                if entry is None:
                    parts.append("-")
                else:
                    flag = "*" if residuals.flagged(entry) else ""
                    parts.append(f"{1e3 * entry.residual:.3f}{flag}")
            cells.append(" / ".join(parts))
        lines.append(f"| {_cell(name)} | " + " | ".join(cells) + " |")
    lines += ["", "![measured vs predicted positions](parity.png)", ""]
    return "\n".join(lines)


def residuals_csv(residuals: DataResiduals) -> str:
    """Every measurement's residual as CSV (SI units: m, rad)."""
    out = io.StringIO()
    writer = csv.writer(out, lineterminator="\n")
    writer.writerow(
        [
            "experiment", "row", "type", "at", "measured_x", "measured_y", "measured_z",
            "predicted_x", "predicted_y", "predicted_z", "residual", "sigma", "sigmas", "outlier",
        ]
    )  # fmt: skip
    for item in residuals.items:
        values = [*item.measured, *item.predicted, item.residual, item.sigma, item.sigmas]
        writer.writerow(
            [item.experiment, item.row, item.kind, item.point]
            + [repr(float(v)) for v in values]
            + [str(residuals.flagged(item)).lower()]
        )
    return out.getvalue()


def _cell(text: str) -> str:
    """``text`` for a Markdown table cell (``|`` escaped, no line breaks)."""
    return text.replace("|", "\\|").replace("\n", " ")


def draw_parity_figure(path: Path, residuals: DataResiduals) -> None:
    """Measured against predicted position components, one panel per point; outliers
    marked."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    positions = [item for item in residuals.items if item.kind == "position"]
    points = list(dict.fromkeys(item.point for item in positions)) or ["-"]
    figure, axes = plt.subplots(1, len(points), figsize=(4.2 * len(points), 4.2), squeeze=False)
    for panel, point in zip(axes[0], points, strict=True):
        chosen = [item for item in positions if item.point == point]
        for c, axis in enumerate("xyz"):
            inlier = [i for i in chosen if not residuals.flagged(i)]
            outlier = [i for i in chosen if residuals.flagged(i)]
            panel.plot(
                [1e3 * i.measured[c] for i in inlier],
                [1e3 * i.predicted[c] for i in inlier],
                ".",
                color=f"C{c}",
                label=axis,
            )
            panel.plot(
                [1e3 * i.measured[c] for i in outlier],
                [1e3 * i.predicted[c] for i in outlier],
                "x",
                color=f"C{c}",
                label=f"{axis}, outlier" if outlier else None,
            )
        low, high = panel.get_xlim()
        panel.plot([low, high], [low, high], "k-", linewidth=0.6)
        panel.set_title(point)
        panel.set_xlabel("measured [mm]")
        panel.set_ylabel("PRBM [mm]")
        panel.legend(fontsize=7)
    figure.suptitle("Measured vs identified PRBM positions")
    figure.tight_layout()
    figure.savefig(path, dpi=120)
    plt.close(figure)


def _layout_lines(result: Identification) -> list[str]:
    choice = result.layout
    crit = "(2a)" if result.data is None else "J"
    sel = "(2a) in l1" if result.data is None else "J"
    joined = ", ".join(str(c) for c in choice.layout)
    if choice.mode != "search":
        rule = {"given": "identify.topology", "apportioned": "apportioned to the intervals"}
        return [f"Joints per interval between reference points: {joined} ({rule[choice.mode]})."]
    lines = [
        f"Joints per interval between reference points: {joined}, chosen by the layout search "
        f"({searched(choice)}, {choice.seconds:.1f} s with the full runs, "
        "`docs/identification.md`):",
        "",
        f"| step | joints per interval | screening {crit} | screening, selection {sel} | "
        f"full run {crit} | full run, selection {sel} |",
        "|---|---|---|---|---|---|",
    ]

    def value(number: float | None) -> str:
        return "-" if number is None else f"{number:.6g}"

    for trial in choice.trials:
        lines.append(
            f"| {trial.step} | {', '.join(str(c) for c in trial.layout)} | "
            f"{trial.objective:.6g} | {value(choice.screened_selection.get(trial.layout))} | "
            f"{value(choice.full.get(trial.layout))} | "
            f"{value(choice.selection.get(trial.layout))} |"
        )
    screened = {trial.layout for trial in choice.trials}
    for layout, objective in choice.full.items():  # run in full without screening
        if layout not in screened:
            lines.append(
                f"| - | {', '.join(str(c) for c in layout)} | - | - | {value(objective)} | "
                f"{value(choice.selection.get(layout))} |"
            )
    lines += [
        "",
        f"Kept: of the full runs no worse than the apportioned layout's on {crit}, the least "
        f'selection {sel} (`docs/identification.md`, "Joint layout").',
    ]
    return lines


def _table_v_rows(metrics: dict[str, dict[str, float]]) -> list[str]:
    rows = []
    for name, m in metrics.items():
        rows.append(
            f"| {name} | {1e3 * m['position_rms']:.4f} | {m['position_rms_L']:.2e} | "
            f"{1e3 * m['position_max']:.4f} | {m['position_max_L']:.2e} | {m['angle_rms']:.2e} | "
            f"{m['angle_max']:.2e} |"
        )
    return rows


def report_markdown(
    config: CatheterConfig,
    result: Identification,
    validation: Validation,
    baseline: Validation | None,
) -> str:
    """The Markdown report."""
    p = result.parameters
    L = config.length
    crit = "(2a)" if result.data is None else "J"
    lines = [
        "# PRBM identification report",
        "",
        f"Catheter: L = {1e3 * L:g} mm, E = {config.tube.youngs_modulus / 1e6:g} MPa, "
        f"radii {1e3 * config.tube.inner_radius:g}/{1e3 * config.tube.outer_radius:g} mm, "
        f"E I = {config.tube.bending_stiffness:.4g} N m^2; reference points "
        + ", ".join(f"{name} at {1e3 * s:g} mm" for name, s in config.named_points.items())
        + ".",
        "",
        f"Joints: {p.n_joints} (topology {result.topology}); seed {result.seed}; "
        f"PSO {result.settings['pso']}; IPOPT {result.settings['ipopt']}; "
        f"total {result.seconds:.1f} s.",
        "",
        _objective_line(result),
        "",
        *_layout_lines(result),
        "",
        "## Parameters",
        "",
        "| | r (normalised link lengths) | k (normalised stiffness, E I / L) |",
        "|---|---|---|",
        f"| identified | {', '.join(f'{v:.4f}' for v in p.link_lengths)} | "
        f"{', '.join(f'{v:.3f}' for v in p.stiffness)} |",
        f"| paper, Table III (normalised to sum 1) | "
        f"{', '.join(f'{v:.4f}' for v in PrbmParameters.table_iii().link_lengths)} | "
        f"{', '.join(f'{v:.3f}' for v in PrbmParameters.table_iii().stiffness)} |",
        "",
        "Physical: link lengths "
        + ", ".join(f"{1e3 * v:.3f}" for v in result.chain.physical_link_lengths())
        + " mm; joint stiffness "
        + ", ".join(f"{v:.4e}" for v in np.asarray(p.stiffness) * config.tube.bending_stiffness / L)
        + " N m/rad.",
        "",
        "## Subproblems (Algorithm 1)",
        "",
        f"| stage | load cases | {crit} after PSO | {crit} final | IPOPT | PSO [s] | IPOPT [s] |",
        "|---|---|---|---|---|---|---|",
    ]
    for stage in result.stages:
        statuses = ", ".join(_ipopt_status(item) for item in stage.ipopt) or "-"
        lines.append(
            f"| {stage.point} | {stage.cases} | {stage.pso_objective:.6g} | "
            f"{stage.objective:.6g} | {statuses} | {stage.seconds['pso']:.2f} | "
            f"{stage.seconds['ipopt']:.2f} |"
        )
    lines += [
        "",
        "IPOPT runs from the best distinct PSO candidates (status and iterations of each);",
        "converged means IPOPT's convergence test was met (tolerance "
        f"{config.identify.ipopt.tolerance:g}). Every result is re-evaluated with the",
        f"exact {crit}, the value in the table (`docs/identification.md`).",
        "",
        *_valley_lines(result),
    ]
    ours = validation.metrics()
    theirs = {} if baseline is None else baseline.metrics()
    header = [
        "| point | RMS position [mm] | RMS position [L] | max position [mm] | max position [L] "
        "| RMS angle [rad] | max angle [rad] |",
        "|---|---|---|---|---|---|---|",
    ]
    lines += [
        "",
        "## Validation (3D, Table IV loads, each component on its own, both directions)",
        "",
        f"{len(validation.labels)} load cases; the spatial PRBM uses the planar parameters for "
        "both bending axes. Compressive axial tip loads carry the "
        f"{1e3 * config.identify.lateral_seed_force:g} mN lateral seed force. "
        f"Failed PRBM cases: {validation.failed or 'none'}.",
        "",
        "Identified PRBM vs rod reference:",
        "",
        *header,
        *_table_v_rows(ours),
        "",
        "The paper's Table III parameters on the same rod reference (the baseline):",
        "",
        *(
            header + _table_v_rows(theirs)
            if theirs
            else ["(Table III does not fit this catheter's reference points.)"]
        ),
        "",
        "The paper's Table V (its positions printed in mm; read as fractions of L here):",
        "",
        "| point | RMS position [L] | max position [L] | RMS angle [rad] | max angle [rad] |",
        "|---|---|---|---|---|",
    ]
    for name, row in PAPER_TABLE_V.items():
        lines.append(
            f"| {name} | {row['position_rms']:.2e} | {row['position_max']:.2e} | "
            f"{row['angle_rms']:.2e} | {row['angle_max']:.2e} |"
        )
    lines += ["", "Ratio of RMS position errors, Table III / identified (acceptance: >= 3):", ""]
    for name in ours:
        if name in theirs:
            ratio = theirs[name]["position_rms"] / ours[name]["position_rms"]
            lines.append(f"- {name}: {ratio:.2f}")
    beaten = [
        name
        for name, row in PAPER_TABLE_V.items()
        if name in ours
        and ours[name]["position_rms_L"] < row["position_rms"]
        and ours[name]["angle_rms"] < row["angle_rms"]
    ]
    lines += [
        "",
        f"Rows of Table V beaten (RMS position and RMS angle): {beaten or 'none'}.",
        "",
        "## Figures",
        "",
        "![rod vs PRBM shapes](shapes.png)",
        "",
        "![errors per validation load case](errors.png)",
        "",
    ]
    return "\n".join(lines)


def _quadrant_cases(config: CatheterConfig) -> list[tuple[str, list[PointLoad]]]:
    """Combined coil torques and tip forces with directions chosen so that the catheter bends
    into each quadrant (like the paper's Fig. 3), magnitudes from Table IV's maxima."""
    cases = []
    for label, (ux, uy) in (("+x", (1, 0)), ("+y", (0, 1)), ("-x", (-1, 0)), ("-y", (0, -1))):
        torque = 0.35e-3  # [N m]
        force = 10.5e-3  # [N]
        loads = [
            PointLoad.at(config, "coil1", moment=(-uy * torque, ux * torque, 0.0)),
            PointLoad.at(config, "coil2", moment=(-uy * torque, ux * torque, 0.0)),
            PointLoad.at(config, "tip", force=(ux * force / 3, uy * force / 3, 0.0)),
        ]
        cases.append((f"bend {label}", loads))
    return cases


def draw_figures(
    directory: Path,
    config: CatheterConfig,
    parameters: PrbmParameters,
    topology: dict[str, int],
    validation: Validation,
    rod: RodModel,
) -> None:
    """Write shapes.png and errors.png into ``directory``."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    model = PrbmModel(config, parameters, topology=topology, joint=RotationVector())
    L = config.length
    figure = plt.figure(figsize=(9, 7))
    axes = figure.add_subplot(projection="3d")
    s = np.linspace(0.0, L, 121)
    for index, (label, loads) in enumerate(_quadrant_cases(config)):
        color = f"C{index}"
        rod_shape = rod.solve(loads).positions(s)
        axes.plot(*(1e3 * rod_shape.T), color=color, label=f"rod, {label}")
        try:
            solution = model.solve(loads)
        except ConvergenceError:  # the figure shows it; the report lists failed cases
            axes.plot([], [], "x", color=color, label=f"PRBM, {label}: no stable equilibrium")
            continue
        joints = model.pinocchio.joint_positions(solution.angles)
        chain = np.vstack([[0.0, 0.0, 0.0], joints, solution.position("tip")])
        axes.plot(*(1e3 * chain.T), "o--", color=color, markersize=3, label=f"PRBM, {label}")
        for name in ("coil1", "coil2"):
            if name in config.named_points:
                axes.scatter(*(1e3 * solution.position(name)), color=color, marker="s", s=20)
    axes.set_xlabel("x [mm]")
    axes.set_ylabel("y [mm]")
    axes.set_zlabel("z [mm]")
    axes.set_title("Rod reference (lines) and PRBM (joints, dashed; coils as squares)")
    axes.legend(fontsize=7, loc="upper left")
    figure.tight_layout()
    figure.savefig(directory / "shapes.png", dpi=120)
    plt.close(figure)

    figure, (top, bottom) = plt.subplots(2, 1, figsize=(11, 7), sharex=True)
    x, groups = _case_positions(validation.labels)
    markers = "os^Dv"
    for j, name in enumerate(validation.points):
        style = {"marker": markers[j % len(markers)], "linestyle": "none", "ms": 4, "label": name}
        top.plot(x, 1e3 * validation.position_error[:, j], **style)
        bottom.plot(x, validation.angle_error[:, j], **style)
    for axes_ in (top, bottom):
        for g in range(1, len(groups)):
            axes_.axvline(g - 0.5, color="0.85", linewidth=0.8)
        axes_.grid(axis="y", color="0.92")
    top.set_ylabel("position error [mm]")
    bottom.set_ylabel("angle error [rad]")
    bottom.set_xticks(range(len(groups)), groups, rotation=30, fontsize=8)
    bottom.set_xlabel(
        "validation load: where and which component (in each group, from the largest negative "
        "to the largest positive load)"
    )
    top.legend(title="error at", fontsize=8)
    top.set_title("Identified PRBM vs rod, validation loads (Table IV, both directions)")
    figure.tight_layout()
    figure.savefig(directory / "errors.png", dpi=120)
    plt.close(figure)


def _case_positions(labels: list[str]) -> tuple[np.ndarray, list[str]]:
    """x positions of load cases labelled ``"<point> <component> = <value> <unit>"``, grouped
    by point and component (group g spans g - 0.35 .. g + 0.35, its cases ordered by value),
    and the group names."""
    groups: list[str] = []
    keys = []
    for label in labels:
        name, _, rest = label.partition(" = ")
        try:
            value = float(rest.split()[0])
        except (IndexError, ValueError):
            value = 0.0
        if name not in groups:
            groups.append(name)
        keys.append((groups.index(name), value))
    x = np.zeros(len(labels))
    for g in range(len(groups)):
        members = sorted((v, i) for i, (k, v) in enumerate(keys) if k == g)
        offsets = np.linspace(-0.35, 0.35, len(members)) if len(members) > 1 else [0.0]
        for offset, (_, i) in zip(offsets, members, strict=True):
            x[i] = g + offset
    return x, groups


# The files ``catheter-prbm identify`` writes into its output directory (parity.png and
# residuals.csv with ``--data`` only).
OUTPUTS = (
    "azimuth.png",
    "errors.png",
    "params.json",
    "parity.png",
    "prbm.urdf",
    "report.md",
    "residuals.csv",
    "shapes.png",
)


def write_outputs(
    out: str | Path,
    config: CatheterConfig,
    result: Identification,
    validation: Validation,
    baseline: Validation | None,
    rod: RodModel,
) -> list[Path]:
    """Write params.json, prbm.urdf (spatial), report.md and the figures as the directory
    ``out``.

    Everything is produced in a new directory next to ``out``, which replaces ``out`` only when
    all files are complete (:func:`catheter_prbm._io.write_directory`); a failure or an
    interrupt leaves ``out`` as it was. ``out`` may hold only the files of :data:`OUTPUTS`.
    """

    def fill(staging: Path) -> None:
        spatial = PrbmChain.from_config(
            config, result.parameters, topology=result.topology, joint=RotationVector()
        )
        document = params_document(result, validation, baseline)
        (staging / "params.json").write_text(json.dumps(document, indent=2) + "\n")
        (staging / "prbm.urdf").write_text(urdf_from_chain(spatial, config, frame="z-up"))
        planes = validate_planes(config, result.parameters, result.topology, rod)
        currents = {
            kind: validate_currents(
                config, result.parameters, result.topology, rod, joint=joint_named(kind, True)
            )
            for kind in planes.validations
        }
        text = report_markdown(config, result, validation, baseline)
        if result.data is not None:
            residuals = data_residuals(
                config, result.parameters, result.topology, result.data, result.scales
            )
            text += "\n" + data_markdown(result, residuals)
            (staging / "residuals.csv").write_text(residuals_csv(residuals))
            draw_parity_figure(staging / "parity.png", residuals)
        (staging / "report.md").write_text(text + planes_markdown(planes, currents))
        draw_figures(staging, config, result.parameters, result.topology, validation, rod)
        draw_azimuth_figure(staging / "azimuth.png", planes)

    return write_directory(out, OUTPUTS, fill)


def planes_markdown(planes: PlaneSweep, currents: dict[str, Validation]) -> str:
    """Report section: errors in every bending plane and under coil currents, for the
    rotation-vector (default) and the gimbal joints."""
    lines = [
        "",
        "## Every bending plane and coil currents",
        "",
        "The validation loads turned by an azimuth about the base axis (rod solved at each "
        "azimuth); RMS position error per point [mm], rotation-vector joints (the model) and "
        "the earlier gimbal joints, same parameters:",
        "",
        "| azimuth [deg] | "
        + " | ".join(
            f"{kind} {name}"
            for kind in planes.validations
            for name in planes.validations[kind][0].points
        )
        + " |",
        "|---|" + "---|" * sum(len(v[0].points) for v in planes.validations.values()),
    ]
    tables = {kind: planes.rms(kind) for kind in planes.validations}
    for a, azimuth in enumerate(planes.azimuths):
        cells = [f"{1e3 * value:.4f}" for kind in tables for value in tables[kind][a]]
        lines.append(f"| {azimuth:g} | " + " | ".join(cells) + " |")
    lines += [
        "",
        f"Combined 3D loads: {len(next(iter(currents.values())).labels)} random currents on "
        "both coil sets (direction uniform on the sphere, 0.25-1 of the limit, seeded), torsion "
        "on; RMS / max position error [mm]:",
        "",
        "| joints | " + " | ".join(next(iter(currents.values())).points) + " |",
        "|---|" + "---|" * len(next(iter(currents.values())).points),
    ]
    for kind, validation in currents.items():
        metrics = validation.metrics()
        cells = [
            f"{1e3 * row['position_rms']:.4f} / {1e3 * row['position_max']:.4f}"
            for row in metrics.values()
        ]
        failed = f" (failed: {validation.failed})" if validation.failed else ""
        lines.append(f"| {kind}{failed} | " + " | ".join(cells) + " |")
    lines += ["", "![error against azimuth](azimuth.png)", ""]
    return "\n".join(lines)


def draw_azimuth_figure(path: Path, planes: PlaneSweep) -> None:
    """RMS position error per point against the azimuth of the validation loads."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    figure, axes = plt.subplots(figsize=(7, 4.2))
    styles = {"rotation-vector": "-o", "gimbal": "--s"}
    for kind, validations in planes.validations.items():
        rms = planes.rms(kind)
        for j, name in enumerate(validations[0].points):
            axes.plot(
                planes.azimuths,
                1e3 * rms[:, j],
                styles.get(kind, "-"),
                color=f"C{j}",
                label=f"{name}, {kind}",
                markersize=4,
            )
    axes.set_xlabel("azimuth of the validation loads about the base axis [deg]")
    axes.set_ylabel("RMS position error vs rod [mm]")
    axes.set_xticks(planes.azimuths)
    axes.set_title("Table IV loads turned about the tube axis")
    axes.legend(fontsize=7, ncol=2)
    figure.tight_layout()
    figure.savefig(path, dpi=120)
    plt.close(figure)
