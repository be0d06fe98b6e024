"""The PRBM chain: one description from which the URDF, the Pinocchio model and the CasADi view
are all generated.

A chain of ``n`` joints has ``n + 1`` rigid links along the undeflected tube (+z). Link ``i`` has
normalised length ``r[i]`` (physical ``r[i] L``); joint ``j`` (1-based) sits at arc length
``S_j = L (r[0] + ... + r[j-1])`` and has normalised stiffness ``k[j-1]`` (physical
``k[j-1] E I / L`` for bending, ``k[j-1] G J / L`` for the optional torsion revolute). Reference
points (coils, tip, any other arc length) are rigidly attached to the link that holds them; how
many joints precede each point (the topology) is part of the description.
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass
from functools import cached_property
from pathlib import Path
from typing import Any

import numpy as np

from .._io import parse_json, read_text
from .._io import write_text_atomic as write_text_atomic  # re-exported: prbm.write_text_atomic
from ..config import MAX_JOINTS, CatheterConfig
from ..errors import ConfigError
from .joints import JointModel, Planar, resolve_joint

# |sum(r) - 1| accepted for the normalised link lengths [unitless]. Loose enough for values that
# went through a text file with 10 significant digits, tight enough that a rounded published
# table (Table III sums to 1.00005) is caught rather than silently renormalised.
LENGTH_SUM_TOLERANCE = 1e-9
# A joint closer than this to a reference point it must precede (or follow) still counts as on
# the right side: the point then lies on the joint axis, where both links give the same pose
# [fraction of L].
TOPOLOGY_TOLERANCE = 1e-12

# Table III of the seed paper (stiffnesses k_j normalised by E I / L [N m/rad]). The published
# link lengths are rounded to four digits and sum to 1.00005; TABLE_III_LINK_LENGTHS divides them
# by that sum so that (2d) holds (each value moves by 0.005 %).
_TABLE_III_R = (0.01655, 0.2181, 0.2893, 0.2455, 0.2306)
TABLE_III_LINK_LENGTHS = tuple(value / math.fsum(_TABLE_III_R) for value in _TABLE_III_R)
TABLE_III_STIFFNESS = (8.884, 3.659, 3.996, 2.701)

PARAMS_FORMAT = "catheter-prbm/params"
# Version of the params.json layout; files without ``format_version`` are version 1.
PARAMS_FORMAT_VERSION = 1


@dataclass(frozen=True)
class PrbmParameters:
    """Normalised PRBM parameters.

    Parameters
    ----------
    link_lengths : tuple of float
        ``r``, shape (n + 1,): link lengths as fractions of the tube length L, each >= 0, summing
        to 1 within :data:`LENGTH_SUM_TOLERANCE` [unitless].
    stiffness : tuple of float
        ``k``, shape (n,): joint stiffnesses in units of E I / L, each > 0 [unitless].
    """

    link_lengths: tuple[float, ...]
    stiffness: tuple[float, ...]

    def __post_init__(self) -> None:
        r = _finite_tuple("link_lengths", self.link_lengths)
        k = _finite_tuple("stiffness", self.stiffness)
        if len(k) < 1:
            raise ConfigError("stiffness = []: expected at least one joint")
        if len(k) > MAX_JOINTS:
            raise ConfigError(
                f"stiffness has {len(k)} values: expected at most {MAX_JOINTS} joints "
                "(the limit of docs/configuration.md)"
            )
        if len(r) != len(k) + 1:
            raise ConfigError(
                f"link_lengths has {len(r)} values for {len(k)} joints: expected "
                f"n_joints + 1 = {len(k) + 1}"
            )
        for i, value in enumerate(r):
            if value < 0.0:
                raise ConfigError(f"link_lengths[{i}] = {value!r}: expected >= 0 [unitless]")
        total = math.fsum(r)
        if abs(total - 1.0) > LENGTH_SUM_TOLERANCE:
            raise ConfigError(
                f"link_lengths sum to {total:.12g}: expected 1 within {LENGTH_SUM_TOLERANCE:g} "
                "(they are fractions of the tube length; divide them by their sum)"
            )
        for j, value in enumerate(k):
            if value <= 0.0:
                raise ConfigError(f"stiffness[{j}] = {value!r}: expected > 0 [unitless, E I / L]")
        object.__setattr__(self, "link_lengths", r)
        object.__setattr__(self, "stiffness", k)

    @property
    def n_joints(self) -> int:
        """Number of joints n."""
        return len(self.stiffness)

    @classmethod
    def table_iii(cls) -> PrbmParameters:
        """The seed paper's Table III parameters (4 joints), lengths divided by their sum."""
        return cls(TABLE_III_LINK_LENGTHS, TABLE_III_STIFFNESS)

    @classmethod
    def hencky(cls, n_joints: int) -> PrbmParameters:
        """Hencky's layout: half-length first and last links, equal links between, k_j = n.

        Parameters
        ----------
        n_joints : int
            Number of joints n >= 1.
        """
        if isinstance(n_joints, bool) or not isinstance(n_joints, int) or n_joints < 1:
            raise ConfigError(f"n_joints = {n_joints!r}: expected an integer >= 1")
        r = [1.0 / n_joints] * (n_joints + 1)
        r[0] = r[-1] = 0.5 / n_joints
        return cls(tuple(r), (float(n_joints),) * n_joints)

    def joint_positions(self) -> np.ndarray:
        """Joint arc lengths S_j / L, shape (n,) [unitless]."""
        return np.cumsum(self.link_lengths)[:-1]

    def to_vector(self) -> np.ndarray:
        """``[r, k]``, shape (2 n + 1,) [unitless]."""
        return np.array(self.link_lengths + self.stiffness)


