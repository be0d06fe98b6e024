"""Point loads on the tube and grids of load cases.

A load is a point wrench at an arc length ``s``: a force [N] and a moment [N m]. World-fixed loads
(the default) keep their direction in the world frame as the tube bends (dead loads); body-fixed
loads (``frame="body"``) are given in the local frame of the cross-section at ``s`` and turn with
it (follower loads). A load case is a sequence of point loads applied together.

Load grids expand tables such as Tables II and IV of the seed paper: each :class:`LoadRange`
varies one component of the force or moment at one point from ``start`` to ``stop`` by
``increment``; a :class:`LoadGrid` combines its ranges one at a time (``mode="each"``) or as a
Cartesian product (``mode="product"``).
"""

from __future__ import annotations

import itertools
import math
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass

import numpy as np

from .config import MAX_MAGNITUDE, CatheterConfig
from .errors import ConfigError

FRAMES = ("world", "body")
AXES = {"x": 0, "y": 1, "z": 2}
QUANTITIES = ("force", "moment")


def _vector(name: str, value: Iterable[float], unit: str) -> tuple[float, float, float]:
    items = tuple(value)
    if len(items) != 3:
        raise ConfigError(f"{name} = {list(items)!r}: expected 3 components [{unit}]")
    result = []
    for index, item in enumerate(items):
        if isinstance(item, bool) or not isinstance(item, (int, float, np.floating, np.integer)):
            raise ConfigError(f"{name}[{index}] = {item!r}: expected a number [{unit}]")
        if not math.isfinite(float(item)):
            raise ConfigError(f"{name}[{index}] = {item!r}: expected a finite number [{unit}]")
        result.append(float(item))
    return (result[0], result[1], result[2])


@dataclass(frozen=True)
class PointLoad:
    """A point wrench on the tube.

    Parameters
    ----------
    s : float
        Arc length of the loading point from the clamped base [m], > 0 (a load at the clamp
        does not deform the tube).
    force : tuple of 3 float
        Force [N], shape (3,).
    moment : tuple of 3 float
        Moment [N m], shape (3,).
    frame : {"world", "body"}
        ``"world"``: components in the world frame, fixed in direction (dead load).
        ``"body"``: components in the cross-section frame at ``s`` (follower load).
    name : str or None
        Name of the loading point, if it is a named point (for reports).
    """

    s: float
    force: tuple[float, float, float] = (0.0, 0.0, 0.0)
    moment: tuple[float, float, float] = (0.0, 0.0, 0.0)
    frame: str = "world"
    name: str | None = None

    def __post_init__(self) -> None:
        if isinstance(self.s, bool) or not isinstance(self.s, (int, float)):
            raise ConfigError(f"load s = {self.s!r}: expected an arc length [m]")
        if not (math.isfinite(self.s) and self.s > 0.0):
            raise ConfigError(f"load s = {self.s!r}: expected an arc length > 0 [m]")
        object.__setattr__(self, "s", float(self.s))
        object.__setattr__(self, "force", _vector("load force", self.force, "N"))
        object.__setattr__(self, "moment", _vector("load moment", self.moment, "N m"))
        if self.frame not in FRAMES:
            raise ConfigError(f"load frame = {self.frame!r}: expected one of {', '.join(FRAMES)}")

    @classmethod
    def at(
        cls,
        config: CatheterConfig,
        at: str | float,
        force: Iterable[float] = (0.0, 0.0, 0.0),
        moment: Iterable[float] = (0.0, 0.0, 0.0),
        frame: str = "world",
    ) -> PointLoad:
        """A load at a named point (``"coil1"``, ``"tip"``, ...) or an arc length [m].

        Parameters
        ----------
        config : CatheterConfig
            The catheter, to resolve names and check the range (0, L].
        at : str or float
            Named point or arc length [m].
        force : sequence of 3 float
            Force [N], shape (3,).
        moment : sequence of 3 float
            Moment [N m], shape (3,).
        frame : {"world", "body"}
            Frame of the components.
        """
        s = config.arc_length(at, "load point")
        name = at if isinstance(at, str) and at in config.named_points else config.point_name(s)
        return cls(s=s, force=tuple(force), moment=tuple(moment), frame=frame, name=name)  # type: ignore[arg-type]

    @property
    def planar(self) -> bool:
        """Whether the load bends the tube in the xz-plane only (f_y, m_x and m_z zero), as a
        planar PRBM can carry it."""
        return self.force[1] == 0.0 and self.moment[0] == 0.0 and self.moment[2] == 0.0

    def scaled(self, factor: float) -> PointLoad:
        """This load with force and moment multiplied by ``factor`` [unitless]."""
        return PointLoad(
            s=self.s,
            force=tuple(factor * c for c in self.force),  # type: ignore[arg-type]
            moment=tuple(factor * c for c in self.moment),  # type: ignore[arg-type]
            frame=self.frame,
            name=self.name,
        )


