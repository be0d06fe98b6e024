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

Three models (:data:`JOINT_TYPES`):

``planar``
    One revolute about y: ``E = R_y(theta)``, ``A = e_y``. Bending in the xz-plane only.
``rotation-vector`` (default spatial joint)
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
``gimbal`` (the earlier spatial joint, kept as an option)
    Revolutes about x, then y (then z with torsion): ``E = R_x R_y (R_z)``, axes ``e_x``,
    ``R_x e_y`` (, ``R_x R_y e_z``). Not axisymmetric: a bend in the 45 deg plane is not
    ``R_x(a / sqrt 2) R_y(a / sqrt 2)`` and is not stored with the same energy.

The trigonometric ratios are evaluated so that neither the values nor the derivatives CasADi
takes of them ever meet 0/0 (Newton starts at theta = 0): a and b at a regularised
``t = sqrt(|theta|^2 + EPSILON^2)``, c by its series for small angles (:func:`exp_ratios`).
"""

from __future__ import annotations

from dataclasses import dataclass

import casadi as ca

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


@dataclass(frozen=True)
class JointModel:
    """One PRBM joint's kinematics.

    Parameters
    ----------
    kind : {"planar", "rotation-vector", "gimbal"}
        See the module.
    coordinates : tuple of int
        Which components are coordinates, in order (0 = x, 1 = y bending, 2 = z torsion).
    """

    kind: str
    coordinates: tuple[int, ...]

    def __post_init__(self) -> None:
        if self.kind not in ("planar", *JOINT_TYPES):
            raise ValueError(f"joint kind {self.kind!r}: expected planar, {', '.join(JOINT_TYPES)}")

    @property
    def n_coordinates(self) -> int:
        """Coordinates per joint."""
        return len(self.coordinates)

    def rotation_and_axes(self, theta: ca.SX) -> tuple[ca.SX, ca.SX]:
        """Relative rotation E (3, 3) and axes A (3, n_coordinates), both in the parent frame.

        Parameters
        ----------
        theta : casadi.SX
            The joint's coordinates, shape (n_coordinates,) [rad].
        """
        if self.kind == "rotation-vector":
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
        # planar and gimbal: revolutes about the coordinate axes, in order.
        return self._revolutes(theta)

    def generalized_forces(self, theta: ca.SX, moment: ca.SX) -> list[ca.SX]:
        """Rotation-vector joints: ``J_l^T m = a m - b theta x m + c theta (theta . m)``, the
        generalized force of each coordinate under a moment ``m`` about the joint point, given
        in the parent frame (n_coordinates SX scalars) [N m], without forming J_l (fewer
        operations for the statics and their derivatives; revolutes take ``a_d . m`` on their
        world axes instead).
        """
        if self.kind != "rotation-vector":
            raise ValueError(f"generalized_forces: for rotation-vector joints, not {self.kind}")
        vector = self._full(theta)
        a, b, c = exp_ratios(ca.dot(vector, vector))
        force = a * moment - b * ca.cross(vector, moment) + c * ca.dot(vector, moment) * vector
        return [force[component] for component in self.coordinates]

    def _full(self, theta: ca.SX) -> ca.SX:
        full = [ca.SX(0), ca.SX(0), ca.SX(0)]
        for position, component in enumerate(self.coordinates):
            full[component] = theta[position]
        return ca.vertcat(*full)

    def _revolutes(self, theta: ca.SX) -> tuple[ca.SX, ca.SX]:
        rotation = ca.SX.eye(3)
        columns = []
        for position, component in enumerate(self.coordinates):
            unit = ca.SX.zeros(3)
            unit[component] = 1
            columns.append(ca.mtimes(rotation, unit))
            rotation = ca.mtimes(rotation, rotation_about(component, theta[position]))
        return rotation, ca.horzcat(*columns)


def joint_model(spatial: bool, torsion: bool, joint_type: str) -> JointModel:
    """The joint model of a chain's flags (planar when not ``spatial``)."""
    if not spatial:
        return JointModel("planar", (1,))
    return JointModel(joint_type, (0, 1, 2) if torsion else (0, 1))
