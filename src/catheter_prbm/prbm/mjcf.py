"""MJCF (MuJoCo) export of a PRBM chain: joints with the identified springs, masses, geometry,
and what :mod:`catheter_prbm.mujoco` needs to actuate it.

The chain's links are bodies, nested from ``link_0`` (welded to the world: it has no joint) to
``link_n``; body ``link_j`` sits at the end of link ``j - 1`` and carries PRBM joint ``j``:

- planar chains: one hinge about y per joint (``joint_j_y``, as in the URDF);
- gimbal chains: hinges about x, then y (then z with torsion) in one body, which MuJoCo
  composes in order, ``R_x R_y (R_z)``: the gimbal joint exactly, under the URDF's names
  (``joint_j_x``, ``joint_j_y``, ``joint_j_z``);
- rotation-vector chains: one ball joint per joint (``joint_j``; the URDF, which has no ball
  joint, writes its revolutes ``joint_j_x``, ``joint_j_y`` (, ``joint_j_z``) instead). MuJoCo's
  ball spring is ``-k theta`` in the rotation vector theta of the joint's quaternion: the
  isotropic energy ``1/2 k |theta|^2`` exactly, which is the model's bending energy, but with
  the bending stiffness also about the tube axis. The model's twist stiffness differs: ``k G J
  / E I`` with torsion joints, and none at all without them (the joint cannot twist).
  :class:`catheter_prbm.mujoco.CoilDrive` adds the difference exactly, ``-(k_t - k) theta_z
  J_l(theta)^-1 e_z`` (the generalized force of ``1/2 (k_t - k) theta_z^2``, J_l the left
  Jacobian of SO(3)); for a chain without torsion joints ``k_t`` is the lock stiffness
  :data:`TWIST_LOCK` times k, a twist stiff enough that the tip moves less than 1e-8 m
  (measured in docs/prbm.md). MuJoCo without that module simulates the isotropic ball: exact
  under loads in a plane through the tube axis, which make no twist.

Stiffness of each joint coordinate: the chain's physical values ``k_j E I / L`` (bending) and
``k_j G J / L`` (twist) [N m/rad]; damping: ``tube.joint_damping`` [N m s/rad] for every one.

Masses: each link is the hollow tube over its length, ``tube.density`` times the wall's area
(explicit inertia of a hollow cylinder, centre at mid-length), and each coil a solid cylinder
of the coil's mass at its point (body ``<coil>_coil``, oriented as its link: the coil frame).
Under gravity the statics carry the coil weights and, with ``gravity.tube`` (the default), each
link's weight at its midpoint, as MuJoCo does. With ``gravity.tube = false`` (the paper's
loads) the link bodies get ``gravcomp="1"``: MuJoCo then cancels the tube's weight, and its
rest state is again the model's. Gravity (``<option gravity>``) is ``[gravity]``'s vector when
enabled, else zero.

World frame (:mod:`catheter_prbm.prbm.frames`): ``frame="package"`` keeps the package's (tube
along +z); ``frame="z-up"`` turns ``link_0`` so that the configured gravity points along -z,
and gravity and the field with it.

Geometry: a cylinder per link (the tube's outer radius) and a wider, shorter cylinder per coil,
coloured, with collisions off (``contype="0" conaffinity="0"``: adjacent PRBM links overlap at
their joints); a light, and an off-screen buffer of 1280 x 960 for rendering. Sites: one per
reference point (``coil1``, ``coil2``, ``tip``, ...), at its arc length, a fifth of the tube's
radius, in the hidden geom group 3; apply point loads there. A ``<custom><text
name="catheter_prbm">`` element holds JSON: the joint model, the parameters, each MJCF joint's
bend and twist stiffness, the coils (moment per ampere, current limit), the field, the world
frame and this package's version (:func:`metadata`).
"""

from __future__ import annotations

import json
from typing import Any
from xml.etree import ElementTree as ET

import numpy as np

from .._version import __version__
from ..config import CatheterConfig
from .chain import PrbmChain
from .frames import quaternion, world_from_package
from .urdf import COIL_LENGTH, COIL_RADIUS_FACTOR, check_prefix

