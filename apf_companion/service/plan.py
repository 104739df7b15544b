"""The operator's mission, as the autopilot stores it (MAVLink mission items in lat/lon), turned
into the legs the service flies in its local NED frame; and global goals (lat, lon, altitude
above home) converted the same way. Pure: no I/O; refusals raise `MissionError` naming the item.

What each item means here (common.xml's MAV_CMD, read as ArduCopter and PX4 fly them):

- NAV_TAKEOFF (22): climb to its altitude (z) where the vehicle is.
- NAV_WAYPOINT (16): fly there with avoidance; param1 hold time (s) once there, param2 the
  acceptance radius (m; 0: the configured goal tolerance).
- NAV_LOITER_TIME (19): fly there, hold param1 seconds.
- NAV_LAND (21): fly there with avoidance, then the autopilot's own LAND (a latitude and
  longitude of 0 land where the vehicle is, as ArduPilot's AP_Mission reads them).
- NAV_RETURN_TO_LAUNCH (20): fly home with avoidance at the altitude it is at, then LAND (the
  autopilot's RTL would fly a straight line through whatever is in the way).
- DO_CHANGE_SPEED (178): param2 m/s from the next leg on, never above the configured maximum
  (-1: no change; -2 or 0: back to the configured maximum).
- Any other NAV_ command (below 100 in MAV_CMD: splines, loiter turns, delays, VTOL) and the DO_
  items that move or re-route the vehicle (DO_JUMP, DO_REPOSITION, DO_GO_AROUND) refuse the whole
  mission; other DO_ and CONDITION_ items are skipped, one warning each.

Frames: GLOBAL (0) and GLOBAL_INT (5) give the altitude above mean sea level, GLOBAL_RELATIVE_ALT
(3) and _INT (6) above home (HOME_POSITION); latitude and longitude are placed about the EKF
origin (GPS_GLOBAL_ORIGIN), the local frame's origin. Terrain frames (10, 11), local frames and
the rest refuse the mission. A leg farther than ``max_coordinate_m`` from home is refused.

Imports nothing of the service; `geo` and `errors` only.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Literal

from apf_companion.errors import InputError
from apf_companion.geo import Geodetic, global_to_ned

NAV_WAYPOINT = 16
NAV_LOITER_TIME = 19
NAV_RETURN_TO_LAUNCH = 20
NAV_LAND = 21
NAV_TAKEOFF = 22
DO_CHANGE_SPEED = 178
# DO_ items that move or re-route the vehicle: a mission holding one is not flown.
MOVING_DO = {177: "DO_JUMP", 191: "DO_GO_AROUND", 192: "DO_REPOSITION"}
NAV_LAST = 100  # MAV_CMD below this: NAV_ commands (NAV_LAST is 95 in common.xml)
FRAMES_AMSL = frozenset({0, 5})  # MAV_FRAME_GLOBAL, MAV_FRAME_GLOBAL_INT
FRAMES_RELATIVE = frozenset({3, 6})  # MAV_FRAME_GLOBAL_RELATIVE_ALT(_INT)
COMMAND_NAMES = {
    16: "NAV_WAYPOINT",
    17: "NAV_LOITER_UNLIM",
    18: "NAV_LOITER_TURNS",
    19: "NAV_LOITER_TIME",
    20: "NAV_RETURN_TO_LAUNCH",
    21: "NAV_LAND",
    22: "NAV_TAKEOFF",
    31: "NAV_LOITER_TO_ALT",
    82: "NAV_SPLINE_WAYPOINT",
    84: "NAV_VTOL_TAKEOFF",
    85: "NAV_VTOL_LAND",
    93: "NAV_DELAY",
    178: "DO_CHANGE_SPEED",
    **MOVING_DO,
}
FRAME_NAMES = {
    0: "GLOBAL",
    1: "LOCAL_NED",
    2: "MISSION",
    3: "GLOBAL_RELATIVE_ALT",
    5: "GLOBAL_INT",
    6: "GLOBAL_RELATIVE_ALT_INT",
    10: "GLOBAL_TERRAIN_ALT",
    11: "GLOBAL_TERRAIN_ALT_INT",
}

LegKind = Literal["takeoff", "waypoint", "land", "rtl"]


class MissionError(InputError):
    """An autopilot mission (or a global goal) that cannot be flown; refused whole."""


@dataclass(frozen=True)
class MissionItemIn:
    """One downloaded MISSION_ITEM_INT: x, y latitude and longitude in degrees * 1e7."""

    seq: int
    frame: int
    command: int
    param1: float = 0.0
    param2: float = 0.0
    param3: float = 0.0
    param4: float = 0.0
    x: int = 0
    y: int = 0
    z: float = 0.0


@dataclass(frozen=True)
class Leg:
    """One thing the service flies: ``position`` in local NED (a take-off: None, its altitude
    in ``altitude_z``; an RTL: home's north and east, the altitude taken when the leg starts),
    the autopilot's item number ``seq``, the hold once there, the acceptance radius (None: the
    configured tolerance), the speed limit in force (None: the configured maximum), and whether
    the autopilot lands once there."""

    kind: LegKind
    seq: int
    position: tuple[float, float, float] | None
    altitude_z: float | None = None
    hold_s: float = 0.0
    acceptance_m: float | None = None
    speed_m_s: float | None = None

    @property
    def lands(self) -> bool:
        return self.kind in ("land", "rtl")


@dataclass(frozen=True)
class MissionPlan:
    """The legs in order, the autopilot's item count, and one warning per skipped item."""

    legs: tuple[Leg, ...]
    count: int
    warnings: tuple[str, ...] = ()


