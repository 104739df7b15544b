"""Navigation: the planner's carrot walked ahead of the vehicle and commanded at a speed it can
stop from, and the re-plan after "no safe step" (a fresh plan, a back-off, the other side).

The two are one module because they call each other: a re-plan flies its way through
`_navigate`, and `_navigate` re-plans when the planner finds no step.

Imports every service module but `decide`; of apf_companion `geometry` and `planner`. The
carrot walks to the route's sub-goal (`routing._aim`) where the route is on.
"""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np

from apf_companion.geometry import FloatArray, ObstacleSet
from apf_companion.planner import PlannerState, follow_from, plan_step, restarted
from apf_companion.service.backoff import _back_away
from apf_companion.service.hold import _hold, _yaw_hold
from apf_companion.service.records import Decision, ServiceState, VehicleInput
from apf_companion.service.routing import _aim, _corner_params
from apf_companion.service.settings import ServiceSettings
from apf_companion.service.speed import approach_speed_limit, approached

# Planner steps looked ahead per tick at the most; with the default 0.1 m step that is 4 m, more
# than the stopping distance at any speed a multicopter companion should command.
_MAX_LOOKAHEAD_STEPS = 40
# The ways tried, in this order, when the planner finds no safe step in free space (_replan):
# its verdict may come from a state that no longer fits the vehicle (a follower that took the
# carrot's restarts for loops, a pinch it cannot pass), so it is not taken as the last word.
REPLAN_WAYS = ("a fresh plan", "a back-off", "the other side")


def arrived(
    position: FloatArray, velocity: FloatArray | None, goal: FloatArray, settings: ServiceSettings
) -> bool:
    """The vehicle is at ``goal``: within the goal tolerance, and slow enough that where it
    stops is within it too: its distance to the goal plus the distance it covers before it
    stands (v t, t the autopilot's reaction time, then v^2 / 2a at the top acceleration) is
    within the tolerance. A vehicle that only passes through the tolerance (PX4, lagging its
    setpoints, overshot the goal by ~0.5 m after `reached`) has not arrived. An unknown
    velocity is taken as stopped (the autopilot streams no LOCAL_POSITION_NED velocity)."""
    to_goal_m = float(np.linalg.norm(goal - position))
    if to_goal_m > settings.goal_tolerance_m:
        return False
    if velocity is None:
        return True
    speed = float(np.linalg.norm(velocity))
    stopping_m = speed * settings.reaction_time_s + speed * speed / (2.0 * settings.max_accel_m_s2)
    return to_goal_m + stopping_m <= settings.goal_tolerance_m


def _replan(
    state: ServiceState,
    position: FloatArray,
    vehicle: VehicleInput,
    obstacles: ObstacleSet,
    nearest_m: float,
    goal: FloatArray,
    settings: ServiceSettings,
) -> tuple[Decision, ServiceState]:
    """The planner found no safe step: try the next of REPLAN_WAYS, or hold for good once every
    one has failed since the vehicle last made progress (see _navigate).

    - a fresh plan: a new planner state from the vehicle's position (the old one's verdict may
      rest on a path the vehicle never flew);
    - a back-off: straight away from the nearest surfaces to the planner's clearance plus g0,
      at the back-away speed, then a fresh plan from there (its view of the way round is wider);
    - the other side: boundary following from here on the side the planner was not following.

    The count only goes back to zero when the vehicle has come g0 closer to the goal than where
    this series began, and that distance only shrinks, so a re-plan loop that never gets there
    ends in the hold, after at most len(REPLAN_WAYS) tries per g0 of progress.
    """
    latch = (position, vehicle.velocity, vehicle.yaw_rad)
    params = settings.planner
    tried = state.replans
    if tried >= len(REPLAN_WAYS):
        reason = f"no safe step: every way tried ({', '.join(REPLAN_WAYS)})"
        return _hold(
            replace(state, carrot=None), "holding", reason, nearest_m, goal, settings, latch
        )
    to_goal_m = float(np.linalg.norm(goal - position))
    side = state.replan_side
    if tried == 0:
        side = state.planner.follow_side if state.planner.mode == "follow" else 1
    way = REPLAN_WAYS[tried]
    fresh = replace(
        state,
        replans=tried + 1,
        replan_from_m=min(state.replan_from_m, to_goal_m) if tried == 0 else state.replan_from_m,
        replan_side=side,
        planner=PlannerState.initial(),
        carrot=None,
    )
    if way == "a back-off":
        clear_to_m = params.robot_radius_m + params.g0
        backed = replace(fresh, backoff_to_m=clear_to_m, backoff_from=position.copy())
        if nearest_m < clear_to_m:
            backing = _back_away(
                backed, position, obstacles, nearest_m, goal, settings, clear_to_m=clear_to_m
            )
            if backing[0].velocity is not None:
                reason = f"re-planning after no safe step: {backing[0].reason}"
                return replace(backing[0], reason=reason), replace(backing[1], reason=reason)
        # Nowhere to back off to: that way has failed, take the next.
        return _replan(
            replace(fresh, backoff_to_m=None),
            position,
            vehicle,
            obstacles,
            nearest_m,
            goal,
            settings,
        )
    if way == "the other side":
        follow = follow_from(position, goal, obstacles, params, -side)
        if follow is None:
            return _replan(fresh, position, vehicle, obstacles, nearest_m, goal, settings)
        fresh = replace(fresh, planner=follow)
    return _navigate(fresh, position, vehicle, obstacles, nearest_m, goal, settings, way)


