"""Command-line interface: ``catheter-prbm``.

A thin layer: :func:`get_argument_parser` builds the parser, :func:`main` dispatches to plain
functions. Every error a user can cause ends with one line on stderr and exit status 2; a solver
that does not converge exits with status 3.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import math
import os
import re
import sys
import time
import warnings
from collections.abc import Sequence
from pathlib import Path
from typing import Any, NoReturn

import numpy as np

from ._signals import interrupt_guard
from ._version import __version__
from .config import DATA_LOSSES, LAYOUTS, MAX_JOINTS, MAX_SEED, CatheterConfig
from .errors import CatheterPrbmError, ConfigError, ConvergenceError
from .loads import PointLoad, gravity_loads, tube_weight
from .prbm.joints import (
    JOINT_TYPES,
    Gimbal,
    JointModel,
    Planar,
    RotationVector,
    joint_model,
    joint_named,
)

PROG = "catheter-prbm"
PARAMS_HELP = (
    "params.json, or 'table-iii' (the paper's Table III) (default: the default catheter's "
    "identified PRBM)"
)


PREFIX_HELP = "put P before every name (to attach the catheter to another robot, or load two)"
FRAMES_CHOICES = ("z-up", "package")
FRAME_HELP = (
    "world frame: z-up (default; the base turned so that the configured gravity points along "
    "-z, as MuJoCo, Gazebo and Drake expect) or package (the tube along +z)"
)
JOINT_TYPE_HELP = (
    "spatial joint model: rotation-vector (axisymmetric, default) or gimbal (revolutes x, y "
    "[, z] in sequence; the earlier model)"
)


class _Parser(argparse.ArgumentParser):
    """Argument parser whose errors are one line, without the usage block.

    Negative numbers in scientific notation (``-8e-3``) and ``-inf``/``-nan`` are values, not
    options: argparse's own pattern only knows ``-8`` and ``-0.008``, so it is widened here (the
    value checks then say what is wrong with a non-finite one).
    """

    def __init__(self, *args: Any, **kwargs: Any) -> None:
        super().__init__(*args, **kwargs)
        self._negative_number_matcher = re.compile(
            r"^-((\d+\.?\d*|\.\d+)([eE][-+]?\d+)?|inf(inity)?|nan)$", re.IGNORECASE
        )

    def error(self, message: str) -> NoReturn:
        self.exit(2, f"{self.prog}: error: {message}\n")


# Version of the CLI's JSON documents (deflect, reach, validate --json); each carries
# ``"format": "catheter-prbm/<command>"`` and ``"format_version"``.
JSON_FORMAT_VERSION = 1


def load_config(path: str | None) -> CatheterConfig:
    """The configuration of ``--config`` (or the embedded default), its ``[identify]`` plan
    checked too (:func:`catheter_prbm.identify.plan.check_plan`): every command refuses a
    configuration that ``identify`` would refuse, at once."""
    from .config import load_config as read
    from .identify.plan import check_plan

    config = read(path)
    check_plan(config)
    return config


def _format(command: str) -> dict[str, Any]:
    return {"format": f"{PROG}/{command}", "format_version": JSON_FORMAT_VERSION}


def get_argument_parser() -> argparse.ArgumentParser:
    """The ``catheter-prbm`` argument parser."""
    parser = _Parser(prog=PROG, description="Pseudo-Rigid-Body Models of MRI-actuated catheters.")
    parser.add_argument("--version", action="version", version=f"{PROG} {__version__}")
    commands = parser.add_subparsers(dest="command", required=True, parser_class=_Parser)

    deflect = commands.add_parser(
        "deflect",
        help="static deflection of the catheter under point loads",
        description="Static deflection under point loads (world frame, SI units).",
    )
    deflect.add_argument(
        "--model", choices=("rod", "prbm"), default="rod", help="model to solve (default: rod)"
    )
    deflect.add_argument(
        "--params",
        metavar="FILE",
        help="--model prbm: " + PARAMS_HELP,
    )
    deflect.add_argument(
        "--spatial",
        action="store_true",
        help="--model prbm: two bending coordinates per joint (needed for out-of-plane loads)",
    )
    deflect.add_argument(
        "--torsion",
        action="store_true",
        help="--model prbm --spatial: a twist coordinate per joint (as under --current)",
    )
    deflect.add_argument(
        "--joint-type", choices=JOINT_TYPES, default=JOINT_TYPES[0], help=JOINT_TYPE_HELP
    )
    deflect.add_argument("--config", metavar="FILE", help="catheter TOML (default: embedded)")
    deflect.add_argument(
        "--force",
        nargs=4,
        action="append",
        default=[],
        metavar=("AT", "FX", "FY", "FZ"),
        help="point force [N] at AT (arc length [m] or coil1, coil2, tip); repeatable",
    )
    deflect.add_argument(
        "--moment",
        nargs=4,
        action="append",
        default=[],
        metavar=("AT", "MX", "MY", "MZ"),
        help="point moment [N m] at AT; repeatable",
    )
    deflect.add_argument(
        "--current",
        nargs=4,
        action="append",
        default=[],
        metavar=("COILSET", "IX", "IY", "IZ"),
        help="currents [A] of a coil set's x, y (side) and z (axial) coils; repeatable "
        "(with --model prbm: a spatial chain with torsion)",
    )
    deflect.add_argument(
        "--at",
        action="append",
        default=[],
        metavar="AT",
        help="report the pose here (arc length [m] or name); repeatable (default: named points)",
    )
    deflect.add_argument(
        "--gravity",
        action="store_true",
        help="add the coil weights and, with gravity.tube, the tube's weight (direction and "
        "magnitude from the config)",
    )
    deflect.add_argument("--json", action="store_true", help="print JSON in SI units")
    deflect.add_argument(
        "--plot", metavar="FILE.png", help="draw the deflected tube, coils and loads (PNG)"
    )
    deflect.add_argument(
        "--compare", action="store_true", help="with --model prbm --plot: draw the rod too"
    )
    deflect.set_defaults(handler=_deflect)

    export = commands.add_parser(
        "export-urdf",
        help="write the PRBM as URDF",
        description="Write the PRBM chain as URDF (joint stiffness as Gazebo springStiffness).",
    )
    export.add_argument("--params", metavar="FILE", help=PARAMS_HELP)
    export.add_argument("--config", metavar="FILE", help="catheter TOML (default: embedded)")
    axes = export.add_mutually_exclusive_group()
    axes.add_argument("--planar", action="store_true", help="one revolute (y) per joint")
    axes.add_argument("--spatial", action="store_true", help="bending x and y per joint (default)")
    export.add_argument(
        "--torsion", action="store_true", help="with --spatial: a twist (z) per joint"
    )
    export.add_argument(
        "--joint-type", choices=JOINT_TYPES, default=JOINT_TYPES[0], help=JOINT_TYPE_HELP
    )
    export.add_argument("--frame", choices=FRAMES_CHOICES, default="z-up", help=FRAME_HELP)
    export.add_argument("--prefix", default="", metavar="P", help=PREFIX_HELP)
    export.add_argument(
        "-o", "--output", metavar="FILE", required=True, help="URDF file to write (- for stdout)"
    )
    export.set_defaults(handler=_export_urdf)

    mjcf = commands.add_parser(
        "export-mjcf",
        help="write the PRBM as an MJCF (MuJoCo) model",
        description="Write the PRBM chain as MJCF: joint springs and damping, masses, geometry, "
        "sites at the named points, gravity from the config (docs/prbm.md).",
    )
    mjcf.add_argument("--params", metavar="FILE", help=PARAMS_HELP)
    mjcf.add_argument("--config", metavar="FILE", help="catheter TOML (default: embedded)")
    mjcf_axes = mjcf.add_mutually_exclusive_group()
    mjcf_axes.add_argument("--planar", action="store_true", help="one hinge (y) per joint")
    mjcf_axes.add_argument(
        "--spatial", action="store_true", help="a ball (or gimbal hinges) per joint (default)"
    )
    mjcf.add_argument("--torsion", action="store_true", help="with --spatial: twist per joint")
    mjcf.add_argument(
        "--joint-type", choices=JOINT_TYPES, default=JOINT_TYPES[0], help=JOINT_TYPE_HELP
    )
    mjcf.add_argument("--frame", choices=FRAMES_CHOICES, default="z-up", help=FRAME_HELP)
    mjcf.add_argument("--prefix", default="", metavar="P", help=PREFIX_HELP)
    mjcf.add_argument(
        "-o", "--output", metavar="FILE", required=True, help="MJCF file to write (- for stdout)"
    )
    mjcf.set_defaults(handler=_export_mjcf)

    reach = commands.add_parser(
        "reach",
        help="coil currents that bring the tip to a target (Gauss-Newton, then IPOPT, on the PRBM)",
        description="Currents for a tip target [m] (and optionally a tip direction), with the "
        "remaining error of a forward solve.",
    )
    reach.add_argument("x", metavar="X", help="target tip position x [m]")
    reach.add_argument("y", metavar="Y", help="target tip position y [m]")
    reach.add_argument("z", metavar="Z", help="target tip position z [m]")
    reach.add_argument(
        "--direction", nargs=3, metavar=("UX", "UY", "UZ"), help="target tip direction"
    )
    reach.add_argument("--params", metavar="FILE", help=PARAMS_HELP)
    reach.add_argument("--config", metavar="FILE", help="catheter TOML (default: embedded)")
    reach.add_argument("--json", action="store_true", help="print JSON (SI units)")
    reach.add_argument(
        "--plot", metavar="FILE.png", help="draw the tube under the currents found (PNG)"
    )
    reach.set_defaults(handler=_reach)

    space = commands.add_parser(
        "workspace",
        help="where the tip can go within the current limits, and the design's figures",
        description="Sample the coil currents within their limits (both coil sets, every "
        "direction), solve the PRBM for all of them, and report the largest bend angle, the "
        "lateral reach, the workspace volume, the tip deflection per ampere and the lateral tip "
        "stiffness at the straight pose, and the PRBM's tip error against the rod on a "
        "subsample (docs/actuation.md).",
    )
    space.add_argument("--params", metavar="FILE", help=PARAMS_HELP)
    space.add_argument("--config", metavar="FILE", help="catheter TOML (default: embedded)")
    space.add_argument(
        "--samples", metavar="N", default="4000", help="current samples to solve (default 4000)"
    )
    space.add_argument(
        "--rod-samples",
        metavar="M",
        default="12",
        help="of those, how many to compare with the rod (default 12; the extremes first)",
    )
    space.add_argument("--seed", metavar="N", default="0", help="sampling seed (default 0)")
    space.add_argument("--json", action="store_true", help="print JSON (SI units)")
    space.add_argument(
        "--plot", metavar="FILE.png", help="draw the reachable tip positions in 3D (PNG)"
    )
    space.set_defaults(handler=_workspace)

    ident = commands.add_parser(
        "identify",
        help="identify a PRBM of the catheter (Algorithm 1: PSO, then IPOPT)",
        description="Identify PRBM link lengths and stiffnesses against the rod reference, "
        "validate in 3D, and write params.json, prbm.urdf, report.md and figures.",
    )
    ident.add_argument("--config", metavar="FILE", help="catheter TOML (default: embedded)")
    ident.add_argument("--out", metavar="DIR", default="identification", help="output directory")
    ident.add_argument("--seed", metavar="N", help="random seed (default: identify.seed)")
    ident.add_argument("--joints", metavar="N", help="number of joints (default: identify.joints)")
    ident.add_argument(
        "--layout",
        choices=LAYOUTS,
        help="joints between reference points: apportioned to the intervals' lengths, or the "
        "layout search (default: identify.layout; auto searches at every n)",
    )
    ident.add_argument(
        "--data",
        metavar="FILE",
        help="measured experiments (CSV, docs/configuration.md) to fit instead of the rod",
    )
    ident.add_argument(
        "--loss",
        choices=DATA_LOSSES,
        help="with --data: the loss on each residual (default: identify.data.loss, huber)",
    )
    ident.add_argument(
        "--with-model",
        action="store_true",
        help="with --data: fit the rod reference under the training loads too",
    )
    ident.set_defaults(handler=_identify)

    sweep = commands.add_parser(
        "sweep",
        help="a design sweep of identifications on Dask (docs/sweeps.md)",
        description="Identify and validate every design of a sweep file (a base configuration "
        "and axes of config fields), each one Dask task; results stream into DIR/results.csv, "
        "each design's outputs into DIR/designs/<id>/. Rerunning skips the designs done.",
    )
    sweep.add_argument("file", metavar="FILE", help="sweep file (TOML)")
    sweep.add_argument("--out", metavar="DIR", required=True, help="output directory")
    sweep.add_argument(
        "--scheduler", metavar="ADDRESS", help="a running Dask scheduler (default: local cluster)"
    )
    sweep.add_argument(
        "--workers", metavar="N", help="local cluster worker processes (default: CPU count)"
    )
    sweep.add_argument(
        "--outputs",
        choices=("full", "light"),
        default="full",
        help="per design: every output of identify --out (full, default) or params.json alone "
        "(light; its row in results.csv carries the figures)",
    )
    sweep.set_defaults(handler=_sweep)

    build = commands.add_parser(
        "compile",
        help="build the PRBM statics a catheter's commands use, ahead of them",
        description="Compile (into the cache, ~/.cache/catheter-prbm or $CATHETER_PRBM_CACHE) "
        "the PRBM statics that identify, validate, deflect, reach and workspace use for the "
        "catheter's joint count: the planar chain of the identification, the spatial chains of "
        "the validation (both joint models) and the actuated chain with torsion. Optional: "
        "every command compiles what it needs on first use.",
    )
    build.add_argument("--config", metavar="FILE", help="catheter TOML (default: embedded)")
    build.add_argument("--joints", metavar="N", help="number of joints (default: identify.joints)")
    build.set_defaults(handler=_compile_ahead)

    check = commands.add_parser(
        "validate",
        help="validation metrics (Table V layout) of a params.json",
        description="Errors of the spatial PRBM against the rod under the validation loads.",
    )
    check.add_argument("--params", metavar="FILE", required=True, help=PARAMS_HELP)
    check.add_argument("--config", metavar="FILE", help="catheter TOML (default: embedded)")
    check.add_argument(
        "--joint-type", choices=JOINT_TYPES, default=JOINT_TYPES[0], help=JOINT_TYPE_HELP
    )
    check.add_argument("--json", action="store_true", help="print JSON (SI units)")
    check.set_defaults(handler=_validate)
    return parser


def _number(option: str, label: str, text: str, unit: str) -> float:
    try:
        value = float(text)
    except ValueError:
        raise CatheterPrbmError(
            f"{option}: {label} {text!r} is not a number (expected {unit})"
        ) from None
    if not math.isfinite(value):
        raise CatheterPrbmError(f"{option}: {label} {text!r} is not finite (expected {unit})")
    return value


def _parse_loads(config: CatheterConfig, args: argparse.Namespace) -> list[PointLoad]:
    loads = []
    for option, values, unit, labels in (
        ("--force", args.force, "N", ("FX", "FY", "FZ")),
        ("--moment", args.moment, "N m", ("MX", "MY", "MZ")),
    ):
        for at, *components in values:
            s = config.arc_length(at, f"{option} AT")
            if s == 0.0:
                raise CatheterPrbmError(
                    f"{option} AT {at!r}: expected an arc length > 0 (a load at the clamp "
                    "does not deform the tube)"
                )
            vector = [
                _number(option, label, text, unit)
                for label, text in zip(labels, components, strict=True)
            ]
            if option == "--force":
                loads.append(PointLoad.at(config, at, force=vector))
            else:
                loads.append(PointLoad.at(config, at, moment=vector))
    return loads


def _report_points(config: CatheterConfig, requested: Sequence[str]) -> list[tuple[float, str]]:
    if not requested:
        return [(s, name) for name, s in config.named_points.items()]
    points = []
    for at in requested:
        s = config.arc_length(at, "--at")
        points.append((s, at if at in config.named_points else (config.point_name(s) or "")))
    return points


def _parse_currents(args: argparse.Namespace) -> dict[str, list[float]]:
    currents: dict[str, list[float]] = {}
    for name, *values in args.current:
        if name in currents:
            raise CatheterPrbmError(f"--current {name}: given twice")
        currents[name] = [
            _number("--current", label, text, "A")
            for label, text in zip(("IX", "IY", "IZ"), values, strict=True)
        ]
    return currents


def _deflect(args: argparse.Namespace) -> int:
    config = load_config(args.config)
    if args.gravity:
        import dataclasses

        config = dataclasses.replace(
            config, gravity=dataclasses.replace(config.gravity, enabled=True)
        )
    loads = _parse_loads(config, args)
    points = _report_points(config, args.at)
    currents = _parse_currents(args)
    if args.model == "rod" and (args.params or args.spatial or args.torsion):
        raise CatheterPrbmError("--params, --spatial and --torsion apply to --model prbm only")
    if args.torsion and not args.spatial and not currents:
        raise CatheterPrbmError("--torsion needs --spatial (a planar chain has no twist)")
    if args.compare and (args.model != "prbm" or not args.plot):
        raise CatheterPrbmError("--compare needs --model prbm and --plot")
    if args.plot:
        from ._io import check_output_file

        check_output_file(args.plot, "plot")
    from .actuation import Catheter, world_wrenches

    try:
        solution, applied = _deflect_solve(args, config, loads, points, currents)
    except ConvergenceError as error:
        hint = _axial_hint(loads, currents)
        if hint is None:
            raise
        raise ConvergenceError(f"{error}; {hint}") from None
    if args.plot:
        from .plots import plot_deflection

        label = "rod" if args.model == "rod" else f"PRBM ({solution.chain.joint.name})"
        curves: list[tuple[str, Any]] = [(label, solution)]
        if args.compare:
            if currents:
                rod_solution = Catheter(config, model="rod").solve(currents, loads=loads).solution
            else:
                from .rod import RodModel

                rod_solution = RodModel(config).solve(loads)
            curves.append(("rod", rod_solution))
        plot_deflection(args.plot, config, curves, world_wrenches(solution, applied))
        print(f"wrote {args.plot}", file=sys.stderr)
    from .prbm.frames import quaternion

    entries: list[dict[str, Any]] = []
    for s, name in points:
        rotation = solution.rotation(s)
        entries.append(
            {
                "s": s,
                "name": name or None,
                "position": solution.position(s).tolist(),
                "tangent": rotation[:, 2].tolist(),
                "rotation": rotation.tolist(),
                "quaternion": list(quaternion(rotation)),
            }
        )
    if args.json:
        document = {
            **_format("deflect"),
            "model": args.model,
            "points": entries,
            "field": list(config.magnetic_field.vector),
            "loads": world_wrenches(solution, applied),
            # the tube's weight along the body (gravity with gravity.tube), not a point wrench
            "distributed_force": tube_weight(config).tolist(),
        }
        if args.model == "prbm":
            from .prbm.mjcf import joint_values

            document["joints"] = joint_values(solution.chain, solution.angles)
        if args.model == "rod":
            # RK4 steps over the length, and the Richardson estimate of the position error
            # [fraction of L] when rod.accuracy chose them (null with fixed steps)
            diagnostics = getattr(solution, "diagnostics", {})
            document["rod"] = {
                "steps": int(diagnostics.get("rod_steps", config.rod.steps)),
                "error_estimate": diagnostics.get("error_estimate"),
            }
        print(json.dumps(document, indent=2))
    else:
        print(_table(args.model, entries))
    return 0


def _deflect_solve(
    args: argparse.Namespace,
    config: CatheterConfig,
    loads: list[PointLoad],
    points: list[tuple[float, str]],
    currents: dict[str, list[float]],
) -> tuple[Any, list[Any]]:
    """``deflect``'s solution and every load applied to it."""
    from .actuation import Catheter

    applied: list[Any]
    if args.model == "prbm":
        from .prbm import PrbmModel

        parameters, topology = _parameters(config, args.params)
        extra = [load.s for load in loads] + [s for s, _ in points]
        if currents:
            catheter = Catheter(
                config,
                parameters,
                topology or None,
                "prbm",
                extra_points=extra,
                joint=joint_named(args.joint_type, torsion=True),
            )
            state = catheter.solve(currents, loads=loads)
            solution: Any = state.solution
            applied = list(state.applied)
        else:
            model = PrbmModel(
                config,
                parameters,
                topology=topology or None,
                extra_points=extra,
                joint=joint_model(args.spatial, args.torsion, args.joint_type),
            )
            solution = model.solve(loads)
            applied = [*loads, *gravity_loads(config)]
    else:
        if currents:
            state = Catheter(config, model="rod").solve(currents, loads=loads)
            solution, applied = state.solution, list(state.applied)
        else:
            from .rod import RodModel

            solution = RodModel(config).solve(loads)
            applied = list(solution.loads)
    return solution, applied


