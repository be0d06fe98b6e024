"""MJCF (MuJoCo) export of a PRBM chain: joints with the identified springs, masses, geometry.

The chain's links are bodies, nested from ``link_0`` (welded to the world: it has no joint) to
``link_n``; body ``link_j`` sits at the end of link ``j - 1`` and carries PRBM joint ``j``:

- planar chains: one hinge about y per joint (``joint_j_y``);
- gimbal chains: hinges about x, then y (then z with torsion) in one body, which MuJoCo
  composes in order, ``R_x R_y (R_z)``: the gimbal joint exactly (``joint_j_x``, ...);
- rotation-vector chains: one ball joint per joint (``joint_j``), whose spring is
  ``-k theta`` in the rotation vector theta of the joint's quaternion: the model's bending
  energy ``1/2 k |theta|^2`` exactly, but with the same stiffness about the tube axis. With
  torsion joints, a twist hinge (``joint_j_twist``, in a child body ``link_j`` of the ball's
  body ``link_j_bend``: MuJoCo allows no joint after a ball in one body) in series with the
  ball gives the twist stiffness ``k G J / E I`` exactly in pure twist (hinge stiffness
  ``1 / (1 / k_t - 1 / k)``); combined bending and twist match to second order. Without
  torsion joints the model cannot twist while the ball can (stiffness k). Loads in a plane
  through the axis make no twist, and there the export is exact; docs/prbm.md gives the
  measured effect otherwise.

Stiffness of each joint coordinate: the chain's physical values ``k_j E I / L`` (bending) and
``k_j G J / L`` (twist) [N m/rad]; damping: ``tube.joint_damping`` [N m s/rad] for every one.

Masses: each link is the hollow tube over its length, ``tube.density`` times the wall's area
(explicit inertia of a hollow cylinder, centre at mid-length), and each coil a solid cylinder
of the coil's mass at its point. Under gravity the statics carry the coil weights and, with
``gravity.tube`` (the default), each link's weight at its midpoint, as MuJoCo does. With
``gravity.tube = false`` (the paper's loads) the link bodies get ``gravcomp="1"``: MuJoCo then
cancels the tube's weight, and its rest state is again the model's. The massless-in-effect
marker bodies of the ball chain (``link_j_bend``) always have ``gravcomp="1"``. Gravity
(``<option gravity>``) is ``[gravity]``'s vector when enabled, else zero.

Geometry: a cylinder per link (the tube's outer radius) and a wider, shorter cylinder per coil,
coloured, with collisions off (``contype="0" conaffinity="0"``: adjacent PRBM links overlap at
their joints). Sites: one per reference point (``coil1``, ``coil2``, ``tip``, ...), at its arc
length; apply point loads there. A ``<custom><text name="catheter_prbm">`` element records the
joint model, the parameters and this package's version.
"""

from __future__ import annotations

import json
from xml.etree import ElementTree as ET

import numpy as np

from .. import __version__
from ..config import CatheterConfig
from .chain import PrbmChain
from .urdf import COIL_LENGTH, COIL_RADIUS_FACTOR

_TUBE_RGBA = "0.2 0.45 0.8 1"
_COIL_RGBA = "0.85 0.55 0.15 1"
_BEND_MASS = 1e-9  # [kg]
_BEND_INERTIA = 1e-15  # [kg m^2]
# Added inertia of every joint coordinate [kg m^2]: the thin tube's own inertia about its axis
# (~1e-13) leaves twist nearly massless, which MuJoCo's solver rejects; like the masses, it
# shapes only the approach to rest.
_ARMATURE = 1e-10
_TIMESTEP = 1e-3  # [s]: MuJoCo's default is 2e-3; the stiff short links prefer smaller steps


def _number(value: float) -> str:
    return repr(float(value))


def _vector(values: np.ndarray | tuple[float, ...] | list[float]) -> str:
    return " ".join(_number(v) for v in values)


def _hollow_inertia(mass: float, outer: float, inner: float, length: float) -> list[float]:
    """Principal inertia (xx, yy, zz) of a hollow cylinder along z about its centre [kg m^2]."""
    radial = outer**2 + inner**2
    lateral = mass * (3.0 * radial + length**2) / 12.0
    return [lateral, lateral, 0.5 * mass * radial]


