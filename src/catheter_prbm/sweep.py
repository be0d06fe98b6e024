"""Design sweeps on Dask (``catheter-prbm sweep``): many identifications, each one
task, on a local cluster or a real one.

A sweep file (TOML) names a base configuration and the axes of the design grid::

    base = "default"                   # the embedded catheter, or a TOML path (relative to
                                       # the sweep file)
    [sweep]
    mode = "product"                   # or "zip" (the axes side by side, equal lengths)
    "tube.outer_radius" = [0.5e-3, 0.6e-3]
    "coils.coil2.position" = [0.035, 0.0375, 0.04]
    joints = [4, 6, 8]                 # identify.joints
    seeds = [0, 1]                     # identify.seed

An axis is a dotted path into the configuration's TOML tables (any field ``load_config``
reads) with a list of values; ``joints`` and ``seeds`` are short for ``identify.joints`` and
``identify.seed``. Every design's configuration is built and validated before anything runs.

Each design is one task (:func:`run_design`: identify, validate against the rod, write the
usual outputs into ``DIR/designs/<id>/``); results stream into ``DIR/results.csv``, one row per
design, rewritten whole after each one. A design's id is a hash of its axis values and the base
configuration, so rerunning the same command skips the designs already done; a design that
fails is recorded with its error and retried on the next run.
"""

from __future__ import annotations

import copy
import csv
import hashlib
import io
import itertools
import json
import logging
import math
import os
import re
import socket
import time
from collections.abc import Callable
from dataclasses import dataclass
from importlib import resources
from pathlib import Path
from typing import Any

from ._io import parse_toml, read_text, write_text_atomic
from ._signals import deferred_signals
from .config import CatheterConfig, config_from_dict
from .errors import CatheterPrbmError, ConfigError

MODES = ("product", "zip")
# Short axis names.
ALIASES = {"joints": "identify.joints", "seeds": "identify.seed"}
# Most designs a sweep may hold (a typo in a product must not submit millions of tasks).
MAX_DESIGNS = 10_000
# Dask settings of the local cluster's workers. A design is seconds of CPU-bound Python; the
# worker's statistical profiler (a thread sampling every task's stack every 10 ms) and its
# event loop's fast ticks contend with it for the GIL and, with a worker per core, for the
# cores (measured: designs 1.4x slower with 2 workers than with 1 on 2 cores, with them on).
QUIET_WORKERS = {
    "distributed.worker.profile.enabled": False,
    "distributed.admin.tick.interval": "1s",
    "distributed.worker.memory.monitor-interval": "1s",
}
# What DIR may hold (``check_output_directory``): the sweep's own files.
OUTPUTS = ("results.csv", "summary.png", "designs")
# What each design writes into DIR/designs/<id>/: every output of ``identify --out``, or
# params.json alone (its row carries the figures).
DESIGN_OUTPUTS = ("full", "light")
# The design figures of every row (catheter_prbm.workspace), SI units, with their labels.
WORKSPACE_COLUMNS = {
    "lateral_reach": "lateral reach [mm]",
    "max_bend_angle": "largest bend angle [deg]",
    "volume": "workspace volume [cm^3]",
    "deflection_per_ampere": "tip deflection per ampere [mm/A]",
    "lateral_stiffness": "lateral tip stiffness [mN/m]",
    "rod_error_rms": "PRBM vs rod, workspace RMS [mm]",
}
# SI value to the unit of the label above.
_DISPLAY = {
    "lateral_reach": 1e3,
    "max_bend_angle": 180.0 / math.pi,
    "volume": 1e6,
    "deflection_per_ampere": 1e3,
    "lateral_stiffness": 1e3,
    "rod_error_rms": 1e3,
}


