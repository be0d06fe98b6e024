"""Joint models of a PRBM: how a joint's coordinates turn the next link, and which axes they
turn it about.

A PRBM joint ``j`` carries coordinates ``theta_j`` (one, two or three angles) and gives the
rotation of link ``j`` relative to link ``j - 1``, ``E_j = E(theta_j)``. The statics need two
things of it, both in the parent link's frame:

- the relative rotation ``E(theta)`` (3, 3), and
- the axes ``A(theta)`` (3, n_coords): the angular velocity of the child, in the parent's frame,
  per unit rate of each coordinate, ``omega = A(theta) theta_dot``. A joint's generalized force
  is then ``A^T M`` with M the moment about the joint of every load distal to it.

Its spring energy is ``1/2 sum_c k_c theta_c^2``: the bending stiffness ``k_j E I / L`` on the x
and y coordinates, the torsion stiffness on z.

Three models, each a type (:class:`Planar`, :class:`RotationVector`, :class:`Gimbal`, all
:class:`JointModel`) that owns its CasADi kinematics, the Pinocchio joint it maps to, and what
the URDF and MJCF writers put in a file for it. A chain takes one instance for all its joints,
``PrbmChain.from_config(config, joint=RotationVector(torsion=True))``:

``planar`` (:class:`Planar`)
    One revolute about y: ``E = R_y(theta)``, ``A = e_y``. Bending in the xz-plane only.
``rotation-vector`` (:class:`RotationVector`, the default spatial joint)
    Rotation-vector (exponential) coordinates of the relative rotation,
    ``E = exp(theta^)`` with ``theta = (theta_x, theta_y, theta_z)`` (``theta_z = 0`` without
    torsion) and ``A = J_l(theta)``, the left Jacobian of SO(3) (equivalently
    ``E J_r(theta)`` in the child's frame):

        exp(theta^) = I + a theta^ + b theta^2,    J_l(theta) = I + b theta^ + c theta^2,
        a = sin t / t,  b = (1 - cos t) / t^2,  c = (t - sin t) / t^3,  t = |theta|.

    Turning the whole chain by phi about the base axis maps ``theta -> R_z(phi) theta`` at
    every joint (``R_z E R_z^T = exp((R_z theta)^)``), which leaves the energy
    ``1/2 k (theta_x^2 + theta_y^2) + 1/2 k_t theta_z^2`` unchanged: the model is axisymmetric,
    a discrete Kirchhoff rod. A bend in the xz-plane has ``theta = (0, theta_y, 0)``, where
    ``E = R_y(theta_y)`` and ``J_l e_y = e_y``: the planar joint's kinematics and energy.
``gimbal`` (:class:`Gimbal`, the earlier spatial joint, kept as an option)
    Revolutes about x, then y (then z with torsion): ``E = R_x R_y (R_z)``, axes ``e_x``,
    ``R_x e_y`` (, ``R_x R_y e_z``). Not axisymmetric: a bend in the 45 deg plane is not
    ``R_x(a / sqrt 2) R_y(a / sqrt 2)`` and is not stored with the same energy.

The trigonometric ratios are evaluated so that neither the values nor the derivatives CasADi
takes of them ever meet 0/0 (Newton starts at theta = 0): a and b at a regularised
``t = sqrt(|theta|^2 + EPSILON^2)``, c by its series for small angles (:func:`exp_ratios`).
"""

from __future__ import annotations

import math
import warnings
from dataclasses import dataclass
from typing import Any, ClassVar

import casadi as ca

from ..errors import CatheterPrbmDeprecationWarning, ConfigError

JOINT_TYPES = ("rotation-vector", "gimbal")

# Regularisation of |theta| in the ratios a and b [rad], and the switch of c to its series
# [rad^2] (see exp_ratios).
EPSILON = 1e-16
SERIES_BELOW = 1e-2


def rotation_about(axis: int, angle: ca.SX) -> ca.SX:
    """Rotation matrix about coordinate axis ``axis`` (0 = x, 1 = y, 2 = z), shape (3, 3)."""
    c, s = ca.cos(angle), ca.sin(angle)
    if axis == 0:
        rows = [[1, 0, 0], [0, c, -s], [0, s, c]]
    elif axis == 1:
        rows = [[c, 0, s], [0, 1, 0], [-s, 0, c]]
    else:
        rows = [[c, -s, 0], [s, c, 0], [0, 0, 1]]
    return ca.vertcat(*[ca.horzcat(*row) for row in rows])  # type: ignore[misc,return-value]


def skew(vector: ca.SX) -> ca.SX:
    """``v^``: the matrix with ``v^ w = v x w``, shape (3, 3)."""
    x, y, z = vector[0], vector[1], vector[2]
    return ca.vertcat(ca.horzcat(0, -z, y), ca.horzcat(z, 0, -x), ca.horzcat(-y, x, 0))