def _name(command: int) -> str:
    return COMMAND_NAMES.get(command, f"command {command}")


def _where(item: MissionItemIn) -> str:
    return f"mission item {item.seq} ({_name(item.command)})"


def global_point(
    origin: Geodetic,
    home: Geodetic,
    lat_deg: float,
    lon_deg: float,
    alt_m: float,
    relative: bool,
) -> tuple[float, float, float]:
    """Local NED about ``origin`` of a geodetic point; ``alt_m`` above home if ``relative``,
    else above mean sea level. ValueError if a value is not a real position."""
    values = (lat_deg, lon_deg, alt_m)
    if not all(math.isfinite(v) for v in values):
        raise ValueError("latitude, longitude and altitude must be finite")
    if not -90.0 <= lat_deg <= 90.0:
        raise ValueError(f"latitude {lat_deg} outside [-90, 90]")
    if not -180.0 <= lon_deg <= 180.0:
        raise ValueError(f"longitude {lon_deg} outside [-180, 180]")
    amsl = home[2] + alt_m if relative else alt_m
    return global_to_ned(origin, (lat_deg, lon_deg, amsl))


def _check_range(
    point: tuple[float, float, float], home_ned: tuple[float, float, float], limit_m: float
) -> str | None:
    far = math.dist(point[:2], home_ned[:2])
    if far > limit_m:
        return f"{far:.0f} m from home (> feeds.max_coordinate_m {limit_m:g})"
    return None


