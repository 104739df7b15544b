"""Fusion of the obstacle feeds into the one snapshot the planner reads (CONTRACT section 3). Pure.

`Fusion` owns, for every source, its latest accepted report (replaced whole; ``[]`` clears it;
expired at stamp + ttl), the source policies (``required`` fails closed: the snapshot is *held*
while such a source is unheard, expired or dead; ``optional`` fails open: its obstacles just
expire), liveliness (a token that disappears kills its source at once), a short pose history that
places ``body_frd`` reports where the vehicle was at their stamp, the other vehicles (moving
spheres), and the counters of what was rejected or dropped. Time is always a parameter.

Memory is bounded whatever the feeds do: at most ``feeds.max_sources`` sources and as many other
vehicles, each report bounded by the decoder's limits, a fixed-length pose history.
"""

from __future__ import annotations

import math
from collections import deque
from collections.abc import Mapping
from dataclasses import dataclass
from types import MappingProxyType

import numpy as np

from apf_companion import frames
from apf_companion.codec import ros2
from apf_companion.codec.reports import ObstacleReport, ReportLimits, decode_report
from apf_companion.config import FeedsConfig, Ros2TopicConfig, SourcePolicy
from apf_companion.errors import ReportError
from apf_companion.geometry import ObstacleSet, PreparedObstacles, Primitive, distance_to
from apf_companion.memory import SensorMemory

PREPARED_ALONE_POINTS = 512  # a report this large is indexed on its own and kept (_parts)
POSE_HISTORY_LEN = 512  # poses kept (about 10 s at 50 Hz)
POSE_TOLERANCE_S = 0.5  # a body_frd stamp may lie this far outside the pose history, s
SHARED_PREFIX = "shared/"  # source names of apf/shared/obstacles/<src> reports
# ROS 2 sensor returns are thinned to one a voxel of this size (local NED, m) before they are
# indexed: a 3-D lidar's 30,000 points a scan lie centimetres apart near the vehicle, and the
# index's clustering costs per point while the field it builds does not depend on the sampling
# density (DESIGN.md, ObstacleSet.build). A kept point is a real return, never moved; the points
# dropped lie within one voxel diagonal (0.17 m) of one that is kept, on the same surface.
ROS2_VOXEL_M = 0.1
# A depth image is deprojected at one pixel in ceil(width / DEPTH_COLUMNS) each way (640 x 480:
# one in 8, 80 x 60 points) before the voxel thinning: neighbouring pixels of a VGA camera lie
# millimetres apart at a few metres, far below the index's resolution.
DEPTH_COLUMNS = 80


@dataclass(frozen=True)
class SourceStatus:
    """One source as of the snapshot: age of its report (s; None if never heard), primitives it
    holds (a cloud counts its points), its policy, and liveliness (None: it declares no token)."""

    age_s: float | None
    count: int
    policy: SourcePolicy
    alive: bool | None
    stamp: float | None  # stamp of the report in force, unix s

    def age_at(self, now: float) -> float | None:
        """The report's age at ``now`` (the snapshot is cached, so its ``age_s`` may be older)."""
        return None if self.stamp is None else now - self.stamp


@dataclass(frozen=True, eq=False)
class Snapshot:
    """What the planner believes at ``built_at``: immutable; a new object only when something
    changed or expired."""

    obstacles: ObstacleSet
    version: int  # bumped on every change of the obstacles, so the control loop can replan
    sources: Mapping[str, SourceStatus]
    held: bool  # a required source is unheard, expired or dead: do not fly on this picture
    hold_reason: str | None
    obstacle_count: int  # primitives over all sources and other vehicles, a cloud its points
    rejected_reports: int  # every report rejected since start
    last_error: str | None
    dropped: Mapping[str, int]  # what the limits refused, by reason
    built_at: float

    def nearest(self, position: np.ndarray) -> float:
        """Signed surface distance from ``position`` to the nearest obstacle (inf if none), m."""
        return float(self.obstacles.distance(np.asarray(position, dtype=np.float64)))


@dataclass(frozen=True, eq=False)
class _Entry:
    """A source's report in force, already in local NED."""

    primitives: tuple[Primitive, ...]
    stamp: float
    expires_at: float
    count: int


@dataclass(frozen=True, eq=False)
class _Vehicle:
    position: np.ndarray
    stamp: float
    expires_at: float


