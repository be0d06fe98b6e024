"""Pinocchio view of a PRBM chain: the model built from its generated URDF.

This is the kinematic truth that control code and other tools share: placements and frame
Jacobians (LOCAL_WORLD_ALIGNED) of the reference frames. The only module that imports Pinocchio.
"""

from __future__ import annotations

import numpy as np
import pinocchio as pin

from ..errors import ConfigError
from .chain import PrbmChain
from .urdf import parse_urdf, urdf_from_chain


class PinocchioChain:
    """A chain's Pinocchio model and data.

    Parameters
    ----------
    chain : PrbmChain
        The chain; its URDF is generated and parsed by ``pin.buildModelFromXML``.
    urdf : str, optional
        URDF text to load instead (e.g. a file read from disk); it must describe ``chain``.

    Attributes
    ----------
    model, data : pinocchio.Model, pinocchio.Data
    frame_ids : dict of str to int
        Frame id of every reference point.
    """

    def __init__(self, chain: PrbmChain, urdf: str | None = None) -> None:
        self.chain = chain
        self.urdf = urdf_from_chain(chain) if urdf is None else urdf
        parse_urdf(self.urdf)  # refuses DOCTYPEs before Pinocchio's parser sees the text
        self.model = pin.buildModelFromXML(self.urdf)
        self.data = self.model.createData()
        names = chain.dof_names()
        if self.model.nq != len(names):
            raise ConfigError(
                f"URDF has {self.model.nq} joint coordinates: expected {len(names)} for the chain"
            )
        # Configuration index in Pinocchio's q of every revolute, in the chain's order.
        joints = [self.model.joints[self.model.getJointId(name)] for name in names]
        self._index = np.array([joint.idx_q for joint in joints])
        self._velocity_index = np.array([joint.idx_v for joint in joints])
        self.frame_ids = {}
        for point in chain.points:
            if not self.model.existFrame(point.name):
                raise ConfigError(f"URDF has no frame {point.name!r}")
            self.frame_ids[point.name] = self.model.getFrameId(point.name)

    def configuration(self, angles: np.ndarray) -> np.ndarray:
        """Pinocchio's q from the chain's joint angles [rad], shape (n_dofs,)."""
        q = np.zeros(self.model.nq)
        q[self._index] = np.asarray(angles, dtype=float)
        return q

    def placements(self, angles: np.ndarray) -> dict[str, tuple[np.ndarray, np.ndarray]]:
        """Rotation (3, 3) and position (3,) [m] of every reference frame in the base frame.

        Parameters
        ----------
        angles : array-like, shape (n_dofs,)
            Joint angles in the chain's order [rad].
        """
        q = self.configuration(angles)
        pin.forwardKinematics(self.model, self.data, q)
        pin.updateFramePlacements(self.model, self.data)
        result = {}
        for name, frame in self.frame_ids.items():
            placement = self.data.oMf[frame]
            result[name] = (placement.rotation.copy(), placement.translation.copy())
        return result

    def jacobians(self, angles: np.ndarray) -> dict[str, np.ndarray]:
        """Frame Jacobians, LOCAL_WORLD_ALIGNED, columns in the chain's order, shape (6, n_dofs).

        Rows 0-2 linear velocity of the frame origin [m/rad], rows 3-5 angular velocity [1].
        """
        q = self.configuration(angles)
        pin.computeJointJacobians(self.model, self.data, q)
        pin.updateFramePlacements(self.model, self.data)
        result = {}
        for name, frame in self.frame_ids.items():
            jac = pin.getFrameJacobian(
                self.model, self.data, frame, pin.ReferenceFrame.LOCAL_WORLD_ALIGNED
            )
            # (6, nv); a one-column Jacobian comes back from the binding as shape (6,).
            jac = np.asarray(jac).reshape(6, self.model.nv)
            result[name] = jac[:, self._velocity_index].copy()
        return result

    def joint_positions(self, angles: np.ndarray) -> np.ndarray:
        """Positions of the PRBM joints (the first revolute of each) in the base frame [m],
        shape (n, 3); for drawing the chain."""
        q = self.configuration(angles)
        pin.forwardKinematics(self.model, self.data, q)
        names = self.chain.dof_names()[:: len(self.chain.axes)]
        return np.array(
            [self.data.oMi[self.model.getJointId(name)].translation.copy() for name in names]
        )