METADATA_NAME = "catheter_prbm"
METADATA_VERSION = 2
# Twist stiffness of a rotation-vector joint without torsion, as a multiple of its bending
# stiffness [unitless]: stiff enough that the twist it allows moves the tip by less than
# 1e-8 m under the validation loads (docs/prbm.md), soft enough for a stable explicit step.
TWIST_LOCK = 1e4
_TUBE_RGBA = "0.2 0.45 0.8 1"
_COIL_RGBA = "0.85 0.55 0.15 1"
_SITE_RGBA = "0.8 0.1 0.1 1"
_SITE_GROUP = "3"  # hidden by default in MuJoCo's viewer (groups 0-2 are shown)
_SITE_RADIUS_FACTOR = 0.2
TIMESTEP = 1e-3  # [s]: MuJoCo's default is 2e-3; the stiff short links prefer smaller steps
# Added inertia of every joint coordinate [kg m^2]: the thin tube's own inertia about its axis
# (~1e-13) leaves twist nearly massless, which MuJoCo's solver rejects, and the stiffest
# spring (a locked twist) is explicit in MuJoCo's step: an armature of at least the stiffness
# times the step squared keeps omega dt <= 1. Like the masses, it shapes only the approach to
# rest, not the rest state.
_MIN_ARMATURE = 1e-10
_OFFSCREEN = ("1280", "960")


def _number(value: float) -> str:
    return repr(float(value))


def _vector(values: np.ndarray | tuple[float, ...] | list[float]) -> str:
    return " ".join(_number(v) for v in values)


def _hollow_inertia(mass: float, outer: float, inner: float, length: float) -> list[float]:
    """Principal inertia (xx, yy, zz) of a hollow cylinder along z about its centre [kg m^2]."""
    radial = outer**2 + inner**2
    lateral = mass * (3.0 * radial + length**2) / 12.0
    return [lateral, lateral, 0.5 * mass * radial]


def joint_springs(chain: PrbmChain) -> list[dict[str, Any]]:
    """Each MJCF joint's name and stiffness [N m/rad], in MuJoCo's order.

    Hinges (planar and gimbal chains): ``{"name", "type": "hinge", "stiffness"}``. Balls
    (rotation-vector chains): ``{"name", "type": "ball", "stiffness"}`` (bending, MuJoCo's own
    spring) and ``"twist_stiffness"``: the model's twist stiffness ``k G J / E I`` with torsion
    joints, else the lock :data:`TWIST_LOCK` k.
    """
    stiffness = chain.physical_stiffness().tolist()
    width = chain.joint.n_coordinates
    springs: list[dict[str, Any]] = []
    for j in range(1, chain.n_joints + 1):
        values = stiffness[(j - 1) * width : j * width]
        springs += chain.joint.mjcf_joints(j, values, TWIST_LOCK)
    return springs


def _armature(springs: list[dict[str, Any]]) -> float:
    """Every joint's armature [kg m^2]: the stiffest spring times the step squared."""
    stiffest = max(max(s["stiffness"], s.get("twist_stiffness", 0.0)) for s in springs)
    return max(_MIN_ARMATURE, stiffest * TIMESTEP**2)


def metadata(chain: PrbmChain, config: CatheterConfig, frame: str = "package") -> dict[str, Any]:
    """The JSON the MJCF carries in ``<custom><text name="catheter_prbm">``.

    Keys: ``generator``, ``version`` (of this layout), ``joint_type``, ``torsion``,
    ``link_lengths`` and ``stiffness`` (normalised parameters), ``length`` [m],
    ``bending_stiffness`` and ``torsional_stiffness`` [N m^2], ``joints`` (:func:`joint_springs`),
    ``coils`` (each ``name``, ``body``, ``moment_per_ampere`` [A m^2 / A] of its x, y, z coils in
    the coil frame, ``max_current`` [A]), ``field`` (B in the world frame [T]), ``frame`` and
    ``world_from_package`` (the rotation (3, 3) as nested lists).
    """
    rotation = world_from_package(config, frame)
    return {
        "generator": f"catheter-prbm {__version__}",
        "version": METADATA_VERSION,
        "joint_type": chain.joint.name,
        "torsion": bool(chain.torsion),
        "link_lengths": list(chain.parameters.link_lengths),
        "stiffness": list(chain.parameters.stiffness),
        "length": chain.length,
        "bending_stiffness": chain.bending_stiffness,
        "torsional_stiffness": chain.torsional_stiffness,
        "joints": joint_springs(chain),
        "coils": [
            {
                "name": coil.name,
                "body": f"{coil.name}_coil",
                "moment_per_ampere": list(coil.moment_per_ampere),
                "max_current": coil.max_current,
            }
            for coil in config.coils
        ],
        "field": list(rotation @ np.asarray(config.magnetic_field.vector, dtype=float)),
        "frame": frame,
        "world_from_package": rotation.tolist(),
    }


