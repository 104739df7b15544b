"""The global route in the service (issue 23): the route kept for this tick over the fused map,
the hold when the goal is enclosed, and the sub-goal the carrot walks to.

The route package does the work (`route.keep`, `route.aim`), as it does for `simulate`; this
module only ties it to the service: the vehicle's position to plan from, the planner's keep-out
(its robot radius: the vehicle's radius plus the tracking allowance), the geofence's polygon
and the tick's clock. With `ServiceSettings.route_thread` (the daemon) the tick plans nothing:
it takes the plan handed in (`route_arrived`; `route.accept` keeps or discards it) and asks for
the next (`route.ask`: `ServiceState.route_request`, which the daemon's route thread plans).

Imports `settings`, `records` and `hold` of the service; of apf_companion `geometry`, `planner`
and `route`.
"""

from __future__ import annotations

from dataclasses import replace

from apf_companion.geometry import FloatArray, ObstacleSet
from apf_companion.planner import PlannerParams, PlannerState
from apf_companion.route import (
    RouteKeeper,
    RouteResult,
    accept,
    aim,
    ask,
    default_cell_m,
    ease_clearance_m,
    keep,
    lead_m,
)
from apf_companion.service.hold import _hold
from apf_companion.service.records import Decision, ServiceState, VehicleInput
from apf_companion.service.settings import ServiceSettings


def _keep_route(
    state: ServiceState,
    position: FloatArray,
    vehicle: VehicleInput,
    obstacles: ObstacleSet,
    nearest_m: float,
    goal: FloatArray,
    settings: ServiceSettings,
    now: float,
) -> tuple[ServiceState, tuple[Decision, ServiceState] | None]:
    """The state with this tick's route (``planner.route`` on), and a hold when no route can
    reach the goal through the known map (else None: navigate)."""
    params = settings.planner
    if not params.route:
        return state, None
    cell_m = default_cell_m(params.g0)
    ease_m = ease_clearance_m(params.robot_radius_m, params.g0)
    fence = _fence(settings)
    keeper: RouteKeeper | None
    if settings.route_thread:
        keeper, state = _take_route(state, goal, obstacles, params.robot_radius_m)
        keeper, asked = ask(
            keeper,
            state.route_request,
            position,
            goal,
            obstacles,
            params.robot_radius_m,
            now,
            cell_m,
            ease_m=ease_m,
            last_seq=state.route_seq,
            fence=fence,
        )
        seq = state.route_seq if asked is None else max(state.route_seq, asked.seq)
        state = replace(state, route_request=asked, route_seq=seq)
    else:
        keeper = keep(
            state.route, position, goal, obstacles, params.robot_radius_m, now, cell_m,
            ease_m=ease_m, fence=fence,
        )  # fmt: skip
    # A new plan: the carrot and the planner's memory were walking to the old one's corner
    # (or, on the route thread, to the goal itself while the route was being made).
    old = state.route
    if keeper is not None and (
        (old is not None and keeper.plans != old.plans) or (old is None and settings.route_thread)
    ):
        state = replace(state, carrot=None, planner=_fresh(state.planner))
    state = replace(state, route=keeper)
    if keeper is None:
        # The route thread has not answered for this goal yet: the APF flies to the goal itself.
        return state, None
    if keeper.planned.enclosed:
        latch = (position, vehicle.velocity, vehicle.yaw_rad)
        reason = f"goal unreachable: {keeper.planned.reason}"
        return state, _hold(
            replace(state, carrot=None), "holding", reason, nearest_m, goal, settings, latch
        )
    return state, None


def _fence(settings: ServiceSettings) -> FloatArray | None:
    """The geofence's polygon the route keeps inside (None: no horizontal fence)."""
    return None if settings.geofence is None else settings.geofence.polygon


def _take_route(
    state: ServiceState, goal: FloatArray, obstacles: ObstacleSet, keep_out_m: float
) -> tuple[RouteKeeper | None, ServiceState]:
    """The route in force after taking the result the daemon handed in (`route_arrived`), if
    any: accepted or discarded by `route.accept`, the request it answers no longer in flight."""
    result = state.route_result
    if result is None:
        return state.route, state
    asked = state.route_request
    if asked is not None and result.request.seq >= asked.seq:
        asked = None  # answered
    state = replace(state, route_result=None, route_request=asked)
    made, why = accept(state.route, result, goal, obstacles, keep_out_m)
    if made is None:
        return state.route, replace(
            state,
            route_discarded=state.route_discarded + 1,
            route_discard_reason=why,
        )
    return made, state


def route_arrived(state: ServiceState, result: RouteResult) -> ServiceState:
    """The state with a plan made on the route thread, for the next tick to take or discard
    (a newer result replaces one not yet taken)."""
    return replace(state, route_result=result)


def _corner_params(params: PlannerParams) -> PlannerParams:
    """The planner's parameters while its goal is a corner of the route: the goal-line shortcut
    asks of the line to it the route's own clearance (the keep-out and a quarter cell), which the
    route checked on every leg (as `simulate.corner_planner`)."""
    clearance = params.robot_radius_m + 0.25 * default_cell_m(params.g0)
    return replace(params, goal_line_clearance_m=clearance)


def _fresh(planner: PlannerState) -> PlannerState:
    """A planner state for a new sub-goal: the stall window's progress was measured to the old
    one; the count of stalls and the last heading (reversal damping) go on."""
    return PlannerState.initial()._replace(
        stuck_events=planner.stuck_events, last_heading=planner.last_heading
    )


def _aim(
    keeper: RouteKeeper | None,
    walker: FloatArray,
    goal: FloatArray,
    obstacles: ObstacleSet,
    planner: PlannerState,
    settings: ServiceSettings,
    corner_params: PlannerParams,
) -> tuple[FloatArray, RouteKeeper | None, PlannerState, PlannerParams]:
    """The sub-goal for the carrot at ``walker`` (the goal itself without a route), the keeper
    with its corner moved on, the planner state (fresh when the corner moved) and the planner's
    parameters for it (``corner_params`` while it is a corner: `simulate.corner_planner`)."""
    params = settings.planner
    if keeper is None or keeper.route is None:
        return goal, keeper, planner, params
    # As `simulate`: passed within a step, or once the next corner is in sight with the
    # shortcut's clearance.
    sight_m = corner_params.goal_line_clearance_m or params.robot_radius_m
    point, moved = aim(
        keeper, walker, obstacles, sight_m, params.step, lead_m(params.g0), _fence(settings)
    )
    if moved.renewals != keeper.renewals:
        planner = _fresh(planner)
    if point is moved.goal:
        return goal, moved, planner, params
    return point, moved, planner, corner_params
