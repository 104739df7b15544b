"""The escape (ours, beyond the paper): after a stall, the walk along the line to the goal
(``direct`` mode) and boundary following (``follow`` mode) from Bug2's hit point, with the side
chosen by a look-ahead of the follower (or probe rays), Bug2's leave rule, loop detection and the
hand-back to the field; and the two entries callers use, `follow_from` and `restarted`.

Imports `params`, `field`, `state`, `safe` and `stall` of the package; never `step`, which calls
it.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from apf_companion.planner.field import Obstacles
from apf_companion.planner.params import FloatArray, PlannerParams
from apf_companion.planner.safe import (
    _clear,
    _follow_radius,
    _free_margin,
    _goal_line_free,
    _nearest,
    _reach,
    _rotate,
    _safe_step,
    _standoff,
)
from apf_companion.planner.stall import STALL_PROGRESS_STEPS
from apf_companion.planner.state import PlannerState, StepResult, _ResultFn

# Rays probed either side of the goal direction to choose the side to follow (degrees).
_PROBE_DEG = tuple(range(10, 181, 10))
# At a hit, boundary following is simulated this many steps on each side to choose the side.
_SIDE_LOOK_AHEAD_STEPS = 40
# A look-ahead that comes back this close (step lengths) to a point it passed has no way on.
_REVISIT_STEPS = 0.5
# Boundary following halves its standoff after each full loop down to this fraction of it.
_MIN_STANDOFF_FRACTION = 0.2
# Boundary following gives up (blocked) after this many steps of one escape; it also ends
# (blocked) when it comes back to its hit point without a way to the goal.
FOLLOW_MAX_STEPS = 4000
# An escape hands back to the field once it is g0 closer to the goal than where it stalled, so
# that the rest of the way is the smooth APF path and not a boundary hug around every obstacle
# (the minimum it left is then behind it: it was farther from the goal). After this many stalls
# the escape keeps the robot to the goal, so that two minima cannot trade it back and forth.
MAX_FIELD_RETURNS = 3


def _on_stall(
    x: FloatArray,
    g: FloatArray,
    obstacles: Obstacles,
    params: PlannerParams,
    state: PlannerState,
    near: Any,
    result: _ResultFn,
) -> StepResult:
    """A stall: hold (escape off, the paper's behaviour) or start the escape in ``direct`` mode,
    which walks the line to the goal and follows a boundary where the line is blocked."""
    events = state.stuck_events + (0 if state.stalled else 1)
    if not params.escape:
        new = state._replace(stuck_events=events, stalled=True)
        return result(x.copy(), np.zeros_like(x), "stalled", new, _nearest(near))
    rho_g = math.sqrt(float((g - x) @ (g - x)))
    new = state._replace(
        stuck_events=events,
        mode="direct",
        since_progress=0,
        window_steps=0,
        loops=0,
        escape_from_m=rho_g,
    )
    return _direct_step(x, g, obstacles, params, new, near, result)


def _look_ahead(params: PlannerParams, state: PlannerState) -> float:
    """How far the goal line must be free to leave a boundary: the follow radius, or after a
    loop round it (another obstacle near the goal line kept the wider check from passing) just
    past the standoff, so the escape leaves and meets that obstacle as a boundary of its own."""
    if state.loops == 0:
        return _follow_radius(params)
    return state.follow_standoff_m + 2.0 * params.step


def _direct_step(
    x: FloatArray,
    g: FloatArray,
    obstacles: Obstacles,
    params: PlannerParams,
    state: PlannerState,
    near: Any,
    result: _ResultFn,
) -> StepResult:
    """Escape, motion to the goal: a straight step to the goal while it keeps the standoff (or
    the whole line to the goal is free); else boundary following starts here (Bug2's hit)."""
    offset = g - x
    rho_g = math.sqrt(float(offset @ offset))
    heading = offset / rho_g
    length = min(params.step, rho_g)
    target = x + length * heading
    standoff = _standoff(params)
    # ``near`` lists every surface within at least the step's reach (see _safe_step's bound).
    free_m = float(near.distances.min()) if len(near.distances) else _reach(params)
    clr = free_m - length
    if clr < standoff:
        clr = obstacles.segment_clearance(x, target)
    ahead = _look_ahead(params, state)
    if _clear(clr, params) and (
        clr >= standoff or _goal_line_free(x, g, rho_g, obstacles, params, ahead)
    ):
        new = state._replace(steps=state.steps + 1, last_heading=tuple(heading.tolist()))
        if state.stuck_events <= MAX_FIELD_RETURNS and rho_g - length < state.escape_from_m - (
            params.g0
        ):
            # Past the minimum: back to the field, with fresh stall detection.
            new = new._replace(
                mode="field",
                best_distance_m=rho_g - length,
                since_progress=0,
                window_anchor=tuple(target.tolist()),
                window_steps=0,
                hit_point=None,
                loops=0,
                escape_from_m=math.inf,
            )
            return result(target, heading, "moving", new, clr)
        return result(target, heading, "escaping", new, clr)
    near_follow = obstacles.query(x, _follow_radius(params))
    if not len(near_follow.distances):
        return result(x.copy(), heading, "blocked", state, clr)
    normal = near_follow.normals[int(np.argmin(near_follow.distances))]
    tangent = np.zeros_like(x)
    tangent[0], tangent[1] = -normal[1], normal[0]
    new = _hit(state, x, rho_g, near_follow, params)
    # Follow the side whose way round is shorter, by a look-ahead of the follower itself (see
    # _look_ahead_side); when that ties (a symmetric wall), the side whose probe ray opens nearer
    # the goal (see _probe_side); when neither ray opens within the follow radius, the side that
    # turns less away from the goal, an exact tie going left (deterministic).
    side = _look_ahead_side(x, g, obstacles, params, new, near_follow, result)
    if not side:
        side = _probe_side(x, g, heading, obstacles, params)
    if not side:
        side = 1 if float(tangent @ heading) >= 0.0 else -1
    new = new._replace(follow_side=side)
    return _follow_step(x, g, obstacles, params, new, near_follow, result, leave=False)


def _hit(
    state: PlannerState, x: FloatArray, rho_g: float, near_follow: Any, params: PlannerParams
) -> PlannerState:
    """Boundary following starts at ``x`` (Bug2's hit point), ``rho_g`` from the goal."""
    return state._replace(
        mode="follow",
        hit_point=tuple(x.tolist()),
        hit_distance_m=rho_g,
        hit_clearance_m=float(near_follow.distances.min()),
        loops=0,
        follow_steps=0,
        left_hit=False,
        follow_standoff_m=_standoff(params),
    )


def follow_from(
    position: FloatArray,
    goal: FloatArray,
    obstacles: Obstacles,
    params: PlannerParams,
    side: int,
) -> PlannerState | None:
    """A fresh escape that follows the nearest boundary from ``position`` on ``side`` (1 or -1,
    as ``follow_side``), whatever side the look-ahead would choose: the way round the other end
    for a caller whose first way failed. None when no boundary is within the follow radius."""
    x = np.asarray(position, dtype=np.float64)
    offset = np.asarray(goal, dtype=np.float64) - x
    near_follow = obstacles.query(x, _follow_radius(params))
    if not len(near_follow.distances):
        return None
    rho_g = math.sqrt(float(offset @ offset))
    start = PlannerState.initial()._replace(stuck_events=1, escape_from_m=rho_g)
    return _hit(start, x, rho_g, near_follow, params)._replace(follow_side=side)


def restarted(state: PlannerState) -> PlannerState:
    """``state`` for a walker moved to a new point by its caller (a carrot restarted at the
    vehicle): a boundary follower's loop detection starts afresh, so that the jump, which may
    land next to the hit point, is not read as a loop round the obstacle (each such loop halves
    the standoff, and the second ends the escape as blocked)."""
    if state.mode != "follow" or not state.left_hit:
        return state
    return state._replace(left_hit=False)


def _look_ahead_side(
    x: FloatArray,
    g: FloatArray,
    obstacles: Obstacles,
    params: PlannerParams,
    hit: PlannerState,
    near: Any,
    result: _ResultFn,
) -> int:
    """The side to follow from a hit (1 or -1, as ``follow_side``), or 0 on a tie.

    Each side's follow is simulated with the follower's own step (pure, at most
    _SIDE_LOOK_AHEAD_STEPS steps) until Bug2's leave rule would let it go; its cost is the path so
    far plus the straight distance left to the goal, a lower bound on the way round that side.
    The cheaper side wins. Rays from the hit (_probe_side) cross a gap in a wall at a slant and
    rarely count it as open, so alone they choose the way round the wall's far end about as often
    as the gap (campaign gap worlds flown offline at the daemon's planning radius 0.75: median
    path ratio 1.64 with the rays alone, 1.23 with this look-ahead).
    """
    costs = []
    bound = math.inf  # the second side stops once its lower bound exceeds the first side's cost
    for side in (1, -1):
        cost = _follow_cost(
            x, g, obstacles, params, hit._replace(follow_side=side), near, result, bound
        )
        costs.append(cost)
        bound = min(bound, cost)
    if costs[0] == costs[1]:
        return 0
    return 1 if costs[0] < costs[1] else -1


def _follow_cost(
    x: FloatArray,
    g: FloatArray,
    obstacles: Obstacles,
    params: PlannerParams,
    state: PlannerState,
    near: Any,
    result: _ResultFn,
    bound: float,
) -> float:
    """The look-ahead of one side (see _look_ahead_side): path length plus the distance left, at
    the first point where the follower would leave or after the last step; infinite when the
    follow is blocked, comes back to where it was (it is caught between two surfaces, or has
    gone round a small obstacle) or its lower bound passes ``bound``."""
    position = x
    path_m = 0.0
    visited = np.empty((_SIDE_LOOK_AHEAD_STEPS + 1, len(x)))
    visited[0] = x
    for index in range(_SIDE_LOOK_AHEAD_STEPS + 1):
        offset = g - position
        rho_g = math.sqrt(float(offset @ offset))
        if path_m + rho_g > bound:
            return math.inf
        if index == _SIDE_LOOK_AHEAD_STEPS:
            break
        if index > 0 and _may_leave(position, g, rho_g, obstacles, params, state):
            break
        out = _follow_step(position, g, obstacles, params, state, near, result, leave=False)
        if out.status != "escaping":
            return math.inf
        moved = out.setpoint - position
        path_m += math.sqrt(float(moved @ moved))
        position, state = out.setpoint, out.state
        visited[index + 1] = position
        if index > 0:
            back = np.linalg.norm(visited[:index] - position, axis=1)
            if float(back.min()) < _REVISIT_STEPS * params.step:
                return math.inf
    return path_m + rho_g


def _probe_side(
    x: FloatArray, g: FloatArray, heading: FloatArray, obstacles: Obstacles, params: PlannerParams
) -> int:
    """The side to follow from a hit (1 or -1, as ``follow_side``), or 0 when neither opens.

    Tangent Bug's choice with a range sensor of the follow radius: on each side, the first ray
    turned from the goal direction (in _PROBE_DEG steps) that is free as far as that radius
    (the margin of _goal_line_free) ends at a point round the obstacle's edge as seen from here;
    the side whose point is nearer the goal is the shorter way round. The nearest-surface
    tangent alone picks the side of the local slope, which at a wall met off its middle is
    often the long way (campaign: that choice was about half of the escape's excess).
    """
    radius = _follow_radius(params)
    needed = _free_margin(params)
    best: tuple[float, int] | None = None
    for side in (1, -1):
        for degrees in _PROBE_DEG:
            # follow_side 1 turns the tangent counter-clockwise from the outward normal, which
            # with the obstacle ahead is a clockwise turn from the goal direction.
            direction = _rotate(heading, math.radians(-side * degrees))
            end = x + radius * direction
            if obstacles.segment_clear(x, end, needed):
                rest = g - end
                left_m = math.sqrt(float(rest @ rest))
                if best is None or left_m < best[0]:  # a tie keeps side 1 (deterministic)
                    best = (left_m, side)
                break
    return 0 if best is None else best[1]


def _may_leave(
    x: FloatArray,
    g: FloatArray,
    rho_g: float,
    obstacles: Obstacles,
    params: PlannerParams,
    state: PlannerState,
) -> bool:
    """Bug2's leave rule while following: closer to the goal than the hit point (by the stall
    progress), and the goal direction free as far as the leave look-ahead."""
    if rho_g >= state.hit_distance_m - STALL_PROGRESS_STEPS * params.step:
        return False
    return _goal_line_free(x, g, rho_g, obstacles, params, _look_ahead(params, state))


def _follow_step(
    x: FloatArray,
    g: FloatArray,
    obstacles: Obstacles,
    params: PlannerParams,
    state: PlannerState,
    near: Any,
    result: _ResultFn,
    leave: bool = True,
) -> StepResult:
    """Escape, boundary following at the standoff, keeping the obstacle on one side; leaves by
    Bug2's rule (closer to the goal than the hit point, and the goal direction free)."""
    offset = g - x
    rho_g = math.sqrt(float(offset @ offset))
    radius = _follow_radius(params)
    rr = params.robot_radius_m
    if leave and _may_leave(x, g, rho_g, obstacles, params, state):
        return _direct_step(x, g, obstacles, params, state._replace(mode="direct"), near, result)
    near = obstacles.query(x, radius)
    if not len(near.distances):
        # The boundary fell out of reach (it cannot at the standoff); walk to the goal again.
        return _direct_step(x, g, obstacles, params, state._replace(mode="direct"), near, result)
    if state.hit_point is not None and state.follow_steps > 0:
        back = np.asarray(state.hit_point) - x
        back_m = math.sqrt(float(back @ back))
        # The hit point lies off the followed path: met at hit_clearance_m from the surface, the
        # path keeps the standoff. A loop has come back when it passes the hit point within
        # that difference (plus two steps), after having been two steps farther than that.
        return_m = abs(state.follow_standoff_m - state.hit_clearance_m) + 2.0 * params.step
        away = state.left_hit or back_m > return_m + 2.0 * params.step
        if state.left_hit and back_m < return_m:
            # Around the whole obstacle without a way to the goal. A closer standoff may find the
            # narrow passages the wider one went round (S1's ring), and the leave rule looks
            # less far ahead (another obstacle near the goal line kept it from leaving); after
            # that, no safe route.
            closer = rr + 0.5 * (state.follow_standoff_m - rr)
            if closer - rr < _MIN_STANDOFF_FRACTION * (_standoff(params) - rr):
                return result(x.copy(), np.zeros_like(x), "blocked", state, _nearest(near))
            away = False
            state = state._replace(follow_standoff_m=closer, follow_steps=0, loops=state.loops + 1)
        state = state._replace(left_hit=away)
    if state.follow_steps >= FOLLOW_MAX_STEPS:
        return result(x.copy(), np.zeros_like(x), "blocked", state, _nearest(near))
    index = int(np.argmin(near.distances))
    normal = near.normals[index]
    distance = float(near.distances[index])
    tangent = np.zeros_like(x)
    side = state.follow_side
    tangent[0], tangent[1] = -side * normal[1], side * normal[0]
    # Steer back to the standoff: towards the surface when farther, away when closer.
    pull = max(-1.0, min(1.0, (distance - state.follow_standoff_m) / params.step))
    heading = tangent - pull * normal
    heading /= math.sqrt(float(heading @ heading))
    found = _safe_step(x, heading, params.step, obstacles, params, turn_sign=side, free_m=distance)
    if found is None:
        return result(x.copy(), heading, "blocked", state, _nearest(near))
    target, direction, clr = found
    new = state._replace(
        steps=state.steps + 1,
        follow_steps=state.follow_steps + 1,
        last_heading=tuple(direction.tolist()),
    )
    return result(target, direction, "escaping", new, clr)
