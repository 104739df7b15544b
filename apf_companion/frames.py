"""Frame conventions between ROS 2 and the service, as rotation matrices and point maps. Pure.

- ROS (REP-103): a body frame ``base_link`` is FLU (x forward, y left, z up); a world frame
  ``map`` is ENU (x east, y north, z up). Roll-pitch-yaw are fixed-axis rotations about x, then
  y, then z (``tf2::Quaternion::setRPY``): R = Rz(yaw) Ry(pitch) Rx(roll).
- The service (MAVLink): the body frame is FRD (x forward, y right, z down), the world frame
  local NED (x north, y east, z down); ATTITUDE's roll, pitch and yaw are the 3-2-1 Euler angles
  of FRD about NED: R_ned_frd = Rz(yaw) Ry(pitch) Rx(roll), the same product.
- FLU -> FRD and ENU -> NED are each their own inverse: (x, y, z) -> (x, -y, -z) and
  (x, y, z) -> (y, x, -z).

Points are (N, 3) float64 arrays, one point a row; a transform ``(R, t)`` maps p to R p + t.
"""

from __future__ import annotations

import math

import numpy as np

FLU_TO_FRD = np.diag([1.0, -1.0, -1.0])
ENU_TO_NED = np.array([[0.0, 1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, -1.0]])


def rpy_matrix(roll: float, pitch: float, yaw: float) -> np.ndarray:
    """Rz(yaw) Ry(pitch) Rx(roll), radians: ROS's setRPY and MAVLink's 3-2-1 attitude alike."""
    return np.array(rpy_rows(roll, pitch, yaw))


Rows = tuple[tuple[float, float, float], tuple[float, float, float], tuple[float, float, float]]


def rpy_rows(roll: float, pitch: float, yaw: float) -> Rows:
    """`rpy_matrix` as rows of Python floats (for one vector, cheaper than numpy's calls)."""
    cr, sr = math.cos(roll), math.sin(roll)
    cp, sp = math.cos(pitch), math.sin(pitch)
    cy, sy = math.cos(yaw), math.sin(yaw)
    return (
        (cy * cp, cy * sp * sr - sy * cr, cy * sp * cr + sy * sr),
        (sy * cp, sy * sp * sr + cy * cr, sy * sp * cr - cy * sr),
        (-sp, cp * sr, cp * cr),
    )


def mount_to_frd(
    xyz: tuple[float, float, float], rpy_deg: tuple[float, float, float]
) -> tuple[np.ndarray, np.ndarray]:
    """The sensor frame -> body FRD transform of a mount given in base_link (FLU): the sensor's
    pose in base_link (``tf2_echo base_link <frame_id>``), then FLU -> FRD."""
    rotation = rpy_matrix(*(math.radians(a) for a in rpy_deg))
    return FLU_TO_FRD @ rotation, FLU_TO_FRD @ np.asarray(xyz, dtype=np.float64)


def frd_to_ned(
    points: np.ndarray, position: np.ndarray, roll: float, pitch: float, yaw: float
) -> np.ndarray:
    """Body FRD points -> local NED, the vehicle at ``position`` with that attitude (rad)."""
    return apply(points, rpy_matrix(roll, pitch, yaw), np.asarray(position, dtype=np.float64))


def enu_to_ned(points: np.ndarray) -> np.ndarray:
    """World ENU (x east, y north, z up) -> NED about the same origin."""
    return np.asarray(points, dtype=np.float64) @ ENU_TO_NED.T


def apply(points: np.ndarray, rotation: np.ndarray, translation: np.ndarray) -> np.ndarray:
    """R p + t for every row p of ``points``."""
    out = np.asarray(points, dtype=np.float64) @ rotation.T
    out += translation  # in place: a second (N, 3) array costs as much as the product
    return out
