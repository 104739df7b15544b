"""The flavour logic of the stub: what an ArduCopter or a PX4 multicopter does with commands.

Pure: no socket, no clock. Every method takes the simulated time ``now`` (seconds since boot) and
the vehicle truth; the endpoint turns MAVLink messages into these calls and their results into
COMMAND_ACKs. Sources of each rule:
- ArduCopter GUIDED and SET_POSITION_TARGET_LOCAL_NED: ardupilot.org/dev/docs/
  copter-commands-in-guided-mode.html: frames LOCAL_NED, LOCAL_OFFSET_NED, BODY_NED,
  BODY_OFFSET_NED; any other frame stops the vehicle; a type_mask with neither position nor
  velocity stops it; velocity (and the velocity part of pos+vel) times out after GUID_TIMEOUT
  (3 s) and the vehicle stops, a position target is held. Not GUIDED: the message is ignored.
  Commands that fail answer MAV_RESULT_FAILED (arming checks, mode changes, takeoff).
- PX4 offboard: every valid SET_POSITION_TARGET_LOCAL_NED is PX4's "proof of life", in any mode
  (``src/modules/mavlink/mavlink_receiver.cpp`` publishes offboard_control_mode on each one).
  OFFBOARD can run, so a switch to it or arming in it is accepted, as soon as the last one is
  younger than COM_OF_LOSS_T (1 s) and the local position is valid
  (``src/modules/commander/HealthAndArmingChecks/checks/offboardCheck.cpp``: data_is_recent,
  local_position_invalid): one setpoint, then the mode command at once (MAVSDK's
  ``set_position_ned`` then ``start``), is enough. COM_OF_LOSS_T after the last one the mode
  fallback engages (``src/modules/commander/failsafe/failsafe.cpp`` checkModeFallback,
  fromOffboardLossActParam) with the COM_OBL_RC_ACT action; the stub models COM_OBL_RC_ACT = 5,
  Hold (AUTO.LOITER where the vehicle is), what a vehicle without RC needs (docs/
  stub-fidelity.md, section PX4, has what the default 0 does on the real SITL). Only
  MAV_FRAME_LOCAL_NED and MAV_FRAME_BODY_NED. Commander answers a refused mode change or arming
  with VEHICLE_CMD_RESULT_TEMPORARILY_REJECTED, an unknown mode with DENIED. The fallback is a
  failsafe: when setpoints stream again PX4 returns to OFFBOARD by itself, unless a mode was
  asked for meanwhile (the user's intended mode, commander's _user_intended_mode).
- PX4's position controller lags its setpoints: the PX4 flavour flies `sitl.px4_control`.
- PX4 MAV_CMD_NAV_TAKEOFF param7 is an AMSL altitude (NaN: MIS_TAKEOFF_ALT 2.5 m above home); the
  vehicle goes to AUTO.TAKEOFF, then AUTO.LOITER at the altitude. ArduCopter's param7 is the
  altitude above home and needs GUIDED, armed and landed.
- ArduCopter GUIDED take-off (read in ArduCopter/GCS_MAVLink_Copter.cpp and mode_guided.cpp,
  ArduPilot master of 2025-10): every SET_POSITION_TARGET_LOCAL_NED in GUIDED, on the ground or
  in the air, ends the TakeOff sub-mode: handle_message_set_position_target_local_ned calls
  ModeGuided::set_pos_NED_m / set_vel_accel / set_pos_vel_accel (-> pos_control_start,
  velaccel_control_start, posvelaccel_control_start, each setting guided_mode), or init(true) for
  a frame or mask it cannot use (velaccel_control_start). A landed copter under any of those
  controllers only runs make_safe_ground_handling (ModeGuided::pos_control_run,
  velaccel_control_run, posvelaccel_control_run: ``if (is_disarmed_or_landed())``): it stays on
  the ground. Only ModeGuided::takeoff_run (_AutoTakeoff::run, ArduCopter/takeoff.cpp) lifts it.
- ArduCopter auto-disarm (Copter::auto_disarm_check, ArduCopter/motors.cpp): armed and landed
  (ap.land_complete) for DISARM_DELAY (10 s) without a break -> disarm; the timer restarts
  whenever the copter is not landed, so it counts from arming, or from touching down.
- ArduCopter EXTENDED_SYS_STATE (GCS_MAVLINK_Copter::landed_state): ON_GROUND while landed,
  TAKEOFF while ModeGuided::is_taking_off (the climb not complete), else IN_AIR.
- ArduCopter's LOITER, POSHOLD and ALT_HOLD take their climb rate from the throttle stick; the
  stub has no RC, so (as a SITL without RC) the stick is at its minimum and they descend at the
  pilot's descent rate and land where they are (protocol._AP_PILOT_CLIMB_MODES); BRAKE holds.
- PX4's Hold (AUTO.LOITER) holds a moving multicopter at its braking stop point
  (Navigator::preproject_stop_point; protocol.MPC_ACC_HOR_M_S2), not where the mode changed.
- Both: no arming before the position estimate is ready (ArduPilot "PreArm: EKF not ready",
  PX4 "Preflight Fail: No valid position"), unless forced (param2 = 21196); disarming in the air
  only when forced; PX4 auto-disarms 10 s after arming if still on the ground
  (COM_DISARM_PRFLT) and after landing.

Owns :class:`Autopilot`, the one object with the autopilot's state: a little over 500 lines,
left whole because its rules (modes, arming, take-off, setpoints, timeouts) all read and write
that one state, and a tenth of the file is the import of protocol's numbers. Imports
``protocol`` of the package and ``sitl.kinematics``; never the endpoint, the runner or pymavlink.
"""