def _axial_hint(loads: list[PointLoad], currents: dict[str, list[float]]) -> str | None:
    """For a failed solve under purely axial compressive forces (no lateral component, no
    moment, no currents): the advice to select a bending plane."""
    if currents or not loads:
        return None
    forces = np.array([load.force for load in loads], dtype=float)
    moments = np.array([load.moment for load in loads], dtype=float)
    axial = not forces[:, :2].any() and not moments.any() and (forces[:, 2] < 0.0).any()
    if not axial or any(load.frame != "world" for load in loads):
        return None
    tip = next((load for load in loads if load.force[2] < 0.0), loads[0])
    return (
        "a purely axial compressive load leaves the straight tube no preferred bending plane "
        "(beyond its buckling load no stable straight state exists): add a small lateral "
        f"force to select one, e.g. --force {tip.s:g} 1e-5 0 {tip.force[2]:g}"
    )


def _reach(args: argparse.Namespace) -> int:
    config = load_config(args.config)
    target = [
        _number("reach", label, text, "m")
        for label, text in zip(("X", "Y", "Z"), (args.x, args.y, args.z), strict=True)
    ]
    direction = None
    if args.direction:
        direction = [
            _number("--direction", label, text, "unitless")
            for label, text in zip(("UX", "UY", "UZ"), args.direction, strict=True)
        ]
    from .actuation import Catheter

    if args.params:
        parameters, topology = _parameters(config, args.params)
        catheter = Catheter(config, parameters, topology or None)
    else:
        catheter = Catheter(config)
    if args.plot:
        from ._io import check_output_file

        check_output_file(args.plot, "plot")
    result = catheter.currents_for(target, target_direction=direction)
    if args.plot:
        from .actuation import world_wrenches
        from .plots import plot_deflection

        state = result.state
        plot_deflection(
            args.plot,
            catheter.config,
            [("PRBM under the currents found", state.solution)],
            world_wrenches(state.solution, list(state.applied)),
            title=(
                "target ("
                + ", ".join(f"{1e3 * v:.2f}" for v in target)
                + f") mm: {'reached' if result.reached else 'not reached'}, "
                f"miss {1e3 * result.error:.3g} mm"
            ),
            target=target,
        )
        print(f"wrote {args.plot}", file=sys.stderr)
    document: dict[str, Any] = {
        **_format("reach"),
        "currents": {name: values.tolist() for name, values in result.currents.items()},
        "tip_position": result.state.tip_position.tolist(),
        "error": result.error,
        "reached": result.reached,
        "solver": {
            "method": result.diagnostics.get("method"),
            "iterations": result.diagnostics.get("iterations"),
            "return_status": result.diagnostics.get("return_status"),  # IPOPT's
            "starts": result.diagnostics.get("starts"),  # IPOPT's
        },
    }
    if direction is not None:
        document["direction_error"] = result.direction_error
    if args.json:
        print(json.dumps(document, indent=2))
    else:
        for name, values in result.currents.items():
            print(f"{name}: " + "  ".join(f"{1e3 * v:9.3f} mA" for v in values))
        print("tip [mm]: " + "  ".join(f"{1e3 * v:.4f}" for v in result.state.tip_position))
        print(f"error: {result.error:.3e} m ({'reached' if result.reached else 'NOT reached'})")
    if not result.reached:
        _stderr(
            f"target not reached: the closest of {result.diagnostics.get('starts')} local "
            f"solutions within the limits leaves {result.error:.3e} m (IPOPT: "
            f"{result.diagnostics.get('return_status')})"
        )
    return 0