def exp_ratios(s: ca.SX) -> tuple[ca.SX, ca.SX, ca.SX]:
    """``a = sin t / t``, ``b = (1 - cos t) / t^2``, ``c = (t - sin t) / t^3`` of ``s = t^2``.

    a and b are evaluated at ``t = sqrt(s + EPSILON^2)``: no branch, and neither they nor their
    derivatives meet 0/0 at theta = 0, where Newton starts (shifting s by 1e-32 moves them by
    ~1e-33); ``b = 2 (sin(t/2) / t)^2`` avoids the cancellation of ``1 - cos t``. c, which
    ``(1 - a) / t^2`` would give with a cancellation that its derivative amplifies like
    1 / t^3, is its Taylor series below :data:`SERIES_BELOW` (error below 3e-18 there) and
    ``(1 - a) / t^2`` above (~1e-13 relative at the switch, and no second sine).
    """
    t2 = s + EPSILON**2
    t = ca.sqrt(t2)
    a = ca.sin(t) / t
    half = ca.sin(0.5 * t) / t
    b = 2 * half**2
    series = 1.0 / 6 - s / 120 + s**2 / 5040 - s**3 / 362880 + s**4 / 39916800
    # (1 - a) / t^2 from the same a: used only above the switch, where it is well conditioned;
    # below it, it and its derivative stay finite (t^2 >= 1e-32), so the branch not taken
    # contributes exactly zero.
    c = ca.if_else(s < SERIES_BELOW, series, (1 - a) / t2)
    return a, b, c


def _revolutes(coordinates: tuple[int, ...], theta: ca.SX) -> tuple[ca.SX, ca.SX]:
    """Revolutes about the coordinate axes, in order: rotation (3, 3) and axes (3, n)."""
    rotation = ca.SX.eye(3)
    columns = []
    for position, component in enumerate(coordinates):
        unit = ca.SX.zeros(3)
        unit[component] = 1
        columns.append(ca.mtimes(rotation, unit))
        rotation = ca.mtimes(rotation, rotation_about(component, theta[position]))
    return rotation, ca.horzcat(*columns)


# The spring energy the URDF's metadata states for revolute joints.
_REVOLUTE_ENERGY = "spring energy 1/2 k q^2 per revolute (springStiffness)"
# MJCF joints: (name, type, stiffness [N m/rad]) and a ball's "twist_stiffness".
MjcfJoint = dict[str, Any]


@dataclass(frozen=True)
class JointModel:
    """The kinematics of every joint of a PRBM chain (see the module); use one of
    :class:`Planar`, :class:`RotationVector`, :class:`Gimbal`.

    Parameters
    ----------
    torsion : bool
        A third (twist) coordinate about z per joint, stiffness ``k_j G J / L`` (spatial models
        only).

    Attributes
    ----------
    name : str
        ``"planar"``, ``"rotation-vector"`` or ``"gimbal"`` (the URDF metadata's and the
        command line's name).
    spatial : bool
        Whether the joint bends about x and y (else about y only).
    urdf_energy : str
        The spring energy the URDF's metadata states.
    urdf_exact : bool
        Whether a URDF tool that puts each revolute's ``springStiffness`` on it simulates this
        model (revolute chains) or another one (rotation-vector joints: URDF has no ball).
    """

    torsion: bool = False
    name: ClassVar[str] = ""
    spatial: ClassVar[bool] = False
    urdf_energy: ClassVar[str] = _REVOLUTE_ENERGY
    urdf_exact: ClassVar[bool] = True

    def __post_init__(self) -> None:
        if type(self) is JointModel:
            raise TypeError("JointModel is abstract: use Planar, RotationVector or Gimbal")
        if not isinstance(self.torsion, bool):
            raise ConfigError(f"torsion = {self.torsion!r}: expected True or False")
        if self.torsion and not self.spatial:
            raise ConfigError("torsion = True: a planar joint has no twist (use a spatial model)")

    @property
    def kind(self) -> str:
        """The model's name (as :attr:`name`)."""
        return self.name

    @property
    def coordinates(self) -> tuple[int, ...]:
        """Which components are coordinates, in order (0 = x, 1 = y bending, 2 = z torsion)."""
        if not self.spatial:
            return (1,)
        return (0, 1, 2) if self.torsion else (0, 1)

    @property
    def n_coordinates(self) -> int:
        """Coordinates per joint."""
        return len(self.coordinates)

    @property
    def structure_name(self) -> str:
        """Short name, e.g. ``planar``, ``rotvec_xyz``, ``gimbal_xy`` (a C identifier stem)."""
        return "planar"

    def rotation_and_axes(self, theta: ca.SX) -> tuple[ca.SX, ca.SX]:
        """Relative rotation E (3, 3) and axes A (3, n_coordinates), both in the parent frame.

        Parameters
        ----------
        theta : casadi.SX
            The joint's coordinates, shape (n_coordinates,) [rad].
        """
        return _revolutes(self.coordinates, theta)

    def pinocchio_joint(self) -> Any:
        """The Pinocchio joint model one PRBM joint becomes, or None where Pinocchio takes the
        URDF's revolutes as they are (planar and gimbal joints)."""
        return None

    def mjcf_joints(self, j: int, stiffness: list[float], twist_lock: float) -> list[MjcfJoint]:
        """The MJCF joints of PRBM joint ``j`` with their springs, in MuJoCo's order:
        ``{"name", "type": "hinge" | "ball", "stiffness"}`` [N m/rad] (and a ball's
        ``"twist_stiffness"``).

        Parameters
        ----------
        j : int
            The joint's number, 1 .. n.
        stiffness : list of float
            The joint's spring per coordinate [N m/rad], length n_coordinates.
        twist_lock : float
            Multiple of the bending stiffness that stands in for a missing twist coordinate
            where the MJCF joint can twist (balls) [unitless].
        """
        return [
            {"name": f"joint_{j}_{'xyz'[c]}", "type": "hinge", "stiffness": float(value)}
            for c, value in zip(self.coordinates, stiffness, strict=True)
        ]

    def mjcf_values(self, j: int, values: list[float]) -> dict[str, Any]:
        """Each MJCF joint's value of PRBM joint ``j`` at its coordinates ``values`` [rad]
        (length n_coordinates): a hinge's angle [rad] or a ball's unit quaternion (w, x, y, z)
        of ``exp(theta^)``."""
        return {
            f"joint_{j}_{'xyz'[c]}": float(value)
            for c, value in zip(self.coordinates, values, strict=True)
        }


