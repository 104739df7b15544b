"""Obstacle reports on Zenoh (docs/interfaces.md, "Zenoh keys"): bytes <-> `ObstacleReport`. Pure.

Two encodings are understood:

- ``application/json``: the JSON report, UTF-8. ``zenoh/bytes`` and ``zenoh/string`` (what a
  publisher sends when it sets no encoding, e.g. ``z_put``) and ``text/plain`` / ``text/json`` are
  read as JSON too.
- ``application/octet-stream``: a binary point cloud, little-endian float32 ``x, y, z`` triples,
  with the JSON metadata ``{"frame", "stamp", "ttl", "crc32"}`` (all optional) in the Zenoh
  attachment; ``crc32``, the CRC-32 of the payload bytes (zlib's), is checked when present, so a
  payload damaged or spliced on the way (it keeps a valid length) is rejected whole.

Every malformed input is rejected whole with a `ReportError` whose path names the field.
"""

from __future__ import annotations

import json
import math
import re
import zlib
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any, Literal

import numpy as np

from apf_companion.codec.obstacles import (
    beyond_limit,
    parse_number,
    parse_obstacle,
    primitive_to_dict,
)
from apf_companion.config import FeedsConfig
from apf_companion.errors import ReportError
from apf_companion.geometry import Primitive

Frame = Literal["local_ned", "body_frd"]
FRAMES: tuple[Frame, ...] = ("local_ned", "body_frd")

JSON_ENCODINGS = frozenset(
    {"application/json", "text/json", "text/plain", "zenoh/bytes", "zenoh/string", ""}
)
BINARY_ENCODINGS = frozenset({"application/octet-stream"})

_REPORT_KEYS = frozenset({"frame", "stamp", "ttl", "obstacles"})
_META_KEYS = frozenset({"frame", "stamp", "ttl", "crc32"})
_POINT_BYTES = 12  # three little-endian float32
_CLOUD_DTYPE = np.dtype("<f4")


@dataclass(frozen=True)
class ReportLimits:
    """What one report may hold; anything larger is rejected whole (``feeds.*`` limits)."""

    max_primitives: int = 20000  # primitives in one report
    max_points: int = 300000  # points in one report, over all its primitives
    max_payload_bytes: int = 8 * 1024 * 1024  # checked before any decoding
    max_future_s: float = 2.0  # a stamp further ahead of the receiver's clock is rejected, s
    max_coordinate_m: float = 1e6  # a coordinate or radius farther from 0 is rejected, m

    @classmethod
    def from_feeds(cls, feeds: FeedsConfig) -> ReportLimits:
        return cls(
            feeds.max_primitives,
            feeds.max_points,
            feeds.max_payload_bytes,
            feeds.max_future_s,
            feeds.max_coordinate_m,
        )


@dataclass(frozen=True, eq=False)
class ObstacleReport:
    """One decoded, validated report: its frame, stamp (unix s), ttl (s; None: the source's
    default) and primitives in that frame."""

    frame: Frame
    stamp: float
    ttl: float | None
    obstacles: tuple[Primitive, ...]

    @property
    def count(self) -> int:
        """Primitives held, a cloud counting its points (the status ``count``)."""
        return sum(p.points.shape[0] if p.kind == "cloud" else 1 for p in self.obstacles)


def encode_report(
    obstacles: Sequence[Primitive],
    frame: str = "local_ned",
    stamp: float | None = None,
    ttl: float | None = None,
) -> bytes:
    """The JSON report (UTF-8) for ``obstacles``; stamp and ttl are left out when None."""
    body: dict[str, Any] = {"frame": frame}
    if stamp is not None:
        body["stamp"] = stamp
    if ttl is not None:
        body["ttl"] = ttl
    body["obstacles"] = [primitive_to_dict(p) for p in obstacles]
    return json.dumps(body, separators=(",", ":"), allow_nan=False).encode("utf-8")


