"""URDF of a PRBM chain: writer, strict reader and the parameter round trip.

Layout (see ``docs/prbm.md``): links ``link_0`` .. ``link_n`` along +z; PRBM joint ``j`` is one
revolute ``joint_j_y`` (planar) or ``joint_j_x`` then ``joint_j_y`` (then ``joint_j_z`` with
torsion) at the same point, the revolutes between them connected by point-like
``gimbal_j_<axis>`` links; reference frames ``coil1``, ``coil2``, ``tip`` are links on fixed joints
``<name>_joint``; coil masses are their inertial elements; joint stiffness is carried as Gazebo's
``springStiffness``; the tube constants needed to read normalised parameters back, and the joint
model, are in a ``<catheter_prbm>`` element, which URDF parsers ignore.

URDF has no ball joint. A rotation-vector joint (the default spatial model) is written as its
revolutes x, y (, z) at one point, each with the joint's spring, and the metadata says
``joint_type="rotation-vector"``: the model's energy is ``1/2 k_j (theta_x^2 + theta_y^2) +
1/2 k_t theta_z^2`` in the rotation vector theta of the joint's relative rotation
``R_x(q_x) R_y(q_y) R_z(q_z) = exp(theta^)``, not in the revolute angles q. A simulator that puts
each ``springStiffness`` on its revolute simulates the gimbal chain instead: the same in the xz-
and yz-planes, different in between (measured in ``docs/prbm.md``). This package reads the
metadata back and so gets the exact model.

The XML is written with the standard library (not yourdfpy, which drops unknown elements) and read
with a parser that refuses any document type declaration, so no DTD or entity, internal or
external, is ever resolved.
"""

from __future__ import annotations

import math
import xml.etree.ElementTree as ET
from collections.abc import Callable
from pathlib import Path
from xml.parsers import expat

from .._io import read_text
from .._version import __version__
from ..config import MAX_JOINTS, CatheterConfig
from ..errors import ConfigError
from .chain import PrbmChain, PrbmParameters, ReferencePoint
from .frames import rpy, world_from_package
from .joints import JOINT_TYPES, joint_named

ROBOT_NAME = "catheter_prbm"
META_TAG = "catheter_prbm"
# Version 2 adds joint_type; a version-1 file (no joint_type) described gimbal joints.
META_VERSION = "2"
# What URDF tools simulate of a rotation-vector chain, said in the file (an XML comment: no
# double hyphen) and by export-urdf. The
# gap: tip of the default catheter's gimbal chain against its rotation-vector chain under a
# 5 mN tip force at 45 deg about the tube axis (docs/prbm.md).
GIMBAL_NOTICE = (
    "URDF has no ball joint: tools that put each springStiffness on its revolute (MuJoCo, "
    "PyBullet, Drake, Gazebo) simulate the gimbal chain (joint type gimbal), not "
    "this rotation-vector model; for the default catheter the tip differs by 0.47 mm under a "
    "5 mN tip force at 45 deg about the tube axis. The exact model in a simulator: "
    "export-mjcf, driven by catheter_prbm.mujoco.CoilDrive; catheter-prbm reads this file "
    "back as the exact model."
)
# Nominal joint limits written for URDF consumers that require them [rad], [N m], [rad/s]:
# a revolute needs <limit>, and +-pi is beyond any deflection the statics accept.
_LIMIT = {"lower": repr(-math.pi), "upper": repr(math.pi), "effort": "1000", "velocity": "1000"}


# Simulator-ready form: the links between a joint's revolutes (gimbal_j_<axis>) are points; they
# get this mass and inertia [kg], [kg m^2] because MuJoCo, PyBullet and sdformat's URDF
# conversion reject or alter massless moving links: sdformat 12 drops a link of 1e-6 kg or less
# (its zero-mass test) and all links after it, so 2e-6 kg. Reference points that are not coils
# (the tip) get POINT_MASS, just above that cut-off: PyBullet makes massless links 1 kg, and
# sdformat, told by ``<gazebo reference="<point>_joint"><preserveFixedJoint>`` to keep the
# reference points as links (Gazebo's frames for coil1, coil2, tip), would drop a lighter one.
# Each marker's mass is taken from the heaviest body rigidly attached at its point's side (a
# coil, or a tube link), which keeps at least POINT_MASS and whose centre of mass moves so
# that its first moment is unchanged: the file's generalized gravity is then the statics'
# exactly (:func:`_mass_layout`).
GIMBAL_MASS = 2e-6
GIMBAL_INERTIA = 1e-12
POINT_MASS = 1.1e-6
# A reference point's mass at or below this is read back as a massless marker [kg] (files of
# the metadata's version 2 without point_masses gave the tip marker 1e-9 kg).
_LEGACY_POINT_MASS = 1e-9
# Coils drawn and weighed as solid cylinders of 1.5 tube outer radii and 2 mm length [m] (the
# configuration gives only their mass); the MJCF export uses the same.
COIL_RADIUS_FACTOR = 1.5
COIL_LENGTH = 2e-3
_COLOURS = {"tube": "0.2 0.45 0.8 1", "coil": "0.85 0.55 0.15 1", "point": "0.8 0.1 0.1 1"}