@dataclass(frozen=True)
class Design:
    """One point of the design grid.

    Attributes
    ----------
    id : str
        ``d`` and 10 hex digits of a hash of the axis values and the base configuration.
    index : int
        Position in the grid (0-based).
    values : dict of str to object
        Axis name (as written in the sweep file) to value.
    data : dict
        The design's configuration as TOML tables (validated).
    """

    id: str
    index: int
    values: dict[str, Any]
    data: dict[str, Any]

    @property
    def config(self) -> CatheterConfig:
        """The design's configuration."""
        return config_from_dict(copy.deepcopy(self.data))


@dataclass(frozen=True)
class Sweep:
    """A parsed sweep file.

    Attributes
    ----------
    axes : tuple of str
        Axis names, in the file's order.
    mode : {"product", "zip"}
    designs : tuple of Design
    source : str
        The sweep file.
    """

    axes: tuple[str, ...]
    mode: str
    designs: tuple[Design, ...]
    source: str


def read_sweep(path: str | Path) -> Sweep:
    """Read and validate a sweep file (every design's configuration included).

    Raises
    ------
    ConfigError
        One line naming the file and the axis, value or design at fault.
    """
    path = Path(path)
    return parse_sweep(read_text(path, "sweep file"), str(path), path.parent)


def parse_sweep(text: str, source: str, directory: str | Path = ".") -> Sweep:
    """:func:`read_sweep` of the text of a sweep file; a relative ``base`` is read from
    ``directory``."""
    data = parse_toml(text, f"sweep file {source!r}")
    unknown = sorted(set(data) - {"base", "sweep"})
    if unknown:
        raise ConfigError(f"{source}: unknown key {unknown[0]!r}; expected base and [sweep]")
    base_text = _base_text(data.get("base", "default"), source, Path(directory))
    base = parse_toml(base_text, f"{source}: base")
    try:
        config_from_dict(copy.deepcopy(base))
    except ConfigError as error:
        raise ConfigError(f"{source}: base: {error}") from None
    table = data.get("sweep")
    if not isinstance(table, dict) or not table:
        raise ConfigError(f"{source}: [sweep] is missing or empty; expected axes with values")
    table = dict(table)
    mode = table.pop("mode", "product")
    if mode not in MODES:
        raise ConfigError(f"{source}: sweep.mode = {mode!r}: expected one of {', '.join(MODES)}")
    axes: dict[str, list[Any]] = {}
    fields: dict[str, str] = {}  # the config field each axis sets, to its axis
    for name, values in _flatten(table):
        if not isinstance(values, list) or not values:
            raise ConfigError(
                f"{source}: sweep axis {name!r} = {values!r}: expected a non-empty list of values"
            )
        field = ALIASES.get(name, name)
        if field in fields:
            raise ConfigError(
                f"{source}: sweep axes {fields[field]!r} and {name!r} both set {field}; "
                "expected one axis per field"
            )
        fields[field] = name
        axes[name] = values
    if not axes:
        raise ConfigError(f"{source}: [sweep] has no axes; expected at least one")
    lengths = {name: len(values) for name, values in axes.items()}
    if mode == "zip" and len(set(lengths.values())) > 1:
        raise ConfigError(
            f"{source}: sweep.mode = 'zip' with axes of lengths {lengths}: expected equal lengths"
        )
    count = next(iter(lengths.values())) if mode == "zip" else math.prod(lengths.values())
    if count > MAX_DESIGNS:
        raise ConfigError(
            f"{source}: {count} designs: expected at most {MAX_DESIGNS} (fewer values)"
        )
    for name, values in axes.items():  # each axis alone: a bad name or value names the axis
        for value in values:
            _design_data(base, {name: value}, f"{source}: sweep axis {name!r} = {value!r}")
    if mode == "zip":
        grid = [dict(zip(axes, row, strict=True)) for row in zip(*axes.values(), strict=True)]
    else:
        grid = [dict(zip(axes, row, strict=True)) for row in itertools.product(*axes.values())]
    base_key = hashlib.sha256(base_text.encode()).hexdigest()
    designs = []
    seen: dict[str, int] = {}
    for index, values in enumerate(grid):
        label = ", ".join(f"{name} = {value!r}" for name, value in values.items())
        design_data = _design_data(base, values, f"{source}: design {index + 1} ({label})")
        key = json.dumps([base_key, sorted(values.items())], sort_keys=True, default=str)
        identifier = "d" + hashlib.sha256(key.encode()).hexdigest()[:10]
        if identifier in seen:
            raise ConfigError(
                f"{source}: design {index + 1} ({label}) repeats design {seen[identifier] + 1}; "
                "expected distinct values"
            )
        seen[identifier] = index
        designs.append(Design(identifier, index, values, design_data))
    return Sweep(tuple(axes), mode, tuple(designs), source)


