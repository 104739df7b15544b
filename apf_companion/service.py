"""One control tick: vehicle state and the fused obstacle snapshot in, one decision out (pure).

This is the only place where missing, stale or bad data becomes a safety decision (CONTRACT
section 4). It never sends a motion setpoint computed from data older than its timeout:

- no heartbeat yet -> ``waiting_for_vehicle``; no heartbeat for the link timeout -> ``failsafe``:
  nothing is streamed, so the autopilot's own failsafe takes over (PX4 leaves OFFBOARD after
  COM_OF_LOSS_T; ArduPilot holds the last position target, which was never further ahead than the
  vehicle can stop within);
- no position yet -> ``waiting_for_position`` (nothing streamed);
- a stale position, a dead required feed, a cancel, no safe step, a setpoint outside the geofence,
  a goal inside an obstacle -> ``holding``: the setpoint is the stop point latched from the last
  fresh data (where the vehicle can stop at the configured deceleration), never a step forward;
- a vehicle bring-up that failed for good -> ``holding`` with ``bring-up failed: ...``;
- a take-off the autopilot flies itself (ArduCopter's MAV_CMD_NAV_TAKEOFF) -> ``navigating``
  with nothing streamed until the climb is done: any SET_POSITION_TARGET_LOCAL_NED in GUIDED
  would end ArduCopter's TakeOff sub-mode (see `tick`);
- otherwise ``idle`` (no goal: hold), ``navigating`` or ``reached`` (hold at the goal).

Time comes in as ``now`` (the daemon's monotonic clock); the function keeps no clock of its own.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace
from typing import Literal

import numpy as np

from apf_companion.geometry import FloatArray, Nearest, ObstacleSet
from apf_companion.planner import PlannerParams, PlannerState, follow_from, plan_step, restarted

State = Literal[
    "waiting_for_vehicle",
    "waiting_for_position",
    "idle",
    "navigating",
    "reached",
    "holding",
    "failsafe",
]
YawMode = Literal["hold", "travel"]

# Planner steps looked ahead per tick at the most; with the default 0.1 m step that is 4 m, more
# than the stopping distance at any speed a multicopter companion should command.
_MAX_LOOKAHEAD_STEPS = 40
# The ways tried, in this order, when the planner finds no safe step in free space (_replan):
# its verdict may come from a state that no longer fits the vehicle (a follower that took the
# carrot's restarts for loops, a pinch it cannot pass), so it is not taken as the last word.
REPLAN_WAYS = ("a fresh plan", "a back-off", "the other side")


@dataclass(frozen=True)
class Geofence:
    """Where setpoints may go: a polygon in local NED x/y and altitude limits (metres up)."""

    polygon: FloatArray | None = None  # (K, 2) x north, y east; None: no horizontal limit
    min_altitude_m: float | None = None  # altitude = -z (up), m
    max_altitude_m: float | None = None

    def violation(self, point: FloatArray) -> str | None:
        """Why ``point`` lies outside the fence, or None when inside."""
        altitude_m = -float(point[2]) if point.shape[0] > 2 else None
        if altitude_m is not None:
            if self.min_altitude_m is not None and altitude_m < self.min_altitude_m:
                return (
                    f"altitude {altitude_m:.2f} m below the geofence minimum {self.min_altitude_m}"
                )
            if self.max_altitude_m is not None and altitude_m > self.max_altitude_m:
                return (
                    f"altitude {altitude_m:.2f} m above the geofence maximum {self.max_altitude_m}"
                )
        if self.polygon is not None and not _inside_polygon(point[:2], self.polygon):
            return f"position ({point[0]:.2f}, {point[1]:.2f}) outside the geofence polygon"
        return None


def _inside_polygon(xy: FloatArray, polygon: FloatArray) -> bool:
    """Even-odd rule over the polygon's edges (vectorised)."""
    a = polygon
    b = np.roll(polygon, -1, axis=0)
    crosses = (a[:, 1] > xy[1]) != (b[:, 1] > xy[1])
    with np.errstate(divide="ignore", invalid="ignore"):
        x_at = a[:, 0] + (xy[1] - a[:, 1]) * (b[:, 0] - a[:, 0]) / (b[:, 1] - a[:, 1])
    return bool(np.count_nonzero(crosses & (xy[0] < x_at)) % 2 == 1)