from __future__ import annotations

import math
from typing import Any

from sitl.autopilot.protocol import (
    _AP_GUIDED_FLAG,
    _AP_NEEDS_POSITION,
    _AP_NOT_ARMABLE,
    _AP_PILOT_CLIMB_MODES,
    _PX4_MANUAL_MODES,
    _PX4_NEEDS_POSITION,
    ARDUCOPTER_MODES,
    COM_OF_LOSS_T_S,
    DISARM_DELAY_S,
    FLAVORS,
    GUID_TIMEOUT_S,
    LAND_SPEED_M_S,
    MAV_AUTOPILOT_ARDUPILOTMEGA,
    MAV_AUTOPILOT_PX4,
    MAV_FRAME_BODY_NED,
    MAV_FRAME_BODY_OFFSET_NED,
    MAV_FRAME_LOCAL_NED,
    MAV_FRAME_LOCAL_OFFSET_NED,
    MAV_LANDED_STATE_IN_AIR,
    MAV_LANDED_STATE_LANDING,
    MAV_LANDED_STATE_ON_GROUND,
    MAV_LANDED_STATE_TAKEOFF,
    MAV_MODE_FLAG_AUTO_ENABLED,
    MAV_MODE_FLAG_CUSTOM_MODE_ENABLED,
    MAV_MODE_FLAG_GUIDED_ENABLED,
    MAV_MODE_FLAG_MANUAL_INPUT_ENABLED,
    MAV_MODE_FLAG_SAFETY_ARMED,
    MAV_MODE_FLAG_STABILIZE_ENABLED,
    MAV_RESULT_ACCEPTED,
    MAV_RESULT_DENIED,
    MAV_RESULT_FAILED,
    MAV_RESULT_TEMPORARILY_REJECTED,
    MAV_RESULT_UNSUPPORTED,
    MAV_STATE_ACTIVE,
    MAV_STATE_STANDBY,
    MAV_TYPE_QUADROTOR,
    MIS_TAKEOFF_ALT_M,
    MOT_SPOOL_TIME_S,
    MPC_ACC_HOR_M_S2,
    MPC_JERK_AUTO_M_S3,
    PILOT_SPEED_DN_M_S,
    PX4_MODES,
    TAKEOFF_REACHED_M,
    TYPE_MASK_POSITION_IGNORE,
    TYPE_MASK_VELOCITY_IGNORE,
    TYPE_MASK_YAW_IGNORE,
    TYPE_MASK_YAW_RATE_IGNORE,
    Event,
    Flavor,
    Setpoint,
    px4_custom_mode,
    px4_mode_name,
)
from sitl.kinematics import Command, Vec3, VehicleState


def _rotate_yaw(vec: Vec3, yaw_rad: float) -> Vec3:
    """A body-axes (heading-rotated) horizontal vector in local NED."""
    c, s = math.cos(yaw_rad), math.sin(yaw_rad)
    return (c * vec[0] - s * vec[1], s * vec[0] + c * vec[1], vec[2])


