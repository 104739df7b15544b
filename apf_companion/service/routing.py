"""The global route in the service (issue 23): the route kept for this tick over the fused map,
the hold when the goal is enclosed, and the sub-goal the carrot walks to.

The route package does the work (`route.keep`, `route.aim`), as it does for `simulate`; this
module only ties it to the service: the vehicle's position to plan from, the planner's keep-out
(its robot radius: the vehicle's radius plus the tracking allowance) and the tick's clock.

Imports `settings`, `records` and `hold` of the service; of apf_companion `geometry`, `planner`
and `route`.
"""

from __future__ import annotations

from dataclasses import replace

from apf_companion.geometry import FloatArray, ObstacleSet
from apf_companion.planner import PlannerState
from apf_companion.route import RouteKeeper, aim, default_cell_m, ease_clearance_m, keep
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
    keeper = keep(
        state.route,
        position,
        goal,
        obstacles,
        params.robot_radius_m,
        now,
        default_cell_m(params.g0),
        ease_m=ease_clearance_m(params.robot_radius_m, params.g0),
    )
    if state.route is not None and keeper.plans != state.route.plans:
        # A new plan: the carrot and the planner's memory were walking to the old one's corner.
        state = replace(state, carrot=None, planner=_fresh(state.planner))
    state = replace(state, route=keeper)
    if keeper.planned.enclosed:
        latch = (position, vehicle.velocity, vehicle.yaw_rad)
        reason = f"goal unreachable: {keeper.planned.reason}"
        return state, _hold(
            replace(state, carrot=None), "holding", reason, nearest_m, goal, settings, latch
        )
    return state, None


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
) -> tuple[FloatArray, RouteKeeper | None, PlannerState]:
    """The sub-goal for the carrot at ``walker`` (the goal itself without a route), the keeper
    with its corner moved on, and the planner state (fresh when the corner moved)."""
    if keeper is None or keeper.route is None:
        return goal, keeper, planner
    params = settings.planner
    arrive_m = 2.0 * max(params.tolerance, params.step)
    point, moved = aim(keeper, walker, obstacles, params.robot_radius_m, arrive_m)
    if moved.target != keeper.target:
        planner = _fresh(planner)
    return point, moved, planner
