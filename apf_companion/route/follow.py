"""Keeping a route while the map changes, and the sub-goal it hands the APF (pure, time a
parameter): `RouteKeeper`, `keep`, `ask` / `accept`, `aim`.

When to plan (Nav2's rule: a global planner replans at a bounded rate or when its path is
blocked):

- a new goal, or no plan yet: at once;
- a new map (another snapshot object) on which the rest of the route (from the point it aims at
  on) no longer keeps the keep-out: at once, the map checked at most once per
  ``BLOCKED_CHECK_S`` (a moving sensor makes a new map every tick: checking the whole route on
  each cost a tenth of a lidar's CPU, for a route the APF does not need to stay safe);
- a new map otherwise, or no route on the last map: at most once per ``period_s`` (a map that
  opened a shorter way is taken up within a period; a route that stays clear is not redone every
  tick of a moving sensor's feed).

Away from the tick (`ask`, `accept`): the same rules ask for a plan (a `RouteRequest`, one in
flight for a goal at a time) instead of making it, and a plan that comes (`RouteResult`) is
judged on the map in force when it comes: discarded when made for another goal, older than the
route in force, or blocked on that map.

The sub-goal (`aim`): the route's next corner, or a later one as soon as it is in sight from the
walker with the keep-out kept (one segment check per call at the most, and a corner within
``arrive_m`` counts as passed). The APF still does all the avoiding; the corner only tells it
which way round.

Imports `plan` of the package; of apf_companion `geometry`.
"""

from __future__ import annotations

import itertools
import math
from dataclasses import dataclass, replace

import numpy as np

from apf_companion.geometry import FloatArray, ObstacleSet
from apf_companion.route.plan import MAX_CELL_M, Planned, Route, plan_route
from apf_companion.route.raster import fence_clear

# The least time between two plans that no blocked route asks for, s.
REPLAN_PERIOD_S = 1.0
# The least time between two checks of the route on new maps (its legs against the keep-out), s:
# a route blocked by a new wall is replanned within this, while the APF steers on every map.
BLOCKED_CHECK_S = 0.2
# The APF's memory is renewed when its sliding sub-goal has moved this far along a leg, m.
RENEW_M = 1.0


@dataclass(frozen=True, eq=False)
class RouteKeeper:
    """The route in force and what it was planned on: the goal, the map (the snapshot object),
    the time, the corner aimed at (an index into ``planned.route.points``)."""

    goal: FloatArray
    planned: Planned
    planned_on: ObstacleSet
    planned_at: float
    checked_on: ObstacleSet  # the last map the route was found clear on
    target: int = 1
    plans: int = 1
    # How far along the aimed corner's leg the sub-goal was when the APF's memory was last
    # renewed (m), and how often it has been renewed: the caller renews it when this changes.
    renewed_at_m: float = 0.0
    renewals: int = 0
    seq: int = 0  # the number of the request it was made for (`ask`; 0: planned in the tick)
    checked_at: float = -math.inf  # when ``checked_on`` was checked (or planned on)

    @property
    def route(self) -> Route | None:
        return self.planned.route

    def age_s(self, now: float) -> float:
        return max(now - self.planned_at, 0.0)

    def remaining_m(self, position: FloatArray) -> float:
        """The route's length from ``position`` through the corner aimed at to the goal."""
        route = self.planned.route
        if route is None:
            return math.inf
        pts = route.points[self.target :]
        first = float(np.linalg.norm(pts[0] - position))
        return first + float(np.linalg.norm(np.diff(pts, axis=0), axis=1).sum())


def lead_m(g0_m: float) -> float:
    """How far ahead of the walker the sub-goal slides along a leg: twice the APF's influence
    distance, so a wall within its reach repels as the walker nears the sub-goal, not the goal."""
    return 2.0 * g0_m


def _plan(
    position: FloatArray,
    goal: FloatArray,
    obstacles: ObstacleSet,
    keep_out_m: float,
    cell_m: float,
    ease_m: float,
    now: float,
    plans: int,
    fence: FloatArray | None = None,
) -> RouteKeeper:
    planned = plan_route(position, goal, obstacles, keep_out_m, cell_m, ease_m, fence)
    return RouteKeeper(
        goal.copy(), planned, obstacles, now, obstacles, 1, plans + 1, checked_at=now
    )


def _blocked(keeper: RouteKeeper, obstacles: ObstacleSet, keep_out_m: float) -> bool:
    route = keeper.planned.route
    if route is None:
        return False
    # The legs from the corner passed last on: the walker's own line to its corner bends round
    # what the APF avoids, and is no sign of a new wall.
    pts = route.points[keeper.target - 1 :]
    return not all(obstacles.segment_clear(a, b, keep_out_m) for a, b in itertools.pairwise(pts))