def _materials(robot: ET.Element) -> None:
    for name, rgba in _COLOURS.items():
        material = ET.SubElement(robot, "material", name=name)
        ET.SubElement(material, "color", rgba=rgba)


def _coil_names(config: CatheterConfig) -> set[str]:
    return {coil.name for coil in config.coils}


def _inertial(link: ET.Element, mass: float, inertia: tuple[float, ...], z: float) -> None:
    inertial = ET.SubElement(link, "inertial")
    ET.SubElement(inertial, "origin", xyz=_xyz(0.0, 0.0, z), rpy="0 0 0")
    ET.SubElement(inertial, "mass", value=_num(mass))
    ixx, iyy, izz = inertia
    ET.SubElement(
        inertial,
        "inertia",
        ixx=_num(ixx),
        ixy="0",
        ixz="0",
        iyy=_num(iyy),
        iyz="0",
        izz=_num(izz),
    )


def _cylinder(
    link: ET.Element, radius: float, length: float, z: float, material: str, trim: float = 0.0
) -> None:
    """Visual cylinder along z centred at z, and a collision cylinder ``trim`` shorter at each
    end (none if nothing is left)."""
    for tag, size in (("visual", length), ("collision", length - 2.0 * trim)):
        if size <= 0.0:
            continue
        element = ET.SubElement(link, tag)
        ET.SubElement(element, "origin", xyz=_xyz(0.0, 0.0, z), rpy="0 0 0")
        geometry = ET.SubElement(element, "geometry")
        ET.SubElement(geometry, "cylinder", radius=_num(radius), length=_num(size))
        if tag == "visual":
            ET.SubElement(element, "material", name=material)


class _Body:
    """Mass [kg], centre of mass on its link's z [m] and inertia about it [kg m^2] of one URDF
    link; ``frame`` is the z of the link's origin in its rigid assembly (the PRBM link and the
    reference points on it) [m]."""

    def __init__(self, mass: float, com: float, inertia: tuple[float, ...], frame: float) -> None:
        self.mass, self.com, self.inertia, self.frame = mass, com, inertia, frame

    def give(self, mass: float, at: float) -> None:
        """Hand ``mass`` at assembly z ``at`` to another body, keeping the first moment."""
        moment = self.mass * (self.frame + self.com) - mass * at
        self.mass -= mass
        self.com = moment / self.mass - self.frame