def encode_cloud(
    points: np.ndarray,
    frame: str = "local_ned",
    stamp: float | None = None,
    ttl: float | None = None,
) -> tuple[bytes, bytes]:
    """A binary cloud: (payload of little-endian float32 xyz, attachment of JSON metadata with
    the payload's CRC-32)."""
    pts = np.asarray(points, dtype=np.float64)
    if pts.ndim != 2 or pts.shape[1] != 3:
        raise ValueError(f"a binary cloud is (N, 3), got shape {pts.shape}")
    meta: dict[str, Any] = {"frame": frame}
    if stamp is not None:
        meta["stamp"] = stamp
    if ttl is not None:
        meta["ttl"] = ttl
    payload = np.ascontiguousarray(pts, dtype=_CLOUD_DTYPE).tobytes()
    meta["crc32"] = zlib.crc32(payload)
    return payload, json.dumps(meta, allow_nan=False).encode("utf-8")


def decode_report(
    payload: bytes,
    encoding: str,
    attachment: bytes | None,
    now: float,
    limits: ReportLimits,
) -> ObstacleReport:
    """Decode and validate one report received at ``now`` (unix s); `ReportError` if unusable."""
    if len(payload) > limits.max_payload_bytes:
        raise ReportError(
            "payload", f"too large: {len(payload)} bytes > limit {limits.max_payload_bytes}"
        )
    base = encoding.split(";", 1)[0].strip().lower()
    if base in BINARY_ENCODINGS:
        return _decode_cloud(payload, attachment, now, limits)
    if base in JSON_ENCODINGS:
        return _decode_json(payload, now, limits)
    raise ReportError(
        "encoding",
        f"unsupported encoding {encoding!r} (application/json or application/octet-stream)",
    )


def _load_json(data: bytes, path: str) -> Any:
    try:
        text = data.decode("utf-8")
    except UnicodeDecodeError as exc:
        raise ReportError(path, f"not UTF-8: {exc.reason} at byte {exc.start}") from None
    try:
        return _DECODER.decode(text)
    except json.JSONDecodeError as exc:
        raise ReportError(
            path, f"bad JSON: {exc.msg} at line {exc.lineno} column {exc.colno}"
        ) from None
    except RecursionError:
        raise ReportError(path, "bad JSON: nested too deeply") from None
    except ValueError as exc:
        # e.g. an integer literal beyond Python's int-to-str digit limit
        raise ReportError(path, f"bad JSON: {exc}") from None


def _reject_constant(name: str) -> Any:
    raise ReportError("payload", f"bad JSON: {name} is not a number JSON allows")


# one decoder for every report: json.loads with an option builds a new decoder on each call
_DECODER = json.JSONDecoder(parse_constant=_reject_constant)


def _header(
    obj: Mapping[str, Any], path: str, now: float, limits: ReportLimits
) -> tuple[Frame, float, float | None]:
    """frame, stamp and ttl of a report or of a cloud's metadata, validated."""
    prefix = f"{path}." if path else ""
    frame = obj.get("frame", "local_ned")
    if frame not in FRAMES:
        raise ReportError(f"{prefix}frame", f"unknown frame {frame!r} (local_ned or body_frd)")
    stamp = now
    if obj.get("stamp") is not None:
        stamp = _stamp(obj["stamp"], f"{prefix}stamp", now, limits)
    ttl: float | None = None
    if obj.get("ttl") is not None:
        ttl = parse_number(obj["ttl"], f"{prefix}ttl", ReportError)
        if ttl <= 0:
            raise ReportError(f"{prefix}ttl", "must be > 0")
    return frame, stamp, ttl


def _stamp(value: Any, path: str, now: float, limits: ReportLimits) -> float:
    """A report's ``stamp`` (unix s), no further ahead of ``now`` than feeds.max_future_s."""
    stamp = parse_number(value, path, ReportError)
    if stamp > now + limits.max_future_s:
        raise ReportError(
            path,
            f"{stamp - now:.3f} s in the future (limit {limits.max_future_s} s): clocks apart?",
        )
    return stamp


