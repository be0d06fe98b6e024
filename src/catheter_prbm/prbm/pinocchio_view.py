"""Pinocchio view of a PRBM chain: the model built from its generated URDF.

This is the kinematic truth that control code and other tools share: placements and frame
Jacobians (LOCAL_WORLD_ALIGNED) of the reference frames. The only module that imports Pinocchio.

Planar and gimbal chains are the URDF's revolute chain as Pinocchio parses it. URDF has no ball
joint, so for rotation-vector joints the URDF's revolutes (x, y [, z] at one point) are merged
into one spherical joint of Pinocchio (``JointModelSpherical``, configuration a unit quaternion,
velocity the child's angular velocity in its own frame) at the same placement, and every frame
keeps its placement from the URDF. With ``theta`` the joint's rotation vector, the quaternion is
``exp3(theta)`` and the local angular velocity is ``Jexp3(theta) theta_dot`` (``Jexp3``, the
right Jacobian of SO(3)), so the frame Jacobian in the chain's coordinates is Pinocchio's times
``Jexp3(theta)`` (its columns for the coordinates the joint has). The CasADi view gets the same
Jacobians from the left Jacobian in world axes; the tests pin the two together.

Thread safety: the model is shared, each thread computes in a ``pinocchio.Data`` of its own.
"""

from __future__ import annotations

import threading
from collections.abc import Sequence

import numpy as np
import pinocchio as pin

from ..errors import ConfigError
from .chain import PrbmChain
from .urdf import parse_urdf, urdf_from_chain


def _spherical_model(revolutes: pin.Model, chain: PrbmChain) -> pin.Model:
    """The revolute model of a rotation-vector chain with each joint's revolutes merged into one
    spherical joint at the first revolute's placement; frames keep their URDF placements."""
    model = pin.Model()
    model.name = revolutes.name
    names = chain.dof_names()
    width = len(chain.axes)
    merged = {0: 0}  # revolute model joint id -> spherical model joint id
    parent = 0
    for j in range(chain.n_joints):
        ids = [revolutes.getJointId(name) for name in names[j * width : (j + 1) * width]]
        for later in ids[1:]:
            if not revolutes.jointPlacements[later].isIdentity(1e-15):
                raise ConfigError(
                    f"URDF revolute {revolutes.names[later]!r} is not at joint {j + 1}'s point: "
                    "a rotation-vector joint needs its revolutes at one point"
                )
        parent = model.addJoint(
            parent,
            chain.joint.pinocchio_joint(),
            revolutes.jointPlacements[ids[0]],
            f"joint_{j + 1}",
        )
        for revolute in ids:
            merged[revolute] = parent
    for frame in revolutes.frames:
        if frame.type != pin.FrameType.BODY or frame.name.startswith("gimbal_"):
            continue
        parent = merged[frame.parentJoint]
        model.addFrame(pin.Frame(frame.name, parent, frame.placement, pin.FrameType.OP_FRAME))
    return model