def _mass_layout(chain: PrbmChain, config: CatheterConfig) -> dict[str, _Body]:
    """Every link's inertial in the simulator-ready form.

    The tube links (``tube.density``) and the coils (solid cylinders of their mass) are the
    model's masses. The marker bodies, gimbal links (:data:`GIMBAL_MASS`, at their joint's
    point) and reference points without mass (:data:`POINT_MASS`), take their mass from the
    heaviest body of an adjacent rigid assembly (for a joint point, the PRBM links before and
    after it; for a reference point, its own link), whose centre of mass moves to keep its
    first moment: a point mass at a joint's point has no moment about that joint, so each
    joint's generalized gravity is the statics'. The gimbal links of the first joint sit on the
    welded base link and need no donor (their weight acts on no joint), and the welded
    ``link_0`` weighs at least GIMBAL_MASS (for sdformat; nothing moves it). When no body can
    give a marker's mass and keep POINT_MASS, the marker's weight is added.
    """
    tube = config.tube
    lengths = chain.physical_link_lengths()
    starts = [0.0, *(chain.parameters.joint_positions() * chain.length)]
    radial = tube.outer_radius**2 + tube.inner_radius**2
    radius = COIL_RADIUS_FACTOR * tube.outer_radius
    bodies: dict[str, _Body] = {}
    assemblies: list[list[str]] = [[] for _ in range(chain.n_joints + 1)]
    for j, length in enumerate(lengths):
        mass = tube.density * tube.area * float(length)
        lateral = mass * (3.0 * radial + length**2) / 12.0
        bodies[f"link_{j}"] = _Body(mass, 0.5 * length, (lateral, lateral, 0.5 * mass * radial), 0)
        assemblies[j].append(f"link_{j}")
    for point in chain.points:
        offset = point.s - starts[point.joints_before]
        if point.mass > 0.0:
            lateral = point.mass * (3.0 * radius**2 + COIL_LENGTH**2) / 12.0
            inertia = (lateral, lateral, 0.5 * point.mass * radius**2)
            bodies[point.name] = _Body(point.mass, 0.0, inertia, offset)
            assemblies[point.joints_before].append(point.name)
    bodies["link_0"].mass = max(bodies["link_0"].mass, GIMBAL_MASS)

    def donate(mass: float, sides: list[tuple[int, float]]) -> None:
        candidates = [(bodies[name], at) for j, at in sides for name in assemblies[j]]
        donor, at = max(candidates, key=lambda pair: pair[0].mass)
        if donor.mass - mass >= POINT_MASS:
            donor.give(mass, at)

    for j in range(1, chain.n_joints + 1):
        for axis in chain.axes[:-1]:
            bodies[f"gimbal_{j}_{'xyz'[axis]}"] = _Body(GIMBAL_MASS, 0.0, (GIMBAL_INERTIA,) * 3, 0)
            if j > 1:  # at the end of link j-1 and the start of link j
                donate(GIMBAL_MASS, [(j - 1, float(lengths[j - 1])), (j, 0.0)])
    for point in chain.points:
        if point.mass <= 0.0:
            bodies[point.name] = _Body(POINT_MASS, 0.0, (GIMBAL_INERTIA,) * 3, 0.0)
            offset = point.s - starts[point.joints_before]
            donate(POINT_MASS, [(point.joints_before, offset)])
    return bodies


def _tube_body(link: ET.Element, body: _Body, length: float, config: CatheterConfig) -> None:
    """The hollow tube over a link: its inertial (:func:`_mass_layout`) and a cylinder of the
    outer radius. The collision cylinder stops one outer radius short of each joint: links two
    revolutes apart are not parent and child, so a simulator checks them for contact, and
    full-length cylinders would touch at every bent joint (a gap of two radii keeps them apart
    up to ~90 deg per joint)."""
    tube = config.tube
    _inertial(link, body.mass, body.inertia, body.com)
    if length > 0.0:
        _cylinder(link, tube.outer_radius, length, 0.5 * length, "tube", tube.outer_radius)


def _coil_body(link: ET.Element, body: _Body, config: CatheterConfig, coil: bool) -> None:
    """A coil (a solid cylinder) or another reference point (a marker sphere), with its
    inertial (:func:`_mass_layout`)."""
    radius = COIL_RADIUS_FACTOR * config.tube.outer_radius
    _inertial(link, body.mass, body.inertia, body.com)
    if coil:
        _cylinder(link, radius, COIL_LENGTH, 0.0, "coil")
    else:
        element = ET.SubElement(link, "visual")
        ET.SubElement(element, "origin", xyz="0 0 0", rpy="0 0 0")
        geometry = ET.SubElement(element, "geometry")
        ET.SubElement(geometry, "sphere", radius=_num(config.tube.outer_radius))
        ET.SubElement(element, "material", name="point")


def _num(value: float) -> str:
    """Shortest text that reads back to the same double."""
    text = repr(float(value))
    return "0" if text in ("0.0", "-0.0") else text


def _xyz(x: float, y: float, z: float) -> str:
    return f"{_num(x)} {_num(y)} {_num(z)}"


