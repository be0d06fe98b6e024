"""Measured experiments: the CSV file that ``identify --data`` reads.

One row per quantity, in long form (``docs/configuration.md``, "Measurement files")::

    experiment,type,at,x,y,z,sigma
    1,force,tip,0.005,0,0,
    1,current,coil1,0.1,0,0,
    1,position,coil1,0.0012,0.0,0.0224,1e-4
    1,tangent,tip,0.30,0.0,0.954,0.01

``type`` is an applied ``force`` [N] or ``moment`` [N m] (world frame) at a point, the
``current`` [A] of a coil set's x, y, z coils (``at`` names the set; its torque comes from the
config's field), or a measured ``position`` [m] or ``tangent`` [unit vector] of a point; ``at``
is a named point or an arc length [m]; ``sigma`` is the standard deviation of a measurement (m
for positions, rad for tangents), blank for applied loads and currents. Rows of one experiment
share its loads and currents. Every fault is one :class:`~catheter_prbm.errors.ConfigError`
naming the file and the row (row 1 is the header).
"""

from __future__ import annotations

import csv
import io
import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from ._io import read_text, write_text_atomic
from .config import CatheterConfig
from .errors import ConfigError
from .loads import PointLoad, check_load_number

if TYPE_CHECKING:
    from .rod import RodModel

COLUMNS = ("experiment", "type", "at", "x", "y", "z", "sigma")
# The least sigma of a measurement [m or rad]: a picometre or picoradian, far below any
# tracking, and large enough that a residual in sigmas (up to ~2 L / sigma) and its square
# stay finite (with 1e-300 the report's sums overflow).
MIN_SIGMA = 1e-12
LOAD_TYPES = ("force", "moment", "current")
MEASURED_TYPES = ("position", "tangent")
# A measured tangent's length may differ from 1 by this much (rounding in a CSV export, e.g.
# three printed digits per component); it is normalised [unitless].
TANGENT_LENGTH_TOLERANCE = 1e-2


@dataclass(frozen=True)
class Measurement:
    """One measured quantity of an experiment.

    Attributes
    ----------
    kind : {"position", "tangent"}
    s : float
        Arc length of the point [m].
    value : tuple of 3 float
        Position [m] in the base frame, or unit tangent [unitless].
    sigma : float
        Standard deviation [m for positions, rad for tangents], > 0.
    row : int
        Row of the file (1 is the header).
    """

    kind: str
    s: float
    value: tuple[float, float, float]
    sigma: float
    row: int


@dataclass(frozen=True)
class Experiment:
    """The loads, currents and measurements of one experiment.

    Attributes
    ----------
    name : str
        The ``experiment`` column.
    loads : tuple of PointLoad
        Applied world-frame forces and moments.
    currents : dict of str to tuple of 3 float
        Coil set name to the currents of its x, y, z coils [A] (sets not named carry none).
    measurements : tuple of Measurement
        At least one.
    rows : tuple of int
        The experiment's rows in the file.
    """

    name: str
    loads: tuple[PointLoad, ...]
    currents: dict[str, tuple[float, float, float]]
    measurements: tuple[Measurement, ...]
    rows: tuple[int, ...]


@dataclass
class _Group:
    """An experiment while its rows are read."""

    loads: list[PointLoad] = field(default_factory=list)
    currents: dict[str, tuple[float, float, float]] = field(default_factory=dict)
    measurements: list[Measurement] = field(default_factory=list)
    rows: list[int] = field(default_factory=list)
    seen: set[tuple[str, float]] = field(default_factory=set)


def read_measurements(path: str | Path, config: CatheterConfig) -> list[Experiment]:
    """The experiments of a measurement file, in the order they first appear.

    Parameters
    ----------
    path : str or Path
        A CSV file (UTF-8).
    config : CatheterConfig
        The catheter: named points, coil sets and length for the ``at`` column.
    """
    return parse_measurements(read_text(path, "measurement file"), config, str(path))