def _navigate(
    state: ServiceState,
    position: FloatArray,
    vehicle: VehicleInput,
    obstacles: ObstacleSet,
    nearest_m: float,
    goal: FloatArray,
    settings: ServiceSettings,
    replanning: str | None = None,
) -> tuple[Decision, ServiceState]:
    """Walk the planner's carrot ahead of the vehicle and command it.

    The planner steps its own point (the carrot) with fixed steps, exactly as offline
    (`simulate`), so that its stall detection and escape see the path they planned rather than
    the vehicle's lag. The carrot runs at most the stopping distance at full speed ahead of the
    vehicle (ArduPilot holds a position target for ever: if we die, the vehicle stops there), and
    never where the straight line from the vehicle to it would pass too close to an obstacle. A
    vehicle that falls far behind, or a carrot cut off by a new obstacle, restarts it from the
    vehicle's position.

    "No safe step" is re-planned (`_replan`) rather than held; ``replanning`` names the way
    this call tries, for the status.
    """
    latch = (position, vehicle.velocity, vehicle.yaw_rad)
    params = settings.planner
    if state.replans and float(np.linalg.norm(goal - position)) < state.replan_from_m - params.g0:
        # Progress since the last "no safe step": every way may be tried again at the next one.
        state = replace(state, replans=0)
    reach_m = max(params.step, settings.max_speed_m_s**2 / (2.0 * settings.max_accel_m_s2))
    # The line to the carrot keeps the keep-out and the autopilot's turn allowance beyond it
    # (`ServiceSettings.line_clearance_from`).
    line_m = settings.line_clearance_from(nearest_m)
    carrot = state.carrot
    if (
        carrot is None
        or float(np.linalg.norm(carrot - position)) > reach_m + params.step
        or not obstacles.segment_clear(position, carrot, line_m)
    ):
        carrot = position.copy()
        # The walker jumps to the vehicle: not a path its boundary follower walked.
        planner = restarted(state.planner)
    else:
        planner = state.planner
    status = "moving"
    # The route's sub-goal for the carrot (the goal itself with the route off or none found).
    route = state.route if params.route else None
    corner = _corner_params(params)
    aim_at, route, planner, aim_params = _aim(
        route, carrot, goal, obstacles, planner, settings, corner
    )
    for _ in range(_MAX_LOOKAHEAD_STEPS):
        if float(np.linalg.norm(carrot - position)) >= reach_m or status == "reached":
            break
        nxt = plan_step(carrot, aim_at, obstacles, aim_params, planner)
        if nxt.status in ("blocked", "stalled"):
            status = nxt.status
            break
        # The vehicle flies straight at the carrot, cutting the planned corners: keep that safe.
        if not obstacles.segment_clear(position, nxt.setpoint, line_m):
            break
        carrot, planner, status = nxt.setpoint, nxt.state, nxt.status
        aim_at, route, planner, aim_params = _aim(
            route, carrot, goal, obstacles, planner, settings, corner
        )
        if status == "reached" and aim_at is not goal:
            status = "moving"  # a corner of the route, not the goal: walk on to the next

    entered_stall = status in ("stalled", "escaping") and state.last_planner_status not in (
        "stalled",
        "escaping",
    )
    state = replace(
        state,
        carrot=carrot,
        planner=planner,
        stuck_events=state.stuck_events + (1 if entered_stall else 0),
        last_planner_status=status,
        route=route if params.route else state.route,
    )
    offset = carrot - position
    distance_m = float(np.linalg.norm(offset))
    if status in ("blocked", "stalled") and distance_m < 0.5 * params.step:
        if status == "blocked" and nearest_m < params.robot_radius_m + params.step:
            # Outside the margin but inside the planner's clearance (the tracking allowance):
            # the planner finds no step from here, so step out to where it plans again.
            clear_to_m = params.robot_radius_m + 0.5 * params.step
            backing = _back_away(
                state, position, obstacles, nearest_m, goal, settings, clear_to_m=clear_to_m
            )
            if backing[0].velocity is not None:
                return backing
        if status == "blocked":
            return _replan(state, position, vehicle, obstacles, nearest_m, goal, settings)
        return _hold(
            replace(state, carrot=None),
            "holding",
            "planner stalled in a local minimum",
            nearest_m,
            goal,
            settings,
            latch,
        )
    if not obstacles.segment_clear(position, carrot, settings.robot_radius_m):
        return _hold(
            replace(state, carrot=None), "holding", "no safe step", nearest_m, goal, settings, latch
        )
    if settings.geofence is not None:
        violation = settings.geofence.violation(carrot)
        if violation is not None:
            return _hold(
                replace(state, carrot=None),
                "holding",
                f"setpoint would leave the geofence: {violation}",
                nearest_m,
                goal,
                settings,
                latch,
            )

    direction = offset / distance_m if distance_m > 0 else np.zeros_like(offset)
    to_goal_m = float(np.linalg.norm(goal - position))
    # The vehicle lags: it still flies where it was going when the carrot turns (an escape can
    # reverse it). Its own velocity must be one it can still stop from, too, or it is slowed.
    near = approached(position, obstacles, settings)
    actual_limit = math.inf
    if vehicle.velocity is not None:
        speed_now = float(np.linalg.norm(vehicle.velocity))
        if speed_now > 1e-3:
            heading_now = np.asarray(vehicle.velocity, dtype=np.float64) / speed_now
            allowed_now = approach_speed_limit(near, heading_now, settings)
            if speed_now > allowed_now:
                actual_limit = allowed_now
    speed_m_s = min(
        actual_limit,
        approach_speed_limit(near, direction, settings),
        # arrive at rest: at the carrot if the planner stops there, and at the goal
        math.sqrt(2.0 * settings.max_accel_m_s2 * distance_m),
        math.sqrt(
            2.0 * settings.max_accel_m_s2 * max(to_goal_m - 0.5 * settings.goal_tolerance_m, 0.0)
        ),
    )
    velocity = direction * speed_m_s
    yaw: float | None
    if settings.yaw_mode == "travel" and float(np.hypot(direction[0], direction[1])) > 1e-6:
        yaw = math.atan2(float(direction[1]), float(direction[0]))
    else:
        yaw = _yaw_hold(state, latch)
    state = replace(state, hold_point=None, hold_yaw_rad=yaw, state="navigating")
    note = "escaping a local minimum" if status == "escaping" else None
    if replanning is not None:
        note = f"re-planning after no safe step: {replanning}"
    decision = Decision("navigating", note, carrot, velocity, yaw, status, nearest_m, goal)
    return decision, replace(state, reason=note)
