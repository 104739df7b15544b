"""Goal commands, status and vehicle state on Zenoh (docs/interfaces.md): bytes <-> values.

Pure. Decoders raise `ReportError` naming the field; encoders emit compact UTF-8 JSON, with
non-finite floats (e.g. ``nearest_obstacle`` when there is none) written as ``null`` so that
every consumer's JSON parser accepts it.
"""

from __future__ import annotations

import json
import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any, Literal

import numpy as np

from apf_companion.codec.obstacles import parse_number, parse_point
from apf_companion.errors import ReportError

GoalKind = Literal["position", "waypoints", "cancel", "global", "waypoints_global", "mission"]
GOAL_KEYS = ("position", "waypoints", "cancel", "global", "waypoints_global", "mission")
MAX_WAYPOINTS = 1000  # a goal with more waypoints is rejected (bounded memory)
MAX_MESSAGE_BYTES = 1024 * 1024  # goal and state payloads larger than this are rejected


@dataclass(frozen=True)
class GoalCommand:
    """An operator's goal: fly to one position, fly waypoints in order, cancel (hold), the same
    in latitude, longitude and altitude above home (``global``, ``waypoints_global``: each point
    ``(lat_deg, lon_deg, alt_m)``), or start the autopilot's stored mission (``mission``)."""

    kind: GoalKind
    waypoints: tuple[tuple[float, ...], ...] = ()  # (position,) for kind position; () for cancel


@dataclass(frozen=True)
class VehicleStateMsg:
    """Another vehicle's state: local NED position and velocity (its own frame), optional
    geodetic position [lat_deg, lon_deg, alt_m], stamp (unix s)."""

    position: tuple[float, ...]
    velocity: tuple[float, ...]
    global_position: tuple[float, float, float] | None
    stamp: float


def _load_object(payload: bytes, what: str) -> dict[str, Any]:
    if len(payload) > MAX_MESSAGE_BYTES:
        raise ReportError("payload", f"too large: {len(payload)} bytes > {MAX_MESSAGE_BYTES}")
    try:
        obj = _DECODER.decode(payload.decode("utf-8"))
    except UnicodeDecodeError as exc:
        raise ReportError("payload", f"not UTF-8: {exc.reason} at byte {exc.start}") from None
    except json.JSONDecodeError as exc:
        raise ReportError("payload", f"bad JSON: {exc.msg} at column {exc.colno}") from None
    except RecursionError:
        raise ReportError("payload", "bad JSON: nested too deeply") from None
    except ValueError as exc:
        raise ReportError("payload", f"bad JSON: {exc}") from None
    if not isinstance(obj, dict):
        raise ReportError("payload", f"a {what} is a JSON object, got {type(obj).__name__}")
    return obj


def _reject_constant(name: str) -> Any:
    raise ReportError("payload", f"bad JSON: {name} is not a number JSON allows")


# one decoder for every report: json.loads with an option builds a new decoder on each call
_DECODER = json.JSONDecoder(parse_constant=_reject_constant)


def decode_goal(payload: bytes, max_coordinate_m: float = math.inf) -> GoalCommand:
    """``{"position": p}``, ``{"waypoints": [p, ...]}``, ``{"cancel": true}``,
    ``{"global": [lat, lon, alt]}``, ``{"waypoints_global": [[lat, lon, alt], ...]}`` or
    ``{"mission": "start"}``; exactly one key. A local coordinate farther from 0 than
    ``max_coordinate_m`` (``feeds.max_coordinate_m``) is refused; a global one is checked
    once it is placed in the local frame (the daemon knows the origin)."""
    obj = _load_object(payload, "goal command")
    keys = set(obj)
    if len(keys) != 1 or not keys <= set(GOAL_KEYS):
        extra = sorted(keys - set(GOAL_KEYS))
        if extra:
            # named in the reason, not as the path: the daemon prefixes "goal: ", and a sender's
            # {"goal": ...} would read "goal: goal: unknown key"
            why = f"unknown key {str(extra[0])!r} ({', '.join(GOAL_KEYS)})"
            raise ReportError("payload", why)
        raise ReportError("payload", f"a goal has exactly one of {', '.join(GOAL_KEYS)}")
    if "cancel" in obj:
        if obj["cancel"] is not True:
            raise ReportError("cancel", "must be true")
        return GoalCommand("cancel", ())
    if "mission" in obj:
        if obj["mission"] != "start":
            raise ReportError("mission", 'must be "start"')
        return GoalCommand("mission", ())
    if "position" in obj:
        return GoalCommand(
            "position",
            (tuple(parse_point(obj["position"], "position", ReportError, max_coordinate_m)),),
        )
    if "global" in obj:
        return GoalCommand("global", (_global_point(obj["global"], "global"),))
    key = "waypoints" if "waypoints" in obj else "waypoints_global"
    items = obj[key]
    if not isinstance(items, list):
        raise ReportError(key, f"expected a list of points, got {type(items).__name__}")
    if not items:
        raise ReportError(key, "empty (use cancel to stop)")
    if len(items) > MAX_WAYPOINTS:
        raise ReportError(key, f"too many: {len(items)} > limit {MAX_WAYPOINTS}")
    if key == "waypoints_global":
        geodetic = [_global_point(p, f"{key}[{i}]") for i, p in enumerate(items)]
        return GoalCommand("waypoints_global", tuple(geodetic))
    points = [
        tuple(parse_point(p, f"waypoints[{i}]", ReportError, max_coordinate_m))
        for i, p in enumerate(items)
    ]
    for i, p in enumerate(points):
        if len(p) != len(points[0]):
            raise ReportError(f"waypoints[{i}]", "all waypoints must have the same dimension")
    return GoalCommand("waypoints", tuple(points))


