"""The global route over the fused map that hands the APF its sub-goals (pure, no I/O; issue 23).

The APF (`planner`) is the local controller; this package is its global layer, as Nav2 pairs a
global planner with its controller: a shortest path over what is known (the obstacles grown by
the planner's keep-out, unknown space free) on a grid, smoothed by line of sight, and the next
corner of it as the APF's goal. The package, bottom to top (each module may import only those
listed before it):

- `raster`: the known map as blocked and free cells at the flight's altitude band;
- `search`: Dijkstra from the goal over the free cells (scipy's csgraph), the cell path;
- `plan`: one route (`plan_route`): the straight line, or the grid's path smoothed; the verdicts
  "enclosed" and "no route";
- `follow`: when to plan again (`why_plan`, `keep`), the same rules with the plan made away from
  the tick (`ask`, `accept`, `plan_for`: the daemon's route thread) and the sub-goal handed to
  the APF (`aim`).

`simulate` and the service use the same functions. Of apf_companion only `geometry` is imported.
"""

from apf_companion.route.follow import (
    RENEW_M,
    REPLAN_PERIOD_S,
    RouteKeeper,
    RouteRequest,
    RouteResult,
    accept,
    aim,
    ask,
    keep,
    lead_m,
    plan_for,
    why_plan,
)
from apf_companion.route.plan import (
    MAX_CELL_M,
    MAX_CELLS,
    Planned,
    Route,
    default_cell_m,
    ease_clearance_m,
    plan_route,
)
from apf_companion.route.raster import Raster, rasterise
from apf_companion.route.search import warm_up

__all__ = [
    "MAX_CELLS",
    "MAX_CELL_M",
    "RENEW_M",
    "REPLAN_PERIOD_S",
    "Planned",
    "Raster",
    "Route",
    "RouteKeeper",
    "RouteRequest",
    "RouteResult",
    "accept",
    "aim",
    "ask",
    "default_cell_m",
    "ease_clearance_m",
    "keep",
    "lead_m",
    "plan_for",
    "plan_route",
    "rasterise",
    "warm_up",
    "why_plan",
]