def _base_text(base: object, source: str, directory: Path) -> str:
    if base == "default":
        return resources.files("catheter_prbm").joinpath("data/default.toml").read_text("utf-8")
    if not isinstance(base, str) or not base:
        raise ConfigError(
            f"{source}: base = {base!r}: expected 'default' or the path of a catheter TOML"
        )
    path = Path(base)
    return read_text(path if path.is_absolute() else directory / path, f"{source}: base")


def _flatten(table: dict[str, Any], prefix: str = "") -> list[tuple[str, Any]]:
    """Axis names and values of ``[sweep]``: quoted dotted keys, or nested tables."""
    items: list[tuple[str, Any]] = []
    for key, value in table.items():
        name = f"{prefix}{key}"
        if isinstance(value, dict):
            items += _flatten(value, f"{name}.")
        else:
            items.append((name, value))
    return items


def _design_data(base: dict[str, Any], values: dict[str, Any], label: str) -> dict[str, Any]:
    """The base tables with the axis values set, validated by :func:`config_from_dict`."""
    data = copy.deepcopy(base)
    for name, value in values.items():
        path = ALIASES.get(name, name).split(".")
        node = data
        for part in path[:-1]:
            child = node.setdefault(part, {})
            if not isinstance(child, dict):
                raise ConfigError(f"{label}: {part!r} is a value, not a table")
            node = child
        node[path[-1]] = value
    try:
        from .identify.plan import check_plan

        config = config_from_dict(copy.deepcopy(data))
        check_plan(config)
        _check_identifiable(config)
    except ConfigError as error:
        raise ConfigError(f"{label}: {error}") from None
    return data


def _check_identifiable(config: CatheterConfig) -> None:
    """What ``identify`` and its validation would refuse only when they run: training and
    validation loads for the catheter's points, the layout and the subproblem plan."""
    from .identify.plan import stages_for, topology_for, validation_ranges

    n = config.identify.joints
    stages_for(config, n, topology_for(config, n))
    validation_ranges(config)


# ----------------------------------------------------------------------------------------------
# one design
# ----------------------------------------------------------------------------------------------


def run_design(design: Design, out: str, outputs: str = "full") -> dict[str, Any]:
    """Identify and validate one design, measure its workspace, and write its outputs into
    ``out/designs/<id>/`` (``outputs="full"``: the files of ``identify --out``; ``"light"``:
    params.json alone); returns its row of results.csv, with the validation errors and the
    workspace figures (:data:`WORKSPACE_COLUMNS`, prefixed ``workspace_``). A failure of the
    design (no stable fit, a plan the identification refuses) is returned as a row with
    ``status`` ``failed`` and the error, never raised."""
    from .actuation import Catheter
    from .identify import identify
    from .identify.report import params_document, write_outputs
    from .identify.validate import validate_with_baseline
    from .rod import RodModel
    from .workspace import workspace

    clock = time.perf_counter()
    row: dict[str, Any] = {"id": design.id, **_axis_columns(design)}
    row["worker"] = _worker_name()
    try:
        config = design.config
        row.update(seed=config.identify.seed, joints=config.identify.joints)
        rod = RodModel(config)  # one rod model for the identification, validation, report
        result = identify(config, rod=rod)
        validation, baseline = validate_with_baseline(
            config, result.parameters, result.topology, rod
        )
        catheter = Catheter(config, result.parameters, result.topology)
        figures = workspace(catheter).figures
        directory = Path(out) / "designs" / design.id
        if outputs == "light":
            directory.mkdir(parents=True, exist_ok=True)
            document = params_document(result, validation, baseline)
            write_text_atomic(
                directory / "params.json", json.dumps(document, indent=2) + "\n", "params file"
            )
        else:
            write_outputs(directory, config, result, validation, baseline, rod)
    except Exception as error:  # any design error is recorded, never fatal to the sweep
        row.update(status="failed", error=_one_line(error))
    else:
        row.update(
            status="done",
            link_lengths=" ".join(repr(v) for v in result.parameters.link_lengths),
            stiffness=" ".join(repr(v) for v in result.parameters.stiffness),
            objective=result.stages[-1].objective,
            error="",
        )
        for point, metrics in validation.metrics().items():
            row[f"{point}_position_rms"] = metrics["position_rms"]
            row[f"{point}_position_max"] = metrics["position_max"]
        for key in (*WORKSPACE_COLUMNS, "rod_error_max"):
            row[f"workspace_{key}"] = figures[key]
    row["seconds"] = time.perf_counter() - clock
    return row