def _workspace(args: argparse.Namespace) -> int:
    config = load_config(args.config)
    # the defaults are given as text: _count returns a number for each
    samples = int(_count("--samples", args.samples, 10, 10**6) or 0)
    rod_samples = int(_count("--rod-samples", args.rod_samples, 0, 10**6) or 0)
    seed = int(_count("--seed", args.seed, 0, MAX_SEED) or 0)
    if rod_samples > samples:
        raise CatheterPrbmError(f"--rod-samples {rod_samples}: at most --samples ({samples})")
    if args.plot:
        from ._io import check_output_file

        check_output_file(args.plot, "plot")
    from .actuation import Catheter
    from .workspace import workspace

    if args.params:
        parameters, topology = _parameters(config, args.params)
        catheter = Catheter(config, parameters, topology or None)
    else:
        catheter = Catheter(config)
    result = workspace(catheter, samples, rod_samples, seed, progress=_stderr)
    figures = result.figures
    if args.plot:
        from .plots import plot_workspace

        title = (
            f"workspace within the current limits: reach {1e3 * figures['lateral_reach']:.1f} mm, "
            f"bend {math.degrees(figures['max_bend_angle']):.0f} deg, "
            f"{1e6 * figures['volume']:.1f} cm^3"
        )
        plot_workspace(args.plot, catheter.config, result, title)
        _stderr(f"wrote {args.plot}")
    if args.json:
        document = {
            **_format("workspace"),
            "figures": {key: _finite_or_none(value) for key, value in figures.items()},
            "deflection_per_ampere": result.per_coil_set,
            "units": WORKSPACE_UNITS,
        }
        print(json.dumps(document, indent=2))
        return 0
    rows = [
        ("samples solved", f"{int(figures['converged'])} of {int(figures['samples'])}"),
        ("largest bend angle", f"{math.degrees(figures['max_bend_angle']):.2f} deg"),
        ("lateral reach", f"{1e3 * figures['lateral_reach']:.3f} mm"),
        ("workspace volume", f"{1e6 * figures['volume']:.3f} cm^3"),
        ("tip deflection per ampere", f"{1e3 * figures['deflection_per_ampere']:.3f} mm/A"),
        ("lateral tip stiffness", f"{1e3 * figures['lateral_stiffness']:.4f} mN/m"),
    ]
    for name, per_ampere in result.per_coil_set.items():
        rows.append((f"  per ampere, {name}", f"{1e3 * per_ampere:.3f} mm/A"))
    if figures["rod_samples"]:
        rows.append(
            (
                f"PRBM vs rod ({int(figures['rod_samples'])} samples)",
                f"RMS {1e3 * figures['rod_error_rms']:.3f} mm, "
                f"max {1e3 * figures['rod_error_max']:.3f} mm",
            )
        )
    width = max(len(name) for name, _ in rows)
    print("\n".join(f"{name:<{width}}  {value}" for name, value in rows))
    return 0


