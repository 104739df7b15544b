"""Obstacle dicts (scenario files and JSON reports, docs/interfaces.md) -> `Primitive`. Pure."""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np

from apf_companion.errors import InputError
from apf_companion.geometry import KINDS, Primitive

# The keys each obstacle type takes: (required, optional). "type" is always required.
_KEYS: dict[str, tuple[frozenset[str], frozenset[str]]] = {
    "point": (frozenset({"p"}), frozenset({"r"})),
    "sphere": (frozenset({"c", "r"}), frozenset()),
    "segment": (frozenset({"a", "b"}), frozenset({"r"})),
    "polyline": (frozenset({"points"}), frozenset({"r"})),
    "polygon": (frozenset({"points"}), frozenset()),
    "cloud": (frozenset({"points"}), frozenset()),
}
_REQUIRED_SORTED = {kind: tuple(sorted(keys[0])) for kind, keys in _KEYS.items()}
_MIN_POINTS = {"polyline": 2, "polygon": 3, "cloud": 1}


def parse_number(value: Any, path: str, error: type[InputError]) -> float:
    """A finite real number (bools are not numbers here)."""
    if type(value) is float and math.isfinite(value):
        return value  # the common case first: reports are decoded tens of thousands per second
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise error(path, f"expected a number, got {type(value).__name__}")
    try:
        number = float(value)
    except OverflowError:
        # a JSON integer literal with hundreds of digits is valid JSON but no float
        raise error(path, "must be finite (number out of range)") from None
    if not math.isfinite(number):
        raise error(path, "must be finite (NaN and inf are rejected)")
    return number


def parse_point(
    value: Any, path: str, error: type[InputError], limit: float = math.inf
) -> list[float]:
    """A point: a list of 2 or 3 finite numbers, none farther than ``limit`` from 0."""
    if (
        type(value) is list
        and 2 <= len(value) <= 3
        and all(type(v) is float for v in value)
        and all(map(math.isfinite, value))
        and max(map(abs, value)) <= limit
    ):
        return list(value)  # the common case, without building a path per coordinate
    if not isinstance(value, Sequence) or isinstance(value, (str, bytes)):
        raise error(path, f"expected a point [x, y] or [x, y, z], got {type(value).__name__}")
    if len(value) not in (2, 3):
        raise error(path, f"a point has 2 or 3 coordinates, got {len(value)}")
    point = [parse_number(v, f"{path}[{i}]", error) for i, v in enumerate(value)]
    for i, v in enumerate(point):
        if abs(v) > limit:
            raise error(f"{path}[{i}]", beyond_limit(v, limit))
    return point


def beyond_limit(value: float, limit: float) -> str:
    """The reason for a coordinate or radius past the configured limit."""
    return f"{value:g} m is beyond the limit of {limit:g} m (feeds.max_coordinate_m)"


def parse_points(
    value: Any,
    path: str,
    error: type[InputError],
    min_points: int,
    max_points: int | None,
    limit: float = math.inf,
) -> np.ndarray:
    """A list of points of one dimension, as an (K, d) array (coordinates within ±``limit``)."""
    if not isinstance(value, Sequence) or isinstance(value, (str, bytes)):
        raise error(path, f"expected a list of points, got {type(value).__name__}")
    if len(value) < min_points:
        raise error(path, f"needs at least {min_points} points, got {len(value)}")
    if max_points is not None and len(value) > max_points:
        raise error(path, f"too many points: {len(value)} > limit {max_points}")
    pts = [parse_point(p, f"{path}[{i}]", error, limit) for i, p in enumerate(value)]
    dims = {len(p) for p in pts}
    if len(dims) != 1:
        raise error(path, "all points of one obstacle must have the same dimension")
    return np.asarray(pts, dtype=np.float64)


def parse_radius(
    value: Any, path: str, error: type[InputError], positive: bool, limit: float = math.inf
) -> float:
    r = parse_number(value, path, error)
    if r < 0 or (positive and r == 0):
        raise error(path, "radius must be > 0" if positive else "radius must be >= 0")
    if r > limit:
        raise error(path, beyond_limit(r, limit))
    return r


def parse_obstacle(
    obj: Any,
    path: str,
    error: type[InputError],
    max_points: int | None = None,
    max_coordinate_m: float = math.inf,
) -> Primitive:
    """One obstacle dict -> `Primitive`; anything wrong raises ``error`` naming the field. With
    ``max_coordinate_m``, every coordinate and the radius must lie within it."""
    lim = max_coordinate_m
    if not isinstance(obj, Mapping):
        raise error(path, f"an obstacle is an object with a 'type', got {type(obj).__name__}")
    kind = obj.get("type")
    if kind is None:
        raise error(f"{path}.type", "missing")
    if kind not in KINDS:
        raise error(f"{path}.type", f"unknown obstacle type {kind!r} (one of {', '.join(KINDS)})")
    required, optional = _KEYS[kind]
    for key in obj:
        if key != "type" and key not in required and key not in optional:
            raise error(f"{path}.{key}", f"unknown key for a {kind}")
    for key in _REQUIRED_SORTED[kind]:
        if key not in obj:
            raise error(f"{path}.{key}", f"missing (a {kind} needs {', '.join(sorted(required))})")
    radius = 0.0
    if "r" in obj:
        radius = parse_radius(obj["r"], f"{path}.r", error, kind == "sphere", lim)
    if kind == "point":
        pts = np.asarray([parse_point(obj["p"], f"{path}.p", error, lim)])
    elif kind == "sphere":
        pts = np.asarray([parse_point(obj["c"], f"{path}.c", error, lim)])
    elif kind == "segment":
        a = parse_point(obj["a"], f"{path}.a", error, lim)
        b = parse_point(obj["b"], f"{path}.b", error, lim)
        if len(a) != len(b):
            raise error(f"{path}.b", "a and b must have the same dimension")
        pts = np.asarray([a, b])
    else:
        where = f"{path}.points"
        pts = parse_points(obj["points"], where, error, _MIN_POINTS[kind], max_points, lim)
    return Primitive(kind, pts, radius)


def primitive_to_dict(p: Primitive) -> dict[str, Any]:
    """The obstacle dict of docs/interfaces.md for ``p``: the inverse of `parse_obstacle`."""
    out: dict[str, Any] = {"type": p.kind}
    points = p.points.tolist()
    if p.kind == "point":
        out["p"] = points[0]
    elif p.kind == "sphere":
        out["c"] = points[0]
    elif p.kind == "segment":
        out["a"], out["b"] = points[0], points[1]
    else:
        out["points"] = points
    # sphere's r is mandatory; point, segment and polyline carry r only when inflated
    if p.kind == "sphere" or (p.kind in ("point", "segment", "polyline") and p.radius > 0):
        out["r"] = p.radius
    return out