def chain_mjcf(
    chain: PrbmChain,
    config: CatheterConfig,
    model_name: str = "catheter_prbm",
    frame: str = "package",
    prefix: str = "",
) -> str:
    """The MJCF text of ``chain`` with the masses, damping and gravity of ``config``.

    Parameters
    ----------
    chain : PrbmChain
        The chain (planar, gimbal or rotation-vector; with or without torsion).
    config : CatheterConfig
        The catheter: tube radii, density and joint damping, coils, field, gravity.
    model_name : str
        The ``<mujoco model>`` name.
    frame : {"package", "z-up"}
        The world frame (see the module).
    prefix : str
        Put before every body, joint, site, geom, material, light and the record's name (so
        that the catheter can be attached to another model or included twice); the record
        keeps the unprefixed names and the ``prefix`` (:class:`catheter_prbm.mujoco.CoilDrive`
        finds them). Letters, digits, ``_``, ``-`` and ``.`` only.

    Returns
    -------
    str
        An MJCF document (UTF-8 text, no XML declaration).
    """
    tube = config.tube
    rotation = world_from_package(config, frame)
    lengths = chain.physical_link_lengths()
    starts = np.concatenate([[0.0], np.cumsum(lengths)[:-1]])
    coils = {coil.name for coil in config.coils}
    root = ET.Element("mujoco", model=model_name)
    ET.SubElement(root, "compiler", angle="radian", autolimits="true")
    gravity = (
        rotation @ np.asarray(config.gravity.direction, dtype=float) * config.gravity.magnitude
        if config.gravity.enabled
        else np.zeros(3)
    )
    ET.SubElement(
        root, "option", gravity=_vector(gravity), timestep=_number(TIMESTEP), integrator="implicit"
    )
    visual = ET.SubElement(root, "visual")
    ET.SubElement(visual, "global", offwidth=_OFFSCREEN[0], offheight=_OFFSCREEN[1])
    custom = ET.SubElement(root, "custom")
    record = metadata(chain, config, frame) | {"prefix": prefix}
    ET.SubElement(custom, "text", name=METADATA_NAME, data=json.dumps(record))
    asset = ET.SubElement(root, "asset")
    ET.SubElement(asset, "material", name="tube", rgba=_TUBE_RGBA)
    ET.SubElement(asset, "material", name="coil", rgba=_COIL_RGBA)
    parent = ET.SubElement(root, "worldbody")
    # a light above the tube, whichever way the world frame turns it
    ET.SubElement(
        parent,
        "light",
        name="light",
        pos=_vector(rotation @ np.array([0.0, 0.0, 0.5 * chain.length]) + [0.0, 0.0, chain.length]),
        dir="0 0 -1",
        directional="true",
    )
    springs = joint_springs(chain)
    armature = _armature(springs)
    per_joint = len(springs) // chain.n_joints  # MJCF joints per PRBM joint
    # the tube's weight: MuJoCo's, unless the statics leave it out (gravity.tube false)
    gravcomp = "0" if config.gravity.tube else "1"
    site_size = _number(_SITE_RADIUS_FACTOR * tube.outer_radius)
    for j in range(chain.n_joints + 1):
        attributes = {
            "name": f"link_{j}",
            "pos": _vector([0.0, 0.0, lengths[j - 1] if j else 0.0]),
            "gravcomp": gravcomp,
        }
        if j == 0 and frame != "package":
            attributes["quat"] = _vector(quaternion(rotation))
        body = ET.SubElement(parent, "body", attrib=attributes)
        for spring in springs[(j - 1) * per_joint : j * per_joint] if j else []:
            axis = "" if spring["type"] == "ball" else spring["name"][-1]
            _joint(body, spring, tube.joint_damping, armature, axis)
        length = float(lengths[j])
        mass = tube.density * tube.area * length
        ET.SubElement(
            body,
            "inertial",
            pos=_vector([0.0, 0.0, 0.5 * length]),
            mass=_number(mass),
            diaginertia=_vector(
                _hollow_inertia(mass, tube.outer_radius, tube.inner_radius, length)
            ),
        )
        ET.SubElement(
            body,
            "geom",
            name=f"link_{j}_tube",
            type="cylinder",
            fromto=_vector([0.0, 0.0, 0.0, 0.0, 0.0, length]),
            size=_number(tube.outer_radius),
            material="tube",
            contype="0",
            conaffinity="0",
            mass="0",
        )
        for point in chain.points:
            if point.joints_before != j:
                continue
            offset = float(point.s - starts[j])
            ET.SubElement(
                body,
                "site",
                name=point.name,
                pos=_vector([0.0, 0.0, offset]),
                size=site_size,
                group=_SITE_GROUP,
                rgba=_SITE_RGBA,
            )
            if point.name in coils:
                _coil(body, point.name, offset, point.mass, tube.outer_radius)
        parent = body
    if prefix:
        check_prefix(prefix)
        for element in root.iter():
            for key in ("name", "material"):
                if key in element.attrib and element.tag not in ("mujoco",):
                    element.set(key, prefix + element.attrib[key])
    ET.indent(root)
    return ET.tostring(root, encoding="unicode") + "\n"