def _decode_json(payload: bytes, now: float, limits: ReportLimits) -> ObstacleReport:
    obj = _load_json(payload, "payload")
    if not isinstance(obj, dict):
        raise ReportError("payload", f"a report is a JSON object, got {type(obj).__name__}")
    for key in obj:
        if key not in _REPORT_KEYS:
            raise ReportError(str(key), "unknown key (frame, stamp, ttl, obstacles)")
    if "obstacles" not in obj:
        raise ReportError("obstacles", "missing (use [] to clear this source)")
    frame, stamp, ttl = _header(obj, "", now, limits)
    items = obj["obstacles"]
    if not isinstance(items, list):
        raise ReportError("obstacles", f"expected a list, got {type(items).__name__}")
    if len(items) > limits.max_primitives:
        raise ReportError(
            "obstacles", f"too many primitives: {len(items)} > limit {limits.max_primitives}"
        )
    # JSON has no other booleans in a report, so without "true"/"false" in the text a numeric
    # numpy array can hold only JSON numbers: that makes the vectorised cloud path exact.
    numbers_only = b"true" not in payload and b"false" not in payload
    obstacles: list[Primitive] = []
    total_points = 0
    limit = limits.max_coordinate_m
    for i, item in enumerate(items):
        prim = None
        if type(item) is dict:
            kind = item.get("type")
            if kind in _SIMPLE_VERTICES:
                prim = _fast_simple(item, kind, limit)
            elif numbers_only and kind == "cloud":
                prim = _fast_cloud(item, limits)
        if prim is None:
            prim = parse_obstacle(item, f"obstacles[{i}]", ReportError, limits.max_points, limit)
        total_points += prim.points.shape[0]
        if total_points > limits.max_points:
            raise ReportError(
                f"obstacles[{i}]",
                f"too many points in the report: over limit {limits.max_points}",
            )
        obstacles.append(prim)
    return ObstacleReport(frame, stamp, ttl, tuple(obstacles))


# The vertex keys of the primitives `_fast_simple` builds, and whether ``r`` is required.
_SIMPLE_VERTICES: dict[str, tuple[tuple[str, ...], bool]] = {
    "point": (("p",), False),
    "sphere": (("c",), True),
    "segment": (("a", "b"), False),
}


def _fast_simple(item: dict[str, Any], kind: str, limit: float) -> Primitive | None:
    """A well-formed point, sphere or segment of float coordinates, built without
    `parse_obstacle`'s per-key checks (the common small report); None: take the slow path,
    which accepts the rest (integers, say) and finds the exact error."""
    keys, needs_r = _SIMPLE_VERTICES[kind]
    has_r = "r" in item
    if len(item) != len(keys) + 1 + has_r or (needs_r and not has_r):
        return None  # a key unknown for the kind, or one missing
    radius = 0.0
    if has_r:
        radius = item["r"]
        if (
            type(radius) is not float
            or not math.isfinite(radius)
            or radius < 0.0
            or (needs_r and radius == 0.0)
            or radius > limit
        ):
            return None
    vertices = []
    for key in keys:
        value = item.get(key)
        if (
            type(value) is not list
            or not 2 <= len(value) <= 3
            or not all(type(v) is float for v in value)
            or not all(map(math.isfinite, value))
            or max(map(abs, value)) > limit
        ):
            return None
        vertices.append(value)
    if len(vertices) == 2 and len(vertices[0]) != len(vertices[1]):
        return None
    return Primitive(kind, np.array(vertices, dtype=np.float64), radius)  # type: ignore[arg-type]


def _fast_cloud(item: Any, limits: ReportLimits) -> Primitive | None:
    """A well-formed JSON cloud built without a Python loop over its points; None: take the
    slow path of `parse_obstacle` (which also finds the exact error)."""
    if (
        not isinstance(item, dict)
        or item.get("type") != "cloud"
        or item.keys() != {"type", "points"}
    ):
        return None
    raw = item["points"]
    if not isinstance(raw, list) or not raw or len(raw) > limits.max_points:
        return None
    try:
        arr = np.array(raw)
    except (ValueError, OverflowError):
        return None
    if arr.dtype.kind not in "iuf" or arr.ndim != 2 or arr.shape[1] not in (2, 3):
        return None
    pts = arr.astype(np.float64)
    if not np.isfinite(pts).all() or float(np.abs(pts).max()) > limits.max_coordinate_m:
        return None
    return Primitive("cloud", pts, 0.0)


