"""CasADi view of a PRBM chain: frame poses and frame Jacobians as SX expressions of the joint
angles and the normalised link lengths.

Built from the same :class:`~catheter_prbm.prbm.chain.PrbmChain` that generates the URDF (joint
axes, topology, point arc lengths), walking the chain exactly as the URDF's kinematic tree does:
translate along the current link's z by ``r_i L``, then turn by the joint's relative rotation
(:mod:`~catheter_prbm.prbm.joints`: revolutes in order, or the rotation vector's exponential).
The test suite pins every placement and Jacobian to Pinocchio's, built from the URDF, to 1e-12.
Pinocchio itself cannot be called in a CasADi graph (pip ``pin`` has no ``pinocchio.casadi``).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import casadi as ca

from .chain import PrbmChain


@dataclass(frozen=True)
class Revolute:
    """One joint coordinate in the world frame: its axis (3,) (the angular velocity of the next
    link per unit rate, a unit vector for revolutes) and the joint point (3,) [m], SX."""

    axis: ca.SX
    origin: ca.SX
    joint: int  # PRBM joint index, 0-based
    component: int  # 0, 1 bending; 2 torsion


@dataclass(frozen=True)
class PointPose:
    """Pose of a reference point: position (3,) [m] and rotation (3, 3) world <- point, SX."""

    position: ca.SX
    rotation: ca.SX
    joints_before: int


class ChainKinematics:
    """Symbolic forward kinematics of a chain.

    Parameters
    ----------
    chain : PrbmChain
        The chain (axes, topology, points; its numerical parameters are not used: lengths are the
        symbol ``r``).
    q : casadi.SX, optional
        Joint angles, shape (n_dofs,) [rad]; a new symbol if omitted.
    r : casadi.SX, optional
        Normalised link lengths, shape (n + 1,) [unitless]; a new symbol if omitted.
    length : casadi.SX or float, optional
        Tube length L [m]; default the chain's.
    arcs : casadi.SX, optional
        The points' arc lengths, shape (n_points,) [m]; default the chain's.

    Attributes
    ----------
    revolutes : list of Revolute
        In configuration order.
    points : list of PointPose
        In the chain's point order.
    links : list of tuple of casadi.SX
        Per link m = 0..n (m joints before it): its rotation (3, 3) and its start point (3,)
        [m]; the link runs along its z for ``r[m] L``.
    """

    def __init__(
        self,
        chain: PrbmChain,
        q: ca.SX | None = None,
        r: ca.SX | None = None,
        length: ca.SX | float | None = None,
        arcs: ca.SX | None = None,
    ) -> None:
        self.chain = chain
        self.q = ca.SX.sym("q", chain.n_dofs) if q is None else q
        self.r = ca.SX.sym("r", chain.n_joints + 1) if r is None else r
        # The tube length [m] and the points' arc lengths [m]: the chain's values, or symbols
        # (compiled code shared by every tube and coil layout of one structure).
        length = chain.length if length is None else length
        self.length = length
        arc = (
            [point.s for point in chain.points]
            if arcs is None
            else [arcs[i] for i in range(len(chain.points))]
        )
        rotation = ca.SX.eye(3)
        position = ca.SX.zeros(3)
        start = ca.SX(0)
        # Pose at the start of each link (after its joint): index m = joints before.
        link_frames: list[tuple[Any, Any, Any]] = [(rotation, position, start)]
        self.revolutes: list[Revolute] = []
        # per PRBM joint: (parent link rotation (3, 3), its coordinates, the joint point)
        self.joints: list[tuple[ca.SX, ca.SX, ca.SX]] = []
        dof = 0
        joint = chain.joint
        width = joint.n_coordinates
        for j in range(chain.n_joints):
            position = position + rotation[:, 2] * (self.r[j] * length)
            start = start + self.r[j] * length
            relative, axes = joint.rotation_and_axes(self.q[dof : dof + width])
            world_axes = ca.mtimes(rotation, axes)
            self.joints.append((rotation, self.q[dof : dof + width], position))
            for c, component in enumerate(joint.coordinates):
                self.revolutes.append(Revolute(world_axes[:, c], position, j, component))
            dof += width
            rotation = ca.mtimes(rotation, relative)
            link_frames.append((rotation, position, start))
        self.links = [(rot, pos) for rot, pos, _ in link_frames]
        self.points: list[PointPose] = []
        for point, s in zip(chain.points, arc, strict=True):
            rot, pos, begin = link_frames[point.joints_before]
            self.points.append(PointPose(pos + rot[:, 2] * (s - begin), rot, point.joints_before))

    def jacobian(self, index: int) -> ca.SX:
        """Frame Jacobian of point ``index``, LOCAL_WORLD_ALIGNED, shape (6, n_dofs).

        Rows 0-2: velocity of the frame origin in world axes [m/rad]; rows 3-5: angular velocity
        in world axes [1]. Coordinate d contributes (a_d x (p - o_d), a_d) if it precedes the point.
        """
        point = self.points[index]
        columns = []
        for revolute in self.revolutes:
            if revolute.joint < point.joints_before:
                linear = ca.cross(revolute.axis, point.position - revolute.origin)
                columns.append(ca.vertcat(linear, revolute.axis))
            else:
                columns.append(ca.SX.zeros(6))
        return ca.horzcat(*columns)

    def poses_function(self) -> ca.Function:
        """``poses(q, r) -> (positions (3, n_points), rotations (3, 3 n_points))``."""
        positions = ca.horzcat(*[p.position for p in self.points])
        rotations = ca.horzcat(*[p.rotation for p in self.points])
        return ca.Function(
            "poses", [self.q, self.r], [positions, rotations], ["q", "r"], ["p", "R"]
        )

    def jacobians_function(self) -> ca.Function:
        """``jacobians(q, r) -> J (6, n_dofs n_points)``: frame Jacobians side by side."""
        jac = ca.horzcat(*[self.jacobian(i) for i in range(len(self.points))])
        return ca.Function("jacobians", [self.q, self.r], [jac], ["q", "r"], ["J"])