@dataclass(frozen=True)
class DipoleLoad:
    """A magnetic dipole carried by the tube at ``s`` in a uniform field: torque (R m) x B.

    The dipole turns with the cross-section (a coil's moment is fixed in the coil), the field is
    fixed in the world; so the torque depends on the configuration, and the load is conservative
    (potential -m . B).

    Parameters
    ----------
    s : float
        Arc length [m], > 0.
    dipole : tuple of 3 float
        Magnetic moment in the cross-section (coil) frame [A m^2], shape (3,).
    field : tuple of 3 float
        Uniform field in the world frame [T], shape (3,).
    name : str or None
        Name of the point (for reports).
    """

    s: float
    dipole: tuple[float, float, float]
    field: tuple[float, float, float]
    name: str | None = None

    def __post_init__(self) -> None:
        if isinstance(self.s, bool) or not isinstance(self.s, (int, float)):
            raise ConfigError(f"dipole s = {self.s!r}: expected an arc length [m]")
        if not (math.isfinite(self.s) and self.s > 0.0):
            raise ConfigError(f"dipole s = {self.s!r}: expected an arc length > 0 [m]")
        object.__setattr__(self, "s", float(self.s))
        object.__setattr__(self, "dipole", _vector("dipole moment", self.dipole, "A m^2"))
        object.__setattr__(self, "field", _vector("magnetic field", self.field, "T"))

    def world_moment(self, rotation: np.ndarray) -> np.ndarray:
        """Torque (R m) x B [N m], shape (3,), for the frame rotation ``rotation`` (3, 3)."""
        return np.cross(np.asarray(rotation) @ np.asarray(self.dipole), np.asarray(self.field))

    def scaled(self, factor: float) -> DipoleLoad:
        """This dipole multiplied by ``factor`` [unitless]."""
        x, y, z = (factor * c for c in self.dipole)
        return DipoleLoad(self.s, (x, y, z), self.field, self.name)


LoadCase = tuple[PointLoad, ...]
AnyLoad = PointLoad | DipoleLoad


def check_load_number(load: AnyLoad, length: float, bending_stiffness: float) -> None:
    """Refuse a load too large for the solvers to represent: a force whose load number
    L^2 |f| / (E I), a moment whose L |m| / (E I), or a dipole whose L |m| |B| / (E I) exceeds
    :data:`~catheter_prbm.config.MAX_MAGNITUDE`. The norms are taken without overflow
    (``math.hypot``); a number that overflows is infinite and so refused.

    Parameters
    ----------
    load : PointLoad or DipoleLoad
        The load.
    length : float
        Tube length L [m].
    bending_stiffness : float
        E I [N m^2].
    """
    if isinstance(load, DipoleLoad):
        numbers = [
            (
                "dipole",
                load.dipole,
                "A m^2",
                "L |m| |B| / (E I)",
                length * math.hypot(*load.dipole) * math.hypot(*load.field) / bending_stiffness,
            )
        ]
    else:
        numbers = [
            (
                "force",
                load.force,
                "N",
                "L^2 |f| / (E I)",
                length * length * math.hypot(*load.force) / bending_stiffness,
            ),
            (
                "moment",
                load.moment,
                "N m",
                "L |m| / (E I)",
                length * math.hypot(*load.moment) / bending_stiffness,
            ),
        ]
    for kind, vector, unit, formula, number in numbers:
        if not number <= MAX_MAGNITUDE:
            where = f"{load.name} (s = {load.s:g} m)" if load.name else f"s = {load.s:g} m"
            raise ConfigError(
                f"{kind} at {where} = {list(vector)!r} [{unit}]: the load number {formula} = "
                f"{number:.3g}; expected at most {MAX_MAGNITUDE:g}, the range the solvers "
                "represent"
            )


def check_distributed_number(
    force: np.ndarray, length: float, bending_stiffness: float, name: str = "distributed force"
) -> None:
    """Refuse a distributed force [N/m], shape (3,), whose load number L^3 |f| / (E I) exceeds
    :data:`~catheter_prbm.config.MAX_MAGNITUDE` (see :func:`check_load_number`)."""
    x, y, z = (float(c) for c in np.asarray(force, dtype=float).reshape(3))
    number = length * length * length * math.hypot(x, y, z) / bending_stiffness
    if not number <= MAX_MAGNITUDE:
        raise ConfigError(
            f"{name} = {[x, y, z]!r} [N/m]: the load number L^3 |f| / (E I) = {number:.3g}; "
            f"expected at most {MAX_MAGNITUDE:g}, the range the solvers represent"
        )


