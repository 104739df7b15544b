"""What the companion streams to the autopilot, checked and encoded: our HEARTBEAT, the
SET_POSITION_TARGET_LOCAL_NED setpoints, OBSTACLE_DISTANCE and STATUSTEXT.

Each function validates its values (a non-finite setpoint must never leave: ValueError) and
returns the encoder the link calls with pymavlink's MAVLink object under its I/O lock. Owns the
choice of type mask. Imports ``wire`` of the package and geometry's array type only; never the
connection, the state, the commands or signing.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from typing import Any

from apf_companion.geometry import FloatArray
from apf_companion.links.mavlink.wire import (
    MASK_IGNORE_YAW,
    MASK_POSITION,
    MASK_POSITION_VELOCITY,
    Vec3,
    mavlink,
)

Encoder = Callable[[Any], Any]  # pymavlink's MAVLink object -> one message


def heartbeat() -> Encoder:
    """Our HEARTBEAT: an onboard controller, not an autopilot."""
    return lambda mav: mav.heartbeat_encode(
        mavlink.MAV_TYPE_ONBOARD_CONTROLLER,
        mavlink.MAV_AUTOPILOT_INVALID,
        0,
        0,
        mavlink.MAV_STATE_ACTIVE,
    )


def position_target(
    boot_ms: int,
    target: tuple[int, int],
    position_ned: Sequence[float] | FloatArray,
    velocity_ned: Sequence[float] | FloatArray | None = None,
    yaw_rad: float | None = None,
) -> tuple[int, Encoder]:
    """SET_POSITION_TARGET_LOCAL_NED in MAV_FRAME_LOCAL_NED to ``target`` (system, component),
    and the type mask it uses. Non-finite values are refused (ValueError)."""
    position = _vec3(position_ned, "position_ned")
    velocity = (0.0, 0.0, 0.0) if velocity_ned is None else _vec3(velocity_ned, "velocity_ned")
    mask = MASK_POSITION if velocity_ned is None else MASK_POSITION_VELOCITY
    yaw = 0.0
    if yaw_rad is not None:
        if not math.isfinite(yaw_rad):
            raise ValueError(f"yaw_rad must be finite, got {yaw_rad}")
        yaw = float(yaw_rad)
        mask &= ~MASK_IGNORE_YAW
    system, component = target
    return mask, lambda mav: mav.set_position_target_local_ned_encode(
        boot_ms,
        system,
        component,
        mavlink.MAV_FRAME_LOCAL_NED,
        mask,
        *position,
        *velocity,
        0.0,
        0.0,
        0.0,
        yaw,
        0.0,
    )


def obstacle_distance(
    time_usec: int, distances_cm: Sequence[int], min_distance_cm: int, max_distance_cm: int
) -> Encoder:
    """OBSTACLE_DISTANCE (MAVLink common.xml) in MAV_FRAME_BODY_FRD: 72 elements of 5 degrees,
    element 0 straight ahead (angle_offset 0), cm, measured at ``time_usec`` (UNIX epoch us:
    ArduPilot maps it to its boot clock through its RTC, AP_Proximity_MAV.cpp).
    Anything but 72 values in 0..65535 is refused (ValueError)."""
    values = [int(v) for v in distances_cm]
    if len(values) != 72 or not all(0 <= v <= 0xFFFF for v in values):
        raise ValueError("OBSTACLE_DISTANCE needs 72 distances in 0..65535 cm")
    if not 0 <= min_distance_cm <= max_distance_cm < 0xFFFF:
        raise ValueError(f"bad distance range {min_distance_cm}..{max_distance_cm} cm")
    return lambda mav: mav.obstacle_distance_encode(
        int(time_usec),
        mavlink.MAV_DISTANCE_SENSOR_UNKNOWN,
        values,
        5,
        int(min_distance_cm),
        int(max_distance_cm),
        5.0,
        0.0,
        mavlink.MAV_FRAME_BODY_FRD,
    )


def statustext(severity: int, text: str) -> Encoder:
    """STATUSTEXT (MAV_SEVERITY_*); longer than 50 bytes is cut."""
    data = text.encode("utf-8")[:50]
    return lambda mav: mav.statustext_encode(int(severity), data)


def _vec3(values: Sequence[float] | FloatArray, name: str) -> Vec3:
    if len(values) != 3:
        raise ValueError(f"{name} must have 3 components, got {len(values)}")
    x, y, z = float(values[0]), float(values[1]), float(values[2])
    if not (math.isfinite(x) and math.isfinite(y) and math.isfinite(z)):
        raise ValueError(f"{name} must be finite, got {values!r}")
    return (x, y, z)