def why_plan(
    keeper: RouteKeeper | None,
    goal: FloatArray,
    obstacles: ObstacleSet,
    keep_out_m: float,
    now: float,
    period_s: float = REPLAN_PERIOD_S,
) -> str | None:
    """Why the route should be planned again on this map, by the rules of the module: ``goal``
    (a new goal or no plan yet), ``due`` (a new map, a period after the last plan), ``blocked``
    (a new map on which the rest of the route breaks the keep-out, looked at once
    ``BLOCKED_CHECK_S`` after the last look: `_checked` says when one was), or None."""
    if keeper is None or not np.array_equal(keeper.goal, goal):
        return "goal"
    if obstacles is keeper.planned_on or obstacles is keeper.checked_on:
        return None
    if now - keeper.planned_at >= period_s:
        return "due"
    if now - keeper.checked_at < BLOCKED_CHECK_S:
        return None  # looked at a map moments ago: this one waits (not marked checked)
    if _blocked(keeper, obstacles, keep_out_m):
        return "blocked"
    return None


def keep(
    keeper: RouteKeeper | None,
    position: FloatArray,
    goal: FloatArray,
    obstacles: ObstacleSet,
    keep_out_m: float,
    now: float,
    cell_m: float = MAX_CELL_M,
    period_s: float = REPLAN_PERIOD_S,
    ease_m: float = 0.0,
    fence: FloatArray | None = None,
) -> RouteKeeper:
    """The route for this tick: the one in force, or a new plan by the rules of the module
    (``cell_m``, ``ease_m`` and ``fence`` as `plan_route` takes them)."""
    plans = 0 if keeper is None else keeper.plans
    if why_plan(keeper, goal, obstacles, keep_out_m, now, period_s) is not None:
        return _plan(position, goal, obstacles, keep_out_m, cell_m, ease_m, now, plans, fence)
    assert keeper is not None
    return _checked(keeper, obstacles, now)


def _checked(keeper: RouteKeeper, obstacles: ObstacleSet, now: float) -> RouteKeeper:
    """``keeper`` after `why_plan` found no reason to plan on ``obstacles``: marked checked on
    that map if it was looked at (a new map, a check due), else itself."""
    if obstacles is keeper.planned_on or obstacles is keeper.checked_on:
        return keeper
    if now - keeper.checked_at < BLOCKED_CHECK_S:
        return keeper
    return replace(keeper, checked_on=obstacles, checked_at=now)


@dataclass(frozen=True, eq=False)
class RouteRequest:
    """One plan asked for, to be made away from the tick (the daemon's route thread): what
    `plan_route` takes, the map (the snapshot object) it is to be made on, when it was asked
    (the tick's clock) and its number (the newest request has the highest)."""

    seq: int
    start: FloatArray
    goal: FloatArray
    obstacles: ObstacleSet
    asked_at: float
    keep_out_m: float
    cell_m: float = MAX_CELL_M
    ease_m: float = 0.0
    fence: FloatArray | None = None  # the geofence's polygon (K, 2)


@dataclass(frozen=True, eq=False)
class RouteResult:
    """A plan made for a request."""

    request: RouteRequest
    planned: Planned


def plan_for(request: RouteRequest) -> RouteResult:
    """The plan a request asks for (what the route thread runs)."""
    r = request
    planned = plan_route(r.start, r.goal, r.obstacles, r.keep_out_m, r.cell_m, r.ease_m, r.fence)
    return RouteResult(request, planned)


def ask(
    keeper: RouteKeeper | None,
    asked: RouteRequest | None,
    position: FloatArray,
    goal: FloatArray,
    obstacles: ObstacleSet,
    keep_out_m: float,
    now: float,
    cell_m: float = MAX_CELL_M,
    period_s: float = REPLAN_PERIOD_S,
    ease_m: float = 0.0,
    last_seq: int = 0,
    fence: FloatArray | None = None,
) -> tuple[RouteKeeper | None, RouteRequest | None]:
    """`keep`'s rules without the plan: the keeper flown this tick (None when it is another
    goal's: the APF flies to the goal itself until the new route comes) and the request in
    flight, a new one (a higher ``seq``) when a plan is wanted. ``asked`` is the request in
    flight (asked, its result not yet taken), None if there is none; ``last_seq`` the number
    of the last request made (a new one is numbered above it, above ``asked`` and the keeper).

    One request is in flight at a time for one goal: a wanted plan waits for the result in
    flight, which `accept` judges on the map of its arrival (so a newer map that blocks it has
    it discarded and planned again). A new goal asks at once, superseding the request in
    flight: its result, for another goal, is discarded."""
    flying = keeper if keeper is not None and np.array_equal(keeper.goal, goal) else None
    why = why_plan(flying, goal, obstacles, keep_out_m, now, period_s)
    if why is None:
        assert flying is not None
        return _checked(flying, obstacles, now), asked
    if asked is not None and np.array_equal(asked.goal, goal):
        return flying, asked  # planned already: its result is judged when it comes
    seq = max(last_seq, 0 if asked is None else asked.seq, 0 if keeper is None else keeper.seq)
    seq += 1
    request = RouteRequest(
        seq, position.copy(), goal.copy(), obstacles, now, keep_out_m, cell_m, ease_m, fence
    )
    return flying, request


