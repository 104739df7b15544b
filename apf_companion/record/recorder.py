"""The flight recorder: what the daemon saw and decided, as MCAP files for Foxglove (or
Lichtblick), and the same channels live over Foxglove's WebSocket protocol (docs/recording.md).

The control loop calls `Recorder.tick` once a tick with what the tick already has; it copies
references into a small record and offers it to a bounded queue without waiting (a full queue
drops the record, counted in the status's ``recorder.dropped``: a slow card costs records, never
ticks). Log lines at INFO and above are offered the same way by a logging handler. One writer
thread takes what waits every DRAIN_PERIOD_S, builds Foxglove's messages (`record.scene`), and
hands them to foxglove-sdk, whose sinks (the MCAP file, the live server) encode and write them.

SIGKILL: every FLUSH_PERIOD_S the writer closes the chunk it is filling and writes it out
(`MCAPWriter.flush`), so a process killed at any moment leaves a file whose chunks, but for the
one being filled, are whole on disk; the readers (the `mcap` package's, Foxglove's) read such a
file up to its last whole chunk. What a kill loses is at most the last FLUSH_PERIOD_S of
records (and the queue). An orderly stop writes the summary and the footer.

Files: ``<record.dir>/flight-<UTC start>.mcap``, then ``...-001.mcap`` and on when a file passes
``record.max_file_mb``; the oldest ``flight*.mcap`` of the directory are deleted while they add up
to more than ``record.max_total_mb`` (never the file being written).
"""

from __future__ import annotations

import contextlib
import json
import logging
import math
import os
import threading
import time
from collections import deque
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import foxglove
import numpy as np
from foxglove import channels as fc
from foxglove import messages as m
from foxglove.mcap import MCAPWriteOptions

from apf_companion.config import RecordConfig
from apf_companion.fusion import Fusion, Snapshot
from apf_companion.geometry import FloatArray, Primitive
from apf_companion.links.mavlink import VehicleState
from apf_companion.planner import PlannerParams, field_at
from apf_companion.record import scene
from apf_companion.service import Decision, ServiceState

log = logging.getLogger("apf_companion.record")

QUEUE_SIZE = 4096  # records waiting for the writer (a tick's and the log's), then dropped
# The writer takes what waits this often: it is never woken per record (a thread switch per
# record cost more than the record: docs/benchmarks.md); the live view lags by at most this.
DRAIN_PERIOD_S = 0.1
FLUSH_PERIOD_S = 1.0  # the open chunk is closed and written out this often (SIGKILL's loss)
CHUNK_BYTES = 1 << 20  # a chunk's target uncompressed size; the flush usually closes it first
OBSTACLE_PERIOD_S = 0.5  # the fused obstacles at most this often (on a change), s
OBSTACLE_REFRESH_S = 5.0  # and at least this often, so a file opened anywhere shows them, s
FIELD_PERIOD_S = 0.5  # the planner's field at the vehicle, s (2 Hz, as the obstacles)
DISPLAY_PERIOD_S = 1.0  # the fixed map -> local_ned transform, s (and at each file's start)
MB = 1_000_000
FILE_GLOB = "flight*.mcap"

_LEVELS = {
    logging.DEBUG: m.LogLevel.Debug,
    logging.INFO: m.LogLevel.Info,
    logging.WARNING: m.LogLevel.Warning,
    logging.ERROR: m.LogLevel.Error,
    logging.CRITICAL: m.LogLevel.Fatal,
}


def _json_schema(name: str, title: str, properties: dict[str, Any]) -> foxglove.Schema:
    body = {"title": title, "type": "object", "properties": properties}
    return foxglove.Schema(name=name, encoding="jsonschema", data=json.dumps(body).encode())


_NUM = {"type": "number"}
_VEC = {"type": ["array", "null"], "items": _NUM}
_STR = {"type": ["string", "null"]}
STATUS_SCHEMA = ("apf.Status", "The status of docs/interfaces.md (apf/<vid>/status)", {
    "vehicle": {"type": "string"}, "state": {"type": "string"}, "reason": _STR, "stamp": _NUM,
    "position": _VEC, "velocity": _VEC, "goal": _VEC, "setpoint": _VEC,
    "nearest_obstacle": {"type": ["number", "null"]}, "obstacle_count": _NUM,
    "sources": {"type": "object"}, "rejected_reports": _NUM, "last_error": _STR,
    "stuck_events": _NUM, "setpoints_sent": _NUM, "uptime": _NUM,
})  # fmt: skip
STATE_SCHEMA = ("apf.StateChange", "A change of the service's state, and why", {
    "stamp": _NUM, "from": {"type": "string"}, "to": {"type": "string"}, "reason": _STR,
    "position": _VEC,
})  # fmt: skip
REJECTED_SCHEMA = ("apf.Rejected", "An input rejected whole (a report, a message, a goal)", {
    "stamp": _NUM, "number": {"type": ["integer", "null"]}, "input": {"type": "string"},
    "reason": {"type": "string"},
})  # fmt: skip
FIELD_SCHEMA = ("apf.Field", "The planner's field at the vehicle (local NED)", {
    "stamp": _NUM, "position": _VEC, "goal": _VEC, "attraction": _VEC, "repulsion": _VEC,
    "u_att": _NUM, "u_rep": _NUM,
})  # fmt: skip