@dataclass(frozen=True, repr=False)
class Planar(JointModel):
    """One revolute about y per joint: bending in the xz-plane only (no torsion)."""

    name: ClassVar[str] = "planar"
    spatial: ClassVar[bool] = False

    def __repr__(self) -> str:
        return "Planar()"


@dataclass(frozen=True)
class Gimbal(JointModel):
    """Revolutes about x, then y (then z with torsion) per joint; not axisymmetric."""

    name: ClassVar[str] = "gimbal"
    spatial: ClassVar[bool] = True

    @property
    def structure_name(self) -> str:
        return "gimbal_" + "".join("xyz"[a] for a in self.coordinates)


@dataclass(frozen=True)
class RotationVector(JointModel):
    """Rotation-vector (exponential) coordinates of each joint's relative rotation: the
    axisymmetric spatial joint (a discrete Kirchhoff rod), the default."""

    name: ClassVar[str] = "rotation-vector"
    spatial: ClassVar[bool] = True
    urdf_energy: ClassVar[str] = (
        "spring energy of joint j: 1/2 k (theta_x^2 + theta_y^2) + 1/2 k_t theta_z^2, theta the "
        "rotation vector of R_x(q_x) R_y(q_y) R_z(q_z) = exp(theta^) of its revolutes, k and k_t "
        "their springStiffness; springs on the revolute angles q instead give the gimbal chain"
    )
    urdf_exact: ClassVar[bool] = False

    @property
    def structure_name(self) -> str:
        return "rotvec_" + "".join("xyz"[a] for a in self.coordinates)

    def rotation_and_axes(self, theta: ca.SX) -> tuple[ca.SX, ca.SX]:
        vector = self._full(theta)
        hat = skew(vector)
        outer = ca.mtimes(vector, vector.T)
        a, b, c = exp_ratios(ca.dot(vector, vector))
        # theta^2 = theta theta^T - t^2 I, 1 - b t^2 = cos t and 1 - c t^2 = a turn the
        # formulas above into these (fewer operations):
        cosine = 1 - b * ca.dot(vector, vector)
        rotation = cosine * ca.SX.eye(3) + a * hat + b * outer
        left = a * ca.SX.eye(3) + b * hat + c * outer
        axes = ca.horzcat(*[left[:, component] for component in self.coordinates])
        return rotation, axes

    def generalized_forces(self, theta: ca.SX, moment: ca.SX) -> list[ca.SX]:
        """``J_l^T m = a m - b theta x m + c theta (theta . m)``, the generalized force of each
        coordinate under a moment ``m`` about the joint point, given in the parent frame
        (n_coordinates SX scalars) [N m], without forming J_l (fewer operations for the statics
        and their derivatives; revolutes take ``a_d . m`` on their world axes instead).
        """
        vector = self._full(theta)
        a, b, c = exp_ratios(ca.dot(vector, vector))
        force = a * moment - b * ca.cross(vector, moment) + c * ca.dot(vector, moment) * vector
        return [force[component] for component in self.coordinates]

    def _full(self, theta: ca.SX) -> ca.SX:
        full = [ca.SX(0), ca.SX(0), ca.SX(0)]
        for position, component in enumerate(self.coordinates):
            full[component] = theta[position]
        return ca.vertcat(*full)

    def pinocchio_joint(self) -> Any:
        """``pinocchio.JointModelSpherical()``: the URDF's revolutes of one joint merged into
        a ball (configuration a unit quaternion; see :mod:`~.pinocchio_view`)."""
        import pinocchio as pin

        return pin.JointModelSpherical()

    def mjcf_joints(self, j: int, stiffness: list[float], twist_lock: float) -> list[MjcfJoint]:
        """One ball: MuJoCo's isotropic spring of the bending stiffness, and the model's twist
        stiffness (``k G J / E I`` with torsion, else ``twist_lock`` k) for the drive's
        correction."""
        bend = float(stiffness[0])
        twist = float(stiffness[2]) if self.torsion else twist_lock * bend
        return [{"name": f"joint_{j}", "type": "ball", "stiffness": bend, "twist_stiffness": twist}]

    def mjcf_values(self, j: int, values: list[float]) -> dict[str, Any]:
        theta = [0.0, 0.0, 0.0]
        for component, value in zip(self.coordinates, values, strict=True):
            theta[component] = float(value)
        t = math.sqrt(sum(v * v for v in theta))
        half = 0.5 if t < 1e-8 else math.sin(0.5 * t) / t
        return {f"joint_{j}": [math.cos(0.5 * t), *(half * v for v in theta)]}