def _px4_stop_point(state: VehicleState) -> Vec3:
    """Where PX4's Hold holds a moving multicopter: its braking distance ahead along the course
    over ground, at the altitude it is at (protocol.MPC_ACC_HOR_M_S2's comment)."""
    x, y, z = state.position
    vx, vy = state.velocity[0], state.velocity[1]
    speed = math.hypot(vx, vy)
    if speed < 1e-6:
        return state.position
    accel_delay_max = 0.6 * MPC_JERK_AUTO_M_S3  # as Navigator::preproject_stop_point passes it
    distance = speed * (speed / (2.0 * MPC_ACC_HOR_M_S2) + accel_delay_max / MPC_JERK_AUTO_M_S3)
    return (x + vx / speed * distance, y + vy / speed * distance, z)


def _finite(vec: Vec3) -> bool:
    return all(math.isfinite(v) for v in vec)


class Autopilot:
    """Mode, arming and setpoint state of one simulated autopilot of a given flavour.

    Not thread-safe: one owner (the runner's loop) calls it.
    """

    def __init__(self, flavor: Flavor, ekf_delay_s: float = 2.0, home_alt_m: float = 0.0) -> None:
        if flavor not in FLAVORS:
            raise ValueError(f"unknown flavor {flavor!r} (one of {', '.join(FLAVORS)})")
        self.flavor: Flavor = flavor
        self.ekf_delay_s = ekf_delay_s
        self.home_alt_m = home_alt_m
        self.mode = "STABILIZE" if flavor == "ardupilot" else "POSCTL"
        self.armed = False
        self.events: list[Event] = []
        self._armed_at = 0.0
        self._landed_since = 0.0  # ArduCopter's auto_disarm_begin: last arming or touch-down
        self._hold_position: Vec3 | None = None
        self._target_position: Vec3 | None = None
        self._target_velocity: Vec3 | None = None
        self._target_yaw: float | None = None
        self._target_yaw_rate: float | None = None
        self._target_time = 0.0
        self._takeoff_alt_z: float | None = None  # NED z of a takeoff in progress
        self._takeoff_at = 0.0
        self._last_setpoint: float | None = None
        self._landing = False
        # PX4: Hold is the offboard-loss fallback, OFFBOARD still the user's intended mode
        self._offboard_fallback = False

    # -- observation -------------------------------------------------------------------------

    def position_ready(self, now: float) -> bool:
        """True once the simulated EKF has a position estimate."""
        return now >= self.ekf_delay_s

    def custom_mode(self) -> int:
        if self.flavor == "ardupilot":
            return next(num for num, name in ARDUCOPTER_MODES.items() if name == self.mode)
        return px4_custom_mode(*PX4_MODES[self.mode])

    def base_mode(self) -> int:
        flags = MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
        if self.armed:
            flags |= MAV_MODE_FLAG_SAFETY_ARMED
        if self.flavor == "ardupilot":
            flags |= MAV_MODE_FLAG_STABILIZE_ENABLED | MAV_MODE_FLAG_MANUAL_INPUT_ENABLED
            if self.mode in _AP_GUIDED_FLAG:
                flags |= MAV_MODE_FLAG_GUIDED_ENABLED
        elif self.mode in _PX4_MANUAL_MODES:
            # PX4's flags per mode as pymavlink's px4_map lists them (ACRO 65, others 81).
            flags |= MAV_MODE_FLAG_MANUAL_INPUT_ENABLED
            if self.mode != "ACRO":
                flags |= MAV_MODE_FLAG_STABILIZE_ENABLED
        else:
            flags |= (
                MAV_MODE_FLAG_AUTO_ENABLED
                | MAV_MODE_FLAG_GUIDED_ENABLED
                | MAV_MODE_FLAG_STABILIZE_ENABLED
            )
        return flags

    def heartbeat(self) -> tuple[int, int, int, int, int]:
        """(type, autopilot, base_mode, custom_mode, system_status) of HEARTBEAT."""
        autopilot = MAV_AUTOPILOT_ARDUPILOTMEGA if self.flavor == "ardupilot" else MAV_AUTOPILOT_PX4
        status = MAV_STATE_ACTIVE if self.armed else MAV_STATE_STANDBY
        return MAV_TYPE_QUADROTOR, autopilot, self.base_mode(), self.custom_mode(), status

    def landed_state(self, state: VehicleState) -> int:
        if state.on_ground:
            return MAV_LANDED_STATE_ON_GROUND
        if self._takeoff_alt_z is not None:
            return MAV_LANDED_STATE_TAKEOFF
        if self._landing:
            return MAV_LANDED_STATE_LANDING
        return MAV_LANDED_STATE_IN_AIR

    def drain_events(self) -> list[Event]:
        events, self.events = self.events, []
        return events

    # -- commands ----------------------------------------------------------------------------

    def _refused(self) -> int:
        # ArduPilot answers a failed check with FAILED; PX4's commander with TEMPORARILY_REJECTED.
        return MAV_RESULT_FAILED if self.flavor == "ardupilot" else MAV_RESULT_TEMPORARILY_REJECTED

    def _event(self, now: float, kind: str, **details: Any) -> None:
        self.events.append(Event(now, kind, details))

    def _set_mode(
        self,
        now: float,
        name: str,
        state: VehicleState,
        reason: str,
        by: dict[str, Any] | None = None,
    ) -> None:
        if name != self.mode:
            # ``by``: who asked (link, system, component), for a command from a link
            self._event(now, "mode", previous=self.mode, mode=name, reason=reason, **(by or {}))
        self.mode = name
        self._takeoff_alt_z = None
        self._landing = name in ("LAND", "AUTO.LAND")
        self._target_position = None
        self._target_velocity = None
        self._target_yaw = None
        self._target_yaw_rate = None
        self._hold_position = None if state.on_ground else state.position
        if self.flavor == "px4" and name == "AUTO.LOITER" and not state.on_ground:
            self._hold_position = _px4_stop_point(state)

    def request_mode(
        self, now: float, name: str | None, state: VehicleState, by: dict[str, Any] | None = None
    ) -> int:
        """A mode change by name (None: a mode number the flavour does not have) -> MAV_RESULT.

        Obeyed from any sender on any link, as both autopilots do: ArduPilot's
        GCS_MAVLINK::handle_command_do_set_mode / handle_set_mode (libraries/GCS_MAVLink/
        GCS_Common.cpp) check no sender, and PX4's commander takes VEHICLE_CMD_DO_SET_MODE from
        every MAVLink instance (src/modules/commander/Commander.cpp handle_command). ``by`` names
        the sender in the log's ``mode`` event."""
        if name is None:
            return MAV_RESULT_FAILED if self.flavor == "ardupilot" else MAV_RESULT_DENIED
        needs_position = _AP_NEEDS_POSITION if self.flavor == "ardupilot" else _PX4_NEEDS_POSITION
        if name in needs_position and not self.position_ready(now):
            return self._refused()
        if name == "OFFBOARD" and not self.offboard_stream_ok(now):
            return MAV_RESULT_TEMPORARILY_REJECTED
        # A mode the user asks for is the user's intended mode from now on (PX4's commander:
        # _user_intended_mode), whatever failsafe fallback was in force.
        self._offboard_fallback = False
        if name == self.mode:
            return MAV_RESULT_ACCEPTED
        self._set_mode(now, name, state, "command", by)
        if name == "AUTO.TAKEOFF":
            self._takeoff_alt_z = -MIS_TAKEOFF_ALT_M
        return MAV_RESULT_ACCEPTED

    def request_mode_number(
        self,
        now: float,
        base_mode: int,
        custom_mode: int,
        state: VehicleState,
        by: dict[str, Any] | None = None,
    ) -> int:
        """SET_MODE / MAV_CMD_DO_SET_MODE with base_mode and custom_mode -> MAV_RESULT."""
        if not base_mode & MAV_MODE_FLAG_CUSTOM_MODE_ENABLED:
            return MAV_RESULT_UNSUPPORTED
        if self.flavor == "ardupilot":
            return self.request_mode(now, ARDUCOPTER_MODES.get(custom_mode), state, by)
        return self.request_mode(now, px4_mode_name(custom_mode), state, by)

    def arm(
        self,
        now: float,
        arm: bool,
        force: bool,
        state: VehicleState,
        by: dict[str, Any] | None = None,
    ) -> int:
        """MAV_CMD_COMPONENT_ARM_DISARM -> MAV_RESULT."""
        if arm:
            if self.armed:
                return MAV_RESULT_ACCEPTED
            if not force:
                if not self.position_ready(now):
                    return self._refused()
                if self.flavor == "ardupilot" and self.mode in _AP_NOT_ARMABLE:
                    return MAV_RESULT_FAILED
                if self.mode == "OFFBOARD" and not self.offboard_stream_ok(now):
                    return MAV_RESULT_TEMPORARILY_REJECTED
            self.armed = True
            self._armed_at = now
            self._landed_since = now
            self._event(now, "armed", forced=force, **(by or {}))
            return MAV_RESULT_ACCEPTED
        if not self.armed:
            return MAV_RESULT_ACCEPTED
        if not state.on_ground and not force:
            return self._refused()
        self._disarm(now, "command")
        return MAV_RESULT_ACCEPTED

    def _disarm(self, now: float, reason: str) -> None:
        self.armed = False
        self._offboard_fallback = False
        self._takeoff_alt_z = None
        self._event(now, "disarmed", reason=reason)

    def takeoff(self, now: float, altitude_param_m: float, state: VehicleState) -> int:
        """MAV_CMD_NAV_TAKEOFF (param7 as each autopilot reads it) -> MAV_RESULT."""
        if self.flavor == "ardupilot":
            # Copter's do_user_takeoff: armed, landed, a takeoff-capable mode, altitude > 0.
            if (
                self.mode != "GUIDED"
                or not self.armed
                or not state.on_ground
                or not math.isfinite(altitude_param_m)
                or altitude_param_m <= 0
            ):
                return MAV_RESULT_FAILED
            altitude_m = altitude_param_m
        else:
            if not self.position_ready(now):
                return MAV_RESULT_TEMPORARILY_REJECTED
            if math.isfinite(altitude_param_m):
                altitude_m = altitude_param_m - self.home_alt_m
            else:
                altitude_m = MIS_TAKEOFF_ALT_M
            if altitude_m <= 0:
                return MAV_RESULT_DENIED
            self._set_mode(now, "AUTO.TAKEOFF", state, "command")
        self._takeoff_alt_z = -altitude_m
        self._takeoff_at = now
        self._target_position = None
        self._target_velocity = None
        self._event(now, "takeoff", altitude_m=altitude_m)
        return MAV_RESULT_ACCEPTED

    def land(self, now: float, state: VehicleState, by: dict[str, Any] | None = None) -> int:
        """MAV_CMD_NAV_LAND -> MAV_RESULT (both switch to their land mode)."""
        name = "LAND" if self.flavor == "ardupilot" else "AUTO.LAND"
        return self.request_mode(now, name, state, by)

    # -- setpoints ---------------------------------------------------------------------------

    def offboard_stream_ok(self, now: float) -> bool:
        """True when the last setpoint is younger than COM_OF_LOSS_T (offboardCheck.cpp's
        data_is_recent): OFFBOARD can run."""
        return self._last_setpoint is not None and now - self._last_setpoint < COM_OF_LOSS_T_S

    def setpoint(self, now: float, sp: Setpoint, state: VehicleState) -> str:
        """SET_POSITION_TARGET_LOCAL_NED -> what became of it (``followed``, ``ignored: ...``,
        ``stopped: ...``). There is no ack for this message on either autopilot."""
        if not (_finite(sp.position) or sp.type_mask & TYPE_MASK_POSITION_IGNORE):
            return "ignored: position not finite"
        if not (_finite(sp.velocity) or sp.type_mask & TYPE_MASK_VELOCITY_IGNORE):
            return "ignored: velocity not finite"
        if not (math.isfinite(sp.yaw_rad) or sp.type_mask & TYPE_MASK_YAW_IGNORE):
            return "ignored: yaw not finite"
        if not (math.isfinite(sp.yaw_rate_rad_s) or sp.type_mask & TYPE_MASK_YAW_RATE_IGNORE):
            return "ignored: yaw rate not finite"
        use_position = not sp.type_mask & TYPE_MASK_POSITION_IGNORE
        use_velocity = not sp.type_mask & TYPE_MASK_VELOCITY_IGNORE
        if self.flavor == "ardupilot":
            return self._ardupilot_setpoint(now, sp, state, use_position, use_velocity)
        return self._px4_setpoint(now, sp, state, use_position, use_velocity)

    def _accept_target(
        self,
        now: float,
        sp: Setpoint,
        state: VehicleState,
        use_position: bool,
        use_velocity: bool,
        relative: bool,
        body: bool,
    ) -> None:
        position = sp.position
        velocity = sp.velocity
        if body:
            position = _rotate_yaw(position, state.yaw_rad)
            velocity = _rotate_yaw(velocity, state.yaw_rad)
        if relative:
            position = (
                state.position[0] + position[0],
                state.position[1] + position[1],
                state.position[2] + position[2],
            )
        self._target_position = position if use_position else None
        self._target_velocity = velocity if use_velocity else None
        self._target_yaw = None if sp.type_mask & TYPE_MASK_YAW_IGNORE else sp.yaw_rad
        self._target_yaw_rate = (
            None if sp.type_mask & TYPE_MASK_YAW_RATE_IGNORE else sp.yaw_rate_rad_s
        )
        self._target_time = now
        if self.flavor == "ardupilot" or not state.on_ground:
            # ArduCopter: any target ends the TakeOff sub-mode, on the ground too
            # (ModeGuided::set_pos_NED_m and friends switch guided_mode; see the module
            # docstring), and a landed copter then stays landed. PX4: a target replaces a
            # takeoff in progress once airborne.
            self._takeoff_alt_z = None

    def _stop(self, state: VehicleState) -> None:
        if self.flavor == "ardupilot":
            # ModeGuided::init(true): velaccel_control_start, the take-off is over too.
            self._takeoff_alt_z = None
        self._target_position = None
        self._target_velocity = None
        self._hold_position = None if state.on_ground else state.position

    def _ardupilot_setpoint(
        self, now: float, sp: Setpoint, state: VehicleState, use_position: bool, use_velocity: bool
    ) -> str:
        if self.mode != "GUIDED":
            return "ignored: not in GUIDED"
        if sp.frame not in (
            MAV_FRAME_LOCAL_NED,
            MAV_FRAME_LOCAL_OFFSET_NED,
            MAV_FRAME_BODY_NED,
            MAV_FRAME_BODY_OFFSET_NED,
        ):
            self._stop(state)
            return f"stopped: unsupported frame {sp.frame}"
        if not use_position and not use_velocity:
            self._stop(state)
            return "stopped: type_mask has neither position nor velocity"
        self._accept_target(
            now,
            sp,
            state,
            use_position,
            use_velocity,
            relative=sp.frame != MAV_FRAME_LOCAL_NED,
            body=sp.frame in (MAV_FRAME_BODY_NED, MAV_FRAME_BODY_OFFSET_NED),
        )
        return "followed"

    def _px4_setpoint(
        self, now: float, sp: Setpoint, state: VehicleState, use_position: bool, use_velocity: bool
    ) -> str:
        if sp.frame not in (MAV_FRAME_LOCAL_NED, MAV_FRAME_BODY_NED):
            return f"ignored: unsupported frame {sp.frame}"
        if not use_position and not use_velocity:
            return "ignored: type_mask has neither position nor velocity"
        # Any valid setpoint is PX4's offboard "proof of life", in whatever mode.
        self._last_setpoint = now
        if self.mode != "OFFBOARD":
            return "ignored: not in OFFBOARD"
        body = sp.frame == MAV_FRAME_BODY_NED
        self._accept_target(now, sp, state, use_position, use_velocity, relative=body, body=body)
        return "followed"

    # -- the tick ----------------------------------------------------------------------------

    def update(self, now: float, state: VehicleState) -> Command:
        """Timeouts and mode progress at ``now``, then the command for the airframe."""
        if self.armed and self.flavor == "ardupilot":
            # Copter::auto_disarm_check: DISARM_DELAY landed without a break; LAND mode
            # disarms on touch-down (ModeLand::run, ArduCopter/mode_land.cpp: land_complete at
            # ground idle -> disarm).
            if not state.on_ground:
                self._landed_since = now
            elif self._landing:
                self._disarm(now, "landed")
            elif now - self._landed_since >= DISARM_DELAY_S:
                self._disarm(now, "auto-disarm on the ground")
        elif self.armed:
            if state.on_ground and self._landing:
                self._disarm(now, "landed")
            elif (
                state.on_ground
                and self._takeoff_alt_z is None
                and now - self._armed_at >= DISARM_DELAY_S
                and not (self.mode == "OFFBOARD" and self._target_wants_climb(state))
            ):
                self._disarm(now, "auto-disarm on the ground")
        if self.flavor == "px4" and self.mode == "OFFBOARD" and not self.offboard_stream_ok(now):
            # failsafe.cpp checkModeFallback: offboard_control_signal_lost -> COM_OBL_RC_ACT.
            self._set_mode(now, "AUTO.LOITER", state, "offboard lost")
            self._event(now, "offboard_lost", failsafe="AUTO.LOITER")
            self._offboard_fallback = True
        elif (
            self._offboard_fallback
            and self.mode == "AUTO.LOITER"
            and self.armed
            and self.offboard_stream_ok(now)
        ):
            # The fallback is a failsafe that clears with its condition: once setpoints stream
            # again PX4 returns to the user's intended mode, OFFBOARD, by itself
            # (failsafe.cpp checkModeFallback, a local copy of user_intended_mode; framework.cpp
            # removes the action WhenConditionClears). Measured on the real PX4 SITL: Hold, then
            # OFFBOARD within a second of the companion's stream coming back after a link cut.
            # A mode the user chose (a ground station's Hold) is not left (request_mode).
            self._offboard_fallback = False
            self._set_mode(now, "OFFBOARD", state, "offboard regained")
        if (
            self.flavor == "ardupilot"
            and self.mode == "GUIDED"
            and self._target_velocity is not None
            and now - self._target_time > GUID_TIMEOUT_S
        ):
            self._event(now, "guided_timeout", held_position=self._target_position is not None)
            self._target_velocity = None
            self._target_yaw_rate = None
            if self._target_position is None:
                self._stop(state)
        if not self.armed:
            return Command(motors=False)
        return self._command(now, state)

    def _target_wants_climb(self, state: VehicleState) -> bool:
        if self._target_position is not None and self._target_position[2] < state.position[2]:
            return True
        return self._target_velocity is not None and self._target_velocity[2] < 0

    def _hold(self, state: VehicleState) -> Command:
        if self._hold_position is None:
            if state.on_ground:
                return Command()
            self._hold_position = state.position
        return Command(position=self._hold_position)

    def _command(self, now: float, state: VehicleState) -> Command:
        if (
            self.flavor == "ardupilot"
            and self._takeoff_alt_z is not None
            and state.on_ground
            and now - self._takeoff_at < MOT_SPOOL_TIME_S
        ):
            return Command()  # spooling up: still landed (ArduCopter's land_complete)
        if self._takeoff_alt_z is not None:
            x, y, _ = self._hold_position or state.position
            target = (x, y, self._takeoff_alt_z)
            if abs(state.position[2] - self._takeoff_alt_z) <= TAKEOFF_REACHED_M:
                self._event(now, "takeoff_complete", altitude_m=-self._takeoff_alt_z)
                self._takeoff_alt_z = None
                self._hold_position = target
                if self.flavor == "px4":
                    self._set_mode(now, "AUTO.LOITER", state, "takeoff complete")
                    self._hold_position = target
            else:
                self._hold_position = target
            return Command(position=target)
        if self.mode in ("LAND", "AUTO.LAND"):
            return Command(velocity=(0.0, 0.0, LAND_SPEED_M_S))
        if self.mode in ("RTL", "AUTO.RTL"):
            home_above = (0.0, 0.0, state.position[2])
            if math.hypot(state.position[0], state.position[1]) < 0.3:
                self._set_mode(
                    now, "LAND" if self.flavor == "ardupilot" else "AUTO.LAND", state, "rtl"
                )
            return Command(position=home_above)
        if self.mode in ("GUIDED", "OFFBOARD"):
            if self.flavor == "ardupilot" and state.on_ground:
                # ArduCopter stays on the ground in GUIDED until MAV_CMD_NAV_TAKEOFF.
                return Command()
            if self._target_position is not None or self._target_velocity is not None:
                return Command(
                    position=self._target_position,
                    velocity=self._target_velocity,
                    yaw_rad=self._target_yaw,
                    yaw_rate_rad_s=self._target_yaw_rate,
                )
        if self.flavor == "ardupilot" and self.mode in _AP_PILOT_CLIMB_MODES:
            # No RC: the throttle stick at its minimum, the pilot's full descent rate, down to
            # the ground where it stands (protocol._AP_PILOT_CLIMB_MODES).
            if state.on_ground:
                return Command()
            x, y, _ = self._hold_position or state.position
            self._hold_position = (x, y, state.position[2])
            return Command(
                position=(x, y, state.position[2]), velocity=(0.0, 0.0, PILOT_SPEED_DN_M_S)
            )
        return self._hold(state)
