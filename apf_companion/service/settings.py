"""What a tick needs of the config: `ServiceSettings`, the `Geofence` and the yaw mode (pure).

Bottom of the service package: imports nothing of it; of apf_companion only `geometry`,
`planner` (the planner's parameters) and `config` (the goal limits).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

import numpy as np

from apf_companion.config import DEFAULT_GOAL_LIMITS, GoalLimits
from apf_companion.geometry import FloatArray
from apf_companion.planner import PlannerParams

YawMode = Literal["hold", "travel"]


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
    goal_limits: GoalLimits = (
        DEFAULT_GOAL_LIMITS  # mission.min_altitude_m / max_distance_m, from home
    )
    # While paused (the pilot has the vehicle), stream the vehicle's own position: PX4 takes
    # OFFBOARD only while setpoints stream (offboardCheck.cpp), so the hand-back needs them; the
    # daemon sets it for PX4. ArduPilot is sent nothing.
    stream_while_paused: bool = False
    # How far inside the straight line to the carrot the vehicle may fly while it turns, m: the
    # line is kept this much beyond the keep-out. 0 for an autopilot that flies the line; PX4
    # cut inside it by up to 0.13 m rounding a wall's end at the defaults (docs/experiments.md),
    # and the daemon sets it for PX4.
    turn_allowance_m: float = 0.0
    # The route is planned away from the tick (the daemon's route thread): the tick asks for a
    # plan (`ServiceState.route_request`) and takes the one handed in (`route_arrived`), flying
    # the last good route, or the goal itself, meanwhile. Off: planned in the tick (`simulate`).
    route_thread: bool = False

    @property
    def keep_out_m(self) -> float:
        """Distance kept from every obstacle surface: the radius plus the margin."""
        return self.robot_radius_m + self.safety_margin_m

    @property
    def line_clearance_m(self) -> float:
        """Distance the straight line from the vehicle to its carrot keeps from every surface:
        the keep-out plus the autopilot's turn allowance."""
        return self.keep_out_m + self.turn_allowance_m

    def line_clearance_from(self, nearest_m: float) -> float:
        """The clearance a straight line from the vehicle keeps when the vehicle is
        ``nearest_m`` from its nearest surface: `line_clearance_m`, or, from a vehicle already
        inside the turn allowance, no closer than the vehicle is (a line always starts at the
        vehicle: it would never pass, and the vehicle never move on); never under the keep-out."""
        return max(self.keep_out_m, min(self.line_clearance_m, nearest_m - 1e-9))