def urdf_from_chain(
    chain: PrbmChain,
    config: CatheterConfig | None = None,
    frame: str = "package",
    prefix: str = "",
) -> str:
    """The URDF text of a chain.

    Parameters
    ----------
    chain : PrbmChain
        The chain (its points become fixed frames; their masses inertial elements).
    config : CatheterConfig, optional
        With it, the simulator-ready form (``export-urdf``, ``urdf/``): a ``world`` link the
        chain is fixed to, every link's mass and inertia (the tube at ``tube.density``; the
        coils as cylinders of their mass; the marker masses :data:`GIMBAL_MASS` and
        :data:`POINT_MASS` taken from their neighbours so that the generalized gravity is the
        statics'), the reference points' masses in the metadata, visual and collision
        cylinders, and ``tube.joint_damping`` on every revolute. Without it, the kinematic form
        the Pinocchio view reads.
    frame : {"package", "z-up"}
        With ``config``: the ``world_joint``'s rotation, :func:`.frames.world_from_package`
        (``"z-up"`` turns the base so that the configured gravity points along the world's -z),
        recorded in the metadata as ``frame`` and ``world_from_package`` (row-major).
    prefix : str
        Put before every link, joint and material name (``world`` too), so that the chain can
        be attached to another robot or loaded twice; recorded in the metadata (``prefix``),
        from which :func:`chain_from_urdf` reads the names back. Letters, digits, ``_``, ``-``
        and ``.`` only.

    Returns
    -------
    str
        A complete URDF document.
    """
    robot = ET.Element("robot", name=ROBOT_NAME)
    robot.append(
        ET.Comment(
            f" generated by catheter-prbm {__version__}; units m, kg, N m/rad; "
            "normalised parameters: r_i = length / L, k_j = stiffness L / (E I) "
        )
    )
    meta = ET.SubElement(
        robot,
        META_TAG,
        version=META_VERSION,
        length=_num(chain.length),
        bending_stiffness=_num(chain.bending_stiffness),
        torsional_stiffness=_num(chain.torsional_stiffness),
        spatial=str(chain.joint.spatial).lower(),
        torsion=str(chain.joint.torsion).lower(),
        joint_type=chain.joint.name,
    )
    meta.text = chain.joint.urdf_energy
    if not chain.joint.urdf_exact:
        robot.append(ET.Comment(f" {GIMBAL_NOTICE} "))
    lengths = chain.physical_link_lengths()
    stiffness = chain.physical_stiffness()
    names = chain.dof_names()
    masses = {point.name: point.mass for point in chain.points}
    bodies: dict[str, _Body] = {}
    if config is not None:
        # the points' masses as the model has them (the inertials also carry marker masses)
        meta.set("point_masses", " ".join(f"{n} {_num(m)}" for n, m in masses.items()))
        bodies = _mass_layout(chain, config)
        _materials(robot)
        ET.SubElement(robot, "link", name="world")
        weld = ET.SubElement(robot, "joint", name="world_joint", type="fixed")
        ET.SubElement(weld, "parent", link="world")
        ET.SubElement(weld, "child", link="link_0")
        rotation = world_from_package(config, frame)
        meta.set("frame", frame)
        meta.set("world_from_package", " ".join(_num(v) for v in rotation.ravel()))
        ET.SubElement(weld, "origin", xyz="0 0 0", rpy=" ".join(_num(a) for a in rpy(rotation)))
    elif frame != "package":
        raise ConfigError(f"frame = {frame!r}: a URDF without config has the package's frame only")
    link_elements = {"link_0": ET.SubElement(robot, "link", name="link_0")}
    dof = 0
    for j in range(1, chain.n_joints + 1):
        parent = f"link_{j - 1}"
        for position, axis in enumerate(chain.axes):
            last = position == len(chain.axes) - 1
            child = f"link_{j}" if last else f"gimbal_{j}_{'xyz'[axis]}"
            joint = ET.SubElement(robot, "joint", name=names[dof], type="revolute")
            ET.SubElement(joint, "parent", link=parent)
            ET.SubElement(joint, "child", link=child)
            offset = lengths[j - 1] if position == 0 else 0.0
            ET.SubElement(joint, "origin", xyz=_xyz(0.0, 0.0, offset), rpy="0 0 0")
            ET.SubElement(joint, "axis", xyz=_xyz(*(1.0 if i == axis else 0.0 for i in range(3))))
            ET.SubElement(joint, "limit", attrib=dict(_LIMIT))
            if config is not None:
                ET.SubElement(joint, "dynamics", damping=_num(config.tube.joint_damping))
            link_elements[child] = ET.SubElement(robot, "link", name=child)
            parent = child
            dof += 1
    starts = [0.0, *(chain.parameters.joint_positions() * chain.length)]
    for point in chain.points:
        joint = ET.SubElement(robot, "joint", name=f"{point.name}_joint", type="fixed")
        ET.SubElement(joint, "parent", link=f"link_{point.joints_before}")
        ET.SubElement(joint, "child", link=point.name)
        offset = point.s - starts[point.joints_before]
        ET.SubElement(joint, "origin", xyz=_xyz(0.0, 0.0, offset), rpy="0 0 0")
        link = ET.SubElement(robot, "link", name=point.name)
        if config is not None:
            _coil_body(link, bodies[point.name], config, point.name in _coil_names(config))
        elif masses[point.name] > 0.0:
            inertial = ET.SubElement(link, "inertial")
            ET.SubElement(inertial, "origin", xyz="0 0 0", rpy="0 0 0")
            ET.SubElement(inertial, "mass", value=_num(masses[point.name]))
            # A point mass: no rotational inertia about its own centre.
            ET.SubElement(inertial, "inertia", ixx="0", ixy="0", ixz="0", iyy="0", iyz="0", izz="0")
    if config is not None:
        for name, element in link_elements.items():
            if name.startswith("gimbal_"):
                body = bodies[name]
                _inertial(element, body.mass, body.inertia, body.com)
            else:
                length = float(lengths[int(name.split("_")[1])])
                _tube_body(element, bodies[name], length, config)
    for name, value in zip(names, stiffness, strict=True):
        gazebo = ET.SubElement(robot, "gazebo", reference=name)
        ET.SubElement(gazebo, "springStiffness").text = _num(value)
        ET.SubElement(gazebo, "springReference").text = "0"
    if config is not None:  # sdformat keeps the reference frames as links (see POINT_MASS)
        for point in chain.points:
            gazebo = ET.SubElement(robot, "gazebo", reference=f"{point.name}_joint")
            ET.SubElement(gazebo, "preserveFixedJoint").text = "true"
    if prefix:
        meta.set("prefix", check_prefix(prefix))
        _rename(robot, lambda name: prefix + name)
    ET.indent(robot, space="  ")
    return '<?xml version="1.0"?>\n' + ET.tostring(robot, encoding="unicode") + "\n"