def _check_crc32(given: Any, payload: bytes) -> None:
    """``attachment.crc32`` must be the payload's CRC-32 (zlib's, an unsigned 32-bit integer)."""
    if type(given) is not int or not 0 <= given <= 0xFFFFFFFF:
        raise ReportError("attachment.crc32", f"must be an integer in [0, 2**32), got {given!r}")
    actual = zlib.crc32(payload)
    if actual != given:
        raise ReportError(
            "attachment.crc32",
            f"{given} does not match the payload's CRC-32 {actual} ({len(payload)} bytes): "
            "damaged or spliced on the way",
        )


def _decode_cloud(
    payload: bytes, attachment: bytes | None, now: float, limits: ReportLimits
) -> ObstacleReport:
    meta: Any = {}
    if attachment:
        meta = _load_json(attachment, "attachment")
        if not isinstance(meta, dict):
            raise ReportError("attachment", f"expected a JSON object, got {type(meta).__name__}")
        for key in meta:
            if key not in _META_KEYS:
                raise ReportError(f"attachment.{key}", "unknown key (frame, stamp, ttl, crc32)")
    frame, stamp, ttl = _header(meta, "attachment", now, limits)
    if "crc32" in meta:
        _check_crc32(meta["crc32"], payload)
    if len(payload) % _POINT_BYTES:
        raise ReportError(
            "payload", f"binary cloud length {len(payload)} is not a multiple of 12 (float32 xyz)"
        )
    count = len(payload) // _POINT_BYTES
    if count > limits.max_points:
        raise ReportError("payload", f"too many points: {count} > limit {limits.max_points}")
    if count == 0:
        return ObstacleReport(frame, stamp, ttl, ())
    pts = np.frombuffer(payload, dtype=_CLOUD_DTYPE).reshape(count, 3)
    finite = np.isfinite(pts).all(axis=1)
    if not finite.all():
        first = int(np.argmin(finite))
        raise ReportError(f"points[{first}]", "must be finite (NaN and inf are rejected)")
    limit = limits.max_coordinate_m
    beyond = (np.abs(pts) > limit).any(axis=1)
    if beyond.any():
        first = int(np.argmax(beyond))
        far = float(pts[first][np.argmax(np.abs(pts[first]))])
        raise ReportError(f"points[{first}]", beyond_limit(far, limit))
    return ObstacleReport(frame, stamp, ttl, (Primitive("cloud", pts.astype(np.float64), 0.0),))


# How many vertices a report may hold for `nearest_bound` to look at it (in Python floats);
# a larger one is "cannot tell" and goes the full way.
BOUND_MAX_VERTICES = 256
_BOUND_VERTICES = {"point": ("p",), "sphere": ("c",), "segment": ("a", "b")}
_BOUND_SLACK_M = 1e-6  # below the exact distance by more than the exact one's rounding


def nearest_bound(payload: bytes, position: Sequence[float]) -> float:
    """A lower bound on the signed surface distance from ``position`` (local NED, 3 values) to
    every obstacle of the JSON report ``payload``, without validating it: inf for a report with
    no obstacles, -inf when it cannot tell cheaply (not a JSON object of a report's shape, frame
    ``body_frd``, anything malformed, more than BOUND_MAX_VERTICES vertices; the full decoder
    then says what is wrong). Each primitive counts as the box around its vertices, inflated by
    its radius, which holds all of its surface: a polygon's box is taken in the horizontal plane
    and, if it contains ``position``, the bound is -inf (inside a polygon is negative). Never
    raises: it runs on Zenoh's threads, where an exception would lose the report uncounted."""
    try:
        return _nearest_bound(payload, position)
    except (ValueError, ArithmeticError, RecursionError, TypeError):
        # ReportError is a ValueError (a NaN or inf constant); an integer too large for a float
        # is an OverflowError. The full decoder names what is wrong.
        return -math.inf