# topic -> what it carries (docs/recording.md has each one's schema and rate)
TOPICS = (
    "/tf", "/vehicle/pose", "/vehicle/setpoint", "/obstacles", "/obstacles/cloud", "/route",
    "/planner/field", "/planner/field_vectors", "/status", "/state", "/log", "/rejected",
)  # fmt: skip


@dataclass(frozen=True)
class _Tick:
    """What one tick handed over (references to immutable things, nothing copied)."""

    t: float  # unix s, the daemon's wall clock
    position: tuple[float, float, float] | None  # a new position this tick, else None
    position_t: float  # unix s when that position arrived (the pose's own timestamp)
    attitude: tuple[float, float, float]  # roll, pitch, yaw, rad
    setpoint: FloatArray | None
    setpoint_yaw: float | None
    change: tuple[str, str, str | None] | None  # (from, to, reason)
    obstacles: tuple[tuple[str, tuple[Primitive, ...]], ...] | None
    route: tuple[FloatArray | None] | None  # (points or None,) when the route changed
    field: tuple[FloatArray, FloatArray, FloatArray, FloatArray, float, float] | None
    status: dict[str, Any] | None
    rejected: tuple[tuple[int | None, float, str], ...]


@dataclass(frozen=True)
class _Line:
    record: logging.LogRecord


class _Handler(logging.Handler):
    """The product's log records (``apf_companion.*``) at INFO and above to the recorder's
    queue, never waiting (`logs.configure` has them made at INFO whatever --log-level says)."""

    def __init__(self, recorder: Recorder) -> None:
        super().__init__(logging.INFO)
        self._recorder = recorder

    def emit(self, record: logging.LogRecord) -> None:
        self._recorder._offer(_Line(record))