class PinocchioChain:
    """A chain's Pinocchio model.

    Parameters
    ----------
    chain : PrbmChain
        The chain; its URDF is generated and parsed by ``pin.buildModelFromXML``.
    urdf : str, optional
        URDF text to load instead (e.g. a file read from disk); it must describe ``chain``.

    Attributes
    ----------
    model : pinocchio.Model
        The revolute model of the URDF (planar, gimbal), or its spherical-joint form
        (rotation-vector joints).
    urdf_model : pinocchio.Model
        The URDF as Pinocchio parses it.
    frame_ids : dict of str to int
        Frame id of every reference point.
    """

    def __init__(self, chain: PrbmChain, urdf: str | None = None) -> None:
        self.chain = chain
        self.urdf = urdf_from_chain(chain) if urdf is None else urdf
        parse_urdf(self.urdf)  # refuses DOCTYPEs before Pinocchio's parser sees the text
        self.urdf_model = pin.buildModelFromXML(self.urdf)
        names = chain.dof_names()
        if self.urdf_model.nq != len(names):
            raise ConfigError(
                f"URDF has {self.urdf_model.nq} joint coordinates: expected {len(names)} for the "
                "chain"
            )
        for point in chain.points:
            if not self.urdf_model.existFrame(point.name):
                raise ConfigError(f"URDF has no frame {point.name!r}")
        # rotation-vector joints: the URDF's revolutes merged into a ball (JointModel)
        self.spherical = chain.joint.pinocchio_joint() is not None
        if self.spherical:
            self.model = _spherical_model(self.urdf_model, chain)
            joints = [self.model.joints[j] for j in range(1, self.model.njoints)]
            self._index = np.array([joint.idx_q for joint in joints])
            self._velocity_index = np.array([joint.idx_v for joint in joints])
            self._joint_ids = list(range(1, self.model.njoints))
        else:
            self.model = self.urdf_model
            # Configuration index in Pinocchio's q of every revolute, in the chain's order.
            joints = [self.model.joints[self.model.getJointId(name)] for name in names]
            self._index = np.array([joint.idx_q for joint in joints])
            self._velocity_index = np.array([joint.idx_v for joint in joints])
            first = names[:: len(chain.axes)]
            self._joint_ids = [self.model.getJointId(name) for name in first]
        self.frame_ids = {point.name: self.model.getFrameId(point.name) for point in chain.points}
        self._local = threading.local()

    @property
    def data(self) -> pin.Data:
        """This thread's ``pinocchio.Data``."""
        try:
            return self._local.data
        except AttributeError:
            self._local.data = data = self.model.createData()
            return data

    def _angles(self, angles: np.ndarray) -> np.ndarray:
        angles = np.asarray(angles, dtype=float).reshape(-1)
        if angles.shape != (self.chain.n_dofs,):
            raise ConfigError(
                f"angles of shape {angles.shape}: expected ({self.chain.n_dofs},) [rad]"
            )
        return angles

    def _rotation_vectors(self, angles: np.ndarray) -> np.ndarray:
        """Each joint's full rotation vector, shape (n, 3) [rad]."""
        full = np.zeros((self.chain.n_joints, 3))
        full[:, list(self.chain.axes)] = angles.reshape(self.chain.n_joints, -1)
        return full

    def configuration(self, angles: np.ndarray) -> np.ndarray:
        """Pinocchio's q from the chain's joint angles [rad], shape (n_dofs,); for spherical
        joints the quaternions (x, y, z, w) of ``exp3(theta_j)``."""
        angles = self._angles(angles)
        q = np.zeros(self.model.nq)
        if self.spherical:
            for j, vector in enumerate(self._rotation_vectors(angles)):
                start = self._index[j]
                q[start : start + 4] = pin.Quaternion(pin.exp3(vector)).coeffs()
        else:
            q[self._index] = angles
        return q

    def revolute_angles(self, angles: np.ndarray) -> np.ndarray:
        """The URDF's revolute angles that give the same pose (for tools that read the URDF),
        shape (n_dofs,) [rad].

        Revolute chains: the angles themselves. Rotation-vector joints with torsion: the x-y-z
        angles of ``exp3(theta_j)`` (``R_x(a) R_y(b) R_z(c)``, exact for |b| < pi/2). Without
        torsion two revolutes cannot express the small twist of ``exp3(theta)`` in general, so
        this raises.
        """
        angles = self._angles(angles)
        if not self.spherical:
            return angles
        if not self.chain.torsion:
            raise ConfigError(
                "revolute_angles: a rotation-vector chain without torsion has no exact revolute "
                "form (R_x R_y cannot express exp(theta^)); use RotationVector(torsion=True)"
            )
        result = []
        for vector in self._rotation_vectors(angles):
            r = pin.exp3(vector)
            result += [
                np.arctan2(-r[1, 2], r[2, 2]),
                np.arcsin(np.clip(r[0, 2], -1.0, 1.0)),
                np.arctan2(-r[0, 1], r[0, 0]),
            ]
        return np.array(result)

    def placements(self, angles: np.ndarray) -> dict[str, tuple[np.ndarray, np.ndarray]]:
        """Rotation (3, 3) and position (3,) [m] of every reference frame in the base frame.

        Parameters
        ----------
        angles : array-like, shape (n_dofs,)
            Joint angles in the chain's order [rad].
        """
        q = self.configuration(angles)
        data = self.data
        pin.forwardKinematics(self.model, data, q)
        pin.updateFramePlacements(self.model, data)
        result = {}
        for name, frame in self.frame_ids.items():
            placement = data.oMf[frame]
            result[name] = (placement.rotation.copy(), placement.translation.copy())
        return result

    def jacobians(
        self, angles: np.ndarray, frames: Sequence[str] | None = None
    ) -> dict[str, np.ndarray]:
        """Frame Jacobians, LOCAL_WORLD_ALIGNED, columns in the chain's order, shape (6, n_dofs).

        Rows 0-2 linear velocity of the frame origin [m/rad], rows 3-5 angular velocity [1], per
        unit rate of each joint coordinate (for rotation-vector joints, of each component of
        theta_j: Pinocchio's spherical-joint columns times ``Jexp3(theta_j)``).

        Parameters
        ----------
        angles : ndarray, shape (n_dofs,)
            Joint angles [rad].
        frames : sequence of str, optional
            Names of the frames wanted (default: every reference point).
        """
        angles = self._angles(angles)
        wanted = self.frame_ids if frames is None else {n: self.frame_ids[n] for n in frames}
        q = self.configuration(angles)
        data = self.data
        pin.computeJointJacobians(self.model, data, q)
        pin.updateFramePlacements(self.model, data)
        if self.spherical:
            width = len(self.chain.axes)
            columns = list(self.chain.axes)
            chart = np.zeros((self.model.nv, self.chain.n_dofs))
            for j, vector in enumerate(self._rotation_vectors(angles)):
                v = self._velocity_index[j]
                chart[v : v + 3, j * width : (j + 1) * width] = pin.Jexp3(vector)[:, columns]
        result = {}
        for name, frame in wanted.items():
            jac = pin.getFrameJacobian(
                self.model, data, frame, pin.ReferenceFrame.LOCAL_WORLD_ALIGNED
            )
            # (6, nv); a one-column Jacobian comes back from the binding as shape (6,).
            jac = np.asarray(jac).reshape(6, self.model.nv)
            result[name] = jac @ chart if self.spherical else jac[:, self._velocity_index].copy()
        return result

    def joint_positions(self, angles: np.ndarray) -> np.ndarray:
        """Positions of the PRBM joints in the base frame [m], shape (n, 3); for drawing the
        chain."""
        q = self.configuration(angles)
        data = self.data
        pin.forwardKinematics(self.model, data, q)
        return np.array([data.oMi[j].translation.copy() for j in self._joint_ids])
