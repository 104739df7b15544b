"""Frame conversions (frames.py): directions and signs of every one, and the rotation rules."""

from __future__ import annotations

import math

import numpy as np
from hypothesis import given
from hypothesis import strategies as st

from apf_companion import frames

ZERO = np.zeros(3)


def one(points: list[float]) -> np.ndarray:
    return np.array([points], dtype=np.float64)


def test_flu_mount_axes_become_frd() -> None:
    rotation, translation = frames.mount_to_frd((0.1, 0.2, 0.3), (0.0, 0.0, 0.0))
    # forward stays forward; left (+y FLU) is -y FRD (right is +y); up (+z) is -z (down is +z)
    np.testing.assert_allclose(frames.apply(one([1, 0, 0]), rotation, ZERO), [[1, 0, 0]])
    np.testing.assert_allclose(frames.apply(one([0, 1, 0]), rotation, ZERO), [[0, -1, 0]])
    np.testing.assert_allclose(frames.apply(one([0, 0, 1]), rotation, ZERO), [[0, 0, -1]])
    np.testing.assert_allclose(translation, [0.1, -0.2, -0.3])


def test_mount_yawed_left_looks_left() -> None:
    # a sensor yawed +90 deg in base_link (REP-103: counter-clockwise from above) looks left
    rotation, _ = frames.mount_to_frd((0.0, 0.0, 0.0), (0.0, 0.0, 90.0))
    ahead_of_sensor = frames.apply(one([2, 0, 0]), rotation, ZERO)
    np.testing.assert_allclose(ahead_of_sensor, [[0, -2, 0]], atol=1e-12)  # FRD left is -y


def test_mount_pitched_down_looks_down() -> None:
    # ROS pitch is about +y (left): a positive pitch turns +x towards -z, i.e. nose down
    rotation, _ = frames.mount_to_frd((0.0, 0.0, 0.0), (0.0, 30.0, 0.0))
    p = frames.apply(one([1, 0, 0]), rotation, ZERO)[0]
    assert p[0] > 0 and p[2] > 0  # forward and below (FRD z is down)
    assert math.isclose(math.degrees(math.atan2(p[2], p[0])), 30.0)


def test_mount_rolled_right_tilts_left_axis_up() -> None:
    rotation, _ = frames.mount_to_frd((0.0, 0.0, 0.0), (90.0, 0.0, 0.0))
    # roll +90 about forward: the sensor's left axis (+y) points up (+z FLU -> -z FRD)
    np.testing.assert_allclose(
        frames.apply(one([0, 1, 0]), rotation, ZERO), [[0, 0, -1]], atol=1e-12
    )


def test_frd_to_ned_heading_east() -> None:
    p = frames.frd_to_ned(one([2, 0, 0]), np.array([10.0, 20.0, -5.0]), 0.0, 0.0, math.pi / 2)
    np.testing.assert_allclose(p, [[10, 22, -5]], atol=1e-12)  # forward of an east-facing vehicle
    right = frames.frd_to_ned(one([0, 1, 0]), ZERO, 0.0, 0.0, math.pi / 2)
    np.testing.assert_allclose(right, [[-1, 0, 0]], atol=1e-12)  # its right is south


def test_frd_to_ned_pitch_up_and_roll_right() -> None:
    # pitched up 30 deg (MAVLink: positive pitch is nose up): a return 10 m ahead is 5 m higher
    up = frames.frd_to_ned(one([10, 0, 0]), ZERO, 0.0, math.radians(30.0), 0.0)
    np.testing.assert_allclose(up, [[10 * math.cos(math.radians(30)), 0, -5]], atol=1e-9)
    # rolled right 90 deg: the body's right axis points down
    down = frames.frd_to_ned(one([0, 1, 0]), ZERO, math.pi / 2, 0.0, 0.0)
    np.testing.assert_allclose(down, [[0, 0, 1]], atol=1e-12)


def test_enu_to_ned() -> None:
    np.testing.assert_allclose(frames.enu_to_ned(one([1, 0, 0])), [[0, 1, 0]])  # east
    np.testing.assert_allclose(frames.enu_to_ned(one([0, 1, 0])), [[1, 0, 0]])  # north
    np.testing.assert_allclose(frames.enu_to_ned(one([0, 0, 1])), [[0, 0, -1]])  # up


angles = st.floats(-math.pi, math.pi)


@given(angles, angles, angles)
def test_rpy_is_a_rotation_and_the_zyx_product(roll: float, pitch: float, yaw: float) -> None:
    r = frames.rpy_matrix(roll, pitch, yaw)
    np.testing.assert_allclose(r @ r.T, np.eye(3), atol=1e-12)
    assert math.isclose(np.linalg.det(r), 1.0, rel_tol=1e-12)

    def axis(k: int, a: float) -> np.ndarray:
        c, s = math.cos(a), math.sin(a)
        m = np.eye(3)
        i, j = [(1, 2), (2, 0), (0, 1)][k]
        m[i, i], m[i, j], m[j, i], m[j, j] = c, -s, s, c
        return m

    np.testing.assert_allclose(r, axis(2, yaw) @ axis(1, pitch) @ axis(0, roll), atol=1e-12)