def _nearest_bound(payload: bytes, position: Sequence[float]) -> float:
    boxes = _report_boxes(payload)
    return -math.inf if boxes is None else _bound_of_boxes(boxes, position)


# One primitive of a report as `nearest_bound` sees it: the box around its vertices (low, high,
# in the dimensions measured: 2 for a polygon, else the vertices' own), its radius, and whether
# it is a polygon (inside its box, the bound is -inf).
_Box = tuple[tuple[float, ...], tuple[float, ...], float, bool]


def _report_boxes(payload: bytes) -> tuple[_Box, ...] | None:
    """The boxes of a JSON report's primitives, or None when `nearest_bound` cannot tell
    (-inf) at any position: the part of the bound that does not depend on the position."""
    obj = _DECODER.decode(payload.decode("utf-8"))
    if type(obj) is not dict or obj.get("frame", "local_ned") != "local_ned":
        return None
    items = obj.get("obstacles")
    if type(items) is not list:
        return None
    boxes: list[_Box] = []
    vertices = 0
    for item in items:
        if type(item) is not dict:
            return None
        kind = item.get("type")
        keys = _BOUND_VERTICES.get(kind) if type(kind) is str else None
        points: Any
        if keys is not None:
            points = [item.get(key) for key in keys]
        elif kind in ("polyline", "polygon", "cloud"):
            points = item.get("points")
            if type(points) is not list or not points:
                return None
        else:
            return None
        vertices += len(points)
        if vertices > BOUND_MAX_VERTICES:
            return None
        radius = item.get("r", 0.0)
        if type(radius) not in (float, int) or not radius >= 0.0:
            return None
        polygon = kind == "polygon"
        box = _box(points, 2 if polygon else 3)
        if box is None:
            return None
        boxes.append((box[0], box[1], float(radius), polygon))
    return tuple(boxes)


def _bound_of_boxes(boxes: tuple[_Box, ...], position: Sequence[float]) -> float:
    q = [float(v) for v in position]
    best = math.inf
    for low, high, radius, polygon in boxes:
        d2 = 0.0
        for i, lo in enumerate(low):
            hi, x = high[i], q[i]
            gap = lo - x if x < lo else x - hi if x > hi else 0.0
            d2 += gap * gap
        bound = math.sqrt(d2)
        if polygon and bound <= 0.0:
            return -math.inf
        bound -= radius
        if bound < best:
            best = bound
    return best - _BOUND_SLACK_M if best != math.inf else best


def _box(points: list[Any], max_dim: int) -> tuple[tuple[float, ...], tuple[float, ...]] | None:
    """The box (low, high) around ``points`` (all of 2 or all of 3 numbers) in their first
    min(dimension, ``max_dim``) dimensions, finite there; None if they are not such points."""
    first = points[0]
    if type(first) is not list or len(first) not in (2, 3):
        return None
    dim = len(first)
    low = [math.inf] * dim
    high = [-math.inf] * dim
    for point in points:
        if type(point) is not list or len(point) != dim:
            return None
        for i, v in enumerate(point):
            if type(v) is not float and type(v) is not int:
                return None
            if v < low[i]:
                low[i] = v
            if v > high[i]:
                high[i] = v
    measured = min(dim, max_dim)
    lows = tuple(float(low[i]) for i in range(measured))
    highs = tuple(float(high[i]) for i in range(measured))
    if not all(math.isfinite(v) for v in lows + highs):
        return None
    return lows, highs


