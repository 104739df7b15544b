"""Offline planner runs on a scenario (`apf-companion simulate`): the path, its figures, a trace.

Owns the loop that calls `planner.plan_step` from the start until the goal is reached, the planner
stalls or is blocked, or ``max_steps`` runs out, and what is measured on the way (path length, the
smallest clearance along every step, collisions judged with ``robot_radius``). Pure: no files, no
clock; `write_trace` is the one function that writes (the CSV of docs/interfaces.md).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

import numpy as np

from apf_companion.geometry import FloatArray, ObstacleSet
from apf_companion.planner import PlannerKind, PlannerParams, PlannerState, plan_step
from apf_companion.route import RouteKeeper, aim, default_cell_m, ease_clearance_m, keep, lead_m
from apf_companion.scenario import Scenario

# Subtracted from the carried lower bound on clearance at each step (see `run`): far more than the
# rounding of a distance or of the bound, far less than anything a clearance figure resolves.
_LIPSCHITZ_SLACK_M = 1e-9


@dataclass(frozen=True, eq=False)
class SimResult:
    """One run: the outcome, the figures of docs/interfaces.md, and one trace row per position.

    ``positions`` is (N + 1, d): the start, then the position after each of the N ``steps``;
    ``f_att``, ``f_rep`` (force magnitudes), ``u_att``, ``u_rep`` (energies) and ``statuses`` are
    the planner's at each of those positions.
    """

    scenario: str
    planner: PlannerKind
    status: str
    reached: bool
    steps: int
    path_length: float
    min_clearance: float
    collided: bool
    stuck_events: int
    final_distance: float
    positions: FloatArray
    f_att: FloatArray
    f_rep: FloatArray
    u_att: FloatArray
    u_rep: FloatArray
    statuses: tuple[str, ...]
    # The global route (planner.route on): its corner points (K, d) from the start to the goal,
    # or None (route off, or no route: ``route_note`` says why).
    route: FloatArray | None = None
    route_length_m: float | None = None
    route_note: str | None = None

    def summary(self) -> dict[str, Any]:
        """The ``--json`` object (docs/interfaces.md, plus ``status``); inf clearance is null."""
        return {
            "scenario": self.scenario,
            "planner": self.planner,
            "reached": self.reached,
            "steps": self.steps,
            "path_length": self.path_length,
            "min_clearance": self.min_clearance if math.isfinite(self.min_clearance) else None,
            "collided": self.collided,
            "stuck_events": self.stuck_events,
            "final_distance": self.final_distance,
            "status": self.status,
            "route": self._route_summary(),
        }

    def _route_summary(self) -> dict[str, Any] | None:
        if self.route is None:
            return None if self.route_note is None else {"note": self.route_note}
        return {
            "length_m": self.route_length_m,
            "waypoints": self.route.tolist(),
            "note": self.route_note,
        }


def build_obstacles(scenario: Scenario) -> ObstacleSet:
    """The scenario's obstacle snapshot, indexed on cells of the planner's g0."""
    return ObstacleSet.build(list(scenario.obstacles), cell_size_m=scenario.planner.g0)


def run(
    scenario: Scenario, kind: PlannerKind | None = None, obstacles: ObstacleSet | None = None
) -> SimResult:
    """Fly ``scenario`` with its planner (or ``kind``); ``obstacles`` reuses a built snapshot."""
    params = scenario.planner if kind is None else replace(scenario.planner, kind=kind)
    world = build_obstacles(scenario) if obstacles is None else obstacles
    goal = np.asarray(scenario.goal, dtype=np.float64)
    position = np.asarray(scenario.start, dtype=np.float64)
    state = PlannerState.initial()
    positions = [position]
    f_att: list[float] = []
    f_rep: list[float] = []
    u_att: list[float] = []
    u_rep: list[float] = []
    statuses: list[str] = []
    path_length = 0.0
    min_clearance = world.distance(position)
    # A lower bound on the signed distance at `position`. The distance is 1-Lipschitz, so every
    # point of a step of length l keeps at least floor - l: while that is no less than the
    # smallest clearance so far, the step cannot lower it and is not measured (the minimum is
    # the same float it would be; most steps of a walk pass farther than its closest pass).
    floor = min_clearance
    status = "moving"
    steps = 0
    keeper: RouteKeeper | None = None
    aim_at = goal
    corner_params = params
    if params.route:
        keeper = keep(
            None,
            position,
            goal,
            world,
            params.robot_radius_m,
            0.0,
            default_cell_m(params.g0),
            ease_m=ease_clearance_m(params.robot_radius_m, params.g0),
        )
        if keeper.planned.enclosed:
            return _enclosed(scenario, params.kind, position, goal, world, keeper)
        corner_params = corner_planner(params)
        # A corner is passed within a step of it, or once the next is in sight with the
        # shortcut's clearance: the walker then flies the leg beyond straight.
        arrive_m = params.step
        sight_m = corner_params.goal_line_clearance_m or params.robot_radius_m
    while True:
        if keeper is not None:
            renewals = keeper.renewals
            aim_at, keeper = aim(keeper, position, world, sight_m, arrive_m, lead_m(params.g0))
            if keeper.renewals != renewals:
                # A new sub-goal: the stall window's progress was measured to the old one.
                state = PlannerState.initial()._replace(
                    stuck_events=state.stuck_events, last_heading=state.last_heading
                )
        at_corner = keeper is not None and aim_at is not keeper.goal
        result = plan_step(position, aim_at, world, corner_params if at_corner else params, state)
        # What np.linalg.norm computes for a float vector (the root of x.dot(x)), to the bit,
        # without its dispatch (which costs more than the product here).
        f_att.append(math.sqrt(result.f_att.dot(result.f_att)))
        f_rep.append(math.sqrt(result.f_rep.dot(result.f_rep)))
        u_att.append(result.u_att)
        u_rep.append(result.u_rep)
        status = result.status
        if at_corner and status == "reached":
            status = "moving"  # a corner of the route, not the goal: walk on to the next
        statuses.append(status)
        moved = result.setpoint - position
        length = math.sqrt(moved @ moved)
        at_goal = status == "reached" and length == 0.0
        if at_goal or status in ("stalled", "blocked") or steps >= params.max_steps:
            break
        if length > 0.0:
            floor -= length + _LIPSCHITZ_SLACK_M
            if floor < min_clearance:
                # Judged on the obstacles themselves, not on what the planner reported.
                clearance = world.segment_clearance(position, result.setpoint)
                min_clearance = min(min_clearance, clearance)
                floor = clearance
        path_length += length
        position = result.setpoint
        state = result.state
        positions.append(position)
        steps += 1
    offset = goal - position
    final_distance = float(np.sqrt(offset @ offset))
    return SimResult(
        scenario=scenario.name,
        planner=params.kind,
        status=status,
        reached=final_distance <= params.tolerance and status == "reached",
        steps=steps,
        path_length=path_length,
        min_clearance=float(min_clearance),
        collided=bool(min_clearance < scenario.robot_radius),
        stuck_events=result.state.stuck_events,
        final_distance=final_distance,
        positions=np.asarray(positions),
        f_att=np.asarray(f_att),
        f_rep=np.asarray(f_rep),
        u_att=np.asarray(u_att),
        u_rep=np.asarray(u_rep),
        statuses=tuple(statuses),
        **_route_fields(keeper),
    )


def corner_planner(params: PlannerParams) -> PlannerParams:
    """The planner's parameters while its goal is one of the route's corners: the goal-line
    shortcut asks of the line to it the route's own clearance (the keep-out and a quarter cell),
    which the route checked on every leg, so the walker flies a free leg straight."""
    clearance = params.robot_radius_m + 0.25 * default_cell_m(params.g0)
    return replace(params, goal_line_clearance_m=clearance)


def _route_fields(keeper: RouteKeeper | None) -> dict[str, Any]:
    if keeper is None:
        return {}
    route = keeper.route
    if route is None:
        return {"route_note": keeper.planned.reason}
    return {"route": route.points, "route_length_m": route.length_m}


def _enclosed(
    scenario: Scenario,
    kind: PlannerKind,
    position: FloatArray,
    goal: FloatArray,
    world: ObstacleSet,
    keeper: RouteKeeper,
) -> SimResult:
    """A goal no route reaches: no step is taken (the daemon holds likewise)."""
    offset = goal - position
    clearance = float(world.distance(position))
    empty = np.zeros(0)
    return SimResult(
        scenario=scenario.name,
        planner=kind,
        status="enclosed",
        reached=False,
        steps=0,
        path_length=0.0,
        min_clearance=clearance,
        collided=bool(clearance < scenario.robot_radius),
        stuck_events=0,
        final_distance=float(np.sqrt(offset @ offset)),
        positions=position[None, :].copy(),
        f_att=empty,
        f_rep=empty,
        u_att=empty,
        u_rep=empty,
        statuses=(),
        **_route_fields(keeper),
    )


def write_trace(result: SimResult, path: Path) -> None:
    """The CSV trace: ``step,x,y[,z],f_att,f_rep,u_att,u_rep,status``, one row per position."""
    import csv  # only here: a run without --trace writes nothing

    dim = result.positions.shape[1]
    axes = ["x", "y", "z"][:dim]
    with path.open("w", newline="", encoding="utf-8") as handle:
        writer = csv.writer(handle)
        writer.writerow(["step", *axes, "f_att", "f_rep", "u_att", "u_rep", "status"])
        for i, point in enumerate(result.positions):
            writer.writerow(
                [
                    i,
                    *(repr(float(c)) for c in point),
                    repr(float(result.f_att[i])),
                    repr(float(result.f_rep[i])),
                    repr(float(result.u_att[i])),
                    repr(float(result.u_rep[i])),
                    result.statuses[i],
                ]
            )