def tube_weight(config: CatheterConfig, force_enabled: bool = False) -> np.ndarray:
    """The tube's weight per unit length, world frame [N/m], shape (3,): ``rho A g`` when
    gravity (or ``force_enabled``) and ``gravity.tube`` are on, else zero.

    Parameters
    ----------
    config : CatheterConfig
        Catheter with the tube's density [kg/m^3] and area [m^2] and the gravity settings.
    force_enabled : bool
        Apply gravity even when ``config.gravity.enabled`` is false.
    """
    if not ((config.gravity.enabled or force_enabled) and config.gravity.tube):
        return np.zeros(3)
    per_length = config.tube.density * config.tube.area
    return per_length * np.asarray(config.gravity.acceleration, dtype=float)


def coil_dipoles(
    config: CatheterConfig,
    currents: Mapping[str, Sequence[float] | np.ndarray],
    scales: Mapping[str, float] | None = None,
) -> list[DipoleLoad]:
    """The dipoles of coil sets' currents in the config's field: m = scale N A I per coil axis
    (coil frame); sets without current carry none.

    Parameters
    ----------
    config : CatheterConfig
    currents : mapping of str to 3 floats
        Coil set name to the currents of its x, y, z coils [A].
    scales : mapping of str to float, optional
        A scale on each set's moment per ampere [unitless] (default 1).
    """
    field = config.magnetic_field.vector
    loads = []
    for name, current in currents.items():
        coil = config.coil(name)
        scale = 1.0 if scales is None else scales.get(name, 1.0)
        x, y, z = (
            scale * m * float(i) for m, i in zip(coil.moment_per_ampere, current, strict=True)
        )
        if x or y or z:
            loads.append(DipoleLoad(coil.position, (x, y, z), field, coil.name))
    return loads


def gravity_loads(config: CatheterConfig, force_enabled: bool = False) -> LoadCase:
    """World-fixed weights of the coil masses.

    Parameters
    ----------
    config : CatheterConfig
        Catheter with coil masses [kg] and the gravity settings (magnitude [m/s^2], direction).
    force_enabled : bool
        Apply gravity even when ``config.gravity.enabled`` is false.

    Returns
    -------
    tuple of PointLoad
        One force m g at each coil with a nonzero mass; empty when gravity is off.
    """
    if not (config.gravity.enabled or force_enabled):
        return ()
    g = config.gravity.acceleration
    return tuple(
        PointLoad(
            s=coil.position,
            force=(coil.mass * g[0], coil.mass * g[1], coil.mass * g[2]),
            name=coil.name,
        )
        for coil in config.coils
        if coil.mass > 0.0
    )


@dataclass(frozen=True)
class LoadRange:
    """One component of a point load swept over a range.

    Parameters
    ----------
    at : str or float
        Loading point: a named point or an arc length [m].
    quantity : {"force", "moment"}
        Which part of the wrench is varied.
    axis : {"x", "y", "z"}
        Which component is varied.
    start, stop : float
        First and last value [N or N m]; ``stop`` may be below ``start`` (the sweep then goes
        down, as the axial tip force of Table IV does).
    increment : float
        Step size magnitude [N or N m], > 0.
    frame : {"world", "body"}
        Frame of the varied component.
    extra : tuple of PointLoad
        Loads applied unchanged with every value of this range (e.g. the constant 1 mN lateral
        tip force the seed paper adds to the axial tip loads).
    """

    at: str | float
    quantity: str
    axis: str
    start: float
    stop: float
    increment: float
    frame: str = "world"
    extra: tuple[PointLoad, ...] = ()

    def __post_init__(self) -> None:
        if self.quantity not in QUANTITIES:
            raise ConfigError(
                f"load range quantity = {self.quantity!r}: expected one of {', '.join(QUANTITIES)}"
            )
        if self.axis not in AXES:
            raise ConfigError(f"load range axis = {self.axis!r}: expected one of x, y, z")
        for key in ("start", "stop", "increment"):
            value = getattr(self, key)
            if (
                isinstance(value, bool)
                or not isinstance(value, (int, float))
                or not math.isfinite(value)
            ):
                raise ConfigError(f"load range {key} = {value!r}: expected a finite number")
        if self.increment <= 0.0:
            raise ConfigError(
                f"load range increment = {self.increment!r}: expected a positive number"
            )

    @property
    def count(self) -> int:
        """Number of values, without making them."""
        return math.floor(abs(self.stop - self.start) / self.increment + 1e-9) + 1

    def values(self) -> np.ndarray:
        """The swept values from ``start`` to ``stop`` inclusive [N or N m], shape (n,)."""
        direction = 1.0 if self.stop >= self.start else -1.0
        return self.start + direction * self.increment * np.arange(self.count)

    def loads(self, config: CatheterConfig) -> list[LoadCase]:
        """One load case per value: the varied component plus ``extra`` loads."""
        cases = []
        for value in self.values():
            vector = [0.0, 0.0, 0.0]
            vector[AXES[self.axis]] = float(value)
            if self.quantity == "force":
                load = PointLoad.at(config, self.at, force=vector, frame=self.frame)
            else:
                load = PointLoad.at(config, self.at, moment=vector, frame=self.frame)
            cases.append((load, *self.extra))
        return cases