def _finite_tuple(name: str, values: object) -> tuple[float, ...]:
    if isinstance(values, (str, bytes)) or not isinstance(values, Iterable):
        raise ConfigError(f"{name} = {values!r}: expected a list of numbers")
    result = []
    for i, value in enumerate(values):
        if isinstance(value, bool) or not isinstance(value, (int, float, np.floating, np.integer)):
            raise ConfigError(f"{name}[{i}] = {value!r}: expected a number")
        if not math.isfinite(float(value)):
            raise ConfigError(f"{name}[{i}] = {value!r}: expected a finite number")
        result.append(float(value))
    return tuple(result)


@dataclass(frozen=True)
class ReferencePoint:
    """A frame rigidly attached to the chain at an arc length.

    Parameters
    ----------
    name : str
        Frame name (``coil1``, ``coil2``, ``tip``, ...); a valid URDF link name.
    s : float
        Arc length from the base [m].
    joints_before : int
        How many joints precede the point (0..n): it is attached to ``link_<joints_before>``.
    mass : float
        Point mass carried at the frame [kg] (coil masses; 0 for none).
    """

    name: str
    s: float
    joints_before: int
    mass: float = 0.0


@dataclass(frozen=True, init=False)
class PrbmChain:
    """A PRBM of one catheter: parameters, tube constants, joint model and reference points.

    Parameters
    ----------
    parameters : PrbmParameters
        Normalised link lengths and stiffnesses.
    length : float
        Tube length L [m].
    bending_stiffness : float
        E I [N m^2].
    torsional_stiffness : float
        G J [N m^2] (used by torsion coordinates only).
    joint : JointModel
        The kinematics of every joint (:mod:`~catheter_prbm.prbm.joints`): ``Planar()`` (one
        revolute about y: bending in the xz-plane; the default), ``RotationVector(torsion=...)``
        (two bending coordinates with the same stiffness ``k_j E I / L``, axisymmetric; with
        ``torsion`` a twist about z of stiffness ``k_j G J / L``) or ``Gimbal(torsion=...)``
        (revolutes x, y (, z) in sequence, not axisymmetric).
    points : tuple of ReferencePoint
        Reference frames, in increasing arc length; names unique.
    spatial, torsion : bool, optional
        Deprecated (use ``joint``): the joint model's flags.
    joint_type : {"rotation-vector", "gimbal"}, optional
        Deprecated (use ``joint``): the spatial joint model's name.
    """

    parameters: PrbmParameters
    length: float
    bending_stiffness: float
    torsional_stiffness: float
    joint: JointModel
    points: tuple[ReferencePoint, ...]

    def __init__(
        self,
        parameters: PrbmParameters,
        length: float,
        bending_stiffness: float,
        torsional_stiffness: float,
        joint: JointModel | None = None,
        points: Iterable[ReferencePoint] = (),
        *,
        spatial: bool | None = None,
        torsion: bool | None = None,
        joint_type: str | None = None,
    ) -> None:
        joint = resolve_joint("PrbmChain", joint, Planar(), spatial, torsion, joint_type)
        for name, value in (
            ("parameters", parameters),
            ("length", length),
            ("bending_stiffness", bending_stiffness),
            ("torsional_stiffness", torsional_stiffness),
            ("joint", joint),
        ):
            object.__setattr__(self, name, value)
        points = tuple(points)
        names = [point.name for point in points]
        if len(set(names)) != len(names):
            raise ConfigError(f"reference points {names!r}: expected distinct names")
        object.__setattr__(self, "points", tuple(sorted(points, key=lambda p: p.s)))
        check_topology(self.parameters, self.length, self.points)

    # ------------------------------------------------------------------------------------------
    # construction
    # ------------------------------------------------------------------------------------------

    @classmethod
    def from_config(
        cls,
        config: CatheterConfig,
        parameters: PrbmParameters | str | None = None,
        spatial: bool | None = None,
        torsion: bool | None = None,
        topology: Mapping[str, int] | None = None,
        extra_points: Iterable[float] = (),
        joint_type: str | None = None,
        *,
        joint: JointModel | None = None,
    ) -> PrbmChain:
        """The chain of a configured catheter.

        Parameters
        ----------
        config : CatheterConfig
            Tube and coils (coils and the tip become reference points; coil masses are carried).
        parameters : PrbmParameters or "table-iii", optional
            Default: the default catheter's identified PRBM (:func:`parameters_for`), with its
            topology unless ``topology`` is given.
        spatial, torsion : bool, optional
            Deprecated (use ``joint``).
        topology : mapping of str to int, optional
            Joints preceding each named point. Default: as the parameters place them.
        extra_points : iterable of float
            More arc lengths [m] to carry frames (load or report points), named ``s_<mm>mm``
            unless they coincide with a named point.
        joint_type : {"rotation-vector", "gimbal"}, optional
            Deprecated (use ``joint``).
        joint : JointModel, optional
            The joint model, see the class (default ``Planar()``).
        """
        joint = resolve_joint(
            "PrbmChain.from_config", joint, Planar(), spatial, torsion, joint_type
        )
        parameters, default_topology = parameters_for(config, parameters)
        topology = dict(topology or default_topology)
        named = config.named_points
        unknown = sorted(set(topology) - set(named))
        if unknown:
            raise ConfigError(
                f"topology names {unknown!r}: expected reference points {sorted(named)!r}"
            )
        masses = {coil.name: coil.mass for coil in config.coils}
        points = []
        for name, s in named.items():
            before = topology.get(name, joints_before(parameters, config.length, s))
            points.append(ReferencePoint(name, s, before, masses.get(name, 0.0)))
        for value in extra_points:
            s = config.arc_length(value, "reference point")
            if config.point_name(s) is not None or any(abs(p.s - s) <= 1e-15 for p in points):
                continue
            name = f"s_{1e3 * s:.6g}mm".replace(".", "p").replace("-", "m")
            points.append(ReferencePoint(name, s, joints_before(parameters, config.length, s)))
        return cls(
            parameters,
            config.length,
            config.tube.bending_stiffness,
            config.tube.torsional_stiffness,
            joint,
            tuple(points),
        )

    def with_parameters(self, parameters: PrbmParameters) -> PrbmChain:
        """The same chain (joint model, points, topology) with other parameters; checks the
        topology."""
        return PrbmChain(
            parameters,
            self.length,
            self.bending_stiffness,
            self.torsional_stiffness,
            self.joint,
            self.points,
        )

    def with_joint(self, joint: JointModel) -> PrbmChain:
        """The same chain (parameters, points) with another joint model."""
        return PrbmChain(
            self.parameters,
            self.length,
            self.bending_stiffness,
            self.torsional_stiffness,
            joint,
            self.points,
        )

    # ------------------------------------------------------------------------------------------
    # derived
    # ------------------------------------------------------------------------------------------

    @property
    def n_joints(self) -> int:
        """Number of PRBM joints n."""
        return self.parameters.n_joints

    @property
    def spatial(self) -> bool:
        """Whether the joints bend about x and y (``joint.spatial``)."""
        return self.joint.spatial

    @property
    def torsion(self) -> bool:
        """Whether the joints twist about z (``joint.torsion``)."""
        return self.joint.torsion

    @property
    def joint_type(self) -> str:
        """The joint model's name: ``"planar"``, ``"rotation-vector"`` or ``"gimbal"``."""
        return self.joint.name

    @property
    def joint_model(self) -> JointModel:
        """The joint model (as :attr:`joint`)."""
        return self.joint

    @property
    def structure_name(self) -> str:
        """Short name of the joint structure, e.g. ``planar``, ``rotvec_xyz``, ``gimbal_xy``
        (a C identifier stem for compiled functions)."""
        return self.joint.structure_name

    @property
    def axes(self) -> tuple[int, ...]:
        """Coordinate components of each joint, in order (0 = x, 1 = y bending, 2 = z twist)."""
        return self.joint_model.coordinates

    @property
    def n_dofs(self) -> int:
        """Number of revolutes (configuration size) n * len(axes)."""
        return self.n_joints * len(self.axes)

    def dof_names(self) -> list[str]:
        """URDF joint name of every revolute, in configuration order."""
        return [
            f"joint_{j}_{'xyz'[axis]}" for j in range(1, self.n_joints + 1) for axis in self.axes
        ]

    def dof_joint(self) -> np.ndarray:
        """PRBM joint index (0-based) of every revolute, shape (n_dofs,)."""
        return np.repeat(np.arange(self.n_joints), len(self.axes))

    def stiffness_scale(self) -> np.ndarray:
        """Per revolute: physical stiffness / k_j, shape (n_dofs,) [N m/rad]: E I / L for
        bending, G J / L for torsion."""
        scale = [
            (self.torsional_stiffness if axis == 2 else self.bending_stiffness) / self.length
            for _ in range(self.n_joints)
            for axis in self.axes
        ]
        return np.array(scale)

    def physical_stiffness(self) -> np.ndarray:
        """Physical stiffness of every revolute, shape (n_dofs,) [N m/rad]."""
        k = np.asarray(self.parameters.stiffness)[self.dof_joint()]
        return k * self.stiffness_scale()

    def physical_link_lengths(self) -> np.ndarray:
        """Link lengths r_i L, shape (n + 1,) [m]."""
        return np.asarray(self.parameters.link_lengths) * self.length

    def point(self, name: str) -> ReferencePoint:
        """The reference point called ``name``."""
        for point in self.points:
            if point.name == name:
                return point
        raise ConfigError(
            f"reference point {name!r}: unknown; expected one of "
            f"{', '.join(p.name for p in self.points)}"
        )

    @cached_property
    def _point_indices(self) -> dict[float, int]:
        return {point.s: index for index, point in enumerate(self.points)}

    def point_index(self, s: float) -> int:
        """Index of the reference point at arc length ``s`` [m]."""
        index = self._point_indices.get(s)  # the common case: the point's own arc length
        if index is not None:
            return index
        for index, point in enumerate(self.points):
            if abs(point.s - s) <= 1e-12 * self.length:
                return index
        raise ConfigError(
            f"arc length {s!r} m: no reference point of the chain there (points at "
            f"{', '.join(f'{p.s:g}' for p in self.points)} m)"
        )

    def topology(self) -> dict[str, int]:
        """Joints preceding each reference point."""
        return {point.name: point.joints_before for point in self.points}