WORKSPACE_UNITS = {
    "max_bend_angle": "rad",
    "lateral_reach": "m",
    "volume": "m^3",
    "deflection_per_ampere": "m/A",
    "lateral_stiffness": "N/m",
    "rod_error_rms": "m",
    "rod_error_max": "m",
}


def _finite_or_none(value: float) -> float | None:
    return value if math.isfinite(value) else None


def _export_chain(args: argparse.Namespace) -> tuple[CatheterConfig, Any]:
    """The configuration and chain of an export command's options."""
    config = load_config(args.config)
    from .prbm import PrbmChain

    if args.torsion and args.planar:
        raise CatheterPrbmError("--torsion needs --spatial (a planar chain has no twist)")
    parameters, topology = _parameters(config, args.params)
    chain = PrbmChain.from_config(
        config,
        parameters,
        topology=topology or None,
        joint=joint_model(not args.planar, args.torsion, args.joint_type),
    )
    return config, chain


def _write_export(path: str, text: str, summary: str) -> None:
    """An export's text to ``path`` (whole or not at all), or to stdout for ``-``; the summary
    line goes to stdout after a file, to stderr after the document itself."""
    from .prbm import write_text_atomic

    if path == "-":
        sys.stdout.write(text)
        sys.stdout.flush()
        _stderr(summary)
        return
    write_text_atomic(path, text)
    print(summary)


