"""What the service is given, from the config and the MAVLink link's vehicle state: the service's
settings (the planner's clearance, PX4's reaction time), the service's view of the vehicle, the
control mode of each autopilot flavour, and whether the vehicle is on the ground.

Pure mappings, no I/O: the links' VehicleState is read, never the link. Must not import zenoh,
pymavlink or systemd (`links.mavlink` only for its VehicleState type).
"""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np

from apf_companion.config import Config
from apf_companion.links.mavlink import VehicleState
from apf_companion.service import Geofence, ServiceSettings, VehicleInput

TRACKING_ALLOWANCE = 0.5  # of control.safety_margin_m, added to the planner's clearance
# The time PX4 flies on at its speed before a slower setpoint brakes it, as the speed limits near
# obstacles count it (v t + v^2 / 2a): found on the real PX4 SITL, where 0, 0.4 and 0.8 s let
# the daemon into the keep-out by 0.46, 0.25 and 0.12 m, and 1.0 s by 0 m in one flight and by
# 0.10 m in another on a loaded machine (docs/stub-fidelity.md, section PX4: PX4's 0.3 s
# setpoint-to-response delay, its velocity loop and the integrator that held the drag). 1.3 s
# leaves room for that spread.
PX4_REACTION_TIME_S = 1.3
# How far inside the straight line to its setpoint PX4 flies while it turns round an obstacle's
# end, kept beyond the keep-out on that line: at the shipped defaults the real PX4 came 0.10-0.13
# m inside the keep-out beside a wall's end in five runs of six with none
# (experiments/px4_defaults_keepout.py, docs/experiments.md).
PX4_TURN_ALLOWANCE_M = 0.15
ON_GROUND_ALTITUDE_M = 0.3  # below this (and without EXTENDED_SYS_STATE) the vehicle is landed
# PX4's AUTO sub-modes by PX4's own names (px4_custom_mode.h, as MAVROS and the stub spell them),
# where pymavlink's mode_string_v10 drops the "AUTO." (its "LOITER" is PX4's Hold, AUTO.LOITER).
PX4_AUTO_NAMES = {
    "MISSION": "AUTO.MISSION",
    "TAKEOFF": "AUTO.TAKEOFF",
    "LOITER": "AUTO.LOITER",
    "RTL": "AUTO.RTL",
    "LAND": "AUTO.LAND",
    "RTGS": "AUTO.RTGS",
    "FOLLOWME": "AUTO.FOLLOW_TARGET",
}


def settings_from_config(config: Config) -> ServiceSettings:
    """What the service needs of the config."""
    fence = config.control.geofence
    geofence = None
    limits = (fence.polygon, fence.min_altitude_m, fence.max_altitude_m)
    if any(limit is not None for limit in limits):  # a limit of 0 m is a limit
        polygon = None if fence.polygon is None else np.asarray(fence.polygon, dtype=np.float64)
        geofence = Geofence(polygon, fence.min_altitude_m, fence.max_altitude_m)
    tolerance = config.mission.goal_tolerance_m
    margin_m = config.control.safety_margin_m
    # The planner plans half a margin further out than the service's back-away threshold
    # (radius + margin): the vehicle lags its setpoints, and a path planned on the threshold
    # itself would dip inside it at every corner and chatter between backing away and going on.
    planner = replace(
        config.planner,
        robot_radius_m=config.vehicle.radius_m + margin_m * (1.0 + TRACKING_ALLOWANCE),
    )
    return ServiceSettings(
        planner=planner,
        robot_radius_m=config.vehicle.radius_m,
        safety_margin_m=config.control.safety_margin_m,
        max_speed_m_s=config.control.max_speed_m_s,
        max_accel_m_s2=config.control.max_accel_m_s2,
        position_timeout_s=config.control.position_timeout_s,
        link_timeout_s=config.vehicle.link_timeout_s,
        goal_tolerance_m=config.planner.tolerance if tolerance is None else tolerance,
        yaw_mode=config.control.yaw,
        geofence=geofence,
        takeoff_altitude_m=config.mission.takeoff_altitude_m,
        goal_limits=config.mission.limits,
    )


def vehicle_input(vs: VehicleState, control_mode: str | None) -> VehicleInput:
    """The service's view of the link's vehicle state."""
    heartbeat_age = vs.heartbeat_age_s
    position_age = vs.position_age_s
    return VehicleInput(
        heartbeat_age_s=math.inf if heartbeat_age is None else heartbeat_age,
        position=None if vs.position_ned is None else np.asarray(vs.position_ned, dtype=float),
        velocity=None if vs.velocity_ned is None else np.asarray(vs.velocity_ned, dtype=float),
        position_age_s=math.inf if position_age is None else position_age,
        yaw_rad=vs.yaw_rad,
        armed=vs.armed,
        in_control_mode=control_mode is not None and vs.mode == control_mode,
        airborne=vs.armed and not on_ground(vs),
        mode=mode_name(vs),
    )


def mode_name(vs: VehicleState) -> str | None:
    """The autopilot's mode as the autopilot names it (ArduCopter LOITER, BRAKE; PX4
    AUTO.LOITER, POSCTL), for the status and the pilot's-authority messages."""
    if vs.mode is None or vs.flavor != "px4":
        return vs.mode
    return PX4_AUTO_NAMES.get(vs.mode, vs.mode)


def control_mode_of(vs: VehicleState) -> str | None:
    """The mode in which the autopilot follows our setpoints."""
    if vs.flavor == "ardupilot":
        return "GUIDED"
    if vs.flavor == "px4":
        return "OFFBOARD"
    return None


def settings_for(settings: ServiceSettings, vs: VehicleState) -> ServiceSettings:
    """The settings for the autopilot on the link: PX4 reacts later than ArduPilot, cuts
    inside the line to its setpoint in a turn, and takes OFFBOARD back only while setpoints
    stream (so they stream while the pilot has it)."""
    if vs.flavor == "px4" and (
        settings.reaction_time_s != PX4_REACTION_TIME_S
        or not settings.stream_while_paused
        or settings.turn_allowance_m != PX4_TURN_ALLOWANCE_M
    ):
        return replace(
            settings,
            reaction_time_s=PX4_REACTION_TIME_S,
            stream_while_paused=True,
            turn_allowance_m=PX4_TURN_ALLOWANCE_M,
        )
    return settings


def on_ground(vs: VehicleState) -> bool:
    """Landed, by EXTENDED_SYS_STATE where the autopilot sends it, else by altitude."""
    if vs.landed is not None:
        return vs.landed
    return vs.position_ned is not None and -vs.position_ned[2] < ON_GROUND_ALTITUDE_M