def default_parameters() -> tuple[PrbmParameters, dict[str, int]]:
    """The default catheter's identified PRBM and its topology (the packaged copy of
    ``urdf/catheter_prbm.params.json``, the default ``catheter-prbm identify`` run)."""
    from importlib import resources

    text = resources.files("catheter_prbm").joinpath("data/default_params.json").read_text()
    return params_from_dict(parse_json(text, "packaged default parameters"), "packaged defaults")


def fits_default(config: CatheterConfig) -> bool:
    """Whether the default identified PRBM describes ``config``'s catheter: the default tube
    and coils at the default positions (other settings, solver or identification, may
    differ)."""
    from ..config import default_config

    default = default_config()
    positions = [(coil.name, coil.position) for coil in config.coils]
    return config.tube == default.tube and positions == [
        (coil.name, coil.position) for coil in default.coils
    ]


def parameters_for(
    config: CatheterConfig, parameters: PrbmParameters | str | None
) -> tuple[PrbmParameters, dict[str, int]]:
    """The PRBM parameters (and topology, possibly empty) to use for ``config``.

    Parameters
    ----------
    parameters : PrbmParameters, "table-iii", "default" or None
        Given parameters; ``"table-iii"`` the paper's Table III; None or ``"default"`` the
        default catheter's identified PRBM, which is the one default everywhere (library,
        command line, URDF) and fits only the default tube and coils.
    """
    if isinstance(parameters, PrbmParameters):
        return parameters, {}
    if parameters == "table-iii":
        return PrbmParameters.table_iii(), {}
    if parameters in (None, "default"):
        if not fits_default(config):
            raise ConfigError(
                "parameters: required for a catheter other than the default tube and coils "
                "(identify it with `catheter-prbm identify` and use its params.json, or name "
                "'table-iii')"
            )
        return default_parameters()
    raise ConfigError(
        f"parameters = {parameters!r}: expected PrbmParameters, 'table-iii' or 'default'"
    )