def _export_urdf(args: argparse.Namespace) -> int:
    from .prbm import urdf_from_chain
    from .prbm.urdf import GIMBAL_NOTICE

    config, chain = _export_chain(args)
    text = urdf_from_chain(chain, config, frame=args.frame, prefix=args.prefix)
    label = "stdout" if args.output == "-" else args.output
    _write_export(
        args.output,
        text,
        f"wrote {label}: {chain.n_joints} joints, {chain.n_dofs} revolutes, {args.frame} world",
    )
    if not chain.joint.urdf_exact:
        _stderr(f"note: {GIMBAL_NOTICE}")
    return 0


def _export_mjcf(args: argparse.Namespace) -> int:
    from .prbm.mjcf import chain_mjcf

    config, chain = _export_chain(args)
    kind = chain.joint.name
    joints = "ball" if isinstance(chain.joint, RotationVector) else "hinge"
    label = "stdout" if args.output == "-" else args.output
    summary = (
        f"wrote {label}: {chain.n_joints} joints ({kind}, {joints} joints in MJCF), "
        f"{args.frame} world"
    )
    text = chain_mjcf(chain, config, frame=args.frame, prefix=args.prefix)
    _write_export(args.output, text, summary)
    if kind == "rotation-vector":
        _stderr(
            "note: the model's twist stiffness and the coil torques are applied by "
            "catheter_prbm.mujoco.CoilDrive (MuJoCo's ball spring alone is isotropic)"
        )
    return 0