@dataclass(frozen=True)
class LoadGrid:
    """A set of load cases expanded from load ranges.

    Parameters
    ----------
    ranges : tuple of LoadRange
        The swept components.
    mode : {"each", "product"}
        ``"each"``: every range on its own (the other components zero), cases concatenated in
        the order of the ranges. ``"product"``: every combination of one value from each range,
        applied together.
    """

    ranges: tuple[LoadRange, ...]
    mode: str = "each"

    def __post_init__(self) -> None:
        if self.mode not in ("each", "product"):
            raise ConfigError(f"load grid mode = {self.mode!r}: expected 'each' or 'product'")

    def cases(self, config: CatheterConfig) -> list[LoadCase]:
        """Expand the grid into load cases for ``config``."""
        per_range = [r.loads(config) for r in self.ranges]
        if self.mode == "each":
            return [case for cases in per_range for case in cases]
        return [
            tuple(load for case in combination for load in case)
            for combination in itertools.product(*per_range)
        ]


NMM = 1e-3  # one newton-millimetre in newton-metres


def table_ii(config: CatheterConfig, lateral_tip_force: float = 1e-3) -> LoadGrid:
    """Training loads of Table II of the seed paper, each component varied on its own.

    The axial tip force f_3z is applied compressive (along -z) together with a constant lateral
    tip force f_3x = ``lateral_tip_force`` [N], as the paper does to avoid buckling.

    Parameters
    ----------
    config : CatheterConfig
        Catheter with coil sets named ``coil1`` and ``coil2``.
    lateral_tip_force : float
        Constant lateral force added to the axial tip loads [N].
    """
    lateral = PointLoad.at(config, "tip", force=(lateral_tip_force, 0.0, 0.0))
    return LoadGrid(
        (
            LoadRange("coil1", "force", "x", 3e-3, 15e-3, 3e-3),
            LoadRange("coil1", "moment", "y", 0.1 * NMM, 0.5 * NMM, 0.1 * NMM),
            LoadRange("coil2", "force", "x", 3e-3, 15e-3, 3e-3),
            LoadRange("coil2", "moment", "y", 0.1 * NMM, 0.5 * NMM, 0.1 * NMM),
            LoadRange("tip", "force", "x", 5e-3, 9e-3, 1e-3),
            LoadRange("tip", "force", "z", -5e-3, -9e-3, 1e-3, extra=(lateral,)),
        )
    )


def table_iv(config: CatheterConfig) -> LoadGrid:
    """Validation loads of Table IV of the seed paper, each component varied on its own.

    Parameters
    ----------
    config : CatheterConfig
        Catheter with coil sets named ``coil1`` and ``coil2``.
    """
    ranges: list[LoadRange] = []
    for point in ("coil1", "coil2"):
        ranges += [
            LoadRange(point, "force", "x", 4.5e-3, 10.5e-3, 3e-3),
            LoadRange(point, "force", "y", 4.5e-3, 10.5e-3, 3e-3),
            LoadRange(point, "moment", "x", 0.05 * NMM, 0.35 * NMM, 0.1 * NMM),
            LoadRange(point, "moment", "y", 0.05 * NMM, 0.35 * NMM, 0.1 * NMM),
        ]
    ranges += [
        LoadRange("tip", "force", "x", 4.5e-3, 10.5e-3, 3e-3),
        LoadRange("tip", "force", "y", 4.5e-3, 10.5e-3, 3e-3),
        LoadRange("tip", "force", "z", -4.5e-3, -10.5e-3, 3e-3),
    ]
    return LoadGrid(tuple(ranges))


def merge_loads(loads: Sequence[PointLoad]) -> dict[tuple[float, str], np.ndarray]:
    """Sum point loads that act at the same arc length in the same frame (dipoles are skipped).

    Returns
    -------
    dict
        ``(s, frame) -> wrench`` with wrench = [force, moment], shape (6,) [N, N m].
    """
    merged: dict[tuple[float, str], np.ndarray] = {}
    for load in loads:
        if isinstance(load, DipoleLoad):
            continue
        key = (load.s, load.frame)
        wrench = merged.setdefault(key, np.zeros(6))
        wrench[:3] += load.force
        wrench[3:] += load.moment
    return merged