class Recorder:
    """The daemon's recorder: `start`, `tick` every tick, `close` at the end."""

    def __init__(
        self,
        config: RecordConfig,
        *,
        vehicle_id: str,
        fusion: Fusion,
        params: PlannerParams,
        name: str | None = None,
        queue_size: int = QUEUE_SIZE,
        flush_period_s: float = FLUSH_PERIOD_S,
    ) -> None:
        self.config = config
        self._vehicle_id = vehicle_id
        self._fusion = fusion
        self._params = params
        # the files' base name: given (the demo's "flight"), else flight-<UTC start>
        self._name = name
        self._flush_period_s = flush_period_s
        # appended by the loop and the logging threads, popped by the writer (deque's append
        # and popleft are atomic); never waited on
        self._pending: deque[_Tick | _Line] = deque()
        self._capacity = queue_size
        self._stop = threading.Event()
        self._drop_lock = threading.Lock()
        self.dropped = 0  # records the full queue refused
        self.written = 0  # messages the writer handed to the sinks (a tick makes several)
        self.errors = 0  # records the writer could not build or write
        self.deleted: list[Path] = []  # files deleted for record.max_total_mb
        self.files: list[Path] = []  # the files of this run, in order
        self.last_error: str | None = None
        # CPU seconds the recorder has cost (CLOCK_THREAD_CPUTIME_ID): the writer thread's, and
        # the loop's inside `tick` (docs/benchmarks.md measures the recorder with them)
        self.writer_cpu_s = 0.0
        self.tick_cpu_s = 0.0
        self._thread: threading.Thread | None = None
        self._handler: _Handler | None = None
        self._server: Any = None
        self._writer: Any = None
        self._ctx = foxglove.Context()
        # loop thread's memory between ticks
        self._last_position_time: float | None = None
        self._obstacles_at = -math.inf
        self._obstacles_version: int | None = None
        self._route_key: object = None
        self._field_at = -math.inf
        self._rejections_seen = 0
        self._goals_refused: list[tuple[float, str]] = []
        # writer thread's: the latest of each latched channel, written again into a new file
        self._latched: dict[str, tuple[Any, Any]] = {}
        self._display_at = -math.inf

    # --- life cycle (the daemon's thread) -----------------------------------------------------

    def start(self) -> None:
        """Open the first file and the live server, start the writer and the log handler."""
        ctx = self._ctx
        self._ch: dict[str, Any] = {
            "/tf": fc.FrameTransformsChannel("/tf", context=ctx),
            "/vehicle/pose": fc.PoseInFrameChannel("/vehicle/pose", context=ctx),
            "/vehicle/setpoint": fc.PoseInFrameChannel("/vehicle/setpoint", context=ctx),
            "/obstacles": fc.SceneUpdateChannel("/obstacles", context=ctx),
            "/obstacles/cloud": fc.PointCloudChannel("/obstacles/cloud", context=ctx),
            "/route": fc.SceneUpdateChannel("/route", context=ctx),
            "/planner/field": fc.SceneUpdateChannel("/planner/field", context=ctx),
            "/log": fc.LogChannel("/log", context=ctx),
        }
        for topic, (schema_name, title, props) in (
            ("/planner/field_vectors", FIELD_SCHEMA),
            ("/status", STATUS_SCHEMA),
            ("/state", STATE_SCHEMA),
            ("/rejected", REJECTED_SCHEMA),
        ):
            self._ch[topic] = foxglove.Channel(
                topic,
                message_encoding="json",
                schema=_json_schema(schema_name, title, props),
                context=ctx,
            )
        if self.config.dir is not None:
            if self._name is None:
                self._name = "flight-" + time.strftime("%Y%m%d-%H%M%SZ", time.gmtime())
            try:
                self.config.dir.mkdir(parents=True, exist_ok=True)
                self._open(0)
            except (OSError, RuntimeError) as error:
                # a card that cannot be written must not keep the vehicle on the ground: fly,
                # say so, and keep the live view
                self.last_error = f"record.dir {self.config.dir}: {error}"
                log.error("no recording: %s", self.last_error)
        if self.config.live_port:
            try:
                self._server = foxglove.start_server(
                    name=f"apf-companion {self._vehicle_id}",
                    host=self.config.live_host,
                    port=self.config.live_port,
                    context=ctx,
                )
            except (OSError, RuntimeError) as error:  # the port taken: fly without the view
                self.last_error = f"record.live_port {self.config.live_port}: {error}"
                log.error("no live view: %s", self.last_error)
            else:
                log.info(
                    "live view on ws://%s:%d (Foxglove WebSocket, read-only)",
                    self.config.live_host,
                    self._server.port,
                )
        self._thread = threading.Thread(target=self._run, name="apf-recorder", daemon=True)
        self._thread.start()
        self._handler = _Handler(self)
        logging.getLogger("apf_companion").addHandler(self._handler)

    @property
    def live_port(self) -> int | None:
        """The live server's port (the one bound, for live_port chosen by the system)."""
        return None if self._server is None else int(self._server.port)

    def close(self) -> None:
        """Stop taking records, write what waits, finish the file (summary, footer)."""
        if self._handler is not None:
            logging.getLogger("apf_companion").removeHandler(self._handler)
            self._handler = None
        if self._thread is not None:
            self._stop.set()  # the writer takes what waits, then finishes the file
            self._thread.join()
            self._thread = None
        if self._server is not None:
            self._server.stop()
            self._server = None

    def status(self) -> dict[str, Any]:
        """The status's ``recorder`` key."""
        current = self.files[-1] if self.files else None
        return {
            "file": None if current is None else str(current),
            "written": self.written,
            "dropped": self.dropped,
            "errors": self.errors,
            "files_deleted": len(self.deleted),
            "live_port": self.live_port,
            "last_error": self.last_error,
            "cpu_s": self.writer_cpu_s + self.tick_cpu_s,
        }

    # --- the loop's side: cheap, never waits ----------------------------------------------------

    def _offer(self, item: _Tick | _Line) -> None:
        # len then append is not one step: with several producers the queue may pass its
        # capacity by one record a thread, which bounds it all the same
        if len(self._pending) >= self._capacity:
            with self._drop_lock:  # the loop's and the logging threads' drops, counted alike
                self.dropped += 1
            return
        self._pending.append(item)

    def rejected(self, now_w: float, message: str) -> None:
        """An input the daemon itself refused (a goal), for the next tick's record."""
        self._goals_refused.append((now_w, message))

    def tick(
        self,
        now_w: float,
        vs: VehicleState,
        decision: Decision,
        previous: str,
        snapshot: Snapshot,
        state: ServiceState,
        status: dict[str, Any] | None,
    ) -> None:
        """One tick's record: the new position, the setpoint, a state change, the obstacles
        (when changed, at most every OBSTACLE_PERIOD_S), the route (when changed), the field
        (every FIELD_PERIOD_S), the status (when the tick built one), new rejections."""
        cpu0 = time.thread_time()
        self._tick(now_w, vs, decision, previous, snapshot, state, status)
        self.tick_cpu_s += time.thread_time() - cpu0

    def _tick(
        self,
        now_w: float,
        vs: VehicleState,
        decision: Decision,
        previous: str,
        snapshot: Snapshot,
        state: ServiceState,
        status: dict[str, Any] | None,
    ) -> None:
        position = None
        position_t = now_w
        if vs.position_ned is not None and vs.position_time != self._last_position_time:
            self._last_position_time = vs.position_time
            position = vs.position_ned
            if vs.position_time is not None:
                position_t = now_w - (vs.now - vs.position_time)
        attitude = (vs.roll_rad or 0.0, vs.pitch_rad or 0.0, vs.yaw_rad or 0.0)
        obstacles = None
        since = now_w - self._obstacles_at
        changed = snapshot.version != self._obstacles_version
        if (changed and since >= OBSTACLE_PERIOD_S) or since >= OBSTACLE_REFRESH_S:
            self._obstacles_at, self._obstacles_version = now_w, snapshot.version
            obstacles = self._fusion.named_groups()
        keeper = state.route
        points = None if keeper is None or keeper.route is None else keeper.route.points
        route = None
        if points is not self._route_key:
            self._route_key = points
            route = (points,)
        field = None
        here = vs.position_ned
        goal = decision.goal
        if here is not None and goal is not None and now_w - self._field_at >= FIELD_PERIOD_S:
            self._field_at = now_w
            p = np.asarray(here, dtype=np.float64)
            g = np.asarray(goal, dtype=np.float64)
            f = field_at(p, g, snapshot.obstacles, self._params)
            field = (p, g, f.f_att, f.f_rep, float(f.u_att), float(f.u_rep))
        rejected: list[tuple[int | None, float, str]] = []
        if snapshot.rejected_reports > self._rejections_seen:
            rejected.extend(self._fusion.rejections_after(self._rejections_seen))
            self._rejections_seen = snapshot.rejected_reports
        if self._goals_refused:
            rejected.extend((None, t, msg) for t, msg in self._goals_refused)
            self._goals_refused = []
        change = None
        if decision.state != previous:
            change = (previous, decision.state, decision.reason)
        self._offer(
            _Tick(
                t=now_w,
                position=position,
                position_t=position_t,
                attitude=attitude,
                setpoint=decision.setpoint,
                setpoint_yaw=decision.yaw_rad,
                change=change,
                obstacles=obstacles,
                route=route,
                field=field,
                status=status,
                rejected=tuple(rejected),
            )
        )

    # --- the writer thread -------------------------------------------------------------------

    def _run(self) -> None:
        next_flush = time.monotonic() + self._flush_period_s
        while True:
            stopping = self._stop.wait(min(DRAIN_PERIOD_S, self._flush_period_s))
            self._drain()
            if time.monotonic() >= next_flush:
                next_flush = time.monotonic() + self._flush_period_s
                try:
                    self._flush()
                except (OSError, RuntimeError) as error:  # the card gone or full: records drop
                    self.errors += 1
                    self.last_error = f"{type(error).__name__}: {error}"
            self.writer_cpu_s = time.thread_time()  # this thread's, since it began
            if stopping:
                break
        self._close_file()
        self.writer_cpu_s = time.thread_time()

    def _drain(self) -> None:
        """Write every record that waits, oldest first."""
        pending = self._pending
        while pending:
            item = pending.popleft()
            try:
                if isinstance(item, _Line):
                    self._write_line(item.record)
                else:
                    self._write_tick(item)
            except Exception as exc:  # a record that cannot be built must not end the thread
                self.errors += 1
                self.last_error = f"{type(exc).__name__}: {exc}"

    def _log(self, topic: str, message: Any, t: float, latch: bool = False) -> None:
        ns = int(t * 1e9)
        self._ch[topic].log(message, log_time=ns)
        self.written += 1
        if latch:
            self._latched[topic] = (message, t)

    def _write_line(self, record: logging.LogRecord) -> None:
        t = record.created
        self._log(
            "/log",
            m.Log(
                timestamp=scene.timestamp(t),
                level=_LEVELS.get(record.levelno, m.LogLevel.Unknown),
                message=record.getMessage(),
                name=record.name,
                file=record.pathname,
                line=record.lineno,
            ),
            t,
        )

    def _write_tick(self, tick: _Tick) -> None:
        t = tick.t
        roll, pitch, yaw = tick.attitude
        attitude = scene.quaternion_ned(roll, pitch, yaw)
        display = t - self._display_at >= DISPLAY_PERIOD_S
        if display or tick.position is not None:
            if display:
                self._display_at = t
            self._log("/tf", scene.transforms(t, tick.position, attitude, display), t)
        if tick.position is not None:
            self._log("/vehicle/pose", scene.pose(tick.position_t, tick.position, attitude), t)
        if tick.setpoint is not None:
            heading = scene.quaternion_ned(
                0.0, 0.0, yaw if tick.setpoint_yaw is None else tick.setpoint_yaw
            )
            self._log("/vehicle/setpoint", scene.pose(t, tick.setpoint, heading), t)
        if tick.change is not None:
            before, after, reason = tick.change
            body = {"stamp": t, "from": before, "to": after, "reason": reason,
                    "position": _listed(tick.position)}  # fmt: skip
            self._log("/state", json.dumps(body).encode(), t)
        if tick.obstacles is not None:
            update, cloud = scene.obstacles_scene(t, tick.obstacles)
            self._log("/obstacles", update, t, latch=True)
            self._log("/obstacles/cloud", scene.point_cloud(t, cloud), t, latch=True)
        if tick.route is not None:
            z = float(tick.position[2]) if tick.position is not None else 0.0
            self._log("/route", scene.route_scene(t, tick.route[0], z), t, latch=True)
        if tick.field is not None:
            p, g, f_att, f_rep, u_att, u_rep = tick.field
            self._log("/planner/field", scene.field_scene(t, p, f_att, f_rep), t)
            body = {"stamp": t, "position": _listed(p), "goal": _listed(g),
                    "attraction": _listed(f_att), "repulsion": _listed(f_rep),
                    "u_att": u_att, "u_rep": u_rep}  # fmt: skip
            self._log("/planner/field_vectors", json.dumps(body).encode(), t)
        if tick.status is not None:
            self._log("/status", json.dumps(tick.status, default=_plain).encode(), t)
        for number, at, message in tick.rejected:
            what, _, reason = message.partition(": ")
            body = {"stamp": at, "number": number, "input": what, "reason": reason or message}
            self._log("/rejected", json.dumps(body).encode(), at)

    # --- files -------------------------------------------------------------------------------

    def _path(self, part: int) -> Path:
        assert self.config.dir is not None and self._name is not None
        suffix = "" if part == 0 else f"-{part:03d}"
        return self.config.dir / f"{self._name}{suffix}.mcap"

    def _open(self, part: int) -> None:
        path = self._path(part)
        options = MCAPWriteOptions(chunk_size=CHUNK_BYTES, compression_threads=0)
        self._writer = foxglove.open_mcap(
            path, allow_overwrite=True, context=self._ctx, writer_options=options
        )
        self.files.append(path)
        self._part = part
        self._cap()

    def _flush(self) -> None:
        if self._writer is None:
            return
        self._writer.flush()
        path = self.files[-1]
        try:
            size = path.stat().st_size
        except OSError:
            return
        if size >= self.config.max_file_mb * MB:
            self._writer.close()
            self._open(self._part + 1)
            for topic, (message, t) in list(self._latched.items()):
                self._log(topic, message, t)  # the picture in force, at the top of the new file
            self._display_at = -math.inf  # and the display frame with the next tick

    def _close_file(self) -> None:
        if self._writer is not None:
            with contextlib.suppress(Exception):
                self._writer.close()
            self._writer = None

    def _cap(self) -> None:
        """Delete the oldest flight*.mcap of the directory until they leave room for the new
        file to grow to record.max_file_mb within record.max_total_mb."""
        assert self.config.dir is not None
        current = self.files[-1]
        found = []
        for path in self.config.dir.glob(FILE_GLOB):
            if path == current:
                continue
            with contextlib.suppress(OSError):
                st = path.stat()
                found.append((st.st_mtime, path.name, path, st.st_size))
        found.sort()
        total = sum(size for *_, size in found)
        limit = (self.config.max_total_mb - self.config.max_file_mb) * MB
        for _, _, path, size in found:
            if total <= limit:
                break
            try:
                os.remove(path)
            except OSError:
                continue
            total -= size
            self.deleted.append(path)


def _listed(values: Any) -> list[float] | None:
    return None if values is None else [float(v) for v in values]


def _plain(value: Any) -> Any:
    """json.dumps's fallback for numpy values in the status."""
    if isinstance(value, np.ndarray):
        return value.tolist()
    if isinstance(value, np.generic):
        return value.item()
    return str(value)
