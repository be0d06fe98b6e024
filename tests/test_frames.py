"""The exports' world frames: the z-up turn takes any configured gravity direction to -z, and its
URDF roll-pitch-yaw and MJCF quaternion give the same rotation back."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from catheter_prbm import default_config
from catheter_prbm.errors import ConfigError
from catheter_prbm.prbm.frames import quaternion, rpy, world_from_package


def _with_gravity(direction):
    config = default_config()
    return dataclasses.replace(
        config, gravity=dataclasses.replace(config.gravity, direction=tuple(direction))
    )


def _from_rpy(roll, pitch, yaw):
    c, s = np.cos, np.sin
    rx = np.array([[1, 0, 0], [0, c(roll), -s(roll)], [0, s(roll), c(roll)]])
    ry = np.array([[c(pitch), 0, s(pitch)], [0, 1, 0], [-s(pitch), 0, c(pitch)]])
    rz = np.array([[c(yaw), -s(yaw), 0], [s(yaw), c(yaw), 0], [0, 0, 1]])
    return rz @ ry @ rx


def _from_quaternion(w, x, y, z):
    return np.array(
        [
            [1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
            [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
            [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)],
        ]
    )


DIRECTIONS = [
    (-1.0, 0.0, 0.0),  # the default: pitch -90 deg, where roll and yaw fold together
    (1.0, 0.0, 0.0),
    (0.0, 1.0, 0.0),
    (0.0, 0.0, -1.0),  # already down: no turn
    (0.0, 0.0, 1.0),  # straight up: a half turn
    *np.random.default_rng(3).normal(size=(20, 3)).tolist(),
]


@pytest.mark.parametrize("direction", DIRECTIONS)
def test_z_up_turns_gravity_down_and_reads_back(direction):
    direction = np.asarray(direction) / np.linalg.norm(direction)
    rotation = world_from_package(_with_gravity(direction), "z-up")
    np.testing.assert_allclose(rotation @ rotation.T, np.eye(3), atol=1e-14)
    assert np.linalg.det(rotation) == pytest.approx(1.0, abs=1e-14)
    np.testing.assert_allclose(rotation @ direction, [0.0, 0.0, -1.0], atol=1e-14)
    np.testing.assert_allclose(_from_rpy(*rpy(rotation)), rotation, atol=1e-14)
    w, x, y, z = quaternion(rotation)
    assert w >= 0.0 and np.isclose(w * w + x * x + y * y + z * z, 1.0, atol=1e-15)
    np.testing.assert_allclose(_from_quaternion(w, x, y, z), rotation, atol=1e-14)


def test_package_frame_is_the_identity_and_bad_frames_are_refused():
    np.testing.assert_array_equal(world_from_package(default_config(), "package"), np.eye(3))
    with pytest.raises(ConfigError, match="frame = 'y-up'"):
        world_from_package(default_config(), "y-up")