def _one_line(error: BaseException) -> str:
    """The first line of an error, with its type unless it is one of the package's."""
    text = (str(error).splitlines() or [""])[0]
    return text if isinstance(error, CatheterPrbmError) else f"{type(error).__name__}: {text}"


def _failed_row(design: Design, error: BaseException) -> dict[str, Any]:
    """The row of a design whose task itself failed (a worker lost, a task error)."""
    return {"id": design.id, **_axis_columns(design), "status": "failed", "error": _one_line(error)}


def _axis_columns(design: Design) -> dict[str, Any]:
    return {f"axis:{name}": _cell(value) for name, value in design.values.items()}


def _cell(value: Any) -> Any:
    return json.dumps(value) if isinstance(value, (list, dict)) else value


def _worker_name() -> str:
    try:
        from distributed import get_worker

        return str(get_worker().address)
    except (ImportError, ValueError):
        return f"{socket.gethostname()}:{os.getpid()}"


# ----------------------------------------------------------------------------------------------
# results
# ----------------------------------------------------------------------------------------------


def read_results(path: str | Path) -> list[dict[str, str]]:
    """The rows of an earlier results.csv (none if it does not exist)."""
    path = Path(path)
    if not path.exists():
        return []
    return list(csv.DictReader(io.StringIO(read_text(path, "results file"))))


def results_csv(sweep: Sweep, rows: dict[str, dict[str, Any]]) -> str:
    """results.csv for the rows known so far, in design order; SI units (positions [m],
    seconds [s]); ``link_lengths`` and ``stiffness`` as space-separated numbers."""
    keys = [key for row in rows.values() for key in row]  # first appearance
    # this sweep's axes, then those of other sweeps' rows kept in DIR
    axes = list(
        dict.fromkeys(
            [f"axis:{name}" for name in sweep.axes] + [k for k in keys if k.startswith("axis:")]
        )
    )
    metrics = list(
        dict.fromkeys(
            key
            for key in keys
            if key.endswith(("_rms", "_max")) and not key.startswith("workspace_")
        )
    )
    figures = [f"workspace_{key}" for key in (*WORKSPACE_COLUMNS, "rod_error_max")]
    columns = [
        "id",
        "status",
        *axes,
        "seed",
        "joints",
        "link_lengths",
        "stiffness",
        "objective",
        *metrics,
        *figures,
        "seconds",
        "worker",
        "error",
    ]
    out = io.StringIO()
    writer = csv.DictWriter(out, columns, extrasaction="ignore", lineterminator="\n")
    writer.writeheader()
    for design in sweep.designs:
        if design.id in rows:
            writer.writerow(rows[design.id])
    known = {design.id for design in sweep.designs}
    for identifier, row in rows.items():  # rows of other sweeps in DIR: kept, after these
        if identifier not in known:
            writer.writerow(row)
    return out.getvalue()


