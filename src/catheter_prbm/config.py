"""Catheter configuration: a TOML file read into frozen, validated dataclasses.

All values are SI. Derived section properties (second moment of area, E I, G, G J, E A, the
Timoshenko shear coefficient) are computed from the geometry and the material, never typed in.
The embedded default (``data/default.toml``) is the catheter of Table I of the seed paper.

Named points: ``"tip"`` and every coil name (``"coil1"``, ``"coil2"`` by default) are accepted
wherever an arc length is, see :meth:`CatheterConfig.arc_length`.
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass, field
from importlib import resources
from pathlib import Path
from typing import Any

from ._io import parse_toml, read_text
from .errors import ConfigError

ROD_MODELS = ("kirchhoff", "cosserat")


# ----------------------------------------------------------------------------------------------
# field checks: each names the field, the value and what was expected
# ----------------------------------------------------------------------------------------------


def _number(name: str, value: object, unit: str) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise ConfigError(f"{name} = {value!r}: expected a number [{unit}]")
    result = float(value)
    if not math.isfinite(result):
        raise ConfigError(f"{name} = {value!r}: expected a finite number [{unit}]")
    return result


def _positive(name: str, value: object, unit: str) -> float:
    result = _number(name, value, unit)
    if result <= 0.0:
        raise ConfigError(f"{name} = {value!r}: expected a positive number [{unit}]")
    return result


def _non_negative(name: str, value: object, unit: str) -> float:
    result = _number(name, value, unit)
    if result < 0.0:
        raise ConfigError(f"{name} = {value!r}: expected a number >= 0 [{unit}]")
    return result


# Documented limits, checked when a configuration is made, so that no input runs without bound
# (docs/configuration.md, "Limits").
MAX_JOINTS = 20  # PRBM joints: the first spatial solve at 20 joints compiles for minutes
MAX_ROD_STEPS = 100_000  # rod RK4 steps: ~1 s per rod solve at the limit
MIN_ROD_ACCURACY = 1e-10  # rod.accuracy [L]: RK4's error meets rounding's near here
MAX_ITERATIONS = 100_000  # any iteration or step count (rod Newton and continuation, PSO, IPOPT)
MAX_PARTICLES = 10_000  # PSO swarm size
MAX_LOAD_CASES = 100_000  # load cases in the training or the validation set
MAX_SEED = 2**32 - 1  # NumPy's legacy generator, which pyswarms draws from, takes < 2^32
# The magnitudes the solvers represent: every derived scale of the tube (A, I, E I, ..., the
# rod's scales L^2 / (E I) and L / (E I)) lies within [1 / MAX_MAGNITUDE, MAX_MAGNITUDE], and so
# does every load number (L^2 |f| / (E I), L |m| / (E I), :mod:`catheter_prbm.loads`): their
# squares, which norms and Newton steps form, are then finite, normal doubles (1e300 < 1.8e308,
# 1e-300 > 2.2e-308).
MAX_MAGNITUDE = 1e150
# Joint layouts of the identification (IdentifySpec.layout).
LAYOUTS = ("auto", "apportioned", "search")
# Whose positions the default plan weighs (IdentifySpec.positions).
POSITION_WEIGHTS = ("auto", "stage", "all")
# How (2a) sums the weighted errors (IdentifySpec.norm).
OBJECTIVE_NORMS = ("auto", "l1", "l2")


def _integer(name: str, value: object, minimum: int, maximum: int | None = None) -> int:
    expected = f"an integer >= {minimum}" + (f" and <= {maximum}" if maximum is not None else "")
    if isinstance(value, bool) or not isinstance(value, int):
        raise ConfigError(f"{name} = {value!r}: expected {expected}")
    if value < minimum or (maximum is not None and value > maximum):
        shown = (
            repr(value)
            if abs(value) < 10**30
            else f"{str(value)[:12]}... ({len(str(value))} digits)"
        )
        raise ConfigError(f"{name} = {shown}: expected {expected}")
    return value


def _derived(
    sources: tuple[tuple[str, object], ...],
    label: str,
    compute: Any,
    unit: str,
    may_vanish: bool = False,
) -> None:
    """Refuse inputs whose derived quantity ``label`` = ``compute()`` [``unit``] leaves the
    magnitudes the solvers represent (:data:`MAX_MAGNITUDE`; with ``may_vanish``, a load number
    that may be as small as zero, only the upper bound); the error names the inputs."""
    try:
        value = float(compute())
    except (OverflowError, ZeroDivisionError):
        value = math.inf
    lower = 0.0 if may_vanish else 1.0 / MAX_MAGNITUDE
    if not lower <= abs(value) <= MAX_MAGNITUDE:
        named = ", ".join(f"{name} = {source!r}" for name, source in sources)
        expected = (
            f"at most {MAX_MAGNITUDE:g}"
            if may_vanish
            else f"a magnitude within [{lower:g}, {MAX_MAGNITUDE:g}]"
        )
        raise ConfigError(
            f"{named}: {label} = {value:.3g} [{unit}]; expected {expected}, the range the "
            "solvers represent"
        )


def _boolean(name: str, value: object) -> bool:
    if not isinstance(value, bool):
        raise ConfigError(f"{name} = {value!r}: expected true or false")
    return value


def _vector3(name: str, value: object, unit: str) -> tuple[float, float, float]:
    if not isinstance(value, (list, tuple)) or len(value) != 3:
        raise ConfigError(f"{name} = {value!r}: expected a list of 3 numbers [{unit}]")
    x, y, z = (_number(f"{name}[{i}]", v, unit) for i, v in enumerate(value))
    return (x, y, z)


def _unit_vector(name: str, value: object) -> tuple[float, float, float]:
    """A nonzero 3-vector, normalised [unitless]."""
    x, y, z = _vector3(name, value, "unitless")
    # scaled by the largest component first: the squares of 1e200 overflow and those of
    # 5e-324 underflow, and either would make the direction zero
    largest = max(abs(x), abs(y), abs(z))
    if largest == 0.0:
        raise ConfigError(f"{name} = {list(value)!r}: expected a nonzero vector")  # type: ignore[call-overload]
    x, y, z = x / largest, y / largest, z / largest
    norm = math.sqrt(x * x + y * y + z * z)
    return (x / norm + 0.0, y / norm + 0.0, z / norm + 0.0)  # + 0.0: no negative zeros


def _table(name: str, value: object) -> dict[str, Any]:
    if not isinstance(value, dict):
        raise ConfigError(f"{name} = {value!r}: expected a table")
    return value


def _no_unknown_keys(name: str, table: dict[str, Any], allowed: tuple[str, ...]) -> None:
    for key in table:
        if key not in allowed:
            prefix = f"{name}." if name else ""
            raise ConfigError(f"{prefix}{key}: unknown key; expected one of {', '.join(allowed)}")


# ----------------------------------------------------------------------------------------------
# dataclasses
# ----------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class TubeSpec:
    """Geometry and material of the tube: a straight, homogeneous, isotropic circular tube.

    Parameters
    ----------
    youngs_modulus : float
        Young's modulus E [Pa], > 0.
    poissons_ratio : float
        Poisson's ratio nu [unitless], in (-1, 0.5).
    inner_radius : float
        Inner radius [m], >= 0 and below ``outer_radius``.
    outer_radius : float
        Outer radius [m], > 0.
    length : float
        Length L from the clamped base to the free tip [m], > 0.
    shear_coefficient : float or None
        Timoshenko shear coefficient kappa [unitless] used by the Cosserat model; ``None``
        computes Cowper's (1966) value for a hollow circular section.
    density : float
        Density of the tube wall [kg/m^3], > 0: the tube's weight rho A g under gravity (with
        ``gravity.tube``) and the masses and inertias of the exported models (URDF, MJCF). The
        default, 1100, is an example value (a medical polymer), not a measured one.
    joint_damping : float
        Viscous damping of every PRBM joint coordinate in the exported models [N m s/rad],
        >= 0 (example value; it shapes a simulator's approach to rest, not the rest state).
    """

    youngs_modulus: float
    poissons_ratio: float
    inner_radius: float
    outer_radius: float
    length: float
    shear_coefficient: float | None = None
    density: float = 1100.0
    joint_damping: float = 1e-5

    def __post_init__(self) -> None:
        _positive("tube.youngs_modulus", self.youngs_modulus, "Pa")
        nu = _number("tube.poissons_ratio", self.poissons_ratio, "unitless")
        if not -1.0 < nu < 0.5:
            raise ConfigError(
                f"tube.poissons_ratio = {self.poissons_ratio!r}: expected a number in (-1, 0.5)"
            )
        _non_negative("tube.inner_radius", self.inner_radius, "m")
        _positive("tube.outer_radius", self.outer_radius, "m")
        if self.inner_radius >= self.outer_radius:
            raise ConfigError(
                f"tube.inner_radius = {self.inner_radius!r}: expected less than "
                f"tube.outer_radius = {self.outer_radius!r} [m]"
            )
        _positive("tube.length", self.length, "m")
        if self.shear_coefficient is not None:
            _positive("tube.shear_coefficient", self.shear_coefficient, "unitless")
        _positive("tube.density", self.density, "kg/m^3")
        _non_negative("tube.joint_damping", self.joint_damping, "N m s/rad")
        self._check_derived()

    def _check_derived(self) -> None:
        """Every derived section property and scale within the magnitudes the solvers represent
        (:data:`MAX_MAGNITUDE`), each failure naming the inputs it comes from."""
        radii = (("tube.outer_radius", self.outer_radius), ("tube.inner_radius", self.inner_radius))
        material = (("tube.youngs_modulus", self.youngs_modulus), *radii)
        shear = (*material, ("tube.poissons_ratio", self.poissons_ratio))
        scale = (("tube.length", self.length), *material)
        mass = (("tube.density", self.density), ("tube.length", self.length), *radii)
        _derived(radii, "the cross-section area A", lambda: self.area, "m^2")
        _derived(radii, "the second moment of area I", lambda: self.second_moment, "m^4")
        _derived(material, "the bending stiffness E I", lambda: self.bending_stiffness, "N m^2")
        _derived(material, "the axial stiffness E A", lambda: self.axial_stiffness, "N")
        _derived(shear, "the torsional stiffness G J", lambda: self.torsional_stiffness, "N m^2")
        _derived(shear, "the shear stiffness kappa G A", lambda: self.shear_stiffness, "N")
        _derived(
            scale,
            "the force scale L^2 / (E I)",
            lambda: self.length**2 / self.bending_stiffness,
            "1/N",
        )
        _derived(
            scale,
            "the moment scale L / (E I)",
            lambda: self.length / self.bending_stiffness,
            "1/(N m)",
        )
        _derived(scale, "the Euler load pi^2 E I / (4 L^2)", lambda: self.euler_load, "N")
        _derived(
            mass, "the tube's mass rho A L", lambda: self.density * self.area * self.length, "kg"
        )

    @property
    def area(self) -> float:
        """Cross-section area A [m^2]."""
        return math.pi * (self.outer_radius**2 - self.inner_radius**2)

    @property
    def second_moment(self) -> float:
        """Second moment of area I about a diameter [m^4]."""
        return math.pi / 4.0 * (self.outer_radius**4 - self.inner_radius**4)

    @property
    def polar_moment(self) -> float:
        """Polar second moment J = 2 I (torsion constant of a circular tube) [m^4]."""
        return 2.0 * self.second_moment

    @property
    def shear_modulus(self) -> float:
        """Shear modulus G = E / (2 (1 + nu)) [Pa]."""
        return self.youngs_modulus / (2.0 * (1.0 + self.poissons_ratio))

    @property
    def bending_stiffness(self) -> float:
        """Bending stiffness E I, the same about both axes [N m^2]."""
        return self.youngs_modulus * self.second_moment

    @property
    def torsional_stiffness(self) -> float:
        """Torsional stiffness G J [N m^2]."""
        return self.shear_modulus * self.polar_moment

    @property
    def axial_stiffness(self) -> float:
        """Axial stiffness E A [N]."""
        return self.youngs_modulus * self.area

    @property
    def timoshenko_coefficient(self) -> float:
        """Shear coefficient kappa [unitless].

        The configured value, else Cowper's (1966, J. Appl. Mech. 33, 335, Table 1) value for a
        hollow circular section with radius ratio m = r_i / r_o:
        ``6 (1 + nu) (1 + m^2)^2 / ((7 + 6 nu) (1 + m^2)^2 + (20 + 12 nu) m^2)``.
        """
        if self.shear_coefficient is not None:
            return self.shear_coefficient
        nu = self.poissons_ratio
        m2 = (self.inner_radius / self.outer_radius) ** 2
        return (
            6.0
            * (1.0 + nu)
            * (1.0 + m2) ** 2
            / ((7.0 + 6.0 * nu) * (1.0 + m2) ** 2 + (20.0 + 12.0 * nu) * m2)
        )

    @property
    def shear_stiffness(self) -> float:
        """Shear stiffness kappa G A [N]."""
        return self.timoshenko_coefficient * self.shear_modulus * self.area

    @property
    def euler_load(self) -> float:
        """Euler buckling load of the clamped-free tube, pi^2 E I / (4 L^2) [N]."""
        return math.pi**2 * self.bending_stiffness / (4.0 * self.length**2)


@dataclass(frozen=True)
class CoilSpec:
    """A coil set on the tube.

    Parameters
    ----------
    name : str
        Name of the coil set, usable wherever an arc length is (e.g. ``"coil1"``).
    position : float
        Arc length of the coil centre from the clamped base [m], in (0, L].
    mass : float
        Mass of the coil set [kg], >= 0.
    turns : tuple of 3 int
        Turns of the coils whose axes are the coil frame's x, y (side coils) and z (axial coil,
        along the tube), each >= 0 [unitless].
    area : tuple of 3 float
        Area enclosed by one turn of each of those coils [m^2], >= 0.
    max_current : float
        Largest current magnitude allowed in each coil [A], > 0.
    """

    name: str
    position: float
    mass: float = 0.0
    turns: tuple[int, int, int] = (0, 0, 0)
    area: tuple[float, float, float] = (0.0, 0.0, 0.0)
    max_current: float = 1.0

    def __post_init__(self) -> None:
        if not self.name.isidentifier() or self.name == "tip":
            raise ConfigError(
                f"coils.{self.name!r}: expected a coil name made of letters, digits and _ "
                "(not 'tip')"
            )
        _positive(f"coils.{self.name}.position", self.position, "m")
        _non_negative(f"coils.{self.name}.mass", self.mass, "kg")
        if not isinstance(self.turns, (list, tuple)) or len(self.turns) != 3:
            raise ConfigError(
                f"coils.{self.name}.turns = {self.turns!r}: expected 3 integers (x, y, z coils)"
            )
        turns = tuple(
            _integer(f"coils.{self.name}.turns[{i}]", v, 0, 10**9) for i, v in enumerate(self.turns)
        )
        area = _vector3(f"coils.{self.name}.area", self.area, "m^2")
        for i, value in enumerate(area):
            _non_negative(f"coils.{self.name}.area[{i}]", value, "m^2")
        _positive(f"coils.{self.name}.max_current", self.max_current, "A")
        object.__setattr__(self, "turns", turns)
        object.__setattr__(self, "area", area)

    @property
    def moment_per_ampere(self) -> tuple[float, float, float]:
        """N A of the x, y, z coils: the magnetic moment per ampere, coil frame [A m^2 / A]."""
        return tuple(n * a for n, a in zip(self.turns, self.area, strict=True))  # type: ignore[return-value]


@dataclass(frozen=True)
class GravitySpec:
    """Weights under gravity, when enabled: the coil masses as world-fixed point forces and the
    tube's own weight as a world-fixed distributed force.

    Parameters
    ----------
    enabled : bool
        Whether weights are applied.
    magnitude : float
        Gravitational acceleration [m/s^2], >= 0.
    direction : tuple of 3 float
        Direction of gravity in the world frame [unitless]; normalised, must not be zero.
        Default -x: perpendicular to the base axis, in the xz-plane, as in a closed-bore
        scanner whose bore (and field, and catheter base) is horizontal (along the tube, the
        two coil weights would be about five times the tube's buckling load).
    tube : bool
        Whether the tube's own weight, ``rho A g`` per unit length [N/m] (``tube.density``),
        is applied too: along the rod's body, and at the link midpoints of a PRBM (each link's
        weight). Default true; false gives the paper's loads (coil weights only).
    """

    enabled: bool = False
    magnitude: float = 9.81
    direction: tuple[float, float, float] = (-1.0, 0.0, 0.0)
    tube: bool = True

    def __post_init__(self) -> None:
        _boolean("gravity.enabled", self.enabled)
        _boolean("gravity.tube", self.tube)
        _non_negative("gravity.magnitude", self.magnitude, "m/s^2")
        object.__setattr__(self, "direction", _unit_vector("gravity.direction", self.direction))

    @property
    def acceleration(self) -> tuple[float, float, float]:
        """Gravitational acceleration vector in the world frame [m/s^2]."""
        x, y, z = self.direction
        return (self.magnitude * x, self.magnitude * y, self.magnitude * z)


@dataclass(frozen=True)
class FieldSpec:
    """The scanner's static field B0, uniform over the catheter (``[field]`` table).

    Parameters
    ----------
    magnitude : float
        |B0| [T], >= 0 (default 3 T, a clinical high-field scanner).
    direction : tuple of 3 float
        Direction in the world (base) frame, normalised on load, nonzero. Default +z: in a
        cylindrical scanner B0 points along the bore, so this is a catheter base aligned with
        the bore (an example choice); the side coils then bend the straight tube and the axial
        coil acts once it is bent.
    """

    magnitude: float = 3.0
    direction: tuple[float, float, float] = (0.0, 0.0, 1.0)

    def __post_init__(self) -> None:
        _non_negative("field.magnitude", self.magnitude, "T")
        object.__setattr__(self, "direction", _unit_vector("field.direction", self.direction))

    @property
    def vector(self) -> tuple[float, float, float]:
        """B0 in the world frame [T]."""
        x, y, z = self.direction
        return (self.magnitude * x, self.magnitude * y, self.magnitude * z)


@dataclass(frozen=True)
class RodSolverSpec:
    """Settings of the continuum rod reference (:mod:`catheter_prbm.rod`).

    Parameters
    ----------
    model : {"kirchhoff", "cosserat"}
        Kirchhoff: inextensible and unshearable. Cosserat: adds extension (E A) and shear
        (kappa G A).
    steps : int
        Number of fixed RK4 steps over the whole length, >= 8 [unitless]. Each segment between
        load points gets its share, at least one step. The error falls as steps^-4.
    tolerance : float
        Convergence threshold on the shooting residual scaled by L^2 / (E I) (forces) and
        L / (E I) (moments) [unitless], > 0.
    max_iterations : int
        Newton iterations allowed per continuation step, >= 1.
    max_continuation_steps : int
        Load steps allowed from the unloaded state to the full load, >= 1.
    accuracy : float or None
        Target error of the positions at the named points and load points, as a fraction of L
        [unitless], in [1e-10, 1e-2]; None (the default): ``steps`` fixed RK4 steps. With a
        target, each solve chooses its steps: a solve on the N steps the default catheter's
        measured errors predict for it, then the same equilibrium on 2N steps (Newton from the
        first), and the N-step solution is returned once the Richardson estimate of its error,
        16/15 max |p_N - p_2N|, meets the target; otherwise N grows (``docs/rod.md``).
    """

    model: str = "kirchhoff"
    steps: int = 96
    tolerance: float = 1e-11
    max_iterations: int = 16
    max_continuation_steps: int = 400
    accuracy: float | None = None

    def __post_init__(self) -> None:
        if self.model not in ROD_MODELS:
            raise ConfigError(
                f"rod.model = {self.model!r}: expected one of {', '.join(ROD_MODELS)}"
            )
        _integer("rod.steps", self.steps, 8, MAX_ROD_STEPS)
        _positive("rod.tolerance", self.tolerance, "unitless")
        _integer("rod.max_iterations", self.max_iterations, 1, MAX_ITERATIONS)
        _integer("rod.max_continuation_steps", self.max_continuation_steps, 1, MAX_ITERATIONS)
        if self.accuracy is not None:
            value = _positive("rod.accuracy", self.accuracy, "unitless, fraction of L")
            if not MIN_ROD_ACCURACY <= value <= 1e-2:
                raise ConfigError(
                    f"rod.accuracy = {self.accuracy!r}: expected a fraction of L in "
                    f"[{MIN_ROD_ACCURACY:g}, 0.01] (rounding limits the rod near 1e-10 L)"
                )
            object.__setattr__(self, "accuracy", value)


@dataclass(frozen=True)
class SubproblemSpec:
    """One subproblem of Algorithm 1 (the paper's sequential identification).

    Parameters
    ----------
    point : str
        The stage's reference point: the joints before it (and not before the previous stage's
        point) are new variables; the reference points up to it are compared, under the training
        loads at points up to it.
    alpha, beta : tuple of float
        Weights of the position and the angle error of each reference point up to ``point``, in
        arc-length order (objective (2a)) [unitless], >= 0.
    """

    point: str
    alpha: tuple[float, ...]
    beta: tuple[float, ...]


@dataclass(frozen=True)
class LoadRangeSpec:
    """A training or validation load range as written in the config (see ``loads.LoadRange``)."""

    at: str
    quantity: str
    axis: str
    start: float
    stop: float
    increment: float


@dataclass(frozen=True)
class PsoSpec:
    """Global stage: pyswarms ``GlobalBestPSO`` settings.

    Parameters
    ----------
    particles : int
        Swarm size, >= 2.
    iterations : int
        Iterations per subproblem, >= 1.
    cognitive, social, inertia : float
        c1, c2, w of the velocity update [unitless], >= 0.
    """

    particles: int = 40
    iterations: int = 100
    cognitive: float = 0.5
    social: float = 0.3
    inertia: float = 0.7

    def __post_init__(self) -> None:
        _integer("identify.pso.particles", self.particles, 2, MAX_PARTICLES)
        _integer("identify.pso.iterations", self.iterations, 1, MAX_ITERATIONS)
        for key in ("cognitive", "social", "inertia"):
            _non_negative(f"identify.pso.{key}", getattr(self, key), "unitless")


@dataclass(frozen=True)
class IpoptSpec:
    """Local stage: IPOPT settings.

    Parameters
    ----------
    candidates : int
        Best distinct PSO positions refined, >= 0 (0: PSO alone).
    max_iterations : int
        IPOPT iterations per candidate, >= 1.
    tolerance : float
        IPOPT ``tol`` [unitless], > 0.
    smoothing : float
        epsilon of the smooth form (:func:`~catheter_prbm.identify.objective.smooth_form`):
        in the l1 norm each position norm |e| becomes sqrt(|e|^2 + epsilon^2), and so does a
        spatial chain's tangent chord; in a data fit the tangent chord and, under Huber's loss,
        each position residual [unitless], > 0.
    """

    candidates: int = 3
    max_iterations: int = 150
    tolerance: float = 1e-10
    smoothing: float = 1e-9

    def __post_init__(self) -> None:
        _integer("identify.ipopt.candidates", self.candidates, 0, MAX_PARTICLES)
        _integer("identify.ipopt.max_iterations", self.max_iterations, 1, MAX_ITERATIONS)
        _positive("identify.ipopt.tolerance", self.tolerance, "unitless")
        _positive("identify.ipopt.smoothing", self.smoothing, "unitless")


@dataclass(frozen=True)
class CombinedSpec:
    """Extra training loads: random combinations of the training components
    (``[identify.combined]``).

    Parameters
    ----------
    cases : int
        Combined load cases added to the training set, >= 0 (0: none, the default).
    components : int
        Components per case, each drawn from a different training range (a random value of
        its grid), >= 2.
    planes : bool
        Turn every component but the first by a random azimuth about the tube axis (uniform in
        [0, 360) deg), so that the cases bend the tube out of one plane; the identification then
        runs on the spatial chain (rotation-vector joints). False: every component stays in its
        training plane (the xz-plane for Table II).
    seed : int
        Seed of the draw (the cases do not change with ``identify.seed``), >= 0.
    """

    cases: int = 0
    components: int = 2
    planes: bool = False
    seed: int = 0

    def __post_init__(self) -> None:
        _integer("identify.combined.cases", self.cases, 0, MAX_LOAD_CASES)
        _integer("identify.combined.components", self.components, 2, MAX_LOAD_CASES)
        if not isinstance(self.planes, bool):
            raise ConfigError(f"identify.combined.planes = {self.planes!r}: expected true or false")
        _integer("identify.combined.seed", self.seed, 0, MAX_SEED)


# How ``identify --data`` weighs measured residuals (``identify.data.loss``).
DATA_LOSSES = ("huber", "l2")


@dataclass(frozen=True)
class DataSpec:
    """How ``identify --data`` fits measured experiments (``[identify.data]``).

    Each measurement's residual is r = |x - x^| / sigma (positions) or arccos(u . u^) / sigma
    (tangents) [unitless], and the stage objective is sqrt(2 sum rho(r)) over the stage's
    measurements: rho(r) = r^2 / 2 (``l2``: the root of the sum of squares, as (2a) in the
    ``l2`` norm) or Huber's rho, quadratic up to ``huber_threshold`` and linear beyond it.

    Parameters
    ----------
    loss : {"huber", "l2"}
        The loss on each residual; default ``huber`` (robust to outliers).
    huber_threshold : float
        Where Huber's loss turns linear [residuals in sigmas], > 0; default 1.345 (95 %
        efficiency under Gaussian noise).
    outlier_threshold : float
        The report flags a measurement whose residual exceeds this many sigmas, > 0; default 5
        (a position's |x - x^| / sigma of pure noise, sigma per component, is chi-distributed
        with 3 degrees of freedom: RMS sqrt(3), beyond 5 with probability 1.6e-5).
    moment_scale_bounds : (float, float) or ()
        When given, one scale on each coil set's moment per ampere is identified in these
        bounds [unitless], 0 < low < high (the moments are known to a few percent); empty
        (default): the moments as configured.
    modulus_scale_bounds : (float, float) or ()
        When given (with ``--with-model`` only: the rod reference fixes the stiffness
        distribution and the measured experiments its level), one scale on E for the measured
        experiments is identified in these bounds [unitless]; empty (default): E as configured.
    model_position_sigma, model_angle_sigma : float
        With ``--with-model``, the rod reference's poses count as measurements with these
        standard deviations [m], [rad], > 0; default 1e-4 m and 1e-2 rad.
    """

    loss: str = "huber"
    huber_threshold: float = 1.345
    outlier_threshold: float = 5.0
    moment_scale_bounds: tuple[float, ...] = ()
    modulus_scale_bounds: tuple[float, ...] = ()
    model_position_sigma: float = 1e-4
    model_angle_sigma: float = 1e-2

    def __post_init__(self) -> None:
        if self.loss not in DATA_LOSSES:
            raise ConfigError(
                f"identify.data.loss = {self.loss!r}: expected one of {', '.join(DATA_LOSSES)}"
            )
        _positive("identify.data.huber_threshold", self.huber_threshold, "unitless")
        _positive("identify.data.outlier_threshold", self.outlier_threshold, "unitless")
        for name in ("moment_scale_bounds", "modulus_scale_bounds"):
            bounds = getattr(self, name)
            if bounds and not (len(bounds) == 2 and 0.0 < bounds[0] < bounds[1]):
                raise ConfigError(
                    f"identify.data.{name} = {list(bounds)!r}: expected [low, high] with "
                    "0 < low < high [unitless], or [] (not identified)"
                )
        _positive("identify.data.model_position_sigma", self.model_position_sigma, "m")
        _positive("identify.data.model_angle_sigma", self.model_angle_sigma, "rad")


@dataclass(frozen=True)
class IdentifySpec:
    """How ``catheter-prbm identify`` builds the PRBM (``[identify]`` table).

    Parameters
    ----------
    joints : int
        Number of PRBM joints n, >= 1.
    topology : tuple of (str, int)
        Joints preceding each reference point (fixes the layout); empty: chosen by ``layout``.
    layout : {"auto", "apportioned", "search"}
        How the joints are laid out between reference points when ``topology`` is empty:
        ``apportioned`` in proportion to the intervals' lengths (2, 1, 1 joints per
        interval for the default catheter at n = 4, the paper's layout: topology 2, 3, 4),
        ``search`` the layout of least final-stage (2a), of every layout when there are at most
        four, else found by a local search from the apportioned one
        (:mod:`~catheter_prbm.identify.layout`),
        ``auto`` (default) ``search`` at every n.
    positions : {"auto", "stage", "all"}
        Whose positions the default plan's subproblems weigh (when ``subproblems`` is empty):
        ``stage`` the stage point's only (the paper's alpha = [1], [0, 1], [0, 0, 1]), ``all``
        every point up to it (alpha all ones), ``auto`` (default) ``all`` for more than 4
        joints and ``stage`` otherwise.
    angle_weight : float or "auto"
        beta of the default plan's subproblems, on every angle up to the stage point
        [unitless], >= 0; ``auto`` (default) 1 (the paper's) for up to 4 joints and 0.1 for
        more (docs/identification.md, "Angle weight").
    norm : {"auto", "l1", "l2"}
        How (2a) sums the weighted errors over cases and points: ``l1`` the paper's sum,
        ``l2`` the root of the sum of squares (as the validation's RMS errors), ``auto``
        (default) ``l2`` for more than 4 joints and ``l1`` otherwise.
    link_length_bounds : (float, float)
        r_min, r_max of (2b) [unitless], 0 <= r_min < r_max <= 1.
    stiffness_bounds : (float, float)
        k_min, k_max of (2c) [unitless, E I / L], 0 < k_min < k_max.
    bound_width : float
        Later subproblems bound earlier variables to [v (1 - w), v (1 + w)] (within (2b)-(2c))
        around their previous value v [unitless], > 0.
    lateral_seed_force : float
        Lateral tip force added to compressive axial tip loads [N], along +x (the paper's
        1 mN), >= 0.
    seed : int
        Default random seed, >= 0.
    subproblems : tuple of SubproblemSpec
        The plan, in order; empty: the default plan, one per coil, then the tip, with the
        weights of ``positions`` and ``angle_weight`` (up to 4 joints the paper's: alpha 1 on
        the stage point only, beta 1 on all points up to it). Given, it replaces both
        settings; ``norm`` applies to either plan.
    training, validation : tuple of LoadRangeSpec
        Load ranges, each component on its own; empty: Table II (training) and Table IV, in both
        directions (validation), which need coils named coil1 and coil2.
    combined : CombinedSpec
        Extra training cases that combine several components (default none).
    data : DataSpec
        How ``identify --data`` fits measured experiments.
    pso, ipopt : PsoSpec, IpoptSpec
    """

    joints: int = 4
    topology: tuple[tuple[str, int], ...] = ()
    layout: str = "auto"
    positions: str = "auto"
    angle_weight: float | str = "auto"
    norm: str = "auto"
    link_length_bounds: tuple[float, float] = (0.005, 0.6)
    stiffness_bounds: tuple[float, float] = (0.5, 40.0)
    bound_width: float = 0.3
    lateral_seed_force: float = 1e-3
    seed: int = 0
    subproblems: tuple[SubproblemSpec, ...] = ()
    training: tuple[LoadRangeSpec, ...] = ()
    validation: tuple[LoadRangeSpec, ...] = ()
    combined: CombinedSpec = field(default_factory=CombinedSpec)
    data: DataSpec = field(default_factory=DataSpec)
    pso: PsoSpec = field(default_factory=PsoSpec)
    ipopt: IpoptSpec = field(default_factory=IpoptSpec)

    def __post_init__(self) -> None:
        _integer("identify.joints", self.joints, 1, MAX_JOINTS)
        _integer("identify.seed", self.seed, 0, MAX_SEED)
        if self.layout not in LAYOUTS:
            raise ConfigError(
                f"identify.layout = {self.layout!r}: expected one of {', '.join(LAYOUTS)}"
            )
        if self.positions not in POSITION_WEIGHTS:
            raise ConfigError(
                f"identify.positions = {self.positions!r}: expected one of "
                f"{', '.join(POSITION_WEIGHTS)}"
            )
        if self.norm not in OBJECTIVE_NORMS:
            raise ConfigError(
                f"identify.norm = {self.norm!r}: expected one of {', '.join(OBJECTIVE_NORMS)}"
            )
        if self.angle_weight != "auto":
            weight = self.angle_weight
            if (
                isinstance(weight, bool)
                or not isinstance(weight, (int, float))
                or not (math.isfinite(weight) and weight >= 0.0)
            ):
                raise ConfigError(
                    f"identify.angle_weight = {weight!r}: expected 'auto' or a finite number "
                    ">= 0 [unitless]"
                )
        if self.topology and self.layout == "search":
            raise ConfigError(
                "identify.layout = 'search' with identify.topology: the topology fixes the "
                "layout; give one of them"
            )
        low, high = self.link_length_bounds
        if not 0.0 <= low < high <= 1.0:
            raise ConfigError(
                f"identify.link_length_bounds = {list(self.link_length_bounds)!r}: expected "
                "[r_min, r_max] with 0 <= r_min < r_max <= 1"
            )
        low, high = self.stiffness_bounds
        if not 0.0 < low < high:
            raise ConfigError(
                f"identify.stiffness_bounds = {list(self.stiffness_bounds)!r}: expected "
                "[k_min, k_max] with 0 < k_min < k_max"
            )
        _positive("identify.bound_width", self.bound_width, "unitless")
        _non_negative("identify.lateral_seed_force", self.lateral_seed_force, "N")


@dataclass(frozen=True)
class CatheterConfig:
    """A whole catheter description: tube, coil sets, gravity and rod-solver settings.

    Parameters
    ----------
    tube : TubeSpec
        Geometry and material.
    coils : tuple of CoilSpec
        Coil sets, in increasing arc length, each within (0, L].
    gravity : GravitySpec
        Coil weights.
    rod : RodSolverSpec
        Rod reference settings.
    identify : IdentifySpec
        PRBM identification settings.
    magnetic_field : FieldSpec
        The scanner's field for the coil torques (``[field]`` table).
    """

    tube: TubeSpec
    coils: tuple[CoilSpec, ...] = ()
    gravity: GravitySpec = field(default_factory=GravitySpec)
    rod: RodSolverSpec = field(default_factory=RodSolverSpec)
    identify: IdentifySpec = field(default_factory=IdentifySpec)
    magnetic_field: FieldSpec = field(default_factory=FieldSpec)

    def __post_init__(self) -> None:
        names = [coil.name for coil in self.coils]
        if len(set(names)) != len(names):
            raise ConfigError(f"coils: names {names!r}: expected distinct names")
        for coil in self.coils:
            if coil.position > self.tube.length:
                raise ConfigError(
                    f"coils.{coil.name}.position = {coil.position!r}: expected at most "
                    f"tube.length = {self.tube.length!r} [m] (the coil is beyond the tip)"
                )
        object.__setattr__(self, "coils", tuple(sorted(self.coils, key=lambda coil: coil.position)))
        for first, second in zip(self.coils, self.coils[1:], strict=False):
            if first.position == second.position:
                raise ConfigError(
                    f"coils.{second.name}.position = {second.position!r}: the same as "
                    f"coils.{first.name}.position; expected distinct coil positions [m]"
                )
        self._check_load_numbers()

    def _check_load_numbers(self) -> None:
        """The loads the configuration itself defines (the weights under gravity, the training
        and validation ranges, each coil's largest magnetic torque) within the load numbers the
        solvers represent (:data:`MAX_MAGNITUDE`), each failure naming the inputs it comes
        from."""
        tube, length = self.tube, self.tube.length
        ei = tube.bending_stiffness
        # the weights whether or not gravity is enabled: it can be switched on per call
        g = ("gravity.magnitude", self.gravity.magnitude)
        for coil in self.coils:
            _derived(
                (g, (f"coils.{coil.name}.mass", coil.mass)),
                f"the load number L^2 m g / (E I) of {coil.name}'s weight",
                lambda coil=coil: length * length * coil.mass * self.gravity.magnitude / ei,
                "unitless",
                may_vanish=True,
            )
        _derived(
            (g, ("tube.density", tube.density)),
            "the load number L^3 rho A g / (E I) of the tube's weight",
            lambda: length**3 * tube.density * tube.area * self.gravity.magnitude / ei,
            "unitless",
            may_vanish=True,
        )
        for key in ("training", "validation"):
            for i, spec in enumerate(getattr(self.identify, key)):
                scale, formula = (
                    (length * length, "L^2 |f| / (E I)")
                    if spec.quantity == "force"
                    else (length, "L |m| / (E I)")
                )
                for end in ("start", "stop"):
                    value = getattr(spec, end)
                    _derived(
                        ((f"identify.{key}[{i}].{end}", value),),
                        f"the load number {formula}",
                        lambda value=value, scale=scale: scale * abs(value) / ei,
                        "unitless",
                        may_vanish=True,
                    )
        b = ("field.magnitude", self.magnetic_field.magnitude)
        for coil in self.coils:
            _derived(
                (b, (f"coils.{coil.name}.max_current", coil.max_current)),
                f"the load number L |N A| I_max |B| / (E I) of {coil.name}'s largest torque",
                lambda coil=coil: (
                    length
                    * math.hypot(*coil.moment_per_ampere)
                    * coil.max_current
                    * self.magnetic_field.magnitude
                    / ei
                ),
                "unitless",
                may_vanish=True,
            )

    @property
    def length(self) -> float:
        """Tube length L [m]."""
        return self.tube.length

    @property
    def named_points(self) -> dict[str, float]:
        """Named arc lengths: every coil and ``"tip"`` [m]."""
        points = {coil.name: coil.position for coil in self.coils}
        points["tip"] = self.tube.length
        return points

    def coil(self, name: str) -> CoilSpec:
        """The coil set called ``name``."""
        for coil in self.coils:
            if coil.name == name:
                return coil
        raise ConfigError(
            f"coil {name!r}: unknown; expected one of {', '.join(c.name for c in self.coils)}"
        )

    def arc_length(self, at: str | float, name: str = "arc length") -> float:
        """Resolve a named point or a number to an arc length.

        Parameters
        ----------
        at : str or float
            ``"tip"``, a coil name, or an arc length [m] (a number or a numeric string) in
            [0, L].
        name : str
            What the value is, for the error message.

        Returns
        -------
        float
            Arc length from the base [m].
        """
        points = self.named_points
        if isinstance(at, str):
            if at in points:
                return points[at]
            try:
                value = float(at)
            except ValueError:
                raise ConfigError(
                    f"{name} {at!r}: expected a number in [0, {self.length:g}] m or one of "
                    f"{', '.join(points)}"
                ) from None
        elif isinstance(at, bool) or not isinstance(at, (int, float)):
            raise ConfigError(f"{name} {at!r}: expected a number [m] or a named point")
        else:
            value = float(at)
        if not (math.isfinite(value) and 0.0 <= value <= self.length):
            raise ConfigError(
                f"{name} {at!r}: expected an arc length in [0, {self.length:g}] m or one of "
                f"{', '.join(points)}"
            )
        return value

    def point_name(self, s: float) -> str | None:
        """The name of the named point at arc length ``s`` [m], if any."""
        for point, value in self.named_points.items():
            if abs(value - s) <= 1e-12 * self.length:
                return point
        return None


# ----------------------------------------------------------------------------------------------
# reading
# ----------------------------------------------------------------------------------------------

_TUBE_KEYS = (
    "youngs_modulus",
    "poissons_ratio",
    "inner_radius",
    "outer_radius",
    "length",
    "shear_coefficient",
    "density",
    "joint_damping",
)
_COIL_KEYS = ("position", "mass", "turns", "area", "max_current")
_FIELD_KEYS = ("magnitude", "direction")
_GRAVITY_KEYS = ("enabled", "magnitude", "direction", "tube")
_ROD_KEYS = (
    "model",
    "steps",
    "tolerance",
    "max_iterations",
    "max_continuation_steps",
    "accuracy",
)
_TOP_KEYS = ("tube", "coils", "gravity", "rod", "identify", "field")
_IDENTIFY_KEYS = (
    "joints",
    "topology",
    "layout",
    "positions",
    "angle_weight",
    "norm",
    "link_length_bounds",
    "stiffness_bounds",
    "bound_width",
    "lateral_seed_force",
    "seed",
    "subproblem",
    "training",
    "validation",
    "combined",
    "data",
    "pso",
    "ipopt",
)
_DATA_KEYS = (
    "loss",
    "huber_threshold",
    "outlier_threshold",
    "moment_scale_bounds",
    "modulus_scale_bounds",
    "model_position_sigma",
    "model_angle_sigma",
)
_COMBINED_KEYS = ("cases", "components", "planes", "seed")
_SUBPROBLEM_KEYS = ("point", "alpha", "beta")
_RANGE_KEYS = ("at", "quantity", "axis", "start", "stop", "increment")
_PSO_KEYS = ("particles", "iterations", "cognitive", "social", "inertia")
_IPOPT_KEYS = ("candidates", "max_iterations", "tolerance", "smoothing")


def _pair(name: str, value: object, unit: str) -> tuple[float, float]:
    if not isinstance(value, (list, tuple)) or len(value) != 2:
        raise ConfigError(f"{name} = {value!r}: expected a list [min, max] [{unit}]")
    return (_number(f"{name}[0]", value[0], unit), _number(f"{name}[1]", value[1], unit))


def _weights(name: str, value: object) -> tuple[float, ...]:
    if not isinstance(value, (list, tuple)) or not value:
        raise ConfigError(f"{name} = {value!r}: expected a list of weights >= 0")
    return tuple(_non_negative(f"{name}[{i}]", v, "unitless") for i, v in enumerate(value))


def _array_of_tables(name: str, value: object) -> list[dict[str, Any]]:
    if not isinstance(value, list) or not all(isinstance(item, dict) for item in value):
        raise ConfigError(f"{name} = {value!r}: expected an array of tables [[{name}]]")
    return value


def _identify_from_dict(data: dict[str, Any], points: dict[str, float]) -> IdentifySpec:
    _no_unknown_keys("identify", data, _IDENTIFY_KEYS)
    kwargs: dict[str, Any] = {}
    for key in ("joints", "seed", "layout", "positions", "angle_weight", "norm"):
        if key in data:
            kwargs[key] = data[key]
    for key, quantity in (("bound_width", "unitless"), ("lateral_seed_force", "N")):
        if key in data:
            kwargs[key] = _number(f"identify.{key}", data[key], quantity)
    if "link_length_bounds" in data:
        kwargs["link_length_bounds"] = _pair(
            "identify.link_length_bounds", data["link_length_bounds"], "unitless"
        )
    if "stiffness_bounds" in data:
        kwargs["stiffness_bounds"] = _pair(
            "identify.stiffness_bounds", data["stiffness_bounds"], "unitless"
        )
    if "topology" in data:
        topology = _table("identify.topology", data["topology"])
        for name, count in topology.items():
            if name not in points:
                raise ConfigError(
                    f"identify.topology.{name}: unknown point; expected one of {', '.join(points)}"
                )
            _integer(f"identify.topology.{name}", count, 0)
        kwargs["topology"] = tuple(topology.items())
    subproblems = []
    for i, table in enumerate(_array_of_tables("identify.subproblem", data.get("subproblem", []))):
        name = f"identify.subproblem[{i}]"
        _no_unknown_keys(name, table, _SUBPROBLEM_KEYS)
        point = table.get("point")
        if point not in points:
            raise ConfigError(f"{name}.point = {point!r}: expected one of {', '.join(points)}")
        alpha = _weights(f"{name}.alpha", table.get("alpha"))
        beta = _weights(f"{name}.beta", table.get("beta"))
        count = sum(1 for s in points.values() if s <= points[point])
        for label, weights in (("alpha", alpha), ("beta", beta)):
            if len(weights) != count:
                raise ConfigError(
                    f"{name}.{label} has {len(weights)} values: expected {count}, one per "
                    f"reference point up to {point}"
                )
        subproblems.append(SubproblemSpec(point, alpha, beta))
    kwargs["subproblems"] = tuple(subproblems)
    for key in ("training", "validation"):
        ranges = []
        for i, table in enumerate(_array_of_tables(f"identify.{key}", data.get(key, []))):
            name = f"identify.{key}[{i}]"
            _no_unknown_keys(name, table, _RANGE_KEYS)
            for field_name in _RANGE_KEYS:
                if field_name not in table:
                    raise ConfigError(f"{name}.{field_name}: missing")
            if table["at"] not in points:
                raise ConfigError(
                    f"{name}.at = {table['at']!r}: expected one of {', '.join(points)}"
                )
            ranges.append(LoadRangeSpec(**table))
        kwargs[key] = tuple(ranges)
    if "combined" in data:
        combined = _table("identify.combined", data["combined"])
        _no_unknown_keys("identify.combined", combined, _COMBINED_KEYS)
        kwargs["combined"] = CombinedSpec(**combined)
    if "data" in data:
        table = _table("identify.data", data["data"])
        _no_unknown_keys("identify.data", table, _DATA_KEYS)
        options: dict[str, Any] = {}
        for key, value in table.items():
            if key.endswith("_bounds"):
                options[key] = (
                    () if value == [] else _pair(f"identify.data.{key}", value, "unitless")
                )
            elif key == "loss":
                options[key] = value
            else:
                unit = {"model_position_sigma": "m", "model_angle_sigma": "rad"}.get(key)
                options[key] = _number(f"identify.data.{key}", value, unit or "unitless")
        kwargs["data"] = DataSpec(**options)
    if "pso" in data:
        pso = _table("identify.pso", data["pso"])
        _no_unknown_keys("identify.pso", pso, _PSO_KEYS)
        kwargs["pso"] = PsoSpec(**pso)
    if "ipopt" in data:
        ipopt = _table("identify.ipopt", data["ipopt"])
        _no_unknown_keys("identify.ipopt", ipopt, _IPOPT_KEYS)
        kwargs["ipopt"] = IpoptSpec(**ipopt)
    return IdentifySpec(**kwargs)


def config_from_dict(data: dict[str, Any]) -> CatheterConfig:
    """Build a validated :class:`CatheterConfig` from a parsed TOML document.

    Parameters
    ----------
    data : dict
        The document, with tables ``tube`` (required), ``coils``, ``gravity``, ``rod``.

    Raises
    ------
    ConfigError
        For a missing or unknown key, a wrong type or a value out of range.
    """
    _no_unknown_keys("", data, _TOP_KEYS)
    if "tube" not in data:
        raise ConfigError("tube: missing table; expected [tube] with the tube's geometry")
    tube_table = _table("tube", data["tube"])
    _no_unknown_keys("tube", tube_table, _TUBE_KEYS)
    for key in _TUBE_KEYS[:5]:  # the rest are optional
        if key not in tube_table:
            raise ConfigError(f"tube.{key}: missing; expected a number")
    tube = TubeSpec(**tube_table)

    coils = []
    for coil_name, coil_value in _table("coils", data.get("coils", {})).items():
        coil_table = _table(f"coils.{coil_name}", coil_value)
        _no_unknown_keys(f"coils.{coil_name}", coil_table, _COIL_KEYS)
        if "position" not in coil_table:
            raise ConfigError(f"coils.{coil_name}.position: missing; expected a number [m]")
        coils.append(
            CoilSpec(
                name=coil_name,
                position=coil_table["position"],
                mass=coil_table.get("mass", 0.0),
                turns=coil_table.get("turns", (0, 0, 0)),
                area=coil_table.get("area", (0.0, 0.0, 0.0)),
                max_current=coil_table.get("max_current", 1.0),
            )
        )

    gravity_table = _table("gravity", data.get("gravity", {}))
    _no_unknown_keys("gravity", gravity_table, _GRAVITY_KEYS)
    gravity = GravitySpec(**gravity_table)

    rod_table = _table("rod", data.get("rod", {}))
    _no_unknown_keys("rod", rod_table, _ROD_KEYS)
    rod = RodSolverSpec(**rod_table)

    points = {coil.name: coil.position for coil in coils}
    points["tip"] = tube.length
    identify = _identify_from_dict(_table("identify", data.get("identify", {})), points)
    field_table = _table("field", data.get("field", {}))
    _no_unknown_keys("field", field_table, _FIELD_KEYS)
    magnetic_field = FieldSpec(**field_table)
    config = CatheterConfig(
        tube=tube,
        coils=tuple(coils),
        gravity=gravity,
        rod=rod,
        identify=identify,
        magnetic_field=magnetic_field,
    )
    # The [identify] settings that only the identification's plan can judge (its load ranges,
    # topology, subproblems) are checked by catheter_prbm.identify.plan.check_plan, which the
    # command line runs on every configuration it reads and identify() runs first: the
    # configuration does not depend on the identification.
    return config


def load_config(path: str | Path | None = None) -> CatheterConfig:
    """Read a catheter configuration from a TOML file, or the embedded default.

    Parameters
    ----------
    path : str or Path or None
        TOML file; ``None`` reads the embedded default catheter (Table I of the seed paper).

    Raises
    ------
    ConfigError
        If the file cannot be read or parsed, or a field is invalid.
    """
    if path is None:
        text = resources.files("catheter_prbm").joinpath("data/default.toml").read_text("utf-8")
        source = "embedded default"
    else:
        text = read_text(path, "config file")
        source = str(path)
    data = parse_toml(text, f"config file {source!r}")
    return config_from_dict(data)


@functools.lru_cache(maxsize=1)
def default_config() -> CatheterConfig:
    """The embedded default catheter (Table I of the seed paper); read once, and shared (the
    configuration is frozen)."""
    return load_config(None)