def _parameters(config: CatheterConfig, text: str | None) -> tuple[Any, dict[str, int]]:
    """``--params``: a params.json path, ``table-iii``, or (None) the identified default."""
    from .prbm import load_params
    from .prbm.chain import parameters_for

    if text is None or text in ("table-iii", "default"):
        return parameters_for(config, text)
    return load_params(text)


def _count(option: str, text: str | None, minimum: int, maximum: int) -> int | None:
    if text is None:
        return None
    expected = f"expected an integer >= {minimum} and <= {maximum}"
    if len(text) > 40:
        raise CatheterPrbmError(f"{option} {text[:20]!r}...: {expected}")
    try:
        value = int(text)
    except ValueError:
        raise CatheterPrbmError(f"{option} {text!r}: {expected}") from None
    if not minimum <= value <= maximum:
        raise CatheterPrbmError(f"{option} {text!r}: {expected}")
    return value


def _stderr(message: str) -> None:
    print(message, file=sys.stderr, flush=True)


def _metrics_table(metrics: dict[str, dict[str, float]]) -> str:
    lines = [
        f"{'point':>8} {'RMS pos [mm]':>13} {'RMS pos [L]':>12} {'max pos [mm]':>13}"
        f" {'RMS angle [rad]':>16} {'max angle [rad]':>16}"
    ]
    for name, m in metrics.items():
        lines.append(
            f"{name:>8} {1e3 * m['position_rms']:13.4f} {m['position_rms_L']:12.3e}"
            f" {1e3 * m['position_max']:13.4f} {m['angle_rms']:16.3e} {m['angle_max']:16.3e}"
        )
    return "\n".join(lines)