def _joint(
    body: ET.Element, spring: dict[str, Any], damping: float, armature: float, axis: str
) -> None:
    """One MJCF joint of :func:`joint_springs` (a hinge about ``axis``, or a ball)."""
    attributes = {"name": spring["name"], "type": spring["type"]}
    if axis:
        attributes["axis"] = {"x": "1 0 0", "y": "0 1 0", "z": "0 0 1"}[axis]
    attributes |= {
        "stiffness": _number(spring["stiffness"]),
        "damping": _number(damping),
        "armature": _number(armature),
    }
    ET.SubElement(body, "joint", attrib=attributes)


def _coil(body: ET.Element, name: str, offset: float, mass: float, tube_radius: float) -> None:
    radius = COIL_RADIUS_FACTOR * tube_radius
    coil = ET.SubElement(body, "body", name=f"{name}_coil", pos=_vector([0.0, 0.0, offset]))
    if mass > 0.0:
        lateral = mass * (3.0 * radius**2 + COIL_LENGTH**2) / 12.0
        ET.SubElement(
            coil,
            "inertial",
            pos="0 0 0",
            mass=_number(mass),
            diaginertia=_vector([lateral, lateral, 0.5 * mass * radius**2]),
        )
    ET.SubElement(
        coil,
        "geom",
        name=f"{name}_coil",
        type="cylinder",
        size=_vector([radius, 0.5 * COIL_LENGTH]),
        material="coil",
        contype="0",
        conaffinity="0",
        mass="0",
    )


def joint_values(chain: PrbmChain, angles: np.ndarray) -> dict[str, Any]:
    """A solution's joint values under the exported files' joint names (either world frame:
    the base's turn does not change them).

    Parameters
    ----------
    chain : PrbmChain
    angles : ndarray, shape (n_dofs,)
        The chain's coordinates [rad] (``PrbmSolution.angles``).

    Returns
    -------
    dict
        ``"mjcf"``: each MJCF joint's value, a hinge's angle [rad] or a ball's unit quaternion
        (w, x, y, z) of its rotation ``exp(theta^)``; ``"qpos"``: the same in MuJoCo's ``qpos``
        order (set ``data.qpos[:] = qpos``); ``"urdf"``: each URDF revolute's angle [rad] (a
        ROS ``JointState``), exact for planar and gimbal chains and for rotation-vector chains
        with torsion (the x-y-z angles of ``R_x(a) R_y(b) R_z(c) = exp(theta^)``), else None:
        two revolutes ``R_x R_y`` cannot express ``exp(theta^)`` with ``theta_z = 0``.
    """
    from ..errors import ConfigError
    from .pinocchio_view import PinocchioChain

    angles = np.asarray(angles, dtype=float).reshape(chain.n_dofs)
    width = chain.joint.n_coordinates
    mjcf: dict[str, Any] = {}
    for j in range(1, chain.n_joints + 1):
        mjcf.update(chain.joint.mjcf_values(j, angles[(j - 1) * width : j * width].tolist()))
    qpos = [v for value in mjcf.values() for v in (value if isinstance(value, list) else [value])]
    try:  # the URDF's revolute angles, where they express the pose exactly
        revolutes = PinocchioChain(chain).revolute_angles(angles)
        urdf: dict[str, float] | None = {
            name: float(value) for name, value in zip(chain.dof_names(), revolutes, strict=True)
        }
    except ConfigError:
        urdf = None
    return {"mjcf": mjcf, "qpos": qpos, "urdf": urdf}