def parse_measurements(text: str, config: CatheterConfig, source: str) -> list[Experiment]:
    """:func:`read_measurements` of the text of a file; ``source`` names it in errors."""
    reader = csv.reader(io.StringIO(text.removeprefix("\ufeff")))
    row = 0
    try:
        header: list[str] = []
        while not any(field.strip() for field in header):  # blank lines before it skipped
            header = next(reader)
            row += 1
    except StopIteration:
        raise ConfigError(f"{source}: empty; expected a header {','.join(COLUMNS)}") from None
    except csv.Error as error:
        raise ConfigError(f"{source}: row {row + 1}: {error}") from None
    names = [name.strip() for name in header]
    missing = [name for name in COLUMNS if name not in names]
    unknown = [name for name in names if name not in COLUMNS]
    if missing or unknown or len(names) != len(set(names)):
        raise ConfigError(
            f"{source}: row {row} (header) = {','.join(names)}: expected the columns "
            f"{','.join(COLUMNS)}"
            + (f" (missing {', '.join(missing)})" if missing else "")
            + (f" (unknown {', '.join(unknown)})" if unknown else "")
        )
    index = {name: names.index(name) for name in COLUMNS}
    groups: dict[str, _Group] = {}
    try:
        for fields in reader:
            row += 1
            if not fields or all(not field.strip() for field in fields):
                continue  # blank line
            if len(fields) != len(names):
                raise ConfigError(
                    f"{source}: row {row}: {len(fields)} fields; expected {len(names)} "
                    f"({','.join(names)})"
                )
            values = {name: fields[index[name]].strip() for name in COLUMNS}
            _row(values, config, source, row, groups)
    except csv.Error as error:
        raise ConfigError(f"{source}: row {row}: {error}") from None
    if not groups:
        raise ConfigError(f"{source}: no rows after the header; expected at least one experiment")
    experiments = []
    for name, group in groups.items():
        if not group.measurements:
            raise ConfigError(
                f"{source}: row {group.rows[0]}: experiment {name!r} has no position or "
                "tangent row; expected at least one measurement"
            )
        experiments.append(
            Experiment(
                name,
                tuple(group.loads),
                dict(group.currents),
                tuple(group.measurements),
                tuple(group.rows),
            )
        )
    return experiments


def format_measurements(experiments: list[Experiment], config: CatheterConfig) -> str:
    """The CSV text of ``experiments`` (loads, then currents, then measurements per
    experiment; a point by its name where it has one, else its arc length [m]); numbers in
    ``repr`` form, so that :func:`parse_measurements` reads back the same values."""

    def where(s: float, name: str | None = None) -> str:
        return name or config.point_name(s) or number(s)

    def number(value: float) -> str:
        return repr(float(value))  # the shortest text that reads back the same float

    out = io.StringIO()
    writer = csv.writer(out, lineterminator="\n")
    writer.writerow(COLUMNS)
    for experiment in experiments:
        for load in experiment.loads:
            if load.frame != "world":
                raise ConfigError(
                    f"experiment {experiment.name!r}: a {load.frame}-frame load; measurement "
                    "files hold world-frame loads"
                )
            for kind, vector in (("force", load.force), ("moment", load.moment)):
                if any(vector):
                    writer.writerow(
                        [experiment.name, kind, where(load.s, load.name), *map(number, vector), ""]
                    )
        for coil, currents in experiment.currents.items():
            writer.writerow([experiment.name, "current", coil, *map(number, currents), ""])
        for item in experiment.measurements:
            writer.writerow(
                [
                    experiment.name,
                    item.kind,
                    where(item.s),
                    *map(number, item.value),
                    number(item.sigma),
                ]
            )
    return out.getvalue()


def write_measurements(
    path: str | Path, experiments: list[Experiment], config: CatheterConfig
) -> None:
    """Write :func:`format_measurements` to ``path``, whole or not at all."""
    write_text_atomic(path, format_measurements(experiments, config), "measurement file")


