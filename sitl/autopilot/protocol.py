"""The numbers and records the stub's autopilot speaks: MAVLink enum values (common.xml, kept here
so the autopilot needs no pymavlink), the type-mask bits, both flavours' mode tables and
parameter defaults, PX4's custom-mode packing, and the :class:`Setpoint` and :class:`Event`
records. Pure. Sources:

- ArduCopter flight-mode numbers: ardupilot.org/copter/docs/parameters.html#fltmode1 and
  ``enum class Mode::Number`` (STABILIZE 0, ALT_HOLD 2, AUTO 3, GUIDED 4, LOITER 5, RTL 6, LAND 9,
  POSHOLD 16, BRAKE 17). Heartbeat base_mode flags as ``GCS_MAVLINK_Copter::base_mode``.
- PX4 custom_mode: ``union px4_custom_mode {uint16 reserved; uint8 main_mode; uint8 sub_mode}``
  (src/modules/commander/px4_custom_mode.h): custom_mode = main << 16 | sub << 24; main modes
  MANUAL 1, ALTCTL 2, POSCTL 3, AUTO 4, ACRO 5, OFFBOARD 6, STABILIZED 7; AUTO sub modes READY 1,
  TAKEOFF 2, LOITER 3, MISSION 4, RTL 5, LAND 6.

Owns no state. Imports nothing of the stub but ``sitl.kinematics`` (the vector type); never
``rules``, the endpoint or the runner.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Literal

from sitl.kinematics import Vec3

Flavor = Literal["ardupilot", "px4"]
FLAVORS: tuple[Flavor, ...] = ("ardupilot", "px4")

# MAVLink enum values (common.xml), kept here so this module needs no pymavlink.
MAV_TYPE_QUADROTOR = 2
MAV_AUTOPILOT_ARDUPILOTMEGA = 3
MAV_AUTOPILOT_PX4 = 12
MAV_MODE_FLAG_CUSTOM_MODE_ENABLED = 1
MAV_MODE_FLAG_AUTO_ENABLED = 4
MAV_MODE_FLAG_GUIDED_ENABLED = 8
MAV_MODE_FLAG_STABILIZE_ENABLED = 16
MAV_MODE_FLAG_MANUAL_INPUT_ENABLED = 64
MAV_MODE_FLAG_SAFETY_ARMED = 128
MAV_STATE_STANDBY = 3
MAV_STATE_ACTIVE = 4
MAV_RESULT_ACCEPTED = 0
MAV_RESULT_TEMPORARILY_REJECTED = 1
MAV_RESULT_DENIED = 2
MAV_RESULT_UNSUPPORTED = 3
MAV_RESULT_FAILED = 4
MAV_LANDED_STATE_ON_GROUND = 1
MAV_LANDED_STATE_IN_AIR = 2
MAV_LANDED_STATE_TAKEOFF = 3
MAV_LANDED_STATE_LANDING = 4
MAV_FRAME_LOCAL_NED = 1
MAV_FRAME_LOCAL_OFFSET_NED = 7
MAV_FRAME_BODY_NED = 8
MAV_FRAME_BODY_OFFSET_NED = 9
MAV_CMD_NAV_LAND = 21
MAV_CMD_NAV_TAKEOFF = 22
MAV_CMD_DO_SET_MODE = 176
MAV_CMD_COMPONENT_ARM_DISARM = 400
ARM_DISARM_FORCE_MAGIC = 21196

# POSITION_TARGET_TYPEMASK bits (common.xml): a set bit means "ignore this field".
TYPE_MASK_POSITION_IGNORE = 0x0007
TYPE_MASK_VELOCITY_IGNORE = 0x0038
TYPE_MASK_ACCEL_IGNORE = 0x01C0
TYPE_MASK_FORCE_SET = 0x0200
TYPE_MASK_YAW_IGNORE = 0x0400
TYPE_MASK_YAW_RATE_IGNORE = 0x0800
TYPE_MASK_POSITION_ONLY = 0x0DF8  # as MAVROS / MAVSDK / the ArduPilot docs send them
TYPE_MASK_VELOCITY_ONLY = 0x0DC7
TYPE_MASK_POSITION_VELOCITY = 0x0DC0

# ArduCopter: Mode::Number -> name; the modes the stub flies.
ARDUCOPTER_MODES: dict[int, str] = {
    0: "STABILIZE",
    2: "ALT_HOLD",
    4: "GUIDED",
    5: "LOITER",
    6: "RTL",
    9: "LAND",
    16: "POSHOLD",
    17: "BRAKE",
}
_AP_NEEDS_POSITION = frozenset({"GUIDED", "LOITER", "RTL", "POSHOLD", "BRAKE"})
_AP_NOT_ARMABLE = frozenset({"RTL", "LAND"})  # Mode::allows_arming() is false for these
_AP_GUIDED_FLAG = frozenset({"GUIDED", "LOITER", "RTL", "POSHOLD", "BRAKE"})

PX4_MAIN_MANUAL = 1
PX4_MAIN_ALTCTL = 2
PX4_MAIN_POSCTL = 3
PX4_MAIN_AUTO = 4
PX4_MAIN_ACRO = 5
PX4_MAIN_OFFBOARD = 6
PX4_MAIN_STABILIZED = 7
PX4_SUB_AUTO_TAKEOFF = 2
PX4_SUB_AUTO_LOITER = 3
PX4_SUB_AUTO_MISSION = 4
PX4_SUB_AUTO_RTL = 5
PX4_SUB_AUTO_LAND = 6

# PX4 mode name -> (main mode, sub mode); the modes the stub flies.
PX4_MODES: dict[str, tuple[int, int]] = {
    "MANUAL": (PX4_MAIN_MANUAL, 0),
    "ALTCTL": (PX4_MAIN_ALTCTL, 0),
    "POSCTL": (PX4_MAIN_POSCTL, 0),
    "ACRO": (PX4_MAIN_ACRO, 0),
    "STABILIZED": (PX4_MAIN_STABILIZED, 0),
    "OFFBOARD": (PX4_MAIN_OFFBOARD, 0),
    "AUTO.TAKEOFF": (PX4_MAIN_AUTO, PX4_SUB_AUTO_TAKEOFF),
    "AUTO.LOITER": (PX4_MAIN_AUTO, PX4_SUB_AUTO_LOITER),
    "AUTO.RTL": (PX4_MAIN_AUTO, PX4_SUB_AUTO_RTL),
    "AUTO.LAND": (PX4_MAIN_AUTO, PX4_SUB_AUTO_LAND),
}
_PX4_NEEDS_POSITION = frozenset(
    {"POSCTL", "OFFBOARD", "AUTO.TAKEOFF", "AUTO.LOITER", "AUTO.RTL", "AUTO.LAND"}
)
_PX4_MANUAL_MODES = frozenset({"MANUAL", "ACRO", "STABILIZED", "ALTCTL", "POSCTL"})

GUID_TIMEOUT_S = 3.0  # ArduCopter GUID_TIMEOUT default
COM_OF_LOSS_T_S = 1.0  # PX4 COM_OF_LOSS_T default
MIS_TAKEOFF_ALT_M = 2.5  # PX4 default takeoff altitude
DISARM_DELAY_S = 10.0  # ArduCopter DISARM_DELAY / PX4 COM_DISARM_PRFLT
LAND_SPEED_M_S = 0.7  # close to ArduCopter LAND_SPEED 50 cm/s and PX4 MPC_LAND_SPEED 0.7
TAKEOFF_REACHED_M = 0.2  # takeoff done within this of the target altitude
# ArduCopter's take-off keeps the copter landed while its motors spool up (_AutoTakeoff::run:
# "aircraft stays in landed state until rotor speed run up has finished", MOT_SPOOL_TIME 0.5 s
# by default, AP_MotorsMulticopter), then until its throttle ramp lifts it.
MOT_SPOOL_TIME_S = 0.5
# PX4's Hold (AUTO.LOITER) of a multicopter holds where it can stop, not where it was when the
# mode changed: Loiter::set_loiter_position -> setLoiterItemFromCurrentPositionWithBreaking ->
# Navigator::preproject_stop_point (src/modules/navigator/loiter.cpp, mission_block.cpp,
# navigator_main.cpp: "otherwise the vehicle will overshoot and go back"), the braking distance
# math::trajectory::computeBrakingDistanceFromVelocity(v, MPC_JERK_AUTO, MPC_ACC_HOR,
# 0.6 MPC_JERK_AUTO) = v (v / 2 MPC_ACC_HOR + 0.6) (src/lib/mathlib/math/TrajMath.hpp) along
# the course over ground; the defaults:
MPC_ACC_HOR_M_S2 = 3.0
MPC_JERK_AUTO_M_S3 = 4.0
# ArduCopter's modes whose climb rate is the pilot's throttle stick: with no RC (a SITL, a bench)
# the stick reads its minimum, so they descend at the pilot's full descent rate and land
# (ModeLoiter::run, ModePosHold::run, ModeAltHold::run: get_pilot_desired_climb_rate of the
# throttle; Mode::get_pilot_speed_dn: PILOT_SPEED_DN 0 means PILOT_SPEED_UP, 250 cm/s).
_AP_PILOT_CLIMB_MODES = frozenset({"LOITER", "POSHOLD", "ALT_HOLD"})
PILOT_SPEED_DN_M_S = 2.5


def px4_custom_mode(main_mode: int, sub_mode: int) -> int:
    """PX4's packing of main and sub mode into HEARTBEAT.custom_mode."""
    return (main_mode << 16) | (sub_mode << 24)


def px4_mode_name(custom_mode: int) -> str | None:
    """The PX4 mode name of a custom_mode, or None if the stub does not fly it."""
    main_mode = (custom_mode >> 16) & 0xFF
    sub_mode = (custom_mode >> 24) & 0xFF
    for name, (main, sub) in PX4_MODES.items():
        if main == main_mode and (sub == sub_mode or (main != PX4_MAIN_AUTO and sub == 0)):
            return name
    return None


@dataclass(frozen=True)
class Setpoint:
    """SET_POSITION_TARGET_LOCAL_NED as received (fields in the message's own frame)."""

    frame: int
    type_mask: int
    position: Vec3
    velocity: Vec3
    yaw_rad: float
    yaw_rate_rad_s: float


@dataclass(frozen=True)
class Event:
    """Something worth a log line: ``kind`` and its details."""

    t: float
    kind: str
    details: dict[str, Any]