@dataclass(frozen=True)
class ServiceSettings:
    """What a tick needs of the config. Lengths in metres, speeds in m/s, times in seconds."""

    planner: PlannerParams
    robot_radius_m: float = 0.5  # the vehicle's radius
    safety_margin_m: float = 0.5  # kept between the vehicle's radius and any obstacle surface
    max_speed_m_s: float = 2.0  # horizontal and vertical speed commanded at the most
    max_accel_m_s2: float = 2.0  # deceleration assumed for stopping distances (v^2 / 2a)
    position_timeout_s: float = 0.5  # a position older than this is stale: hold
    link_timeout_s: float = 3.0  # no heartbeat for this long: failsafe
    goal_tolerance_m: float = 0.3  # within this of the goal it is reached
    yaw_mode: YawMode = "hold"
    geofence: Geofence | None = None
    takeoff_altitude_m: float | None = None  # 2-D waypoints are flown at this altitude
    # How long the autopilot flies on at its speed before a slower setpoint starts to brake it, s:
    # the stopping distance is v t + v^2 / 2a. 0 for an autopilot that brakes at once; PX4 lags
    # by about 0.3 s (docs/stub-fidelity.md, section PX4), and the daemon sets it for PX4.
    reaction_time_s: float = 0.0

    @property
    def keep_out_m(self) -> float:
        """Distance kept from every obstacle surface: the radius plus the margin."""
        return self.robot_radius_m + self.safety_margin_m


@dataclass(frozen=True)
class VehicleInput:
    """The vehicle as the link last saw it, with ages measured on arrival by our clock."""

    heartbeat_age_s: float  # inf before the first heartbeat
    position: FloatArray | None  # local NED, m; None before the first LOCAL_POSITION_NED
    velocity: FloatArray | None  # local NED, m/s
    position_age_s: float  # inf before the first position
    yaw_rad: float | None = None
    armed: bool = False
    in_control_mode: bool = False  # GUIDED (ArduPilot) or OFFBOARD (PX4)
    # The autopilot flies the take-off climb itself (ArduCopter after MAV_CMD_NAV_TAKEOFF):
    # nothing may be streamed until the climb is done. ``climb_done``: the autopilot said so
    # (ArduCopter's EXTENDED_SYS_STATE went from MAV_LANDED_STATE_TAKEOFF to IN_AIR).
    autopilot_climbs: bool = False
    climb_done: bool = False


@dataclass(frozen=True)
class Decision:
    """What to send this tick and why. ``setpoint`` None: send nothing."""

    state: State
    reason: str | None
    setpoint: FloatArray | None
    velocity: FloatArray | None  # feed-forward, m/s; None with a pure position (hold) setpoint
    yaw_rad: float | None
    planner_status: str | None
    nearest_obstacle_m: float
    goal: FloatArray | None

    @property
    def is_hold(self) -> bool:
        return self.velocity is None


@dataclass(frozen=True)
class ServiceState:
    """What the service remembers between ticks (small and immutable)."""

    waypoints: tuple[FloatArray, ...] = ()
    index: int = 0  # the active waypoint
    cancelled: bool = False
    takeoff_point: FloatArray | None = None  # flown to before the waypoints
    active_goal: FloatArray | None = None  # the active waypoint resolved to 3-D
    hold_point: FloatArray | None = None  # latched stop point of the current hold
    hold_yaw_rad: float | None = None
    planner: PlannerState = field(default_factory=PlannerState.initial)
    carrot: FloatArray | None = None  # the planner's own point, walked ahead of the vehicle
    stuck_events: int = 0
    # Re-planning after "no safe step" (see _replan): the ways tried since the vehicle last made
    # progress, the distance to the goal that progress is measured from, the side the planner
    # was following when the first way was taken, and the clearance a back-off climbs to.
    replans: int = 0
    replan_from_m: float = math.inf
    replan_side: int = 1
    backoff_to_m: float | None = None
    backoff_from: FloatArray | None = None  # where the back-off began
    state: State = "waiting_for_vehicle"
    reason: str | None = None
    last_planner_status: str | None = None
    bring_up_failed: str | None = None  # why mode / arming / take-off failed for good


def set_waypoints(
    state: ServiceState,
    waypoints: tuple[FloatArray, ...],
    obstacles: ObstacleSet,
    keep_out_m: float,
) -> tuple[ServiceState, str | None]:
    """Accept a new goal or waypoint list (replacing the old one), or refuse it with a reason.

    A waypoint inside an obstacle (closer than ``keep_out_m`` to a surface) refuses the whole
    command: the vehicle keeps what it was doing.
    """
    if not waypoints:
        return state, "no waypoints given"
    for i, wp in enumerate(waypoints):
        clearance = obstacles.distance(wp)
        if clearance < keep_out_m:
            where = f"waypoint {i} {_fmt(wp)}"
            return state, (
                f"{where} is {clearance:.2f} m from an obstacle surface "
                f"(< {keep_out_m:.2f} m required): refused"
            )
    new = replace(
        state,
        waypoints=tuple(np.asarray(w, dtype=np.float64) for w in waypoints),
        index=0,
        cancelled=False,
        active_goal=None,
        planner=PlannerState.initial(),
        carrot=None,
        bring_up_failed=None,  # a new goal is a new try
        replans=0,
        replan_from_m=math.inf,
        backoff_to_m=None,
    )
    return new, None


