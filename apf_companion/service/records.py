"""The records a tick reads and writes: `VehicleInput` (the vehicle as the link saw it),
`Decision` (what to send and why), `ServiceState` (memory between ticks) and the `State` names.

Imports nothing of the service package; of apf_companion only `geometry`, `planner` (the
planner's state, which the service keeps) and `route` (the route kept, likewise).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Literal

from apf_companion.geometry import FloatArray
from apf_companion.planner import PlannerState
from apf_companion.route import RouteKeeper, RouteRequest, RouteResult

State = Literal[
    "waiting_for_vehicle",
    "waiting_for_position",
    "idle",
    "navigating",
    "reached",
    "holding",
    "failsafe",
    "paused",
]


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
    # Off the ground, as the autopilot says (EXTENDED_SYS_STATE, else the altitude), and the
    # autopilot's mode by its name (LOITER, BRAKE, AUTO.LOITER, ...): who has the vehicle
    # (service/authority.py).
    airborne: bool = False
    mode: str | None = None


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
    # The pilot's authority (service/authority.py): the autopilot's mode while the pilot has the
    # vehicle (None: not paused), whether that began as a takeover from us, whether we had it
    # (our mode, armed) at the last look, whether it flew since it was armed, why the mission
    # ended (landing, disarm, a start in the air; the idle reason), and whether the waypoints
    # wait for the first look at the vehicle (a mission loaded at start-up).
    paused_mode: str | None = None
    taken_over: bool = False
    in_charge: bool = False
    flown: bool = False
    ended: str | None = None
    # The service itself handed the vehicle to the autopilot's own mode (a mission's LAND): the
    # mode change that follows is not a takeover.
    handed_to_autopilot: bool = False
    await_first_look: bool = False
    route: RouteKeeper | None = None  # the global route in force (planner.route on)
    # With the route planned on the daemon's route thread (`ServiceSettings.route_thread`): the
    # request in flight (the daemon plans it), the result handed in for the next tick to take,
    # how many results were discarded (and why the last one was), and the last request's number.
    route_request: RouteRequest | None = None
    route_result: RouteResult | None = None
    route_discarded: int = 0
    route_discard_reason: str | None = None
    route_seq: int = 0
