"""`tick`, one control tick: vehicle state and the fused snapshot in, one decision out (pure).

This is the only place where missing, stale or bad data becomes a safety decision (CONTRACT
section 4). It never sends a motion setpoint computed from data older than its timeout:

- no heartbeat yet -> ``waiting_for_vehicle``; no heartbeat for the link timeout -> ``failsafe``:
  nothing is streamed, so the autopilot's own failsafe takes over (PX4 leaves OFFBOARD after
  COM_OF_LOSS_T; ArduPilot holds the last position target, which was never further ahead than the
  vehicle can stop within);
- no position yet -> ``waiting_for_position`` (nothing streamed);
- a stale position, a dead required feed, a cancel, no safe step, a setpoint outside the geofence,
  a goal inside an obstacle, a goal no route reaches through the known map -> ``holding``: the
  setpoint is the stop point latched from the last fresh data (where the vehicle can stop at the
  configured deceleration), never a step forward;
- the autopilot out of GUIDED / OFFBOARD in the air (the pilot, a ground station, its own
  failsafe) -> ``paused``: nothing (PX4: the vehicle's own fresh position), the mission kept
  until control is handed back (`authority`); landing or a disarm after flying ends the mission;
- a vehicle bring-up that failed for good -> ``holding`` with ``bring-up failed: ...``;
- a take-off the autopilot flies itself (ArduCopter's MAV_CMD_NAV_TAKEOFF) -> ``navigating``
  with nothing streamed until the climb is done: any SET_POSITION_TARGET_LOCAL_NED in GUIDED
  would end ArduCopter's TakeOff sub-mode (see `tick`);
- otherwise ``idle`` (no goal: hold), ``navigating`` or ``reached`` (hold at the goal).

Time comes in as ``now`` (the daemon's monotonic clock); the function keeps no clock of its own.

Top of the service package: imports every other module of it; nothing of the package imports it
but its `__init__`.
"""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np

from apf_companion.geometry import ObstacleSet
from apf_companion.planner import PlannerState
from apf_companion.service.authority import observe, paused_decision
from apf_companion.service.backoff import _back_away
from apf_companion.service.hold import _hold, _nothing, _yaw_hold
from apf_companion.service.mission import _active_goal, _advance, _resolved, takeoff_done
from apf_companion.service.navigate import _navigate, arrived
from apf_companion.service.records import Decision, ServiceState, State, VehicleInput
from apf_companion.service.routing import _keep_route
from apf_companion.service.settings import ServiceSettings