def check_prefix(prefix: str) -> str:
    """``prefix`` if it is a valid name prefix (letters, digits, ``_``, ``-``, ``.``), else a
    :class:`ConfigError`."""
    if not isinstance(prefix, str) or not all(c.isalnum() or c in "_-." for c in prefix):
        raise ConfigError(
            f"prefix = {prefix!r}: expected letters, digits, '_', '-' or '.' (a name prefix)"
        )
    return prefix


# The attributes that hold a link, joint or material name, per URDF element.
_NAMED = {"link": "name", "joint": "name", "material": "name", "parent": "link", "child": "link"}


def _rename(robot: ET.Element, rename: Callable[[str], str]) -> None:
    """Apply ``rename`` to every link, joint and material name and reference in ``robot``."""
    for element in robot.iter():
        attribute = _NAMED.get(str(element.tag))
        if element.tag == "gazebo":
            attribute = "reference"
        if attribute and attribute in element.attrib:  # a visual's <material name> too
            element.set(attribute, rename(element.attrib[attribute]))


def parse_urdf(text: str, source: str = "URDF") -> ET.Element:
    """Parse URDF text strictly: well-formed XML with no document type declaration.

    Parameters
    ----------
    text : str
        The document.
    source : str
        What it is, for error messages.

    Raises
    ------
    ConfigError
        Malformed XML, a DOCTYPE (and so any DTD or entity declaration), or a root that is not
        ``<robot>``.
    """
    scanner = expat.ParserCreate()
    scanner.SetParamEntityParsing(expat.XML_PARAM_ENTITY_PARSING_NEVER)

    def refuse(*_: object) -> None:
        raise ConfigError(
            f"{source}: has a document type declaration; URDF needs none and external or "
            "internal entities are not resolved"
        )

    scanner.StartDoctypeDeclHandler = refuse
    scanner.EntityDeclHandler = refuse
    try:
        scanner.Parse(text, True)
    except expat.ExpatError as error:
        raise ConfigError(f"{source}: not well-formed XML ({error})") from None
    root = ET.fromstring(text)
    if root.tag != "robot":
        raise ConfigError(f"{source}: root element <{root.tag}>: expected <robot>")
    return root