def _global_point(value: Any, path: str) -> tuple[float, float, float]:
    """``[lat_deg, lon_deg, alt_m_above_home]``, each a finite number, lat/lon in range."""
    if not isinstance(value, list) or len(value) != 3:
        raise ReportError(path, "expected [lat_deg, lon_deg, alt_m_above_home]")
    lat = parse_number(value[0], f"{path}[0]", ReportError)
    lon = parse_number(value[1], f"{path}[1]", ReportError)
    alt = parse_number(value[2], f"{path}[2]", ReportError)
    if not -90.0 <= lat <= 90.0:
        raise ReportError(f"{path}[0]", "latitude must be within [-90, 90] degrees")
    if not -180.0 <= lon <= 180.0:
        raise ReportError(f"{path}[1]", "longitude must be within [-180, 180] degrees")
    return (lat, lon, alt)


def encode_goal(goal: GoalCommand) -> bytes:
    """The JSON goal command for ``goal``."""
    body: dict[str, Any]
    if goal.kind == "cancel":
        body = {"cancel": True}
    elif goal.kind == "mission":
        body = {"mission": "start"}
    elif goal.kind in ("position", "global"):
        body = {goal.kind: list(goal.waypoints[0])}
    else:
        body = {goal.kind: [list(p) for p in goal.waypoints]}
    return json.dumps(body, allow_nan=False).encode("utf-8")


def _plain(value: Any) -> Any:
    """JSON-ready: numpy values and tuples to lists and numbers, non-finite floats to None."""
    if isinstance(value, Mapping):
        return {str(k): _plain(v) for k, v in value.items()}
    if isinstance(value, np.ndarray):
        return _plain(value.tolist())
    if isinstance(value, (list, tuple)):
        return [_plain(v) for v in value]
    if isinstance(value, (bool, np.bool_)):
        return bool(value)
    if isinstance(value, (int, np.integer)):
        return int(value)
    if isinstance(value, (float, np.floating)):
        number = float(value)
        return number if math.isfinite(number) else None
    return value


def encode_status(status: Mapping[str, Any]) -> bytes:
    """The status JSON of docs/interfaces.md, "Status" (the caller supplies its keys)."""
    return json.dumps(_plain(status), separators=(",", ":"), allow_nan=False).encode("utf-8")


def encode_state(
    position: Sequence[float] | np.ndarray,
    velocity: Sequence[float] | np.ndarray,
    global_position: Sequence[float] | np.ndarray | None,
    stamp: float,
) -> bytes:
    """``{"position", "velocity", "global", "stamp"}``; ``global`` is null when unknown.

    Sent every control tick, so the three short vectors are made plain directly rather than
    walked by `_plain`: the same JSON, a third of the cost."""
    body = {
        "position": _numbers(position),
        "velocity": _numbers(velocity),
        "global": None if global_position is None else _numbers(global_position),
        "stamp": _numbers((stamp,))[0],
    }
    return json.dumps(body, separators=(",", ":"), allow_nan=False).encode("utf-8")


def _numbers(values: Sequence[float] | np.ndarray) -> list[float | None]:
    """Floats, non-finite ones as None (as `_plain` makes them)."""
    return [v if math.isfinite(v) else None for v in map(float, values)]


def decode_state(payload: bytes) -> VehicleStateMsg:
    """Another vehicle's state message; `ReportError` naming the field if unusable."""
    obj = _load_object(payload, "state message")
    for key in obj:
        if key not in ("position", "velocity", "global", "stamp"):
            raise ReportError(str(key), "unknown key (position, velocity, global, stamp)")
    for key in ("position", "velocity", "stamp"):
        if key not in obj:
            raise ReportError(key, "missing")
    position = tuple(parse_point(obj["position"], "position", ReportError))
    velocity = tuple(parse_point(obj["velocity"], "velocity", ReportError))
    if len(velocity) != len(position):
        raise ReportError("velocity", "must have the dimension of position")
    stamp = parse_number(obj["stamp"], "stamp", ReportError)
    geo = obj.get("global")
    global_position: tuple[float, float, float] | None = None
    if geo is not None:
        if not isinstance(geo, list) or len(geo) != 3:
            raise ReportError("global", "expected [lat_deg, lon_deg, alt_m]")
        lat = parse_number(geo[0], "global[0]", ReportError)
        lon = parse_number(geo[1], "global[1]", ReportError)
        alt = parse_number(geo[2], "global[2]", ReportError)
        if not -90.0 <= lat <= 90.0:
            raise ReportError("global[0]", "latitude must be within [-90, 90] degrees")
        if not -180.0 <= lon <= 180.0:
            raise ReportError("global[1]", "longitude must be within [-180, 180] degrees")
        global_position = (lat, lon, alt)
    return VehicleStateMsg(position, velocity, global_position, stamp)
