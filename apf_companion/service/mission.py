"""The mission: goals and waypoints accepted or refused, cancel, the take-off point and the
bring-up failure, the active goal in 3-D and the advance to the next one.

Imports `settings` and `records` of the service package; never the tick, navigation or holds.
"""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np

from apf_companion.config import DEFAULT_GOAL_LIMITS, GoalLimits
from apf_companion.geometry import FloatArray, ObstacleSet
from apf_companion.planner import PlannerState
from apf_companion.service.records import ServiceState
from apf_companion.service.settings import ServiceSettings


def set_waypoints(
    state: ServiceState,
    waypoints: tuple[FloatArray, ...],
    obstacles: ObstacleSet,
    keep_out_m: float,
    at_start: bool = False,
    limits: GoalLimits = DEFAULT_GOAL_LIMITS,
    home: FloatArray | None = None,
    flat_altitude_m: float | None = None,
) -> tuple[ServiceState, str | None]:
    """Accept a new goal or waypoint list (replacing the old one), or refuse it with a reason.

    Every goal and waypoint, from the config, from Zenoh or a leg of the autopilot's mission,
    passes here. A waypoint lower than ``limits.min_altitude_m`` above ``home`` or farther than
    ``limits.max_distance_m`` from it (local NED; None: the local origin; a 2-D one judged at
    ``flat_altitude_m``, the altitude it is flown at), or inside an obstacle (closer than
    ``keep_out_m`` to a surface), refuses the whole command: the vehicle keeps what it was doing
    (holds, if it had no goal). ``at_start``: the mission loaded at start-up, flown only if the
    first look finds the vehicle on the ground (service/authority.py).
    """
    if not waypoints:
        return state, "no waypoints given"
    home_xyz = None if home is None else (float(home[0]), float(home[1]), float(home[2]))
    for i, wp in enumerate(waypoints):
        why = limits.violation([float(v) for v in wp], home_xyz, flat_altitude_m)
        if why is not None:
            return state, f"waypoint {i} {_fmt(wp)} {why}: refused"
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
        bring_up_failed=None,  # a new goal is a new try
        ended=None,
        handed_to_autopilot=False,
        await_first_look=at_start,
    )
    return _new_leg(new), None


def cancel(state: ServiceState) -> ServiceState:
    """Cancel the mission: hold where the vehicle can stop."""
    return replace(state, cancelled=True, hold_point=None)


def end_mission(state: ServiceState, why: str, to_autopilot: bool = False) -> ServiceState:
    """The mission is over (landed or disarmed after flying, or a start in the air): no
    waypoints, no take-off, ``why`` as the idle reason; nothing arms for it again.
    ``to_autopilot``: the service hands the vehicle to the autopilot's own mode (the mission's
    LAND), so the mode change that follows is ours, not a pilot's takeover."""
    return _new_leg(
        replace(
            state,
            waypoints=(),
            index=0,
            active_goal=None,
            takeoff_point=None,
            hold_point=None,
            ended=why,
            handed_to_autopilot=to_autopilot,
        )
    )


def request_takeoff(state: ServiceState, position: FloatArray, altitude_m: float) -> ServiceState:
    """Fly straight up to ``altitude_m`` above the local origin before the waypoints."""
    point = np.array([position[0], position[1], -altitude_m], dtype=np.float64)
    return _new_leg(replace(state, takeoff_point=point))


def bring_up_failed(state: ServiceState, why: str) -> ServiceState:
    """The vehicle could not be brought up (mode, arming, take-off): hold, saying why, until a
    new goal; the planned climb is dropped (the next try plans its own)."""
    return replace(state, bring_up_failed=why, takeoff_point=None, hold_point=None)


def takeoff_done(state: ServiceState) -> ServiceState:
    """The climb is over (reached, or the autopilot says so): the waypoints come next."""
    if state.takeoff_point is None:
        return state
    return _advance(state)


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
        return _new_leg(replace(state, takeoff_point=None))
    return _new_leg(replace(state, index=state.index + 1, active_goal=None))


def _new_leg(state: ServiceState) -> ServiceState:
    """A new leg (a new goal, the take-off, the next waypoint) plans afresh: a new planner
    state, no carrot, and the re-plan bookkeeping of "no safe step" cleared."""
    return replace(
        state,
        planner=PlannerState.initial(),
        carrot=None,
        replans=0,
        replan_from_m=math.inf,
        backoff_to_m=None,
    )


def _fmt(point: FloatArray) -> str:
    return "[" + ", ".join(f"{float(v):.2f}" for v in point) + "]"