def plan_from_items(
    items: Sequence[MissionItemIn],
    origin: Geodetic,
    home: Geodetic,
    *,
    skip_home: bool,
    max_speed_m_s: float,
    max_coordinate_m: float = math.inf,
) -> MissionPlan:
    """The legs of a downloaded mission, or `MissionError` naming the first item that cannot be
    flown. ``skip_home``: item 0 is the autopilot's home (ArduPilot), not a place to fly."""
    home_ned = global_to_ned(origin, home)
    legs: list[Leg] = []
    warnings: list[str] = []
    speed: float | None = None
    last_xy: tuple[float, float] | None = None  # where the previous leg ends
    for item in items:
        if skip_home and item.seq == 0:
            continue
        where = _where(item)
        command = item.command
        if command in MOVING_DO:
            raise MissionError(where, "moves or re-routes the vehicle: not flown with avoidance")
        if command == DO_CHANGE_SPEED:
            speed = _speed(item, speed, max_speed_m_s)
            continue
        if command >= NAV_LAST:
            warnings.append(f"{where}: skipped (does not move the vehicle)")
            continue
        if command not in (NAV_WAYPOINT, NAV_LOITER_TIME, NAV_LAND, NAV_RETURN_TO_LAUNCH,
                           NAV_TAKEOFF):  # fmt: skip
            raise MissionError(where, "not a command this service flies")
        if command == NAV_RETURN_TO_LAUNCH:
            legs.append(Leg("rtl", item.seq, (home_ned[0], home_ned[1], math.nan),
                            speed_m_s=speed))  # fmt: skip
            last_xy = home_ned[:2]
            continue
        if item.frame not in FRAMES_AMSL | FRAMES_RELATIVE:
            frame = FRAME_NAMES.get(item.frame, str(item.frame))
            raise MissionError(where, f"frame {frame} is not flown (global or relative only)")
        relative = item.frame in FRAMES_RELATIVE
        if command == NAV_TAKEOFF:
            z = _point(item, origin, home, relative, 0.0, 0.0)[2]
            legs.append(Leg("takeoff", item.seq, None, altitude_z=z, speed_m_s=speed))
            continue
        here = item.x == 0 and item.y == 0
        if here and last_xy is None and command != NAV_LAND:
            raise MissionError(where, "latitude and longitude 0: no position to fly to")
        if here:
            xy = last_xy if last_xy is not None else (math.nan, math.nan)
            point = (xy[0], xy[1], _point(item, origin, home, relative, 0.0, 0.0)[2])
        else:
            point = _point(item, origin, home, relative, item.x / 1e7, item.y / 1e7)
            problem = _check_range(point, home_ned, max_coordinate_m)
            if problem is not None:
                raise MissionError(where, problem)
        hold, accept = _hold_and_radius(item, command, where)
        kind: LegKind = "land" if command == NAV_LAND else "waypoint"
        if kind == "land":
            point = (point[0], point[1], math.nan)  # the autopilot's LAND descends
        legs.append(Leg(kind, item.seq, point, None, hold, accept, speed))
        last_xy = point[:2]
    if not legs:
        raise MissionError("mission", "no item that moves the vehicle")
    return MissionPlan(tuple(legs), len(items), tuple(warnings))


def _point(
    item: MissionItemIn,
    origin: Geodetic,
    home: Geodetic,
    relative: bool,
    lat: float,
    lon: float,
) -> tuple[float, float, float]:
    try:
        if lat == 0.0 and lon == 0.0:
            # the altitude only: placed at the origin's latitude and longitude
            lat, lon = origin[0], origin[1]
        return global_point(origin, home, lat, lon, float(item.z), relative)
    except ValueError as exc:
        raise MissionError(_where(item), str(exc)) from None


def _hold_and_radius(item: MissionItemIn, command: int, where: str) -> tuple[float, float | None]:
    if command not in (NAV_WAYPOINT, NAV_LOITER_TIME):
        return 0.0, None
    hold = float(item.param1)
    if not math.isfinite(hold) or hold < 0:
        raise MissionError(where, f"hold time param1 {item.param1} must be >= 0 s")
    if command == NAV_LOITER_TIME:
        return hold, None
    radius = float(item.param2)
    if not math.isfinite(radius) or radius < 0:
        raise MissionError(where, f"acceptance radius param2 {item.param2} must be >= 0 m")
    return hold, (radius if radius > 0 else None)


def _speed(item: MissionItemIn, current: float | None, max_speed_m_s: float) -> float | None:
    value = float(item.param2)
    if not math.isfinite(value):
        raise MissionError(_where(item), f"speed param2 {item.param2} is not a number")
    if value == -1.0:
        return current
    if value <= 0.0:
        return None  # -2 (and 0): back to the configured speed
    return min(value, max_speed_m_s)