def simulate_experiments(
    config: CatheterConfig,
    cases: list[tuple[PointLoad, ...]],
    currents: list[dict[str, tuple[float, float, float]]] | None = None,
    noise: tuple[float, float] = (0.0, 0.0),
    sigma: tuple[float, float] = (1e-4, 1e-2),
    outliers: tuple[float, float, float] = (0.0, 1e-2, 0.5),
    moment_scale: float = 1.0,
    seed: int = 0,
    rod: RodModel | None = None,
) -> list[Experiment]:
    """Experiments "measured" on the rod: the positions and tangents of every named point
    under each load case, then under each set of coil currents, with Gaussian noise and
    outliers.

    Parameters
    ----------
    config : CatheterConfig
    cases : list of load cases
        Applied world loads, one experiment each (experiments ``1`` .. ``C``).
    currents : list of dict, optional
        Coil set currents [A], one experiment each after the load cases.
    noise : (float, float)
        Standard deviation of the noise: per position component [m], and of the angle a
        tangent is turned by about a random axis normal to it [rad].
    sigma : (float, float)
        The sigma written with each position [m] and tangent [rad].
    outliers : (float, float, float)
        Fraction of the measurements that are outliers, drawn independently [unitless], and
        how far off: a position by this distance in a random direction [m], a tangent turned
        by this angle [rad].
    moment_scale : float
        The rod's coil moments are the config's times this [unitless] (as if the config's
        were off by it).
    seed : int
        The same seed gives the same experiments.
    rod : RodModel, optional
        Default ``RodModel(config)``.
    """
    from .loads import coil_dipoles
    from .rod import RodModel

    rng = np.random.default_rng(seed)
    rod = rod or RodModel(config)
    points = sorted(config.named_points.values())
    fraction, off_position, off_angle = outliers
    scales = {coil.name: moment_scale for coil in config.coils}
    runs: list[tuple[tuple[PointLoad, ...], dict[str, tuple[float, float, float]]]] = [
        (tuple(case), {}) for case in cases
    ] + [((), dict(item)) for item in currents or []]
    result = []
    for index, (loads, coil_currents) in enumerate(runs):
        solution = rod.solve([*loads, *coil_dipoles(config, coil_currents, scales)])
        measured = []
        for s in points:
            position = np.asarray(solution.position(s), dtype=float)
            tangent = np.asarray(solution.tangent(s), dtype=float)
            if noise[0] > 0.0:
                position = position + rng.normal(scale=noise[0], size=3)
            if noise[1] > 0.0:
                tangent = _turned(tangent, abs(rng.normal(scale=noise[1])), rng)
            if fraction > 0.0:
                if rng.random() < fraction:
                    direction = rng.normal(size=3)
                    position = position + off_position * direction / np.linalg.norm(direction)
                if rng.random() < fraction:
                    tangent = _turned(tangent, off_angle, rng)
            measured.append(Measurement("position", s, as_triple(position), sigma[0], 0))
            measured.append(Measurement("tangent", s, as_triple(tangent), sigma[1], 0))
        result.append(Experiment(str(index + 1), loads, coil_currents, tuple(measured), ()))
    return result


def _turned(tangent: np.ndarray, angle: float, rng: np.random.Generator) -> np.ndarray:
    """``tangent`` turned by ``angle`` [rad] about a random axis normal to it."""
    axis = np.cross(tangent, rng.normal(size=3))
    axis /= np.linalg.norm(axis)
    return np.asarray(np.cos(angle) * tangent + np.sin(angle) * np.cross(axis, tangent))


def as_triple(vector: np.ndarray) -> tuple[float, float, float]:
    """``vector`` (3,) as a tuple of 3 floats."""
    x, y, z = (float(v) for v in vector)
    return (x, y, z)