def _identify(args: argparse.Namespace) -> int:
    config = load_config(args.config)
    seed = _count("--seed", args.seed, 0, MAX_SEED)
    joints = _count("--joints", args.joints, 1, MAX_JOINTS)
    if args.layout is not None:
        config = dataclasses.replace(
            config, identify=dataclasses.replace(config.identify, layout=args.layout)
        )
    if args.data is None and (args.loss is not None or args.with_model):
        option = "--loss" if args.loss is not None else "--with-model"
        raise ConfigError(f"{option}: only with --data FILE (measured experiments)")
    if args.loss is not None:
        spec = dataclasses.replace(config.identify.data, loss=args.loss)
        config = dataclasses.replace(
            config, identify=dataclasses.replace(config.identify, data=spec)
        )
    from ._io import check_output_directory
    from .identify import identify
    from .identify.report import OUTPUTS, write_outputs
    from .identify.report import searched as layout_summary
    from .identify.validate import validate_with_baseline
    from .rod import RodModel

    data = None
    if args.data is not None:
        from .identify.data import DataSet

        data = DataSet.read(args.data, config)
    check_output_directory(args.out, OUTPUTS)  # before the work, not after it
    rod = RodModel(config)
    result = identify(
        config,
        seed=seed,
        joints=joints,
        progress=_stderr,
        rod=rod,
        data=data,
        with_model=args.with_model,
    )
    _stderr("validation: rod reference and PRBM under the validation loads")
    clock = time.perf_counter()
    validation, baseline = validate_with_baseline(config, result.parameters, result.topology, rod)
    validated = time.perf_counter() - clock
    _stderr("report: every bending plane, coil currents, figures")
    clock = time.perf_counter()
    written = write_outputs(args.out, config, result, validation, baseline, rod)
    reported = time.perf_counter() - clock
    print(
        f"identified {result.parameters.n_joints}-joint PRBM in {result.seconds:.1f} s "
        f"(seed {result.seed})"
    )
    choice = result.layout
    searched = f", {layout_summary(choice)}" if choice.mode == "search" else ""
    print(
        "joints per interval between reference points: "
        + ", ".join(str(c) for c in choice.layout)
        + f" ({choice.mode}{searched}; topology {result.topology})"
    )
    print("link lengths r: " + ", ".join(f"{v:.4f}" for v in result.parameters.link_lengths))
    print("stiffness k:    " + ", ".join(f"{v:.3f}" for v in result.parameters.stiffness))
    stages = ", ".join(
        f"{stage.point} {stage.converged} of {len(stage.ipopt)}" for stage in result.stages
    )
    print(f"IPOPT runs converged: {stages}")
    if data is not None:
        fitted = ", ".join(f"{name} {value:.4f}" for name, value in result.scales.items())
        print(
            f"fitted {data.measured_count} measured experiments ({data.spec.loss} loss"
            + (", with the rod reference" if args.with_model else "")
            + f"); scales: {fitted or 'none fitted'}"
        )
    print("validation (3D, Table IV loads, both directions):")
    print(_metrics_table(validation.metrics()))
    print("wrote " + ", ".join(str(path) for path in written))
    print(
        f"times: identification {result.seconds:.1f} s ({len(choice.full)} layouts in full), "
        f"validation {validated:.1f} s, report and figures {reported:.1f} s"
    )
    return 0


def _sweep(args: argparse.Namespace) -> int:
    from ._io import check_output_directory
    from .sweep import OUTPUTS, check_scheduler_address, read_sweep, run_sweep

    workers = _count("--workers", args.workers, 1, 1024)
    if args.scheduler is not None:
        check_scheduler_address(args.scheduler)  # before any line or work
    sweep = read_sweep(args.file)  # every design validated before anything runs
    check_output_directory(args.out, OUTPUTS)
    _stderr(
        f"sweep {args.file}: {len(sweep.designs)} designs over {', '.join(sweep.axes)} "
        f"({sweep.mode}); "
        + (f"scheduler {args.scheduler}" if args.scheduler is not None else "local cluster")
    )
    result = run_sweep(sweep, args.out, args.scheduler, workers, outputs=args.outputs)
    ours = [result.rows[d.id] for d in sweep.designs if d.id in result.rows]
    done = sum(1 for row in ours if row.get("status") == "done")
    print(
        f"sweep: {done} of {len(sweep.designs)} designs done ({result.skipped} from an earlier "
        f"run, {result.ran} run now in {result.seconds:.1f} s), {len(result.failed)} failed"
    )
    for identifier in result.failed:
        print(f"  failed {identifier}: {result.rows[identifier].get('error', '')}")
    print(f"wrote {Path(args.out) / 'results.csv'}, {Path(args.out) / 'summary.png'}")
    return 0


def _compile_ahead(args: argparse.Namespace) -> int:
    config = load_config(args.config)
    joints = _count("--joints", args.joints, 1, MAX_JOINTS) or config.identify.joints
    from .identify.plan import initial_parameters, topology_for
    from .prbm import PrbmChain, statics_for
    from .prbm._compile import builds

    topology = topology_for(config, joints)
    parameters = initial_parameters(config, topology, joints)
    wanted: list[tuple[JointModel, str]] = [(Planar(), "world"), (Planar(), "full")]
    for spatial in (RotationVector, Gimbal):
        wanted += [(spatial(), "world"), (spatial(torsion=True), "magnetic")]
    before = len(builds())
    clock = time.perf_counter()
    for joint, layout in wanted:
        chain = PrbmChain.from_config(config, parameters, topology=topology, joint=joint)
        kind = f"{joint.name}{', torsion' if joint.torsion else ''}"
        _stderr(f"statics of {joints} joints ({kind}), {layout} loads")
        statics_for(chain).kernel(layout)
    from .prbm._compile import cache_directory

    print(
        f"compiled {len(builds()) - before} libraries in {time.perf_counter() - clock:.1f} s "
        f"(the others were in the cache: {cache_directory()})"
    )
    return 0