def accept(
    keeper: RouteKeeper | None,
    result: RouteResult,
    goal: FloatArray,
    obstacles: ObstacleSet,
    keep_out_m: float,
) -> tuple[RouteKeeper | None, str | None]:
    """The keeper a result arriving now makes (its corner the first), or None with why it is
    discarded: made for another goal than the one in force; older than the route in force
    (a lower request number); or a route that the map in force (``obstacles``, newer than the
    one it was made on) shows blocked. A verdict without a route (enclosed, no route) is taken
    as it is: the next period plans again on the newer map."""
    request = result.request
    if not np.array_equal(request.goal, goal):
        return None, "made for another goal"
    if keeper is not None and np.array_equal(keeper.goal, goal) and request.seq <= keeper.seq:
        return None, "older than the route in force"
    plans = 0 if keeper is None else keeper.plans
    made = RouteKeeper(
        request.goal, result.planned, request.obstacles, request.asked_at, obstacles, 1, plans + 1
    )
    # checked on the map in force below (its arrival's time unknown here: the ask's, earlier)
    made = replace(made, seq=request.seq, checked_at=request.asked_at)
    if obstacles is not request.obstacles and _blocked(made, obstacles, keep_out_m):
        return None, "blocked on a newer map"
    return made, None


def aim(
    keeper: RouteKeeper,
    walker: FloatArray,
    obstacles: ObstacleSet,
    keep_out_m: float,
    arrive_m: float,
    ahead_m: float | None = None,
    fence: FloatArray | None = None,
) -> tuple[FloatArray, RouteKeeper]:
    """The sub-goal for a walker at ``walker`` and the keeper with its corner moved on: the
    corner aimed at, or the next one once it is in sight (or the aimed one within ``arrive_m``).
    Without a route, the goal.

    With ``ahead_m`` the sub-goal is at most that far along the aimed corner's leg beyond the
    walker's foot on it (the corner itself when nearer). The modified APF's repulsion grows
    with the square of the distance to its goal: a door on the way to a corner 11 m off repels
    the walker 30 times as hard as one 2 m off, and it stalls in front of it. The keeper's
    ``renewals`` count goes up when the corner moves on or the sub-goal has slid ``RENEW_M``:
    the caller renews the APF's memory then (its stall window measures progress to a fixed
    point; a walker stuck in place does not slide the sub-goal, so its stall is still seen)."""
    route = keeper.planned.route
    if route is None:
        return keeper.goal, keeper
    last = route.points.shape[0] - 1
    target = keeper.target
    while target < last:
        here = route.points[target]
        offset = here - walker
        if float(offset @ offset) <= arrive_m * arrive_m:
            target += 1
            continue
        ahead = route.points[target + 1]
        if obstacles.segment_clear(walker, ahead, keep_out_m) and fence_clear(walker, ahead, fence):
            target += 1
        break
    pts = route.points
    if ahead_m is None or last == 1:
        # No sliding on the straight line to the goal: the APF flies it as without a route.
        if target != keeper.target:
            keeper = replace(keeper, target=target, renewals=keeper.renewals + 1)
        point = keeper.goal if target >= last else pts[target]
        return point, keeper
    # The point ahead_m beyond the walker's foot on the aimed corner's leg, at most the corner.
    a, b = pts[target - 1], pts[target]
    leg = b - a
    length = math.sqrt(float(leg @ leg))
    foot = 0.0 if length == 0.0 else min(max(float((walker - a) @ leg) / length, 0.0), length)
    along = foot + ahead_m
    renewed = keeper.renewed_at_m
    renewals = keeper.renewals
    if target != keeper.target or foot - renewed >= RENEW_M:
        renewed = foot
        renewals += 1
    if target != keeper.target or renewals != keeper.renewals:
        keeper = replace(keeper, target=target, renewed_at_m=renewed, renewals=renewals)
    if along >= length:
        return (keeper.goal if target >= last else pts[target]), keeper
    return a + (along / length) * leg, keeper
