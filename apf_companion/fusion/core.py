"""Fusion of the obstacle feeds into the one snapshot the planner reads (docs/interfaces.md). Pure.

`Fusion` owns, for every source, its latest accepted report (replaced whole; ``[]`` clears it;
expired at stamp + ttl), the source policies (``required`` fails closed: the snapshot is *held*
while such a source is unheard, expired or dead; ``optional`` fails open: its obstacles just
expire), liveliness (a token that disappears kills its source at once), a short pose history that
places ``body_frd`` reports where the vehicle was at their stamp, the other vehicles (their last
position, velocity and stamp: `apf_companion.fleet` deconflicts with them; they are not obstacles
of the planner's field, DESIGN.md "The fleet term"), and the counters of what was rejected or
dropped. Time is always a parameter. The pose history is `fusion.poses`', the placing of ROS 2
messages `fusion.ros2`'s, the parts the index is built from (kept between snapshots)
`fusion.parts`'.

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

from apf_companion.codec.reports import ObstacleReport, RepeatDecoder, ReportLimits
from apf_companion.config import FeedsConfig, Ros2TopicConfig, SourcePolicy
from apf_companion.errors import ReportError
from apf_companion.fleet import Neighbour
from apf_companion.fusion.parts import PreparedParts
from apf_companion.fusion.poses import PoseHistory
from apf_companion.fusion.ros2 import ROS2_VOXEL_M, Ros2Returns
from apf_companion.geometry import ObstacleSet, Primitive, distance_to

REJECTIONS_KEPT = 64  # rejections remembered with their reasons (the flight recorder's)
SHARED_PREFIX = "shared/"  # source names of apf/shared/obstacles/<src> reports
ROS2_RESOLUTION_M = ROS2_VOXEL_M * math.sqrt(3.0)  # a voxel's diagonal (Fusion.resolution_m)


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
    vehicles: tuple[Neighbour, ...]  # the other vehicles in force (not in ``obstacles``)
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
    resolution_m: float  # see Fusion.resolution_m


@dataclass(frozen=True, eq=False)
class _Vehicle:
    position: np.ndarray
    velocity: np.ndarray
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
        self._poses = PoseHistory()
        self._ros2 = Ros2Returns(self.limits)
        # each source's last JSON report, so that a repeat with a new stamp is not decoded again
        self._repeats = RepeatDecoder(2 * feeds.max_sources)
        self._rejected = 0
        # the last REJECTIONS_KEPT rejections: (their number since start, time, message)
        self._rejections: deque[tuple[int, float, str]] = deque(maxlen=REJECTIONS_KEPT)
        self._last_error: str | None = None
        self._dropped: dict[str, int] = {}
        self._version = 0
        self._counters_changed = True
        self._snapshot: Snapshot | None = None
        self._obstacles: ObstacleSet | None = None
        self._obstacles_version = -1
        self._builds = 0
        self._parts = PreparedParts(cell_size_m)
        # the other vehicles' spheres (_spheres), kept while the vehicles stay
        self._vehicles_changed = False
        self._neighbours: tuple[Neighbour, ...] = ()

    # --- inputs -------------------------------------------------------------------------------

    def policy(self, source: str) -> SourcePolicy:
        """The configured policy of ``source`` (``optional`` unless the config says otherwise)."""
        conf = self._feeds.sources.get(source)
        return conf.policy if conf is not None else "optional"

    def default_ttl_s(self, source: str) -> float:
        return self._feeds.ttl_of(source)

    def accept(
        self,
        source: str,
        report: ObstacleReport,
        now: float,
        shared: bool = False,
        resolution_m: float = 0.0,
    ) -> bool:
        """Make ``report`` the one in force for ``source`` (``shared/<source>`` if shared), its
        surfaces sampled to within ``resolution_m`` (see `resolution_m`).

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
                previous.primitives, report.stamp, expires_at, report.count, resolution_m
            )
            self._counters_changed = True
            return True
        self._entries[name] = _Entry(
            primitives, report.stamp, expires_at, report.count, resolution_m
        )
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
        name = SHARED_PREFIX + source if shared else source
        try:
            report = self._repeats.decode(name, payload, encoding, attachment, now, self.limits)
        except ReportError as exc:
            self.reject(name, exc, now)
            return False
        return self.accept(source, report, now, shared)

    def ingest_ros2(self, entry: Ros2TopicConfig, payload: bytes, now: float) -> bool:
        """A ROS 2 message of ``entry``'s topic (CDR, as rmw_zenoh carries it), placed in local
        NED by `fusion.ros2` (its stamp held to the rules of every report), made the report in
        force for ``entry.source``, or rejected and counted."""
        report = self.ros2_report(entry, payload, now)
        return report is not None and self.accept_ros2(entry, report, now)

    def ros2_report(
        self, entry: Ros2TopicConfig, payload: bytes, now: float
    ) -> ObstacleReport | None:
        """The first half of `ingest_ros2`: the report the message makes, not yet in force
        (`accept_ros2` puts it there), or None when it is rejected (counted, named)."""
        try:
            report = self._ros2.report(
                entry, payload, now, self.default_ttl_s(entry.source), self._poses
            )
            self._check_extent(report.obstacles)
        except ReportError as exc:
            self.reject(entry.source, exc, now)
            return None
        return report

    def accept_ros2(self, entry: Ros2TopicConfig, report: ObstacleReport, now: float) -> bool:
        """The second half of `ingest_ros2`: a report of `ros2_report` made the one in force for
        ``entry.source`` (False: refused, as `accept` says)."""
        return self.accept(entry.source, report, now, resolution_m=ROS2_RESOLUTION_M)

    @staticmethod
    def nearest_ros2(report: ObstacleReport, position: np.ndarray) -> float:
        """What `nearest_report` + `resolution_m` would be at ``position`` were ``report`` (of
        `ros2_report`) in force: the "came closer" rule's measure, before the accept."""
        return distance_to(report.obstacles, position) + ROS2_RESOLUTION_M

    def ros2_reach(
        self, entry: Ros2TopicConfig, payload: bytes, now: float, position: np.ndarray
    ) -> float:
        """At most what `nearest_report` + `resolution_m` of ``entry.source`` would be at
        ``position`` (local NED, x, y, z) were this message made the source's report by
        `ingest_ros2` now, told without placing its points (`fusion.ros2.Ros2Returns.reach`):
        whether a message can bring an obstacle closer, for the price of reading its ranges.
        -inf when it cannot tell, or when `ingest_ros2` would reject it."""
        reach = self._ros2.reach(
            entry,
            payload,
            now,
            self.default_ttl_s(entry.source),
            self._poses,
            position,
            self._reach_m,
        )
        return reach + ROS2_RESOLUTION_M

    def ros2_camera_info(self, entry: Ros2TopicConfig, payload: bytes, now: float) -> bool:
        """Keep the intrinsics of ``entry``'s camera (its CameraInfo topic) for its images; a
        malformed one is rejected and the last good one stays."""
        try:
            self._ros2.camera_info(entry, payload)
        except ReportError as exc:
            self.reject(entry.source, ReportError(f"camera_info.{exc.path}", exc.reason), now)
            return False
        return True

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
        self._rejections.append((self._rejected, now, self._last_error))
        self._counters_changed = True

    def rejections_after(self, count: int) -> tuple[tuple[int, float, str], ...]:
        """The rejections numbered above ``count`` (1 for the first since start), oldest first,
        as far as the last REJECTIONS_KEPT reach: (number, time, "<source>: <reason>")."""
        if count >= self._rejected:
            return ()
        return tuple(r for r in self._rejections if r[0] > count)

    def record_pose(
        self,
        t: float,
        position: np.ndarray,
        yaw_rad: float,
        roll_rad: float = 0.0,
        pitch_rad: float = 0.0,
    ) -> None:
        """The vehicle's local NED position and attitude (ATTITUDE's 3-2-1 Euler angles of body
        FRD about NED) at ``t`` (unix s), in time order (`PoseHistory.record`)."""
        self._poses.record(t, position, yaw_rad, roll_rad, pitch_rad)

    def other_vehicle(
        self, vid: str, position: np.ndarray, stamp: float, velocity: np.ndarray | None = None
    ) -> None:
        """Another vehicle at ``position`` (our local NED) at ``stamp``, moving at ``velocity``
        (m/s, NED; None: standing): a `Neighbour` of radius ``feeds.other_vehicle_radius_m``
        until stamp + ``feeds.default_ttl_s``. It changes the snapshot's ``vehicles``, not its
        obstacles (no index build, no version bump: the planner's field is the static world's)."""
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
        vel = np.zeros_like(pos)
        if velocity is not None:
            given = np.asarray(velocity, dtype=np.float64).reshape(-1)
            if given.shape != pos.shape or not np.isfinite(given).all():
                self._drop("bad_vehicle_velocity")
                return
            vel = given.copy()
        self._vehicles[vid] = _Vehicle(pos, vel, stamp, stamp + self._feeds.default_ttl_s)
        self._vehicles_changed = True
        self._counters_changed = True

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

    def resolution_m(self, source: str) -> float:
        """How far the surfaces of ``source``'s report in force may lie from where its next
        report of the same scene puts them, by the way they were sampled: 0 for a report (its
        primitives are the surfaces), the thinning voxel's diagonal for ROS 2 returns (a new
        scan keeps other points of the same surfaces, up to that much nearer). 0 if none."""
        entry = self._entries.get(source)
        return 0.0 if entry is None else entry.resolution_m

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
        if expired:
            self._changed()
        if gone:
            self._vehicles_changed = True
            self._counters_changed = True
        if self._vehicles_changed:
            radius = self._feeds.other_vehicle_radius_m
            self._neighbours = tuple(
                Neighbour(vid, v.position, v.velocity, v.stamp, radius)
                for vid, v in sorted(self._vehicles.items())
            )
            self._vehicles_changed = False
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
            reports = [(name, entry.primitives) for name, entry in self._entries.items()]
            self._obstacles = ObstacleSet.merge(self._parts.parts(reports, ()))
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
            vehicles=self._neighbours,
            rejected_reports=self._rejected,
            last_error=self._last_error,
            dropped=MappingProxyType(dict(self._dropped)),
            built_at=now,
        )
        self._snapshot = snap
        self._counters_changed = False
        return snap

    def groups_except(self, excluded: frozenset[str]) -> tuple[tuple[Primitive, ...], ...]:
        """The primitives in force (local NED) of every source but ``excluded``, one tuple per
        source, as of the last `snapshot` (which drops what expired): what the companion passes
        on to the autopilot (`apf_companion.proximity`). Each tuple is the same object while its
        source's obstacles stay, so the receiver may keep what it derives from one
        (`proximity.SectorMap`). The other vehicles are not among them: the fleet term gives
        way to them reciprocally, and an autopilot's own avoidance braking for a vehicle that
        is giving way too would break the reciprocity (DESIGN.md, "The fleet term")."""
        return tuple(e.primitives for name, e in self._entries.items() if name not in excluded)

    def named_groups(self) -> tuple[tuple[str, tuple[Primitive, ...]], ...]:
        """`groups_except` with nothing excluded, each tuple with its source's name (the other
        vehicles as ``vehicles``): what the flight recorder draws, by source."""
        out = [(name, e.primitives) for name, e in self._entries.items()]
        radius = self._feeds.other_vehicle_radius_m
        spheres = tuple(
            Primitive("sphere", v.position.reshape(1, -1), radius)
            for _, v in sorted(self._vehicles.items())
        )
        out.append(("vehicles", spheres))
        return tuple(out)

    def pose_at(self, stamp: float) -> tuple[np.ndarray, float]:
        """The vehicle's position and yaw at ``stamp`` from the pose history (ReportError when
        the history does not reach it): where a sensor reading of that time was taken."""
        position, yaw, _, _ = self._poses.at(stamp, "proximity reading")
        return position, yaw

    # --- internals ----------------------------------------------------------------------------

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
        position, yaw, _, _ = self._poses.at(stamp)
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
    if a is b:
        return True  # a repeat decoded once (codec.reports.RepeatDecoder)
    return len(a) == len(b) and all(
        x.kind == y.kind
        and x.radius == y.radius
        and x.points.shape == y.points.shape
        and x.points.tobytes() == y.points.tobytes()
        for x, y in zip(a, b, strict=True)
    )


def _extent_m(points: np.ndarray, radius: float) -> float:
    """How far from the local origin (on any axis) a primitive's surface may reach."""
    return float(np.abs(points).max()) + radius