def cancel(state: ServiceState) -> ServiceState:
    """Cancel the mission: hold where the vehicle can stop."""
    return replace(state, cancelled=True, hold_point=None)


def request_takeoff(state: ServiceState, position: FloatArray, altitude_m: float) -> ServiceState:
    """Fly straight up to ``altitude_m`` above the local origin before the waypoints."""
    point = np.array([position[0], position[1], -altitude_m], dtype=np.float64)
    return replace(
        state,
        takeoff_point=point,
        planner=PlannerState.initial(),
        carrot=None,
        replans=0,
        replan_from_m=math.inf,
        backoff_to_m=None,
    )


def bring_up_failed(state: ServiceState, why: str) -> ServiceState:
    """The vehicle could not be brought up (mode, arming, take-off): hold, saying why, until a
    new goal; the planned climb is dropped (the next try plans its own)."""
    return replace(state, bring_up_failed=why, takeoff_point=None, hold_point=None)


def takeoff_done(state: ServiceState) -> ServiceState:
    """The climb is over (reached, or the autopilot says so): the waypoints come next."""
    if state.takeoff_point is None:
        return state
    return _advance(state)


def stop_point(
    position: FloatArray, velocity: FloatArray | None, max_accel_m_s2: float
) -> FloatArray:
    """Where the vehicle comes to rest braking at ``max_accel_m_s2``: p + v|v| / 2a."""
    if velocity is None:
        return position.copy()
    speed = float(np.linalg.norm(velocity))
    if speed == 0.0:
        return position.copy()
    return position + velocity * (speed / (2.0 * max_accel_m_s2))


def feed_forward_target(
    decision: Decision, position: FloatArray, period_s: float
) -> FloatArray | None:
    """The position to send with ``decision``'s velocity feed-forward (PX4's position+velocity
    setpoint): where that velocity takes the vehicle in one control period, never past the
    carrot. PX4's position controller flies the feed-forward plus a P correction towards the
    position (vel_sp = vel_ff + MPC_XY_P * (pos_sp - pos)): a carrot metres ahead would add its
    whole correction on top of the speed the service limited, and the vehicle would close on
    an obstacle faster than it can stop. A hold (no velocity) is sent as it is."""
    if decision.setpoint is None or decision.velocity is None:
        return decision.setpoint
    speed = float(np.linalg.norm(decision.velocity))
    offset = decision.setpoint - position
    distance_m = float(np.linalg.norm(offset))
    if speed * period_s >= distance_m:
        return decision.setpoint
    return position + decision.velocity * period_s


def stoppable_speed(room_m: float, accel_m_s2: float, reaction_s: float) -> float:
    """The highest speed that stops within ``room_m``, braking at ``accel_m_s2`` after flying on
    for ``reaction_s``: the root of v t + v^2 / 2a = d (v = sqrt(2 a d) when t = 0)."""
    room_m = max(room_m, 0.0)
    if reaction_s <= 0.0:
        return math.sqrt(2.0 * accel_m_s2 * room_m)
    at = accel_m_s2 * reaction_s
    return math.sqrt(at * at + 2.0 * accel_m_s2 * room_m) - at


def speed_limit(clearance_m: float, settings: ServiceSettings) -> float:
    """The speed from which the vehicle can still stop before the keep-out (v t + v^2 / 2a = d,
    t the autopilot's reaction time); ``clearance_m`` is the distance from the vehicle's centre
    to the nearest surface."""
    room_m = clearance_m - settings.keep_out_m
    return min(
        settings.max_speed_m_s,
        stoppable_speed(room_m, settings.max_accel_m_s2, settings.reaction_time_s),
    )