def joints_before(parameters: PrbmParameters, length: float, s: float) -> int:
    """How many joints of ``parameters`` lie at or before arc length ``s`` [m]."""
    positions = parameters.joint_positions() * length
    return int(np.count_nonzero(positions <= s + TOPOLOGY_TOLERANCE * length))


def check_topology(
    parameters: PrbmParameters, length: float, points: Sequence[ReferencePoint]
) -> None:
    """Raise :class:`ConfigError` if a joint lies on the wrong side of a reference point.

    A point with ``m`` joints before it needs ``S_m <= s <= S_{m+1}`` (``S_0 = 0``,
    ``S_{n+1} = L``) within :data:`TOPOLOGY_TOLERANCE` L.
    """
    n = parameters.n_joints
    bounds = np.concatenate([[0.0], parameters.joint_positions(), [1.0]]) * length
    slack = TOPOLOGY_TOLERANCE * length
    for point in points:
        m = point.joints_before
        if isinstance(m, bool) or not isinstance(m, (int, np.integer)) or not 0 <= m <= n:
            raise ConfigError(
                f"topology {point.name} = {m!r}: expected an integer number of joints in [0, {n}]"
            )
        if not -slack <= point.s <= length + slack:
            raise ConfigError(f"reference point {point.name} s = {point.s!r}: expected [0, L]")
        if m > 0 and bounds[m] > point.s + slack:
            raise ConfigError(
                f"joint {m} at s = {bounds[m]:.6g} m is beyond {point.name} (s = {point.s:.6g} m), "
                f"which it must precede (topology {point.name} = {m})"
            )
        if m < n and bounds[m + 1] < point.s - slack:
            raise ConfigError(
                f"joint {m + 1} at s = {bounds[m + 1]:.6g} m is before {point.name} "
                f"(s = {point.s:.6g} m), which it must follow (topology {point.name} = {m})"
            )


