"""The sections of flying: ``control`` (the setpoint stream, its limits, the geofence),
``mission`` (goals from the config) and ``status``, their records and their parsers.

Imports ``reader`` of the package; no other section.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any, Literal

from apf_companion.config.reader import Point, _kind, _Reader

YawPolicy = Literal["hold", "travel"]


@dataclass(frozen=True)
class GeofenceConfig:
    """Where setpoints may go (``control.geofence.*``); each part optional. Altitudes are
    metres up from the local origin (altitude = -z in NED)."""

    polygon: tuple[tuple[float, float], ...] | None = None  # local NED x/y vertices, m (>= 3)
    min_altitude_m: float | None = None  # lowest setpoint altitude, m up
    max_altitude_m: float | None = None  # highest setpoint altitude, m up


@dataclass(frozen=True)
class ControlConfig:
    """The setpoint stream and its safety limits (``control.*``)."""

    rate_hz: float = 20.0  # SET_POSITION_TARGET_LOCAL_NED rate, Hz
    max_speed_m_s: float = 2.0  # velocity feed-forward and travel speed limit, m/s
    max_accel_m_s2: float = 2.0  # braking the stopping distance is computed with, m/s^2
    position_timeout_s: float = 0.5  # a LOCAL_POSITION_NED older than this is stale (hold), s
    safety_margin_m: float = 0.5  # clearance kept beyond vehicle.radius_m, m
    yaw: YawPolicy = "hold"  # hold the current heading, or face the direction of travel
    geofence: GeofenceConfig = field(default_factory=GeofenceConfig)


MISSION_SOURCES = ("config", "autopilot")


@dataclass(frozen=True)
class MissionConfig:
    """Goals from the config (``mission.*``); Zenoh goal commands replace them at run time."""

    goal: Point | None = None  # one goal, local NED [x, y] or [x, y, z], m
    waypoints: tuple[Point, ...] = ()  # flown in order (instead of goal)
    goal_tolerance_m: float | None = None  # reached within this, m; None: the planner's tolerance
    takeoff_altitude_m: float = 5.0  # auto_arm on the ground takes off to this altitude, m up
    min_altitude_m: float = 1.0  # no goal or waypoint lower than this above home, m
    max_distance_m: float = 1000.0  # nor farther than this from home (horizontally), m
    # config: the goals above (and Zenoh's); autopilot: the mission stored on the autopilot,
    # downloaded each time a mission starts (README "Flying a mission from QGroundControl or
    # Mission Planner")
    source: str = "config"

    @property
    def limits(self) -> GoalLimits:
        """The limits every goal and waypoint is accepted under."""
        return GoalLimits(self.min_altitude_m, self.max_distance_m)


@dataclass(frozen=True)
class GoalLimits:
    """Where a goal or waypoint may be, relative to home (``mission.min_altitude_m`` and
    ``mission.max_distance_m``): the one check of every goal, whatever brought it (the config,
    a Zenoh goal, a waypoint list), in ``violation``. A landing is the autopilot's LAND mode,
    never a waypoint at the ground, so no goal may lie below ``min_altitude_m``."""

    min_altitude_m: float = 1.0
    max_distance_m: float = 1000.0

    def violation(
        self,
        point: Sequence[float],
        home: Sequence[float] | None = None,
        flat_altitude_m: float | None = None,
    ) -> str | None:
        """Why ``point`` (local NED, m) may not be flown to, or None. ``home`` is home in the
        same frame (None: the local origin). A 2-D point flies at ``flat_altitude_m`` above the
        local origin (the take-off altitude), so that altitude is what is judged; with None
        (the vehicle's own altitude) only the distance is."""
        hx, hy, hz = (0.0, 0.0, 0.0) if home is None else (home[0], home[1], home[2])
        distance = math.hypot(point[0] - hx, point[1] - hy)
        if not distance <= self.max_distance_m:
            return (
                f"is {distance:.1f} m from home, beyond mission.max_distance_m "
                f"({self.max_distance_m:g} m)"
            )
        if len(point) > 2:
            altitude = hz - point[2]  # NED: up is -z
            how = f"z {point[2]:g} is {altitude:.2f} m above home"
        elif flat_altitude_m is not None:
            altitude = hz + flat_altitude_m
            how = f"flown at mission.takeoff_altitude_m, {altitude:.2f} m above home"
        else:
            return None
        if not altitude >= self.min_altitude_m:
            return (
                f"{how}, below mission.min_altitude_m ({self.min_altitude_m:g} m; "
                "NED z is down, so a height of h m is z = -h)"
            )
        return None


@dataclass(frozen=True)
class StatusConfig:
    """The status publication (``status.*``)."""

    rate_hz: float = 5.0  # apf/<vid>/status rate, Hz


DEFAULT_GOAL_LIMITS = GoalLimits()


def _control(r: _Reader, data: Any) -> ControlConfig:
    path = "control"
    keys = (
        "rate_hz", "max_speed_m_s", "max_accel_m_s2", "position_timeout_s", "safety_margin_m",
        "yaw", "geofence",
    )  # fmt: skip
    d = r.section(data, path, keys)
    base = ControlConfig()

    def positive(key: str, default: float, maximum: float | None = None) -> float:
        return r.number(d, key, path, default, minimum=0.0, exclusive=True, maximum=maximum)

    return ControlConfig(
        rate_hz=positive("rate_hz", base.rate_hz, maximum=1000.0),
        max_speed_m_s=positive("max_speed_m_s", base.max_speed_m_s),
        max_accel_m_s2=positive("max_accel_m_s2", base.max_accel_m_s2),
        position_timeout_s=positive("position_timeout_s", base.position_timeout_s),
        safety_margin_m=r.number(d, "safety_margin_m", path, base.safety_margin_m, minimum=0.0),
        yaw=r.choice(d, "yaw", path, base.yaw, ("hold", "travel")),  # type: ignore[arg-type]
        geofence=_geofence(r, d.get("geofence"), f"{path}.geofence"),
    )


def _geofence(r: _Reader, data: Any, path: str) -> GeofenceConfig:
    d = r.section(data, path, ("polygon", "min_altitude_m", "max_altitude_m"))
    polygon: tuple[tuple[float, float], ...] | None = None
    raw = d.get("polygon")
    if raw is not None:
        where = f"{path}.polygon"
        if isinstance(raw, str) or not isinstance(raw, Sequence):
            r.fail(where, f"expected a list of [x, y] points, got {_kind(raw)}")
        elif len(raw) < 3:
            r.fail(where, f"needs at least 3 points, got {len(raw)}")
        else:
            vertices: list[tuple[float, float]] = []
            for index, item in enumerate(raw):
                point = r.point(item, f"{where}[{index}]")
                if point is not None and len(point) != 2:
                    r.fail(f"{where}[{index}]", "a geofence vertex is [x, y] (local NED, m)")
                elif point is not None:
                    vertices.append((point[0], point[1]))
            polygon = tuple(vertices) if len(vertices) == len(raw) else None
    low = r.optional_number(d, "min_altitude_m", path)
    high = r.optional_number(d, "max_altitude_m", path)
    if low is not None and high is not None and low >= high:
        r.fail(f"{path}.max_altitude_m", f"must be > min_altitude_m ({low:g}), got {high:g}")
    return GeofenceConfig(polygon=polygon, min_altitude_m=low, max_altitude_m=high)


def _mission(r: _Reader, data: Any) -> MissionConfig:
    path = "mission"
    keys = (
        "goal", "waypoints", "goal_tolerance_m", "takeoff_altitude_m", "min_altitude_m",
        "max_distance_m", "source",
    )  # fmt: skip
    d = r.section(data, path, keys)
    base = MissionConfig()
    goal = None if d.get("goal") is None else r.point(d["goal"], f"{path}.goal")
    waypoints: list[Point] = []
    named: list[tuple[str, Point]] = [] if goal is None else [(f"{path}.goal", goal)]
    raw = d.get("waypoints")
    if raw is not None:
        where = f"{path}.waypoints"
        if isinstance(raw, str) or not isinstance(raw, Sequence):
            r.fail(where, f"expected a list of points, got {_kind(raw)}")
        else:
            for index, item in enumerate(raw):
                point = r.point(item, f"{where}[{index}]")
                if point is not None:
                    waypoints.append(point)
                    named.append((f"{where}[{index}]", point))
            if goal is not None and raw:
                r.fail(where, "give mission.goal or mission.waypoints, not both")
    source = r.choice(d, "source", path, base.source, MISSION_SOURCES)
    if source == "autopilot" and (goal is not None or waypoints):
        r.fail(f"{path}.source", "autopilot flies the autopilot's mission: no goal or waypoints")
    mission = MissionConfig(
        goal=goal,
        waypoints=tuple(waypoints),
        goal_tolerance_m=r.optional_number(
            d, "goal_tolerance_m", path, minimum=0.0, exclusive=True
        ),
        takeoff_altitude_m=r.number(
            d, "takeoff_altitude_m", path, base.takeoff_altitude_m, minimum=0.0, exclusive=True
        ),
        min_altitude_m=r.number(d, "min_altitude_m", path, base.min_altitude_m, minimum=0.0),
        max_distance_m=r.number(
            d, "max_distance_m", path, base.max_distance_m, minimum=0.0, exclusive=True
        ),
        source=source,
    )
    # The config's own goals under the limits every goal meets, home taken at the local origin
    # (where the vehicle is known to be before it reports HOME_POSITION; the daemon checks them
    # again against home once it knows it). Not judged when a limit is itself wrong.
    if not any(e.path in (f"{path}.min_altitude_m", f"{path}.max_distance_m") for e in r.errors):
        for where, point in named:
            why = mission.limits.violation(point, None, mission.takeoff_altitude_m)
            if why is not None:
                r.fail(where, f"{_fmt(point)} {why}")
    return mission


def _fmt(point: Sequence[float]) -> str:
    return "[" + ", ".join(f"{float(v):g}" for v in point) + "]"


def _status(r: _Reader, data: Any) -> StatusConfig:
    d = r.section(data, "status", ("rate_hz",))
    rate = r.number(d, "rate_hz", "status", 5.0, minimum=0.0, exclusive=True, maximum=1000.0)
    return StatusConfig(rate_hz=rate)