@dataclass(frozen=True)
class SweepResult:
    """What a sweep run did.

    Attributes
    ----------
    rows : dict of str to dict
        Every design's row by id (the ones done before included).
    skipped : int
        Designs already done in an earlier run.
    ran : int
        Designs run now.
    failed : list of str
        Ids of the designs that failed (now).
    seconds : float
        Wall time [s].
    """

    rows: dict[str, dict[str, Any]]
    skipped: int
    ran: int
    failed: list[str]
    seconds: float


def run_sweep(
    sweep: Sweep,
    out: str | Path,
    scheduler: str | None = None,
    workers: int | None = None,
    progress: bool = True,
    on_result: Callable[[dict[str, Any]], None] | None = None,
    outputs: str = "full",
) -> SweepResult:
    """Run every design of ``sweep`` not done yet on Dask and write ``out``.

    Parameters
    ----------
    sweep : Sweep
    out : str or Path
        Output directory: results.csv, summary.png, designs/<id>/.
    scheduler : str, optional
        Address of a running Dask scheduler (``tcp://host:8786``); default a local cluster.
    workers : int, optional
        Worker processes of the local cluster (default: the CPU count, at most the designs to
        run); one thread each.
    progress : bool
        A progress bar over designs on stderr.
    on_result : callable, optional
        Called with each row as it arrives.
    outputs : {"full", "light"}
        What each design writes (:func:`run_design`).
    """
    import dask
    from distributed import Client, LocalCluster, as_completed
    from tqdm import tqdm

    clock = time.perf_counter()
    if outputs not in DESIGN_OUTPUTS:
        raise ConfigError(f"--outputs {outputs!r}: expected one of {', '.join(DESIGN_OUTPUTS)}")
    if scheduler is not None and workers is not None:
        raise ConfigError("--workers: for the local cluster only (a scheduler has its own workers)")
    if scheduler is not None:
        check_scheduler_address(scheduler)
    # absolute: the workers write the designs' outputs, each from its own directory
    out = Path(out).absolute()
    results_path = out / "results.csv"
    earlier = {row["id"]: row for row in read_results(results_path)}
    rows: dict[str, dict[str, Any]] = {}
    todo = []
    for design in sweep.designs:
        row = earlier.get(design.id)
        done = (out / "designs" / design.id / "params.json").is_file()  # written whole
        if row and row.get("status") == "done" and done:
            rows[design.id] = row
        else:
            todo.append(design)
    known = {design.id for design in sweep.designs}
    rows.update({key: row for key, row in earlier.items() if key not in known})  # kept as is
    skipped = len(sweep.designs) - len(todo)
    failed: list[str] = []
    if todo:
        count = workers or min(len(todo), os.cpu_count() or 1)
        cluster = client = None
        bar = tqdm(total=len(sweep.designs), initial=skipped, unit="design", disable=not progress)
        try:
            if scheduler is None:
                # a Ctrl-C inside LocalCluster's start leaves workers that neither we (no handle
                # yet) nor Dask's exit hook can close: held until the cluster is up, then raised
                with deferred_signals(), dask.config.set(QUIET_WORKERS):
                    cluster = LocalCluster(
                        n_workers=count,
                        threads_per_worker=1,
                        processes=True,
                        dashboard_address=None,
                        silence_logs=logging.ERROR,
                    )
                    client = Client(cluster, set_as_default=False)
            else:
                client = _connect(scheduler)
            (out / "designs").mkdir(parents=True, exist_ok=True)
            submitted = {
                client.submit(
                    run_design, design, str(out), outputs, pure=False, key=f"design-{design.id}"
                ): design
                for design in todo
            }
            for future in as_completed(list(submitted), loop=client.loop):
                try:
                    row = future.result()
                except Exception as error:  # the task itself failed (e.g. its worker died)
                    row = _failed_row(submitted[future], error)
                rows[row["id"]] = row
                if row["status"] != "done":
                    failed.append(row["id"])
                write_text_atomic(results_path, results_csv(sweep, rows), "results file")
                bar.update(1)
                bar.set_postfix(failed=len(failed))
                if on_result is not None:
                    on_result(row)
        finally:
            bar.close()
            if client is not None:
                client.close()
            if cluster is not None:
                cluster.close()
    out.mkdir(parents=True, exist_ok=True)
    write_text_atomic(results_path, results_csv(sweep, rows), "results file")
    draw_summary(out / "summary.png", sweep, rows)
    return SweepResult(rows, skipped, len(todo), failed, time.perf_counter() - clock)


