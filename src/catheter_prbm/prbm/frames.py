"""World frames of the exported models (URDF, MJCF).

The package's own frame (``"package"``) has the tube's base at the origin and its straight axis
along +z; gravity, the field and every load are given in it (``docs/conventions.md``). Robotics
tools that follow REP-103 (MuJoCo, Gazebo, Drake, PyBullet) put gravity along their world's -z.
The ``"z-up"`` frame turns the base so that the configured gravity direction (``[gravity]
direction``, whether or not gravity is enabled) points along -z: the smallest rotation that
takes that direction to -z (a half turn about x when it is +z). For the default direction, -x,
that is -90 deg about y: the tube then lies along the world's -x, horizontal, and the coils'
weights bend it as ``deflect --gravity`` does.

Positions and vectors map as ``p_world = R p_package`` with ``R`` = :func:`world_from_package`
(the base stays at the origin).
"""

from __future__ import annotations

import math

import numpy as np

from ..config import CatheterConfig
from ..errors import ConfigError

FRAMES = ("package", "z-up")


def world_from_package(config: CatheterConfig, frame: str) -> np.ndarray:
    """The rotation from the package's frame to the exported world, shape (3, 3).

    Parameters
    ----------
    config : CatheterConfig
        Its ``gravity.direction`` (a unit vector, package frame) sets the ``"z-up"`` turn.
    frame : {"package", "z-up"}
        See the module.
    """
    if frame not in FRAMES:
        raise ConfigError(f"frame = {frame!r}: expected one of {', '.join(FRAMES)}")
    if frame == "package":
        return np.eye(3)
    g = np.asarray(config.gravity.direction, dtype=float)
    g = g / np.linalg.norm(g)
    down = np.array([0.0, 0.0, -1.0])
    cosine = float(np.dot(g, down))
    if cosine < -1.0 + 1e-12:
        return np.diag([1.0, -1.0, -1.0])  # gravity along +z: a half turn about x
    # Rodrigues with v = g x down (|v| = sin, g . down = cos): R = I + v^ + v^2 / (1 + cos),
    # exact for axis-aligned directions; for turns beyond 90 deg, where 1 / (1 + cos) would
    # amplify rounding, R = I + sin k^ + (1 - cos) k^2 with the unit axis k = v / |v|.
    v = np.cross(g, down)
    if cosine >= 0.0:
        hat = np.array([[0.0, -v[2], v[1]], [v[2], 0.0, -v[0]], [-v[1], v[0], 0.0]])
        return np.eye(3) + hat + hat @ hat / (1.0 + cosine)
    sine = float(np.linalg.norm(v))
    k = v / sine
    hat = np.array([[0.0, -k[2], k[1]], [k[2], 0.0, -k[0]], [-k[1], k[0], 0.0]])
    return np.eye(3) + sine * hat + (1.0 - cosine) * hat @ hat


def rpy(rotation: np.ndarray) -> tuple[float, float, float]:
    """URDF roll, pitch, yaw [rad] of a rotation matrix (3, 3): ``R = R_z(yaw) R_y(pitch)
    R_x(roll)``."""
    pitch = math.atan2(-rotation[2, 0], math.hypot(rotation[0, 0], rotation[1, 0]))
    if math.hypot(rotation[0, 0], rotation[1, 0]) < 1e-12:  # pitch = +-90 deg: yaw folds into roll
        return (math.atan2(-rotation[1, 2], rotation[1, 1]), pitch, 0.0)
    roll = math.atan2(rotation[2, 1], rotation[2, 2])
    yaw = math.atan2(rotation[1, 0], rotation[0, 0])
    return (roll, pitch, yaw)


def quaternion(rotation: np.ndarray) -> tuple[float, float, float, float]:
    """Unit quaternion (w, x, y, z) of a rotation matrix (3, 3), w >= 0."""
    m = rotation
    trace = m[0, 0] + m[1, 1] + m[2, 2]
    if trace > 0.0:
        s = 2.0 * math.sqrt(1.0 + trace)
        q = (0.25 * s, (m[2, 1] - m[1, 2]) / s, (m[0, 2] - m[2, 0]) / s, (m[1, 0] - m[0, 1]) / s)
    elif m[0, 0] > m[1, 1] and m[0, 0] > m[2, 2]:
        s = 2.0 * math.sqrt(1.0 + m[0, 0] - m[1, 1] - m[2, 2])
        q = ((m[2, 1] - m[1, 2]) / s, 0.25 * s, (m[0, 1] + m[1, 0]) / s, (m[0, 2] + m[2, 0]) / s)
    elif m[1, 1] > m[2, 2]:
        s = 2.0 * math.sqrt(1.0 + m[1, 1] - m[0, 0] - m[2, 2])
        q = ((m[0, 2] - m[2, 0]) / s, (m[0, 1] + m[1, 0]) / s, 0.25 * s, (m[1, 2] + m[2, 1]) / s)
    else:
        s = 2.0 * math.sqrt(1.0 + m[2, 2] - m[0, 0] - m[1, 1])
        q = ((m[1, 0] - m[0, 1]) / s, (m[0, 2] + m[2, 0]) / s, (m[1, 2] + m[2, 1]) / s, 0.25 * s)
    w, x, y, z = (float(v) for v in q)
    if w < 0.0:
        w, x, y, z = -w, -x, -y, -z
    return (w, x, y, z)