def _validate(args: argparse.Namespace) -> int:
    config = load_config(args.config)
    from .identify.validate import validate_currents, validate_planes
    from .rod import RodModel

    parameters, topology = _parameters(config, args.params)
    rod = RodModel(config)
    kind = args.joint_type
    planes = validate_planes(config, parameters, topology or None, rod, joints=(joint_named(kind),))
    result = planes.validations[kind][0]  # azimuth 0: the validation loads as given
    metrics = result.metrics()
    currents = validate_currents(
        config, parameters, topology or None, rod, joint=joint_named(kind, torsion=True)
    )
    plane_rms = planes.rms(kind)
    if args.json:
        document = {
            **_format("validate"),
            "joint_type": kind,
            "points": metrics,
            "cases": len(result.labels),
            "failed_cases": result.failed,
            "planes": {
                "azimuths_deg": list(planes.azimuths),
                "position_rms": {
                    name: plane_rms[:, j].tolist() for j, name in enumerate(result.points)
                },
            },
            "currents": {
                "cases": len(currents.labels),
                "failed_cases": currents.failed,
                "points": currents.metrics(),
            },
        }
        print(json.dumps(document, indent=2))
    else:
        print(
            f"validation ({kind} joints): {len(result.labels)} load cases, failed: "
            f"{result.failed or 'none'}"
        )
        print(_metrics_table(metrics))
        print("the same loads turned about the base axis, RMS position [mm]:")
        print(f"{'azimuth':>9} " + " ".join(f"{name:>8}" for name in result.points))
        for a, azimuth in enumerate(planes.azimuths):
            print(f"{azimuth:9g} " + " ".join(f"{1e3 * v:8.4f}" for v in plane_rms[a]))
        print(
            f"{len(currents.labels)} random coil currents (both coil sets), failed: "
            f"{currents.failed or 'none'}"
        )
        print(_metrics_table(currents.metrics()))
    return 0


def _table(model: str, entries: list[dict[str, Any]]) -> str:
    header = (
        f"{'point':>8} {'s [mm]':>9} {'x [mm]':>10} {'y [mm]':>10} {'z [mm]':>10}"
        f" {'bend [deg]':>11} {'azimuth [deg]':>14}"
    )
    lines = [f"model: {model}", header]
    for entry in entries:
        x, y, z = (1e3 * c for c in entry["position"])
        tx, ty, tz = entry["tangent"]
        bend = math.degrees(math.acos(max(-1.0, min(1.0, tz))))
        azimuth = math.degrees(math.atan2(ty, tx)) if math.hypot(tx, ty) > 1e-12 else 0.0
        lines.append(
            f"{entry['name'] or '-':>8} {1e3 * entry['s']:9.3f} {x:10.4f} {y:10.4f} {z:10.4f}"
            f" {bend:11.4f} {azimuth:14.4f}"
        )
    return "\n".join(lines)


# Options that name a file or directory, by their attribute: an empty one is refused (as a
# path, '' would mean the working directory, and a message would say '.').
_PATH_OPTIONS = {
    "params": "--params",
    "config": "--config",
    "output": "-o",
    "out": "--out",
    "data": "--data",
    "plot": "--plot",
    "file": "FILE",
}


def _check_paths(args: argparse.Namespace) -> None:
    for attribute, option in _PATH_OPTIONS.items():
        if getattr(args, attribute, None) == "":
            raise ConfigError(f"{option} '': expected a file or directory name")


# The commands that may compile kernels (PRBM statics, NLPs, the rod).
_COMPILING = {_deflect, _identify, _validate, _reach, _workspace, _compile_ahead}


def main(argv: Sequence[str] | None = None) -> int:
    """Run the command line; returns the exit status."""
    parser = get_argument_parser()
    args = parser.parse_args(argv)
    try:
        # Failures are reported as one line (exit 3 for solvers); NumPy's RuntimeWarnings from
        # the non-finite trial states on the way would only print noise before it.
        _check_paths(args)
        with interrupt_guard(), np.errstate(all="ignore"), warnings.catch_warnings():
            warnings.simplefilter("ignore", RuntimeWarning)
            if args.handler in _COMPILING:  # a compile takes seconds: say so when it starts
                from .prbm._compile import announce_builds

                announce_builds(_stderr)
            return int(args.handler(args))
    except KeyboardInterrupt:
        print(f"{PROG}: interrupted; outputs left as they were", file=sys.stderr)
        return 130
    except ConvergenceError as error:
        print(f"{PROG}: solver failed: {error}", file=sys.stderr)
        return 3
    except CatheterPrbmError as error:
        print(f"{PROG}: error: {error}", file=sys.stderr)
        return 2
    except (OverflowError, FloatingPointError) as error:
        # the last line of defence: inputs that pass every check and still leave the range
        # of floating point somewhere in a solver
        print(
            f"{PROG}: solver failed: a value left the floating-point range ({error}); "
            "check the magnitudes of the inputs",
            file=sys.stderr,
        )
        return 3
    except BrokenPipeError:  # stdout closed early (`| head`): stop quietly, as cat does
        devnull = os.open(os.devnull, os.O_WRONLY)
        os.dup2(devnull, sys.stdout.fileno())
        return 128 + 13  # SIGPIPE


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