# Seconds to reach a scheduler before giving up.
CONNECT_TIMEOUT = 20.0
# A scheduler address: [protocol://]host:port, host a name, an IPv4 address or [IPv6].
_ADDRESS = re.compile(
    r"(?:(?:tcp|tls|ws|wss|ucx)://)?(?:\[[0-9A-Fa-f:.]+\]|[A-Za-z0-9](?:[A-Za-z0-9.-]*[A-Za-z0-9])?)"
    r":(?P<port>[0-9]{1,5})"
)


def check_scheduler_address(address: str) -> None:
    """Raise ConfigError unless ``address`` reads as a Dask scheduler address
    (``[tcp|tls|ws|wss|ucx://]host:port``, port 1-65535), before any connection is tried
    (a malformed one otherwise stalls in Dask for tens of seconds)."""
    match = _ADDRESS.fullmatch(address)
    if match is None or not 1 <= int(match["port"]) <= 65535:
        raise ConfigError(
            f"--scheduler {address!r}: expected an address such as tcp://host:8786 "
            "(protocol tcp, tls, ws, wss or ucx; a port 1-65535)"
        )


def _unreachable(address: str) -> str | None:
    """Why nothing can listen at a TCP-based ``address`` (a refused connection, an unknown
    host), found in one attempt: Dask's client retries those until its timeout. None where a
    connection is accepted, or cannot be decided here (a timeout, or the ucx protocol)."""
    protocol, _, rest = address.rpartition("://")
    if protocol not in ("", "tcp", "tls", "ws", "wss"):
        return None
    host, _, port = rest.rpartition(":")
    try:
        with socket.create_connection((host.strip("[]"), int(port)), timeout=CONNECT_TIMEOUT):
            return None
    except ConnectionRefusedError:
        return "connection refused: no scheduler listens there"
    except socket.gaierror as error:
        return f"unknown host {host!r}: {error.strerror}"
    except OSError:
        return None


def _connect(address: str) -> Any:
    """A client of the scheduler at ``address``; a ConfigError naming it if it cannot be
    reached."""
    from distributed import Client

    reason = _unreachable(address)
    if reason is not None:
        raise ConfigError(f"--scheduler {address!r}: cannot connect ({reason})")
    try:
        return Client(address, timeout=CONNECT_TIMEOUT, set_as_default=False)
    except (OSError, ValueError, TypeError) as error:  # TimeoutError is an OSError
        detail = (str(error).splitlines() or [type(error).__name__])[0]
        raise ConfigError(f"--scheduler {address!r}: cannot connect ({detail})") from None


# ----------------------------------------------------------------------------------------------
# summary figure
# ----------------------------------------------------------------------------------------------


def design_error(row: dict[str, Any]) -> float:
    """A design's validation error: the largest RMS position error over its points [m]
    (NaN if it failed)."""
    values = [float(v) for k, v in row.items() if k.endswith("_position_rms") and v != ""]
    return max(values) if values and row.get("status") == "done" else math.nan


def pareto_front(points: list[tuple[float, float]]) -> list[tuple[float, float]]:
    """The (joints, error) pairs no other pair beats in both (fewer or equal joints and a
    smaller or equal error, one of them strictly), sorted by joints."""
    front: list[tuple[float, float]] = []
    for joints, error in sorted(set(points)):
        if not front or error < front[-1][1]:
            front.append((joints, error))
    return front