def tick(
    vehicle: VehicleInput,
    obstacles: ObstacleSet,
    feeds_hold_reason: str | None,
    state: ServiceState,
    settings: ServiceSettings,
    now: float = 0.0,
) -> tuple[Decision, ServiceState]:
    """One decision from the freshest inputs. ``feeds_hold_reason`` is set when a required feed is
    dead or silent (the fusion's held snapshot); ``now`` (the daemon's monotonic clock, s) times
    the route's replans and its age."""
    if math.isinf(vehicle.heartbeat_age_s):
        return _nothing(state, "waiting_for_vehicle", "no heartbeat from the autopilot yet")
    if vehicle.heartbeat_age_s > settings.link_timeout_s:
        # Forget the hold point: when the link returns the service resumes from a fresh position.
        reason = f"link lost: no heartbeat for {vehicle.heartbeat_age_s:.1f} s"
        return _nothing(replace(state, hold_point=None), "failsafe", reason)
    if vehicle.position is None:
        return _nothing(state, "waiting_for_position", "no local position from the autopilot yet")
    state = observe(state, vehicle)
    if state.paused_mode is not None:
        # The pilot has it (service/authority.py): no motion of ours, the mission kept.
        return paused_decision(state, vehicle, settings)
    if vehicle.position_age_s > settings.position_timeout_s:
        reason = (
            f"stale position: {vehicle.position_age_s:.2f} s old "
            f"(> {settings.position_timeout_s} s)"
        )
        if state.hold_point is None:
            # Never latch a hold point from stale data: stream nothing until a fresh position.
            return _nothing(state, "holding", reason)
        return _hold(state, "holding", reason, math.inf, None, settings, latch=None)

    position = np.asarray(vehicle.position, dtype=np.float64)
    nearest_m = obstacles.distance(position)
    clearance_m = nearest_m - settings.robot_radius_m
    latch = (position, vehicle.velocity, vehicle.yaw_rad)
    if not vehicle.in_control_mode and state.hold_point is not None:
        # The pilot or another mode flies the vehicle: any hold must start where it is now.
        state = replace(state, hold_point=None)

    # An obstacle inside radius + margin is backed away from before anything else, in a cancel,
    # idle or reached hold too; only a dead required feed (no picture to move on) holds instead.
    too_close = clearance_m < settings.safety_margin_m
    if state.cancelled and not too_close:
        return _hold(
            state, "holding", "cancelled by the operator", nearest_m, None, settings, latch
        )
    if state.bring_up_failed is not None and not too_close:
        reason = f"bring-up failed: {state.bring_up_failed}"
        return _hold(state, "holding", reason, nearest_m, None, settings, latch)
    if feeds_hold_reason is not None:
        return _hold(state, "holding", feeds_hold_reason, nearest_m, None, settings, latch)

    if state.takeoff_point is not None and vehicle.autopilot_climbs:
        # ArduCopter: every SET_POSITION_TARGET_LOCAL_NED in GUIDED ends the TakeOff sub-mode
        # (GCS_MAVLINK_Copter::handle_message_set_position_target_local_ned -> ModeGuided::
        # set_pos_NED_m / set_destination -> pos_control_start), and position control on a
        # landed copter only runs make_safe_ground_handling (ModeGuided::pos_control_run): one
        # target before the climb is over and the copter stays on the ground. Send nothing.
        target_z = float(state.takeoff_point[2])
        altitude_m = max(-float(position[2]), 0.0)
        if vehicle.climb_done or abs(float(position[2]) - target_z) <= settings.goal_tolerance_m:
            state = takeoff_done(state)
        else:
            what = "climbs" if vehicle.armed else "arms for the climb"
            reason = (
                f"taking off: the autopilot {what} to {-target_z:.1f} m (at {altitude_m:.1f} m)"
            )
            return _nothing(replace(state, hold_point=None), "navigating", reason)

    state, goal = _active_goal(state, position, settings)
    if too_close:
        name: State = "navigating" if goal is not None and not state.cancelled else "holding"
        return _back_away(state, position, obstacles, nearest_m, goal, settings, name)
    if goal is None:
        if state.waypoints:
            # The last waypoint was reached: hold there until a new goal comes.
            last = _resolved(state.waypoints[-1], position, settings)
            held = state if state.hold_point is not None else replace(state, hold_point=last)
            return _hold(held, "reached", "goal reached", nearest_m, last, settings, latch)
        return _hold(state, "idle", state.ended or "no goal", nearest_m, None, settings, latch)

    if float(np.linalg.norm(goal - position)) <= settings.goal_tolerance_m:
        # A waypoint on the way is passed through; the last one is reached only once the
        # vehicle has arrived (slow enough to stop within the tolerance: `arrived`).
        passed = _advance(state)
        passed, next_goal = _active_goal(passed, position, settings)
        if next_goal is not None:
            state, goal = passed, next_goal
        elif arrived(position, vehicle.velocity, goal, settings):
            held = replace(passed, hold_point=goal.copy(), hold_yaw_rad=_yaw_hold(passed, latch))
            return _hold(held, "reached", "goal reached", nearest_m, goal, settings, None)

    if state.backoff_to_m is not None:
        # The back-off goes no farther than from the keep-out to its clearance: between two
        # surfaces closer than that it would otherwise wander along them for ever.
        moved_m = (
            0.0
            if state.backoff_from is None
            else float(np.linalg.norm(position - state.backoff_from))
        )
        if nearest_m < state.backoff_to_m and moved_m < state.backoff_to_m - settings.keep_out_m:
            backing = _back_away(
                state, position, obstacles, nearest_m, goal, settings, clear_to_m=state.backoff_to_m
            )
            if backing[0].velocity is not None:
                reason = f"re-planning after no safe step: {backing[0].reason}"
                decision = replace(backing[0], reason=reason)
                return decision, replace(backing[1], reason=reason)
        # Out at the clearance (or no farther to go): plan afresh from here.
        state = replace(state, backoff_to_m=None, planner=PlannerState.initial(), carrot=None)
    state, enclosed = _keep_route(
        state, position, vehicle, obstacles, nearest_m, goal, settings, now
    )
    if enclosed is not None:
        return enclosed
    return _navigate(state, position, vehicle, obstacles, nearest_m, goal, settings)