class Fusion:
    """Per-source latest reports, policies, liveliness, poses and other vehicles -> `Snapshot`."""

    def __init__(self, feeds: FeedsConfig, cell_size_m: float) -> None:
        self._feeds = feeds
        self.limits = ReportLimits.from_feeds(feeds)
        self._cell_size_m = cell_size_m
        # Decoding bounds every coordinate and radius of a local report by feeds.max_coordinate_m,
        # so its surfaces lie within twice that: when the index holds that much, only reports
        # moved here from the body frame need the check (see _check_extent).
        self._reach_m = ObstacleSet.max_coordinate_m(cell_size_m)
        self._check_local = 2.0 * feeds.max_coordinate_m > self._reach_m
        self._entries: dict[str, _Entry] = {}
        self._last_heard: dict[str, float] = {}  # required sources only: stamp of last report
        self._dead_since: dict[str, float] = {}  # sources whose liveliness token disappeared
        self._alive: dict[str, bool] = {}
        self._vehicles: dict[str, _Vehicle] = {}
        # (t, position, yaw, roll, pitch): ATTITUDE's angles, rad
        self._poses: deque[tuple[float, np.ndarray, float, float, float]] = deque(
            maxlen=POSE_HISTORY_LEN
        )
        self._mounts: dict[str, tuple[np.ndarray, np.ndarray]] = {}  # ROS 2 source -> (R, t)
        self._cameras: dict[str, ros2.CameraModel] = {}  # ROS 2 depth source -> its CameraInfo
        self._memories: dict[str, SensorMemory] = {}  # ROS 2 sources with a memory_s
        self._rejected = 0
        self._last_error: str | None = None
        self._dropped: dict[str, int] = {}
        self._version = 0
        self._counters_changed = True
        self._snapshot: Snapshot | None = None
        self._obstacles: ObstacleSet | None = None
        self._obstacles_version = -1
        self._builds = 0
        # The reports grouped for the index (clouds clustered), by the first source of each
        # part, with the primitives they were prepared from (see _parts).
        self._prepared: dict[str, tuple[tuple[tuple[Primitive, ...], ...], PreparedObstacles]] = {}
        self._vehicles_prepared: tuple[tuple[_Vehicle, ...], PreparedObstacles] | None = None

    # --- inputs -------------------------------------------------------------------------------

    def policy(self, source: str) -> SourcePolicy:
        """The configured policy of ``source`` (``optional`` unless the config says otherwise)."""
        conf = self._feeds.sources.get(source)
        return conf.policy if conf is not None else "optional"

    def default_ttl_s(self, source: str) -> float:
        conf = self._feeds.sources.get(source)
        if conf is not None and conf.ttl_s is not None:
            return conf.ttl_s
        return self._feeds.default_ttl_s

    def accept(self, source: str, report: ObstacleReport, now: float, shared: bool = False) -> bool:
        """Make ``report`` the one in force for ``source`` (``shared/<source>`` if shared).

        Returns False when the report is not used: refused by a limit or out of order (counted in
        ``dropped``), or a ``body_frd`` report with no pose near its stamp (counted as rejected).
        """
        name = SHARED_PREFIX + source if shared else source
        if name not in self._entries and len(self._entries) >= self._feeds.max_sources:
            self._drop("sources")
            return False
        dead_since = self._dead_since.get(name)
        if dead_since is not None:
            if report.stamp <= dead_since:
                # measured before the token vanished: in flight when the feed died
                self._drop("from_dead_source")
                return False
            del self._dead_since[name]
            self._alive.pop(name, None)
        previous = self._entries.get(name)
        if previous is not None and report.stamp < previous.stamp:
            self._drop("out_of_order")
            return False
        ttl = report.ttl if report.ttl is not None else self.default_ttl_s(name)
        expires_at = report.stamp + ttl
        if expires_at <= now:
            self._drop("expired_on_arrival")
            return False
        primitives = report.obstacles
        try:
            if report.frame == "body_frd" and primitives:
                primitives = self._to_local(primitives, report.stamp)
                self._check_extent(primitives)
            elif self._check_local:
                self._check_extent(primitives)
        except ReportError as exc:
            self.reject(name, exc, now)
            return False
        if self.policy(name) == "required":
            self._last_heard[name] = report.stamp
        if previous is not None and _same_primitives(previous.primitives, primitives):
            # The source repeats what it holds (a static scene republished): its stamp and
            # expiry move on, its obstacles and their index stay; no rebuild.
            self._entries[name] = _Entry(
                previous.primitives, report.stamp, expires_at, report.count
            )
            self._counters_changed = True
            return True
        self._entries[name] = _Entry(primitives, report.stamp, expires_at, report.count)
        self._changed()
        return True

    def ingest(
        self,
        source: str,
        payload: bytes,
        encoding: str,
        attachment: bytes | None,
        now: float,
        shared: bool = False,
    ) -> bool:
        """Decode a raw report (as the Zenoh link hands it over) and `accept` or `reject` it."""
        try:
            report = decode_report(payload, encoding, attachment, now, self.limits)
        except ReportError as exc:
            self.reject(SHARED_PREFIX + source if shared else source, exc, now)
            return False
        return self.accept(source, report, now, shared)

    def ingest_ros2(self, entry: Ros2TopicConfig, payload: bytes, now: float) -> bool:
        """Decode a ROS 2 message of ``entry``'s topic (CDR, as rmw_zenoh carries it), place its
        points in local NED and make them the report in force for ``entry.source``.

        A ``sensor`` topic is placed with its mount and the vehicle's full attitude and position
        at the message's stamp; a ``map_enu`` one is turned from ENU into NED. The stamp is
        ``header.stamp`` (unix time), held to the rules of every report: further ahead than
        ``feeds.max_future_s`` or older than the source's ttl is rejected (a sender on simulated
        time: ``stamp: receipt`` takes the time of arrival instead)."""
        name = entry.source
        try:
            if len(payload) > self.limits.max_payload_bytes:
                raise ReportError(
                    "payload",
                    f"{len(payload)} bytes, more than {self.limits.max_payload_bytes}",
                )
            if entry.type == ros2.IMAGE:
                camera = self._cameras.get(name)
                if camera is None:
                    raise ReportError(
                        "camera_info", f"no CameraInfo on {entry.camera_info} yet: K unknown"
                    )
                stride = max(1, math.ceil(camera.width / DEPTH_COLUMNS))
                message = ros2.decode_depth_image(payload, camera, stride, self.limits.max_points)
            else:
                message = ros2.decode(entry.type, payload, self.limits.max_points)
            stamp = now if entry.stamp == "receipt" else message.stamp
            ttl = self.default_ttl_s(name)
            if stamp > now + self.limits.max_future_s:
                raise ReportError(
                    "header.stamp",
                    f"{stamp - now:.3f} s in the future (limit {self.limits.max_future_s} s): "
                    "clocks apart?",
                )
            if stamp + ttl <= now:
                raise ReportError(
                    "header.stamp",
                    f"stale: {now - stamp:.3f} s old, beyond its ttl of {ttl:g} s (a sender on "
                    "simulated time? then set stamp: receipt)",
                )
            points = self._place(entry, message, stamp)
            if points.shape[0] and float(np.abs(points).max()) > self.limits.max_coordinate_m:
                raise ReportError(
                    "points",
                    f"a point lies beyond +-{self.limits.max_coordinate_m:g} m of the origin",
                )
            cloud = (Primitive("cloud", points, 0.0),) if points.shape[0] else ()
            self._check_extent(cloud)
        except ReportError as exc:
            self.reject(name, exc, now)
            return False
        return self.accept(name, ObstacleReport("local_ned", stamp, None, cloud), now)

    def ros2_camera_info(self, entry: Ros2TopicConfig, payload: bytes, now: float) -> bool:
        """Keep the intrinsics of ``entry``'s camera (its CameraInfo topic) for its images; a
        malformed one is rejected and the last good one stays."""
        try:
            self._cameras[entry.source] = ros2.decode_camera_info(payload)
        except ReportError as exc:
            self.reject(entry.source, ReportError(f"camera_info.{exc.path}", exc.reason), now)
            return False
        return True

    def _place(
        self, entry: Ros2TopicConfig, message: ros2.SensorPoints, stamp: float
    ) -> np.ndarray:
        """The entry's points in local NED, without those its crop box and minimum height
        ignore, and with what its memory still holds."""
        if entry.frame == "map_enu":
            return _thin(self._above(entry, frames.enu_to_ned(message.points)), ROS2_VOXEL_M)
        mount = self._mounts.get(entry.source)
        if mount is None:
            mount = frames.mount_to_frd(entry.mount.xyz, entry.mount.rpy_deg)
            self._mounts[entry.source] = mount
        position, yaw, roll, pitch = self._pose_at(stamp, f"{entry.topic} message")
        body = frames.apply(message.points, *mount)
        if entry.crop_box is not None:
            flu = body @ frames.FLU_TO_FRD  # FRD -> FLU (the matrix is its own inverse)
            low, high = (np.asarray(c) for c in entry.crop_box)
            body = body[~((flu >= low) & (flu <= high)).all(axis=1)]
        placed = self._above(entry, frames.frd_to_ned(body, position, roll, pitch, yaw))
        placed = _thin(placed, ROS2_VOXEL_M)
        if entry.memory_s is None:
            return placed
        memory = self._memories.get(entry.source)
        if memory is None:
            memory = SensorMemory(entry.memory_s, self.limits.max_points)
            self._memories[entry.source] = memory
        attitude = frames.rpy_matrix(roll, pitch, yaw)
        rotation = attitude @ mount[0]  # the sensor's frame -> local NED
        origin = position + attitude @ mount[1]
        remembered = memory.update(placed, stamp, message.view, rotation, origin)
        return _thin(remembered, ROS2_VOXEL_M)

    @staticmethod
    def _above(entry: Ros2TopicConfig, points: np.ndarray) -> np.ndarray:
        """``points`` without those below the entry's minimum height (the ground)."""
        if entry.min_height_m is None:
            return points
        return points[-points[:, 2] >= entry.min_height_m]

    @property
    def rejected_reports(self) -> int:
        """Reports rejected since start (one per report)."""
        return self._rejected

    @property
    def last_error(self) -> str | None:
        """What was wrong with the last rejected report (source-prefixed), if any."""
        return self._last_error

    def reject(self, source: str, error: ReportError, now: float) -> None:
        """Count a report of ``source`` that could not be used; its previous report stays."""
        self._rejected += 1
        self._last_error = f"{source}: {error}"
        self._counters_changed = True

    def record_pose(
        self,
        t: float,
        position: np.ndarray,
        yaw_rad: float,
        roll_rad: float = 0.0,
        pitch_rad: float = 0.0,
    ) -> None:
        """The vehicle's local NED position and attitude (ATTITUDE's 3-2-1 Euler angles of body
        FRD about NED) at ``t`` (unix s), in time order."""
        pos = np.asarray(position, dtype=np.float64).reshape(-1)
        if pos.shape[0] == 2:
            pos = np.append(pos, 0.0)
        if self._poses and t < self._poses[-1][0]:
            return  # out of order: the history stays sorted
        if self._poses and t == self._poses[-1][0]:
            # the same vehicle sample seen again on the next tick: keep one entry per stamp,
            # so the bounded history covers time rather than repeats
            self._poses.pop()
        self._poses.append((t, pos[:3].copy(), float(yaw_rad), float(roll_rad), float(pitch_rad)))

    def other_vehicle(self, vid: str, position: np.ndarray, stamp: float) -> None:
        """Another vehicle at ``position`` (our local NED) at ``stamp``: a sphere of
        ``feeds.other_vehicle_radius_m`` until stamp + ``feeds.default_ttl_s``."""
        if vid not in self._vehicles and len(self._vehicles) >= self._feeds.max_sources:
            self._drop("vehicles")
            return
        previous = self._vehicles.get(vid)
        if previous is not None and stamp < previous.stamp:
            self._drop("out_of_order")
            return
        pos = np.asarray(position, dtype=np.float64).reshape(-1).copy()
        if (
            pos.shape[0] not in (2, 3)
            or not np.isfinite(pos).all()
            or _extent_m(pos, self._feeds.other_vehicle_radius_m) > self._reach_m
        ):
            self._drop("bad_vehicle_position")
            return
        self._vehicles[vid] = _Vehicle(pos, stamp, stamp + self._feeds.default_ttl_s)
        self._changed()

    def source_alive(self, source: str, alive: bool, now: float | None = None) -> None:
        """Liveliness of ``source`` (full name, e.g. ``lidar`` or ``shared/map``): a token that
        disappears kills the source at once; its report no longer counts."""
        if not alive:
            if source not in self._alive and len(self._alive) >= 2 * self._feeds.max_sources:
                self._drop("liveliness")
                return
            self._alive[source] = False
            entry = self._entries.pop(source, None)
            # reports stamped up to the death (or its last report) were in flight: ignore them
            died = now if now is not None else (entry.stamp if entry is not None else -math.inf)
            self._dead_since[source] = died
            self._changed()
            return
        if source not in self._alive and len(self._alive) >= 2 * self._feeds.max_sources:
            self._drop("liveliness")
            return
        self._alive[source] = True
        self._dead_since.pop(source, None)
        self._counters_changed = True

    def nearest_report(self, source: str, position: np.ndarray) -> float:
        """Signed surface distance from ``position`` (local NED) to the report in force of
        ``source`` (its full name, ``shared/`` included; inf if it holds none), from the report's
        own primitives: no snapshot is built. A snapshot holding the report is at least this
        close, and as close when nothing else is nearer."""
        entry = self._entries.get(source)
        return math.inf if entry is None else distance_to(entry.primitives, position)

    def nearest_vehicle(self, vid: str, position: np.ndarray) -> float:
        """The same for the other vehicle ``vid`` (its sphere; inf if it is not known)."""
        vehicle = self._vehicles.get(vid)
        if vehicle is None:
            return math.inf
        radius = self._feeds.other_vehicle_radius_m
        return distance_to([Primitive("sphere", vehicle.position[np.newaxis, :], radius)], position)

    # --- the snapshot -------------------------------------------------------------------------

    @property
    def version(self) -> int:
        """Bumped on every change of the obstacles (a repeated report changes none); the
        `Snapshot.version` of the next snapshot."""
        return self._version

    @property
    def builds(self) -> int:
        """Obstacle index builds (merges of the prepared parts) since start: one per snapshot
        taken after the obstacles changed, however many changes came in between."""
        return self._builds

    def snapshot(self, now: float) -> Snapshot:
        """The fused picture at ``now``; the cached object unless something changed or expired."""
        expired = [name for name, e in self._entries.items() if e.expires_at <= now]
        for name in expired:
            del self._entries[name]
        gone = [vid for vid, v in self._vehicles.items() if v.expires_at <= now]
        for vid in gone:
            del self._vehicles[vid]
        if expired or gone:
            self._changed()
        held, reason = self._hold(now)
        cached = self._snapshot
        if (
            cached is not None
            and not self._counters_changed
            and cached.version == self._version
            and cached.held == held
            and cached.hold_reason == reason
        ):
            return cached
        if self._obstacles is None or self._obstacles_version != self._version:
            self._obstacles = ObstacleSet.merge(self._parts())
            self._obstacles_version = self._version
            self._builds += 1
        sources: dict[str, SourceStatus] = {}
        for name, entry in self._entries.items():
            sources[name] = SourceStatus(
                now - entry.stamp,
                entry.count,
                self.policy(name),
                self._alive.get(name),
                entry.stamp,
            )
        for name, conf in self._feeds.sources.items():
            if conf.policy == "required" and name not in sources:
                sources[name] = SourceStatus(None, 0, "required", self._alive.get(name), None)
        count = sum(e.count for e in self._entries.values()) + len(self._vehicles)
        snap = Snapshot(
            obstacles=self._obstacles,
            version=self._version,
            sources=MappingProxyType(sources),
            held=held,
            hold_reason=reason,
            obstacle_count=count,
            rejected_reports=self._rejected,
            last_error=self._last_error,
            dropped=MappingProxyType(dict(self._dropped)),
            built_at=now,
        )
        self._snapshot = snap
        self._counters_changed = False
        return snap

    def primitives_except(self, excluded: frozenset[str]) -> tuple[Primitive, ...]:
        """The primitives in force (local NED) of every source but ``excluded``, then the other
        vehicles as spheres, as of the last `snapshot` (which drops what expired): what the
        companion passes on to the autopilot (`apf_companion.proximity`)."""
        out = [p for name, e in self._entries.items() if name not in excluded for p in e.primitives]
        radius = self._feeds.other_vehicle_radius_m
        out.extend(
            Primitive("sphere", v.position[np.newaxis, :], radius) for v in self._vehicles.values()
        )
        return tuple(out)

    def pose_at(self, stamp: float) -> tuple[np.ndarray, float]:
        """The vehicle's position and yaw at ``stamp`` from the pose history (ReportError when
        the history does not reach it): where a sensor reading of that time was taken."""
        position, yaw, _, _ = self._pose_at(stamp, "proximity reading")
        return position, yaw

    # --- internals ----------------------------------------------------------------------------

    def _parts(self) -> list[PreparedObstacles]:
        """Every source's primitives prepared for the index, in source order, then the other
        vehicles: the same primitives, in the same order, as one build of all.

        A large report (a cloud of PREPARED_ALONE_POINTS or more) is one part, prepared when it
        arrives and kept while it is in force, so a small report elsewhere does not re-cluster
        it. Consecutive small reports are prepared together as one part (a call per source
        would cost more than the vectorised whole: a hundred small sources), again only when
        one of them changed."""
        parts: list[PreparedObstacles] = []
        kept: dict[str, tuple[tuple[tuple[Primitive, ...], ...], PreparedObstacles]] = {}
        run: list[tuple[str, _Entry]] = []

        def add(group: list[tuple[str, _Entry]]) -> None:
            name = group[0][0]
            # a repeated report keeps its primitives (accept): those compare by identity
            held = tuple(entry.primitives for _, entry in group)
            cached = self._prepared.get(name)
            if cached is None or cached[0] != held:
                primitives = [p for prims in held for p in prims]
                cached = (held, ObstacleSet.prepare(primitives, self._cell_size_m))
            kept[name] = cached
            parts.append(cached[1])

        for name, entry in self._entries.items():
            if sum(p.points.shape[0] for p in entry.primitives) >= PREPARED_ALONE_POINTS:
                if run:
                    add(run)
                    run = []
                add([(name, entry)])
            else:
                run.append((name, entry))
        if run:
            add(run)
        self._prepared = kept
        vehicles = tuple(self._vehicles.values())
        if self._vehicles_prepared is None or self._vehicles_prepared[0] != vehicles:
            radius = self._feeds.other_vehicle_radius_m
            spheres = [Primitive("sphere", v.position[np.newaxis, :], radius) for v in vehicles]
            self._vehicles_prepared = (vehicles, ObstacleSet.prepare(spheres, self._cell_size_m))
        parts.append(self._vehicles_prepared[1])
        return parts

    def _changed(self) -> None:
        self._version += 1
        self._counters_changed = True

    def _drop(self, reason: str) -> None:
        self._dropped[reason] = self._dropped.get(reason, 0) + 1
        self._counters_changed = True

    def _hold(self, now: float) -> tuple[bool, str | None]:
        """Held while a required source is dead, never heard from, or its report expired."""
        reasons: list[str] = []
        for name in sorted(self._feeds.sources):
            if self._feeds.sources[name].policy != "required":
                continue
            if self._alive.get(name) is False:
                reasons.append(f"required source {name!r} is dead (liveliness token gone)")
            elif name in self._entries:
                continue
            elif name not in self._last_heard:
                reasons.append(f"required source {name!r} not heard from yet")
            else:
                silent = now - self._last_heard[name]
                reasons.append(f"required source {name!r} silent for {silent:.1f} s")
        if not reasons:
            return False, None
        return True, "; ".join(reasons)

    def _pose_at(
        self, stamp: float, what: str = "body_frd report"
    ) -> tuple[np.ndarray, float, float, float]:
        """Position, yaw, roll and pitch at ``stamp``, interpolated; the nearest end within
        POSE_TOLERANCE_S."""
        if not self._poses:
            raise ReportError("frame", f"{what} but no vehicle pose is known yet")
        first_t, first_p, first_y, first_r, first_q = self._poses[0]
        last_t, last_p, last_y, last_r, last_q = self._poses[-1]
        if stamp <= first_t:
            if first_t - stamp > POSE_TOLERANCE_S:
                raise ReportError(
                    "stamp", f"{what} {first_t - stamp:.2f} s older than the pose history"
                )
            return first_p, first_y, first_r, first_q
        if stamp >= last_t:
            if stamp - last_t > POSE_TOLERANCE_S:
                raise ReportError(
                    "stamp", f"{what} {stamp - last_t:.2f} s newer than the last pose"
                )
            return last_p, last_y, last_r, last_q
        # the history is short and sorted: bisect on the times
        times = [p[0] for p in self._poses]
        lo, hi = 0, len(times) - 1
        while hi - lo > 1:
            mid = (lo + hi) // 2
            if times[mid] <= stamp:
                lo = mid
            else:
                hi = mid
        t0, p0, y0, r0, q0 = self._poses[lo]
        t1, p1, y1, r1, q1 = self._poses[hi]
        w = 0.0 if t1 == t0 else (stamp - t0) / (t1 - t0)
        # each angle along the shorter arc, so 179 deg -> -179 deg passes through 180, not 0
        return (
            p0 + w * (p1 - p0),
            y0 + w * _arc(y0, y1),
            r0 + w * _arc(r0, r1),
            q0 + w * _arc(q0, q1),
        )

    def _check_extent(self, primitives: tuple[Primitive, ...]) -> None:
        """ReportError naming the first primitive whose surface lies beyond what the obstacle
        index holds (a body-frame report placed with a pose far out, or a grid too fine for
        feeds.max_coordinate_m): such a report is rejected, not left to fail the snapshot."""
        for i, p in enumerate(primitives):
            extent = _extent_m(p.points, p.radius)
            if extent > self._reach_m:
                raise ReportError(
                    f"obstacles[{i}]",
                    f"lies {extent:g} m from the local origin, beyond the {self._reach_m:g} m "
                    f"the obstacle index holds at planner.g0 = {self._cell_size_m:g} m",
                )

    def _to_local(self, primitives: tuple[Primitive, ...], stamp: float) -> tuple[Primitive, ...]:
        """body_frd (x forward, y right, z down) -> local NED with the pose at ``stamp``."""
        position, yaw, _, _ = self._pose_at(stamp)
        c, s = math.cos(yaw), math.sin(yaw)
        out = []
        for p in primitives:
            pts = p.points
            moved = np.empty_like(pts)
            moved[:, 0] = position[0] + c * pts[:, 0] - s * pts[:, 1]
            moved[:, 1] = position[1] + s * pts[:, 0] + c * pts[:, 1]
            if pts.shape[1] == 3:
                moved[:, 2] = position[2] + pts[:, 2]
            out.append(Primitive(p.kind, moved, p.radius))
        return tuple(out)


