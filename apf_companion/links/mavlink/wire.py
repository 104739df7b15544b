"""The MAVLink wire as the link uses it: pymavlink loaded as MAVLink 2 with the ardupilotmega
dialect, the protocol's numbers (type masks, results), and small value checks shared by the rest
of the package.

Owns the ``MAVLINK20`` switch, so every other module of the package takes ``mavutil`` and
``mavlink`` from here. Imports nothing of ours.

References: ArduPilot's guided-mode commands with the SET_POSITION_TARGET_LOCAL_NED type masks
(https://ardupilot.org/dev/docs/copter-commands-in-guided-mode.html: position 0x0DF8, position +
velocity 0x0DC0; bit 10 yaw ignore, bit 11 yaw-rate ignore; PX4 uses the same
POSITION_TARGET_TYPEMASK in offboard mode), the HEARTBEAT message
(https://mavlink.io/en/messages/common.html#HEARTBEAT).
"""

from __future__ import annotations

import os
from typing import Any, Literal

# pymavlink picks its wire protocol from this variable when mavutil (and each dialect) is loaded:
# set it first so that every message we send and parse is MAVLink 2 (needed for signing).
os.environ["MAVLINK20"] = "1"

from pymavlink import mavutil  # must follow the MAVLINK20 switch above

DIALECT = "ardupilotmega"
mavutil.set_dialect(DIALECT)
mavlink: Any = mavutil.mavlink

Flavor = Literal["ardupilot", "px4"]
Vec3 = tuple[float, float, float]
Address = tuple[str, int]

# SET_POSITION_TARGET_LOCAL_NED type masks (ArduPilot guided-mode page; PX4 offboard accepts the
# same combinations). A set bit means "ignore this field".
MASK_POSITION = 0x0DF8  # use x, y, z; ignore velocity, acceleration, yaw, yaw rate
MASK_POSITION_VELOCITY = 0x0DC0  # use x, y, z and vx, vy, vz
MASK_IGNORE_YAW = 0x0400  # bit 10
MASK_IGNORE_YAW_RATE = 0x0800  # bit 11

MAV_RESULT_ACCEPTED = 0
MAV_RESULT_IN_PROGRESS = 5


class LinkError(RuntimeError):
    """A request the link cannot carry out now (e.g. a mode change before any heartbeat)."""


def _is_vehicle_heartbeat(msg: Any) -> bool:
    """A HEARTBEAT from an autopilot; MAV_AUTOPILOT_INVALID is what companions and ground
    stations send (MAVLink HEARTBEAT docs), so it neither sets the mode nor moves the link."""
    return bool(msg.autopilot != mavlink.MAV_AUTOPILOT_INVALID)


def _enum_name(enum: str, value: int) -> str:
    entry = mavlink.enums.get(enum, {}).get(value)
    return entry.name if entry is not None else f"{enum}({value})"