def _figure_value(row: dict[str, Any], key: str) -> float:
    """A row's value of a summary figure in its display unit (NaN if absent or failed)."""
    if key == "error":
        return 1e3 * design_error(row)
    text = row.get(f"workspace_{key}", "")
    if row.get("status") != "done" or text in ("", None):
        return math.nan
    return float(text) * _DISPLAY[key]


# Axes whose values are labels, not quantities (a seed is a name for a run).
_CATEGORICAL = {"seeds", "identify.seed"}


def draw_summary(path: Path, sweep: Sweep, rows: dict[str, dict[str, Any]]) -> None:
    """``summary.png``: every design figure (the validation error and the workspace figures,
    one row of panels each) against each axis of more than one value, then against the
    validation error (the trade-off), and the Pareto front of error against joints. Written
    whole or not at all."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    done = [(d, rows[d.id]) for d in sweep.designs if d.id in rows]
    figures = {"error": "worst RMS position error [mm]", **WORKSPACE_COLUMNS}
    present = [
        key
        for key in figures
        if key == "error" or any(not math.isnan(_figure_value(row, key)) for _, row in done)
    ]
    # an axis of one value (joints = [4]) says nothing against the others: left out
    shown = [name for name in sweep.axes if len({str(d.values[name]) for d, _ in done}) > 1]
    shown = shown or list(sweep.axes[:1])
    columns = len(shown) + 1
    figure, axes = plt.subplots(
        len(present), columns, figsize=(3.6 * columns, 2.6 * len(present)), squeeze=False
    )
    for line, key in zip(axes, present, strict=True):
        ys = [_figure_value(row, key) for _, row in done]
        for panel, name in zip(line, shown, strict=False):
            values = [d.values[name] for d, _ in done]
            labels = list(dict.fromkeys(str(v) for v in values))
            numeric = name not in _CATEGORICAL and all(
                isinstance(v, (int, float)) and not isinstance(v, bool) for v in values
            )
            xs = [float(v) if numeric else labels.index(str(v)) for v in values]
            panel.plot(xs, ys, "o", alpha=0.7)
            failed = [x for x, y in zip(xs, ys, strict=True) if math.isnan(y)]
            if failed and key == "error":
                panel.plot(failed, [0.0] * len(failed), "rx", label="failed")
                panel.legend(fontsize=7)
            if not numeric:
                panel.set_xticks(range(len(labels)), labels, rotation=30, fontsize=7)
            panel.set_xlabel(name, fontsize=8)
            panel.set_ylabel(figures[key], fontsize=8)
            panel.tick_params(labelsize=7)
        last = line[-1]
        if key == "error":
            points = [
                (float(row["joints"]), 1e3 * design_error(row))
                for _, row in done
                if not math.isnan(design_error(row))
            ]
            if points:
                last.plot(*zip(*points, strict=True), "o", alpha=0.5, label="designs")
                front = pareto_front(points)
                last.plot(
                    *zip(*front, strict=True), "k-o", drawstyle="steps-post", label="Pareto front"
                )
                last.legend(fontsize=7)
            last.set_xlabel("joints", fontsize=8)
            last.set_title("error against joints", fontsize=9)
        else:
            errors = [_figure_value(row, "error") for _, row in done]
            last.plot(errors, ys, "o", alpha=0.7)
            last.set_xlabel("worst RMS position error [mm]", fontsize=8)
            last.set_title("against the validation error", fontsize=9)
        last.set_ylabel(figures[key], fontsize=8)
        last.tick_params(labelsize=7)
    figure.suptitle(
        f"{Path(sweep.source).name}: Table IV validation against the rod, and the workspace "
        "within the current limits"
    )
    figure.tight_layout()
    buffer = io.BytesIO()
    figure.savefig(buffer, format="png", dpi=110)
    plt.close(figure)
    from ._io import write_bytes_atomic

    write_bytes_atomic(path, buffer.getvalue(), "summary figure")