class BoundCache:
    """`nearest_bound` for a stream of reports that repeat their obstacles with a new stamp
    (a feed publishing what it sees at a fixed rate): the boxes of a payload are kept by its
    bytes without the stamp's number, so a repeat costs a byte comparison and the boxes'
    distances rather than a JSON parse. The same answer as `nearest_bound`: the bound does
    not read the stamp, and every other byte is the same. With each payload's boxes the last
    answer is kept with the position it was for: asked again for that same tuple (the daemon's
    screen holds one position a tick; a tuple, so it cannot have changed), it is the answer. At
    most ``size`` payloads are kept (all forgotten when full). Safe on several threads at once
    (one dict, each entry a tuple got and set whole under the GIL)."""

    def __init__(self, size: int = 256) -> None:
        self.size = size
        self._boxes: dict[bytes, tuple[tuple[_Box, ...] | None, object, float]] = {}

    def nearest(self, payload: bytes, position: Sequence[float]) -> float:
        """What `nearest_bound` answers for ``payload`` and ``position``."""
        try:
            key = _STAMP_VALUE.sub(rb"\1", payload) if b'"stamp"' in payload else payload
            held = self._boxes.get(key)
            if held is not None:
                boxes, asked, bound = held
                if asked is position and type(position) is tuple:
                    return bound
            else:
                boxes = _report_boxes(payload)
                if len(self._boxes) >= self.size:
                    self._boxes = {}
            bound = -math.inf if boxes is None else _bound_of_boxes(boxes, position)
            self._boxes[key] = (boxes, position, bound)
            return bound
        except (ValueError, ArithmeticError, RecursionError, TypeError, KeyError):
            return -math.inf  # as nearest_bound: the full decoder names what is wrong


class RepeatDecoder:
    """`decode_report` for sources that repeat their obstacles with a new stamp (a feed
    publishing what it sees at a fixed rate): each source's last good JSON report is kept with
    its bytes less the stamp's number, and a report whose bytes are those again is that report
    with the new stamp, parsed and checked as `decode_report` checks it, without decoding the
    rest again. Exactly `decode_report`'s answer: a valid report has one ``"stamp": <number>``
    (its own: no obstacle key is named stamp, and a string holding those quotes escapes them),
    every other byte is the same, and the obstacles do not depend on the stamp. Anything else
    (another encoding, no stamp or more than one match, a stamp that is not a plain JSON number
    or that `_header` refuses) takes the full decode, which names what is wrong. At most
    ``size`` sources are kept (all forgotten when full)."""

    def __init__(self, size: int = 256) -> None:
        self.size = size
        self._last: dict[str, tuple[bytes, ObstacleReport]] = {}

    def decode(
        self,
        source: str,
        payload: bytes,
        encoding: str,
        attachment: bytes | None,
        now: float,
        limits: ReportLimits,
    ) -> ObstacleReport:
        """What `decode_report` answers for this report of ``source`` (ReportError likewise)."""
        key = None
        if (
            len(payload) <= limits.max_payload_bytes
            and encoding.split(";", 1)[0].strip().lower() in JSON_ENCODINGS
            and payload.count(b'"stamp"') == 1
        ):
            match = _STAMP_VALUE.search(payload)
            if match is not None:
                key = payload[: match.start(2)] + payload[match.end(2) :]
                held = self._last.get(source)
                if held is not None and held[0] == key:
                    stamp = _plain_stamp(match.group(2), now, limits)
                    if stamp is not None:
                        last = held[1]
                        return ObstacleReport(last.frame, stamp, last.ttl, last.obstacles)
        self._last.pop(source, None)
        report = decode_report(payload, encoding, attachment, now, limits)
        if key is not None:
            if len(self._last) >= self.size:
                self._last = {}
            self._last[source] = (key, report)
        return report


def _plain_stamp(number: bytes, now: float, limits: ReportLimits) -> float | None:
    """The stamp a plain JSON number gives, held to `_header`'s rule; None when it is not one
    or is refused (the full decode then says why)."""
    if _JSON_NUMBER.fullmatch(number) is None:
        return None
    try:
        return _stamp(_DECODER.decode(number.decode("ascii")), "stamp", now, limits)
    except (ReportError, ValueError):
        return None


# A JSON number as the grammar has it (RFC 8259 section 6), nothing else.
_JSON_NUMBER = re.compile(rb"-?(?:0|[1-9][0-9]*)(?:\.[0-9]+)?(?:[eE][-+]?[0-9]+)?")
# The number of a "stamp" member, wherever it stands: all BoundCache leaves out of its key.
# Only the characters of a JSON number: the geometry, the frame and the rest stay in the key.
_STAMP_VALUE = re.compile(rb'("stamp"\s*:\s*)([-+0-9.eE]+)')