def chain_mjcf(chain: PrbmChain, config: CatheterConfig, model_name: str = "catheter_prbm") -> str:
    """The MJCF text of ``chain`` with the masses, damping and gravity of ``config``.

    Parameters
    ----------
    chain : PrbmChain
        The chain (planar, gimbal or rotation-vector; with or without torsion).
    config : CatheterConfig
        The catheter: tube radii, density and joint damping, coil masses, gravity.
    model_name : str
        The ``<mujoco model>`` name.

    Returns
    -------
    str
        An MJCF document (UTF-8 text, no XML declaration).
    """
    tube = config.tube
    lengths = chain.physical_link_lengths()
    starts = np.concatenate([[0.0], np.cumsum(lengths)[:-1]])
    stiffness = chain.physical_stiffness()
    coils = {coil.name for coil in config.coils}
    root = ET.Element("mujoco", model=model_name)
    ET.SubElement(root, "compiler", angle="radian", autolimits="true")
    gravity = (
        np.asarray(config.gravity.direction, dtype=float) * config.gravity.magnitude
        if config.gravity.enabled
        else np.zeros(3)
    )
    ET.SubElement(
        root, "option", gravity=_vector(gravity), timestep=_number(_TIMESTEP), integrator="implicit"
    )
    custom = ET.SubElement(root, "custom")
    metadata = {
        "generator": f"catheter-prbm {__version__}",
        "joint_type": chain.joint_model.kind,
        "torsion": bool(chain.torsion),
        "link_lengths": list(chain.parameters.link_lengths),
        "stiffness": list(chain.parameters.stiffness),
        "length": chain.length,
        "bending_stiffness": chain.bending_stiffness,
        "torsional_stiffness": chain.torsional_stiffness,
    }
    ET.SubElement(custom, "text", name="catheter_prbm", data=json.dumps(metadata))
    asset = ET.SubElement(root, "asset")
    ET.SubElement(asset, "material", name="tube", rgba=_TUBE_RGBA)
    ET.SubElement(asset, "material", name="coil", rgba=_COIL_RGBA)
    parent = ET.SubElement(root, "worldbody")
    width = chain.joint_model.n_coordinates
    # the tube's weight: MuJoCo's, unless the statics leave it out (gravity.tube false)
    gravcomp = "0" if config.gravity.tube else "1"
    for j in range(chain.n_joints + 1):
        body = ET.SubElement(
            parent,
            "body",
            name=f"link_{j}",
            pos=_vector([0.0, 0.0, lengths[j - 1] if j else 0.0]),
            gravcomp=gravcomp,
        )
        if j:
            body = _joints(
                body, chain, j, stiffness[(j - 1) * width : j * width], tube.joint_damping
            )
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
            ET.SubElement(body, "site", name=point.name, pos=_vector([0.0, 0.0, offset]))
            if point.name in coils:
                _coil(body, point.name, offset, point.mass, tube.outer_radius)
        parent = body
    ET.indent(root)
    return ET.tostring(root, encoding="unicode") + "\n"


def _joint(
    body: ET.Element, name: str, kind: str, stiffness: float, damping: float, axis: str = ""
) -> None:
    attributes = {"name": name, "type": kind}
    if axis:
        attributes["axis"] = axis
    attributes |= {
        "stiffness": _number(stiffness),
        "damping": _number(damping),
        "armature": _number(_ARMATURE),
    }
    ET.SubElement(body, "joint", attrib=attributes)


def _joints(
    body: ET.Element, chain: PrbmChain, j: int, stiffness: np.ndarray, damping: float
) -> ET.Element:
    """Add joint ``j``'s MJCF joints to ``body``; returns the body that carries the link (a
    child of ``body`` when the twist hinge needs one: MuJoCo allows no joint after a ball in
    the same body)."""
    model = chain.joint_model
    if model.kind != "rotation-vector":
        for component, value in zip(model.coordinates, stiffness, strict=True):
            axis = _vector([1.0 if i == component else 0.0 for i in range(3)])
            _joint(body, f"joint_{j}_{'xyz'[component]}", "hinge", value, damping, axis)
        return body
    bend = float(stiffness[0])
    _joint(body, f"joint_{j}", "ball", bend, damping)
    if not chain.torsion:
        return body  # no twist in the model: the ball's twist (stiffness k) is extra
    twist = _series_twist(bend, bend * chain.torsional_stiffness / chain.bending_stiffness)
    if twist is None:
        return body
    body.set("name", f"link_{j}_bend")
    # MuJoCo needs mass on every moving body; this one is a point of the link's joint (weight
    # cancelled by gravcomp, so only the dynamics of the approach to rest see it).
    gravcomp = body.get("gravcomp", "1")
    body.set("gravcomp", "1")
    ET.SubElement(
        body,
        "inertial",
        pos="0 0 0",
        mass=_number(_BEND_MASS),
        diaginertia=_vector([_BEND_INERTIA] * 3),
    )
    child = ET.SubElement(body, "body", name=f"link_{j}", pos="0 0 0", gravcomp=gravcomp)
    _joint(child, f"joint_{j}_twist", "hinge", twist, damping, "0 0 1")
    return child


def _series_twist(bend: float, twist: float) -> float | None:
    """Stiffness of the twist hinge in series with a ball of stiffness ``bend`` that gives the
    joint the twist stiffness ``twist`` [N m/rad]: ``1 / (1 / twist - 1 / bend)``; None when
    the ball alone is already as compliant (``twist >= bend``, G J >= E I)."""
    if twist >= bend:
        return None
    return 1.0 / (1.0 / twist - 1.0 / bend)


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