def _same_primitives(a: tuple[Primitive, ...], b: tuple[Primitive, ...]) -> bool:
    """Whether two reports hold the same obstacles, bit for bit (kinds, radii, vertices)."""
    return len(a) == len(b) and all(
        x.kind == y.kind
        and x.radius == y.radius
        and x.points.shape == y.points.shape
        and x.points.tobytes() == y.points.tobytes()
        for x, y in zip(a, b, strict=True)
    )


def _thin(points: np.ndarray, voxel_m: float) -> np.ndarray:
    """The first point of ``points`` in each voxel of size ``voxel_m``, in their order."""
    n = points.shape[0]
    if n < 2:
        return points
    cells = np.floor(points / voxel_m).astype(np.int64)
    lows = [int(cells[:, k].min()) for k in range(3)]  # a column at a time: ten times faster
    spans = [int(cells[:, k].max()) - lows[k] + 1 for k in range(3)]  # Python ints: no wrap
    index_bits = (n - 1).bit_length()
    if (spans[0] * spans[1] * spans[2] - 1).bit_length() + index_bits > 63:
        _, first = np.unique(cells, axis=0, return_index=True)
    else:
        # One integer a voxel (exact), with the point's index in its low bits: one plain sort
        # (several times cheaper than np.unique's stable argsort) puts each voxel's points
        # together, its first point at the head.
        key = (cells[:, 0] - lows[0]) * spans[1] + (cells[:, 1] - lows[1])
        key *= spans[2]
        key += cells[:, 2] - lows[2]
        key <<= index_bits
        key |= np.arange(n)
        key.sort()
        voxel = key >> index_bits
        head = np.empty(n, dtype=bool)
        head[0] = True
        np.not_equal(voxel[1:], voxel[:-1], out=head[1:])
        first = key[head] & ((1 << index_bits) - 1)
    if first.shape[0] == n:
        return points
    first.sort()
    return points[first]


def _arc(a: float, b: float) -> float:
    """b - a wrapped to (-pi, pi]: the shorter way round."""
    return math.atan2(math.sin(b - a), math.cos(b - a))


def _extent_m(points: np.ndarray, radius: float) -> float:
    """How far from the local origin (on any axis) a primitive's surface may reach."""
    return float(np.abs(points).max()) + radius