def tick(
    vehicle: VehicleInput,
    obstacles: ObstacleSet,
    feeds_hold_reason: str | None,
    state: ServiceState,
    settings: ServiceSettings,
) -> tuple[Decision, ServiceState]:
    """One decision from the freshest inputs. ``feeds_hold_reason`` is set when a required feed is
    dead or silent (the fusion's held snapshot)."""
    if math.isinf(vehicle.heartbeat_age_s):
        return _nothing(state, "waiting_for_vehicle", "no heartbeat from the autopilot yet")
    if vehicle.heartbeat_age_s > settings.link_timeout_s:
        # Forget the hold point: when the link returns the service resumes from a fresh position.
        reason = f"link lost: no heartbeat for {vehicle.heartbeat_age_s:.1f} s"
        return _nothing(replace(state, hold_point=None), "failsafe", reason)
    if vehicle.position is None:
        return _nothing(state, "waiting_for_position", "no local position from the autopilot yet")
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
        return _hold(state, "idle", "no goal", nearest_m, None, settings, latch)

    if float(np.linalg.norm(goal - position)) <= settings.goal_tolerance_m:
        state = _advance(state)
        state, next_goal = _active_goal(state, position, settings)
        if next_goal is None:
            held = replace(state, hold_point=goal.copy(), hold_yaw_rad=_yaw_hold(state, latch))
            return _hold(held, "reached", "goal reached", nearest_m, goal, settings, None)
        goal = next_goal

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
    return _navigate(state, position, vehicle, obstacles, nearest_m, goal, settings)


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
    carrot = state.carrot
    if (
        carrot is None
        or float(np.linalg.norm(carrot - position)) > reach_m + params.step
        or obstacles.segment_clearance(position, carrot) < settings.keep_out_m
    ):
        carrot = position.copy()
        # The walker jumps to the vehicle: not a path its boundary follower walked.
        planner = restarted(state.planner)
    else:
        planner = state.planner
    status = "moving"
    for _ in range(_MAX_LOOKAHEAD_STEPS):
        if float(np.linalg.norm(carrot - position)) >= reach_m or status == "reached":
            break
        nxt = plan_step(carrot, goal, obstacles, params, planner)
        if nxt.status in ("blocked", "stalled"):
            status = nxt.status
            break
        # The vehicle flies straight at the carrot, cutting the planned corners: keep that safe.
        if obstacles.segment_clearance(position, nxt.setpoint) < settings.keep_out_m:
            break
        carrot, planner, status = nxt.setpoint, nxt.state, nxt.status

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
    if obstacles.segment_clearance(position, carrot) < settings.robot_radius_m:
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


def approached(position: FloatArray, obstacles: ObstacleSet, settings: ServiceSettings) -> Nearest:
    """The obstacles that can limit the speed at ``position``: every one within the keep-out
    plus the braking distance from the top speed (what `approach_speed_limit` reads)."""
    limit = settings.max_speed_m_s
    braking_m = limit * settings.reaction_time_s + limit**2 / (2.0 * settings.max_accel_m_s2)
    return obstacles.query(position, settings.keep_out_m + braking_m)


def approach_speed_limit(near: Nearest, direction: FloatArray, settings: ServiceSettings) -> float:
    """The highest speed along ``direction`` from which the vehicle can still stop before the
    keep-out distance of every obstacle it approaches (v_n t + v_n^2 / 2a = d for the speed
    component v_n towards each one, t the autopilot's reaction time, of the obstacles ``near``,
    from `approached`): it shrinks with the distance to the obstacles ahead, while flying along
    a wall is not slowed by it."""
    a = settings.max_accel_m_s2
    limit = settings.max_speed_m_s
    if near.distances.shape[0] == 0:
        return limit
    closing = -(near.normals @ direction)  # speed fraction towards each obstacle
    approaching = closing > 1e-9
    if not approaching.any():
        return limit
    room_m = np.maximum(near.distances[approaching] - settings.keep_out_m, 0.0)
    at = a * settings.reaction_time_s
    allowed = (np.sqrt(at * at + 2.0 * a * room_m) - at) / closing[approaching]
    return float(min(limit, allowed.min()))