def read_urdf(path: str | Path) -> str:
    """The text of a URDF file, checked by :func:`parse_urdf`."""
    path = Path(path)
    text = read_text(path, "URDF")
    parse_urdf(text, f"URDF {str(path)!r}")
    return text


def chain_from_urdf(text: str, source: str = "URDF") -> PrbmChain:
    """Read a chain back from a URDF written by :func:`urdf_from_chain`.

    Link lengths come from the joint origins, stiffnesses from ``springStiffness``, reference
    points from the fixed joints, masses from the inertial elements; E I, G J and L from the
    ``<catheter_prbm>`` element.

    Raises
    ------
    ConfigError
        The document is not a catheter-prbm URDF (naming the element at fault), or its
        parameters are invalid.
    """
    root = parse_urdf(text, source)

    def fail(message: str) -> ConfigError:
        return ConfigError(f"{source}: {message} (expected a URDF written by catheter-prbm)")

    def attribute(element: ET.Element, name: str) -> str:
        value = element.attrib.get(name)
        if value is None:
            label = element.attrib.get("name") or element.attrib.get("link") or ""
            raise fail(f"<{element.tag}{' ' + repr(label) if label else ''}> has no {name!r}")
        return value

    def number(value: str | None, what: str, positive: bool = False) -> float:
        try:
            result = float(value if value is not None else "")
        except ValueError:
            raise fail(f"{what} = {value!r}: expected a number") from None
        if not math.isfinite(result) or (positive and result <= 0.0):
            raise fail(
                f"{what} = {value!r}: expected a finite{' positive' if positive else ''} number"
            )
        return result

    def child_link(joint: ET.Element, tag: str = "child") -> str:
        element = joint.find(tag)
        if element is None:
            raise fail(f"joint {joint.attrib.get('name')!r} without <{tag}>")
        return attribute(element, "link")

    meta = root.find(META_TAG)
    if meta is None:
        raise fail(f"no <{META_TAG}> element")
    prefix = meta.attrib.get("prefix", "")
    if prefix:
        try:
            check_prefix(prefix)
        except ConfigError as error:
            raise fail(f"<{META_TAG}> {error}") from None

        def strip(name: str) -> str:
            if not name.startswith(prefix):
                raise fail(f"name {name!r} does not start with the recorded prefix {prefix!r}")
            return name[len(prefix) :]

        _rename(root, strip)
    length = number(meta.attrib.get("length"), f"<{META_TAG}> length", positive=True)
    bending = number(
        meta.attrib.get("bending_stiffness"), f"<{META_TAG}> bending_stiffness", positive=True
    )
    torsional = number(
        meta.attrib.get("torsional_stiffness"), f"<{META_TAG}> torsional_stiffness", positive=True
    )
    flags = {}
    for key in ("spatial", "torsion"):
        value = meta.attrib.get(key)
        if value not in ("true", "false"):
            raise fail(f"<{META_TAG}> {key} = {value!r}: expected true or false")
        flags[key] = value == "true"
    spatial, torsion = flags["spatial"], flags["torsion"]
    if torsion and not spatial:
        raise fail(f"<{META_TAG}> torsion = true with spatial = false")
    joint_type = meta.attrib.get("joint_type", "gimbal" if spatial else "planar")
    if joint_type not in ("planar", *JOINT_TYPES) or (joint_type == "planar") == spatial:
        raise fail(f"<{META_TAG}> joint_type = {joint_type!r} with spatial = {spatial}")
    springs: dict[str, float] = {}
    for gazebo in root.findall("gazebo"):
        value = gazebo.findtext("springStiffness")
        if value is not None:
            reference = gazebo.attrib.get("reference", "")
            springs[reference] = number(value, f"springStiffness of {reference!r}", positive=True)
    children: dict[str, list[ET.Element]] = {}
    for joint in root.findall("joint"):
        attribute(joint, "name")
        children.setdefault(child_link(joint, "parent"), []).append(joint)
    joint_model = joint_named(joint_type, torsion)
    axes = joint_model.coordinates

    def offset(joint: ET.Element) -> float:
        origin = joint.find("origin")
        text = "0 0 0" if origin is None else origin.attrib.get("xyz", "0 0 0")
        parts = text.split()
        if len(parts) != 3:
            raise fail(f"joint {joint.attrib['name']!r} origin xyz = {text!r}: expected 3 numbers")
        xyz = [number(v, f"joint {joint.attrib['name']!r} origin xyz") for v in parts]
        if abs(xyz[0]) > 0.0 or abs(xyz[1]) > 0.0:
            raise fail(f"joint {joint.attrib['name']!r} is off the z axis")
        return xyz[2]

    recorded: dict[str, float] = {}  # the simulator-ready form's point masses
    entries = meta.attrib.get("point_masses", "").split()
    if len(entries) % 2:
        raise fail(f"<{META_TAG}> point_masses: expected pairs of a point name and a mass [kg]")
    for name, value in zip(entries[::2], entries[1::2], strict=True):
        recorded[name] = number(value, f"<{META_TAG}> point_masses of {name!r}")
        if recorded[name] < 0.0:
            raise fail(f"<{META_TAG}> point_masses of {name!r} = {value}: expected >= 0 [kg]")
    lengths: list[float] = []
    stiffness: list[float] = []
    points: list[tuple[str, float, int, float]] = []
    link, j, start = "link_0", 0, 0.0
    visited = set()
    while True:
        if link in visited:
            raise fail(f"link {link!r} is reached twice: the joints form a loop")
        visited.add(link)
        revolutes = [jt for jt in children.get(link, []) if jt.attrib.get("type") == "revolute"]
        for fixed in (jt for jt in children.get(link, []) if jt.attrib.get("type") == "fixed"):
            name = child_link(fixed)
            mass_element = root.find(f"link[@name='{name}']/inertial/mass")
            mass = 0.0
            if mass_element is not None:
                mass = number(mass_element.attrib.get("value"), f"mass of link {name!r}")
                if mass < 0.0:
                    raise fail(f"mass of link {name!r} = {mass!r}: expected >= 0 [kg]")
                if mass <= _LEGACY_POINT_MASS:  # an older simulator-ready form's marker mass
                    mass = 0.0
            mass = recorded.get(name, mass)
            s = start + offset(fixed)
            # Sums of link lengths round: snap to the tip within 1e-12 L.
            points.append((name, length if abs(s - length) <= 1e-12 * length else s, j, mass))
        if not revolutes:
            break
        if len(revolutes) != 1:
            raise fail(f"link {link!r} has {len(revolutes)} revolute children")
        if j >= MAX_JOINTS:
            raise fail(f"more than {MAX_JOINTS} joints (the limit of docs/configuration.md)")
        j += 1
        joint = revolutes[0]
        step = offset(joint)
        lengths.append(step)
        start += step
        values = []
        for position, axis in enumerate(axes):
            expected = f"joint_{j}_{'xyz'[axis]}"
            if joint.attrib["name"] != expected:
                raise fail(f"revolute {joint.attrib['name']!r} where {expected!r} belongs")
            if position > 0 and offset(joint) != 0.0:
                raise fail(f"revolute {expected!r} is not at the same point as joint {j}")
            if expected not in springs:
                raise fail(f"no springStiffness for {expected!r}")
            values.append(springs[expected] * length / (torsional if axis == 2 else bending))
            link = child_link(joint)
            if position < len(axes) - 1:
                nxt = [jt for jt in children.get(link, []) if jt.attrib.get("type") == "revolute"]
                if len(nxt) != 1:
                    raise fail(f"joint {j} is incomplete after {expected!r}")
                joint = nxt[0]
        if link != f"link_{j}":
            raise fail(f"joint {j} ends in link {link!r}, not 'link_{j}'")
        if max(values) - min(values) > 1e-12 * max(values):
            raise fail(f"the revolutes of joint {j} have different normalised stiffness {values}")
        stiffness.append(values[0])
    if j == 0:
        raise fail("no revolute joint after 'link_0'")
    lengths.append(length - start)
    try:
        parameters = PrbmParameters(tuple(v / length for v in lengths), tuple(stiffness))
        return PrbmChain(
            parameters=parameters,
            length=length,
            bending_stiffness=bending,
            torsional_stiffness=torsional,
            joint=joint_model,
            points=tuple(ReferencePoint(n, s, b, m) for n, s, b, m in points),
        )
    except ConfigError as error:
        raise ConfigError(f"{source}: {error}") from None
