"""A recorded flight read back: MCAP files (one run's parts, in order) -> `Flight`, with the
`mcap` package's reader and the Foxglove messages decoded from the schemas in the file
(`mcap_protobuf`). Reads in file order, so a file cut short by a kill (no summary, its last
chunk unfinished) is read up to its last whole chunk, and says so.

Owns the reading only; the summary is `record.report`'s, the figure `plots.plot_report`'s.
"""

from __future__ import annotations

import json
import struct
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from mcap.exceptions import McapError
from mcap.reader import NonSeekingReader
from mcap_protobuf.decoder import DecoderFactory

from apf_companion.errors import InputError
from apf_companion.geometry import FloatArray, Primitive

MAGIC = b"\x89MCAP0\r\n"
CLOUD_CELL_M = 0.1  # cloud points kept for the figure: one a cell of this size


class FlightError(InputError):
    """A file that cannot be read as a recorded flight (missing, not MCAP)."""


@dataclass
class Flight:
    """What the recorder's channels say of one run (unix seconds, local NED)."""

    files: tuple[Path, ...]
    start_s: float = float("nan")  # the first message's time
    end_s: float = float("nan")  # the last message's time
    pose_times_s: FloatArray = field(default_factory=lambda: np.zeros(0))  # (N,)
    positions: FloatArray = field(default_factory=lambda: np.zeros((0, 3)))  # (N, 3)
    changes: list[dict[str, Any]] = field(default_factory=list)  # /state: stamp, from, to, reason
    statuses: list[dict[str, Any]] = field(default_factory=list)  # /status
    rejected: list[dict[str, Any]] = field(default_factory=list)  # /rejected
    log_levels: dict[str, int] = field(default_factory=dict)  # /log lines by level name
    obstacles: list[Primitive] = field(default_factory=list)  # every distinct one fused
    cloud: FloatArray = field(default_factory=lambda: np.zeros((0, 3)))  # cloud points fused
    routes: list[FloatArray] = field(default_factory=list)  # each route planned (corners)
    cut_short: list[str] = field(default_factory=list)  # files read only to their last chunk


_LEVEL_NAMES = {0: "UNKNOWN", 1: "DEBUG", 2: "INFO", 3: "WARNING", 4: "ERROR", 5: "FATAL"}


def read_flight(paths: Sequence[Path]) -> Flight:
    """The flight in ``paths`` (one run's files, in order). Raises `FlightError` for a file
    that is missing or not MCAP."""
    flight = Flight(files=tuple(paths))
    factory = DecoderFactory()
    decoders: dict[tuple[Path, int], Any] = {}
    times: list[float] = []
    points: list[tuple[float, float, float]] = []
    seen: set[tuple[str, bytes, float]] = set()
    clouds: list[FloatArray] = []
    first, last = np.inf, -np.inf
    for path in paths:
        try:
            with path.open("rb") as f:
                if f.read(len(MAGIC)) != MAGIC:
                    raise FlightError(str(path), "not an MCAP file (no MCAP magic at its start)")
                f.seek(0)
                reader = NonSeekingReader(f)
                try:
                    for schema, channel, message in reader.iter_messages(log_time_order=False):
                        t = message.log_time * 1e-9
                        first, last = min(first, t), max(last, t)
                        key = (path, channel.id)
                        if channel.message_encoding == "json":
                            value: Any = json.loads(message.data)
                        else:
                            if key not in decoders:
                                decoders[key] = factory.decoder_for(
                                    channel.message_encoding, schema
                                )
                            value = decoders[key](message.data)
                        _take(flight, channel.topic, t, value, times, points, seen, clouds)
                except (McapError, struct.error, EOFError) as error:
                    # a record cut off: its length past the end (a kill), or its header short
                    flight.cut_short.append(f"{path.name}: {error or type(error).__name__}")
        except OSError as error:
            raise FlightError(str(path), f"cannot read it: {error.strerror}") from error
    if times:
        order = np.argsort(np.asarray(times), kind="stable")
        flight.pose_times_s = np.asarray(times)[order]
        flight.positions = np.asarray(points, dtype=np.float64)[order]
    if np.isfinite(first):
        flight.start_s, flight.end_s = float(first), float(last)
    flight.changes.sort(key=lambda c: c["stamp"])
    flight.statuses.sort(key=lambda s: s["stamp"])
    flight.rejected.sort(key=lambda r: r["stamp"])
    if clouds:
        cloud = np.concatenate(clouds)
        cells = np.round(cloud / CLOUD_CELL_M).astype(np.int64)
        _, keep = np.unique(cells, axis=0, return_index=True)
        flight.cloud = cloud[np.sort(keep)]
    return flight


def _take(
    flight: Flight,
    topic: str,
    t: float,
    value: Any,
    times: list[float],
    points: list[tuple[float, float, float]],
    seen: set[tuple[str, bytes, float]],
    clouds: list[FloatArray],
) -> None:
    if topic == "/vehicle/pose":
        ts = value.timestamp
        times.append(ts.seconds + ts.nanos * 1e-9)
        p = value.pose.position
        points.append((p.x, p.y, p.z))
    elif topic == "/state":
        flight.changes.append(value)
    elif topic == "/status":
        flight.statuses.append(value)
    elif topic == "/rejected":
        flight.rejected.append(value)
    elif topic == "/log":
        name = _LEVEL_NAMES.get(int(value.level), "UNKNOWN")
        flight.log_levels[name] = flight.log_levels.get(name, 0) + 1
    elif topic == "/obstacles":
        for entity in value.entities:
            primitive = _primitive(entity)
            if primitive is None:
                continue
            key = (primitive.kind, primitive.points.round(3).tobytes(), primitive.radius)
            if key not in seen:
                seen.add(key)
                flight.obstacles.append(primitive)
    elif topic == "/obstacles/cloud":
        data = np.frombuffer(value.data, dtype="<f4")
        if data.size:
            clouds.append(data.reshape(-1, 3).astype(np.float64))
    elif topic == "/route":
        for entity in value.entities:
            for line in entity.lines:
                flight.routes.append(np.array([[q.x, q.y, q.z] for q in line.points]))


def _primitive(entity: Any) -> Primitive | None:
    """A scene entity of the recorder's `/obstacles` back to the primitive it drew."""
    meta = {kv.key: kv.value for kv in entity.metadata}
    kind = meta.get("kind")
    try:
        radius = float(meta.get("radius_m", "0"))
        dim = int(meta.get("dim", "3"))
    except ValueError:
        return None
    if kind in ("sphere", "point"):
        shapes = list(entity.cylinders) + list(entity.spheres)
        if not shapes:
            return None
        c = shapes[0].pose.position
        centre = [c.x, c.y] if dim == 2 else [c.x, c.y, c.z]
        return Primitive(kind, np.array([centre]), radius)
    if kind in ("segment", "polyline", "polygon") and entity.lines:
        line = entity.lines[0]
        pts = np.array([[q.x, q.y, q.z] for q in line.points])
        return Primitive(kind, pts[:, :dim], radius)
    return None