def _back_away(
    state: ServiceState,
    position: FloatArray,
    obstacles: ObstacleSet,
    nearest_m: float,
    goal: FloatArray | None,
    settings: ServiceSettings,
    name: State = "navigating",
    clear_to_m: float | None = None,
) -> tuple[Decision, ServiceState]:
    """An obstacle is inside the safety margin: move straight away from it before anything else
    (``name``: the state shown meanwhile, navigating with a goal, holding without one).
    ``clear_to_m``: the distance from the vehicle's centre to reach (default the keep-out)."""
    keep_out_m = settings.keep_out_m if clear_to_m is None else clear_to_m

    def hold(reason: str) -> tuple[Decision, ServiceState]:
        return _hold(state, "holding", reason, nearest_m, goal, settings, (position, None, None))

    near = obstacles.query(position, keep_out_m)
    if near.distances.shape[0] == 0:
        return hold("obstacle inside the safety margin")
    # Sum of the normals of everything inside the margin, weighted by how deep it is.
    depth = keep_out_m - near.distances
    away = (near.normals * depth[:, None]).sum(axis=0)
    norm = float(np.linalg.norm(away))
    if norm == 0.0:
        return hold("obstacle inside the safety margin, no way out")
    away = away / norm
    needed_m = keep_out_m - nearest_m + 0.1 * settings.safety_margin_m
    # Away from one obstacle may be towards another (a pinch between two): the move never comes
    # closer to any surface than the vehicle is now; a shorter one, else a hold.
    for fraction in (1.0, 0.5, 0.25):
        target = position + away * (needed_m * fraction)
        if obstacles.segment_clearance(position, target) >= nearest_m - 1e-9:
            break
    else:
        return hold("obstacle inside the safety margin, no way out")
    reason = f"backing away: obstacle {nearest_m:.2f} m from the vehicle centre"
    speed = min(settings.max_speed_m_s, 0.5)
    decision = Decision(
        name,
        reason,
        target,
        away * speed,
        state.hold_yaw_rad,
        "backing_away",
        nearest_m,
        goal,
    )
    return decision, replace(state, hold_point=None, state=name, reason=reason, carrot=None)


def _active_goal(
    state: ServiceState, position: FloatArray, settings: ServiceSettings
) -> tuple[ServiceState, FloatArray | None]:
    """The point flown to now: the takeoff point first, then the active waypoint in 3-D."""
    if state.takeoff_point is not None:
        return state, state.takeoff_point
    if state.index >= len(state.waypoints):
        return state, None
    if state.active_goal is not None:
        return state, state.active_goal
    wp = _resolved(state.waypoints[state.index], position, settings)
    return replace(state, active_goal=wp), wp


def _resolved(waypoint: FloatArray, position: FloatArray, settings: ServiceSettings) -> FloatArray:
    """A waypoint in 3-D: a 2-D one flies at the takeoff altitude (or the current one)."""
    if waypoint.shape[0] == 3:
        return waypoint
    z = -settings.takeoff_altitude_m if settings.takeoff_altitude_m else float(position[2])
    return np.array([waypoint[0], waypoint[1], z], dtype=np.float64)


def _advance(state: ServiceState) -> ServiceState:
    if state.takeoff_point is not None:
        return replace(
            state,
            takeoff_point=None,
            planner=PlannerState.initial(),
            carrot=None,
            replans=0,
            replan_from_m=math.inf,
            backoff_to_m=None,
        )
    return replace(
        state,
        index=state.index + 1,
        active_goal=None,
        planner=PlannerState.initial(),
        carrot=None,
        replans=0,
        replan_from_m=math.inf,
        backoff_to_m=None,
    )


def _yaw_hold(
    state: ServiceState, latch: tuple[FloatArray, FloatArray | None, float | None] | None
) -> float | None:
    if state.hold_yaw_rad is not None:
        return state.hold_yaw_rad
    return latch[2] if latch is not None else None


def _hold(
    state: ServiceState,
    name: State,
    reason: str,
    nearest_m: float,
    goal: FloatArray | None,
    settings: ServiceSettings,
    latch: tuple[FloatArray, FloatArray | None, float | None] | None,
) -> tuple[Decision, ServiceState]:
    """Hold at the latched stop point; latch one from fresh data (``latch``) if there is none."""
    if state.hold_point is None:
        if latch is None:
            return _nothing(state, name, reason)
        position, velocity, _ = latch
        state = replace(
            state,
            hold_point=stop_point(position, velocity, settings.max_accel_m_s2),
            hold_yaw_rad=_yaw_hold(state, latch),
        )
    assert state.hold_point is not None
    decision = Decision(
        name,
        reason,
        state.hold_point,
        None,
        state.hold_yaw_rad,
        state.last_planner_status,
        nearest_m,
        goal,
    )
    return decision, _settled(state, name, reason)


def _nothing(state: ServiceState, name: State, reason: str) -> tuple[Decision, ServiceState]:
    decision = Decision(name, reason, None, None, None, None, math.inf, None)
    return decision, _settled(state, name, reason)


def _settled(state: ServiceState, name: State, reason: str) -> ServiceState:
    """``state`` in ``name`` for ``reason``, with no carrot. A hold repeats every tick with the
    same state and reason: then it is the same object, not a copy."""
    if state.state == name and state.reason == reason and state.carrot is None:
        return state
    return replace(state, state=name, reason=reason, carrot=None)


def _fmt(point: FloatArray) -> str:
    return "[" + ", ".join(f"{float(v):.2f}" for v in point) + "]"