# ----------------------------------------------------------------------------------------------
# params.json
# ----------------------------------------------------------------------------------------------


def params_to_dict(chain: PrbmChain, extra: Mapping[str, Any] | None = None) -> dict[str, Any]:
    """The ``params.json`` content of a chain: normalised and physical values.

    Parameters
    ----------
    chain : PrbmChain
        The chain.
    extra : mapping, optional
        More entries (objective values, settings), merged at the top level.
    """
    p = chain.parameters
    data: dict[str, Any] = {
        "format": PARAMS_FORMAT,
        "format_version": PARAMS_FORMAT_VERSION,
        "n_joints": p.n_joints,
        "link_lengths": list(p.link_lengths),
        "stiffness": list(p.stiffness),
        "topology": chain.topology(),
        "physical": {
            "length": chain.length,
            "bending_stiffness": chain.bending_stiffness,
            "torsional_stiffness": chain.torsional_stiffness,
            "link_lengths": chain.physical_link_lengths().tolist(),
            "joint_positions": (p.joint_positions() * chain.length).tolist(),
            "stiffness": (
                np.asarray(p.stiffness) * chain.bending_stiffness / chain.length
            ).tolist(),
            "torsion_stiffness": (
                np.asarray(p.stiffness) * chain.torsional_stiffness / chain.length
            ).tolist(),
            "units": {
                "length": "m",
                "bending_stiffness": "N m^2",
                "torsional_stiffness": "N m^2",
                "link_lengths": "m",
                "joint_positions": "m",
                "stiffness": "N m/rad",
                "torsion_stiffness": "N m/rad",
            },
        },
    }
    data.update(dict(extra or {}))
    return data


