"""One control tick: vehicle state and the fused obstacle snapshot in, one decision out (pure).

The only place where missing, stale or bad data becomes a safety decision (docs/interfaces.md);
`decide` says how. The package, bottom to top (each module may import only those listed before
it):

- `settings`: `ServiceSettings` (what a tick needs of the config), `Geofence`, the yaw mode;
- `records`: `VehicleInput`, `Decision`, `ServiceState` and the `State` names;
- `speed`: the speeds the vehicle can stop from, and the feed-forward target;
- `hold`: stop points and the latched hold, the tick that sends nothing;
- `mission`: goals and waypoints, cancel, take-off, bring-up failure, the active goal, the
  mission's end;
- `authority`: the pilot's authority (paused, handed back, the mission ended by a landing);
- `backoff`: the back-away out of the safety margin;
- `navigate`: the carrot walked ahead of the vehicle and the re-plan after no safe step;
- `decide`: `tick`, the decision of one tick in its order of states;
- `giveway`: `give_way`, the tick's decision given way to the other vehicles (the fleet term).

The public names are importable from here (``from apf_companion.service import tick``). The
package must not import anything of apf_companion but `errors`, `geo`, `geometry`, `planner`,
`config`, `codec`, `fusion` and `fleet`, nor any I/O, clock or thread library.
"""

# ``service.replace`` is the dataclasses function, as it was when the service was one module
# (tests build states with it).
from dataclasses import replace as replace

from apf_companion.service.authority import has_mission, observe
from apf_companion.service.decide import tick
from apf_companion.service.giveway import fleet_params, give_way
from apf_companion.service.hold import stop_point
from apf_companion.service.mission import (
    bring_up_failed,
    cancel,
    end_mission,
    request_takeoff,
    set_waypoints,
    takeoff_done,
)
from apf_companion.service.navigate import REPLAN_WAYS
from apf_companion.service.records import Decision, ServiceState, State, VehicleInput
from apf_companion.service.routing import route_arrived
from apf_companion.service.settings import Geofence, ServiceSettings, YawMode
from apf_companion.service.speed import (
    approach_speed_limit,
    approached,
    feed_forward_target,
    speed_limit,
    stoppable_speed,
)

__all__ = [
    "REPLAN_WAYS",
    "Decision",
    "Geofence",
    "ServiceSettings",
    "ServiceState",
    "State",
    "VehicleInput",
    "YawMode",
    "approach_speed_limit",
    "approached",
    "bring_up_failed",
    "cancel",
    "end_mission",
    "feed_forward_target",
    "fleet_params",
    "give_way",
    "has_mission",
    "observe",
    "request_takeoff",
    "route_arrived",
    "set_waypoints",
    "speed_limit",
    "stop_point",
    "stoppable_speed",
    "takeoff_done",
    "tick",
]