# The joint models by name (the URDF metadata's and the command line's).
JOINT_MODELS: dict[str, type[JointModel]] = {
    "planar": Planar,
    "rotation-vector": RotationVector,
    "gimbal": Gimbal,
}


def joint_named(name: str, torsion: bool = False) -> JointModel:
    """The joint model called ``name`` (``"planar"``, ``"rotation-vector"``, ``"gimbal"``)."""
    model = JOINT_MODELS.get(name)
    if model is None:
        raise ConfigError(f"joint model {name!r}: expected one of {', '.join(JOINT_MODELS)}")
    return Planar() if model is Planar else model(torsion=torsion)


def joint_model(spatial: bool, torsion: bool, joint_type: str) -> JointModel:
    """The joint model of the flags ``spatial``, ``torsion`` and ``joint_type`` (the spatial
    model's name, ignored when not ``spatial``)."""
    if torsion and not spatial:
        raise ConfigError(
            "torsion = True: expected spatial = True (a planar chain has no twist); the joint "
            "model with twist is RotationVector(torsion=True)"
        )
    if not spatial:
        return Planar()
    if joint_type not in JOINT_TYPES:
        raise ConfigError(f"joint_type = {joint_type!r}: expected one of {', '.join(JOINT_TYPES)}")
    return joint_named(joint_type, torsion)


def resolve_joint(
    where: str,
    joint: JointModel | None,
    default: JointModel,
    spatial: bool | None = None,
    torsion: bool | None = None,
    joint_type: str | None = None,
) -> JointModel:
    """The joint model a call asked for: ``joint``, else ``default``; or, from the deprecated
    ``spatial`` / ``torsion`` / ``joint_type`` arguments (with a
    :class:`CatheterPrbmDeprecationWarning`), the model they describe, the unset ones taken
    from ``default``.

    Raises
    ------
    ConfigError
        ``joint`` is not a JointModel, or it is given together with a deprecated argument.
    """
    given = {
        key: value
        for key, value in (("spatial", spatial), ("torsion", torsion), ("joint_type", joint_type))
        if value is not None
    }
    if joint is not None and not isinstance(joint, JointModel):
        raise ConfigError(
            f"{where}: joint = {joint!r}: expected a joint model (Planar(), RotationVector(...) "
            "or Gimbal(...) of catheter_prbm.prbm.joints)"
        )
    if not given:
        return default if joint is None else joint
    if joint is not None:
        raise ConfigError(
            f"{where}: joint = {joint!r} and {', '.join(f'{k}=' for k in given)}: give joint only"
        )
    spatial_default = default.name if default.spatial else JOINT_TYPES[0]
    result = joint_model(
        bool(given.get("spatial", default.spatial)),
        bool(given.get("torsion", default.torsion)),
        str(given.get("joint_type", spatial_default)),
    )
    ignored = "joint_type" in given and not result.spatial
    warnings.warn(
        f"{where}: {', '.join(f'{k}=' for k in given)} is deprecated and goes in the next "
        f"release; pass joint={result!r}"
        + (" (joint_type applies to spatial chains only: it was ignored)" if ignored else ""),
        CatheterPrbmDeprecationWarning,
        stacklevel=3,
    )
    return result