def params_from_dict(data: object, source: str = "params") -> tuple[PrbmParameters, dict[str, int]]:
    """Parameters and topology (possibly empty) from ``params.json`` content.

    Only ``n_joints``, ``link_lengths`` and ``stiffness`` are required; ``topology`` is optional;
    ``format``, if present, must be ``catheter-prbm/params`` (another format's JSON is refused);
    the ``physical`` block and anything else are informational and not read.
    """
    if not isinstance(data, dict):
        raise ConfigError(
            f"{source}: expected a JSON object with n_joints, link_lengths, stiffness"
        )
    kind = data.get("format", PARAMS_FORMAT)
    if kind != PARAMS_FORMAT:
        raise ConfigError(
            f"{source}: format = {kind!r}: expected {PARAMS_FORMAT!r} (a params.json of "
            "identify or export; another tool's JSON is not read as parameters)"
        )
    version = data.get("format_version", 1)
    if isinstance(version, bool) or not isinstance(version, int) or version < 1:
        raise ConfigError(f"{source}: format_version = {version!r}: expected an integer >= 1")
    if version > PARAMS_FORMAT_VERSION:
        raise ConfigError(
            f"{source}: format_version = {version}: this catheter-prbm reads versions up to "
            f"{PARAMS_FORMAT_VERSION}; upgrade the package"
        )
    for key in ("n_joints", "link_lengths", "stiffness"):
        if key not in data:
            raise ConfigError(f"{source}: missing {key!r}")
    n = data["n_joints"]
    if isinstance(n, bool) or not isinstance(n, int) or not 1 <= n <= MAX_JOINTS:
        raise ConfigError(
            f"{source}: n_joints = {n!r}: expected an integer >= 1 and <= {MAX_JOINTS}"
        )
    try:
        parameters = PrbmParameters(data["link_lengths"], data["stiffness"])
    except ConfigError as error:
        raise ConfigError(f"{source}: {error}") from None
    if parameters.n_joints != n:
        raise ConfigError(
            f"{source}: n_joints = {n} but stiffness has {parameters.n_joints} values: expected "
            "one stiffness per joint"
        )
    topology = data.get("topology", {})
    if not isinstance(topology, dict) or not all(
        isinstance(v, int) and not isinstance(v, bool) for v in topology.values()
    ):
        raise ConfigError(f"{source}: topology = {topology!r}: expected {{name: joints before}}")
    return parameters, dict(topology)


def load_params(path: str | Path) -> tuple[PrbmParameters, dict[str, int]]:
    """Read ``params.json``; see :func:`params_from_dict`."""
    path = Path(path)
    text = read_text(path, "params file")
    data = parse_json(text, f"params file {str(path)!r}")
    return params_from_dict(data, f"params file {str(path)!r}")