def _row(
    values: dict[str, str],
    config: CatheterConfig,
    source: str,
    row: int,
    groups: dict[str, _Group],
) -> None:
    where = f"{source}: row {row}"
    name, kind, at = values["experiment"], values["type"], values["at"]
    if not name:
        raise ConfigError(f"{where}: experiment is empty; expected a name or number")
    if kind not in LOAD_TYPES + MEASURED_TYPES:
        raise ConfigError(
            f"{where}: type = {kind!r}: expected one of {', '.join(LOAD_TYPES + MEASURED_TYPES)}"
        )
    x, y, z = (_number(f"{where}: {axis}", values[axis]) for axis in "xyz")
    vector = (x, y, z)
    group = groups.setdefault(name, _Group())
    group.rows.append(row)
    sigma_text = values["sigma"]
    if kind in LOAD_TYPES:
        if sigma_text:
            raise ConfigError(
                f"{where}: sigma = {sigma_text!r} on an applied {kind}: expected it blank "
                "(sigma is for measured positions and tangents)"
            )
        if kind == "current":
            coils = {coil.name for coil in config.coils}
            if at not in coils:
                raise ConfigError(
                    f"{where}: current at {at!r}: expected a coil set "
                    f"({', '.join(sorted(coils)) or 'none configured'})"
                )
            if at in group.currents:
                raise ConfigError(
                    f"{where}: a second current row for {at!r} in experiment {name!r}; "
                    "expected one per coil set"
                )
            limit = config.coil(at).max_current
            for axis, value in zip("xyz", vector, strict=True):
                # the tolerance of the catheter's own check: a limit written as a sum reads back
                if abs(value) > limit * (1.0 + 1e-12):
                    raise ConfigError(
                        f"{where}: current {axis} = {values[axis]!r} at {at!r}: beyond the limit "
                        f"coils.{at}.max_current = {limit:g} A; expected |current| <= {limit:g} A"
                    )
            group.currents[at] = vector
            return
        zero = (0.0, 0.0, 0.0)
        force, moment = (vector, zero) if kind == "force" else (zero, vector)
        try:
            load = PointLoad.at(config, at, force, moment)
            check_load_number(load, config.length, config.tube.bending_stiffness)
        except ConfigError as error:
            raise ConfigError(f"{where}: {error}") from None
        group.loads.append(load)
        return
    try:
        s = config.arc_length(at, "measured point")
    except ConfigError as error:
        raise ConfigError(f"{where}: {error}") from None
    if (kind, s) in group.seen:
        raise ConfigError(
            f"{where}: a second {kind} at {at!r} in experiment {name!r}; expected one"
        )
    group.seen.add((kind, s))
    sigma = _number(f"{where}: sigma", sigma_text, blank="a standard deviation > 0")
    unit = "m" if kind == "position" else "rad"
    if not sigma >= MIN_SIGMA:
        raise ConfigError(
            f"{where}: sigma = {sigma_text!r}: expected a standard deviation of at least "
            f"{MIN_SIGMA:g} {unit}"
        )
    if kind == "tangent":
        length = math.hypot(*vector)  # no overflow: a huge tangent reads as its length
        if abs(length - 1.0) > TANGENT_LENGTH_TOLERANCE:
            raise ConfigError(
                f"{where}: tangent ({', '.join(values[a] for a in 'xyz')}) has length "
                f"{length:.4g}: expected a unit vector (within {TANGENT_LENGTH_TOLERANCE:g})"
            )
        if abs(length - 1.0) > 1e-15:  # (a unit vector to rounding reads back as written)
            vector = (x / length, y / length, z / length)
    group.measurements.append(Measurement(kind, s, vector, sigma, row))


def _number(what: str, text: str, blank: str = "a number") -> float:
    if not text:
        raise ConfigError(f"{what} is blank; expected {blank}")
    try:
        value = float(text)
    except ValueError:
        raise ConfigError(f"{what} = {text!r}: expected {blank}") from None
    if not math.isfinite(value):
        raise ConfigError(f"{what} = {text!r}: expected a finite number")
    return value
