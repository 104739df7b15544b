"""Fusion: replacement, clearing, expiry, policies, liveliness, frames, other vehicles, limits."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from apf_companion.codec.reports import ObstacleReport, encode_cloud, encode_report
from apf_companion.config import FeedsConfig, SourceConfig
from apf_companion.errors import ReportError
from apf_companion.fusion import Fusion
from apf_companion.geometry import ObstacleSet, Primitive
from tests.unit.test_geometry import assert_same_answers, point_of, primitives

T = 1_765_500_000.0


def point(x: float, y: float, z: float = -2.0) -> Primitive:
    return Primitive("point", np.array([[x, y, z]]))


def report(*prims: Primitive, stamp: float = T, ttl: float | None = 1.0, frame: str = "local_ned"):
    return ObstacleReport(frame, stamp, ttl, tuple(prims))  # type: ignore[arg-type]


def required(*names: str, **kw: object) -> FeedsConfig:
    return FeedsConfig(sources={n: SourceConfig(policy="required") for n in names}, **kw)  # type: ignore[arg-type]


def centres(fusion: Fusion, now: float) -> list[list[float]]:
    return sorted(p.points[0].tolist() for p in fusion.snapshot(now).obstacles.primitives)


class TestReports:
    def test_sources_fuse(self) -> None:
        """Reports of two sources are both in the snapshot."""
        f = Fusion(FeedsConfig(), 1.0)
        f.accept("a", report(point(1, 0)), T)
        f.accept("b", report(point(2, 0)), T)
        assert centres(f, T) == [[1, 0, -2], [2, 0, -2]]

    def test_new_report_replaces_whole(self) -> None:
        """A source's second report replaces its first entirely."""
        f = Fusion(FeedsConfig(), 1.0)
        f.accept("a", report(point(1, 0), point(3, 0)), T)
        f.accept("a", report(point(2, 0), stamp=T + 0.1), T + 0.1)
        assert centres(f, T + 0.1) == [[2, 0, -2]]

    def test_empty_report_clears(self) -> None:
        """obstacles [] clears the source, and it stays listed with count 0."""
        f = Fusion(FeedsConfig(), 1.0)
        f.accept("a", report(point(1, 0)), T)
        f.accept("a", report(stamp=T + 0.1), T + 0.1)
        snap = f.snapshot(T + 0.1)
        assert snap.obstacle_count == 0 and snap.sources["a"].count == 0

    def test_expires_at_stamp_plus_ttl(self) -> None:
        """The report acts until stamp + ttl and not at or after it."""
        f = Fusion(FeedsConfig(), 1.0)
        f.accept("a", report(point(1, 0), ttl=0.5), T)
        assert f.snapshot(T + 0.49).obstacle_count == 1
        assert f.snapshot(T + 0.5).obstacle_count == 0

    def test_source_default_ttl(self) -> None:
        """Without ttl, the source's configured ttl_s applies, else feeds.default_ttl_s."""
        feeds = FeedsConfig(default_ttl_s=2.0, sources={"a": SourceConfig(ttl_s=0.2)})
        f = Fusion(feeds, 1.0)
        f.accept("a", report(point(1, 0), ttl=None), T)
        f.accept("b", report(point(2, 0), ttl=None), T)
        assert centres(f, T + 1.0) == [[2, 0, -2]]

    def test_older_report_does_not_replace_newer(self) -> None:
        """A report stamped before the one in force is dropped and counted."""
        f = Fusion(FeedsConfig(), 1.0)
        f.accept("a", report(point(2, 0), stamp=T + 0.2), T + 0.2)
        assert not f.accept("a", report(point(1, 0), stamp=T + 0.1), T + 0.2)
        snap = f.snapshot(T + 0.2)
        assert centres(f, T + 0.2) == [[2, 0, -2]] and snap.dropped["out_of_order"] == 1

    def test_count_counts_cloud_points(self) -> None:
        """obstacle_count and the source count treat a cloud as its points."""
        f = Fusion(FeedsConfig(), 1.0)
        cloud = Primitive("cloud", np.zeros((7, 3)))
        f.accept("a", report(cloud, point(5, 5)), T)
        snap = f.snapshot(T)
        assert snap.obstacle_count == 8 and snap.sources["a"].count == 8

    def test_shared_reports_under_own_name(self) -> None:
        """A shared report is source shared/<src>, distinct from our own <src>."""
        f = Fusion(FeedsConfig(), 1.0)
        f.accept("map", report(point(1, 0)), T)
        f.accept("map", report(point(2, 0)), T, shared=True)
        assert set(f.snapshot(T).sources) == {"map", "shared/map"}
        assert f.snapshot(T).obstacle_count == 2

    def test_rejected_report_keeps_previous(self) -> None:
        """A malformed report is counted with its error; the previous report stays in force."""
        f = Fusion(FeedsConfig(), 1.0)
        f.accept("a", report(point(1, 0)), T)
        assert not f.ingest("a", b'{"obstacles": [{"type": "cube"}]}', "application/json", None, T)
        snap = f.snapshot(T)
        assert snap.rejected_reports == 1 and snap.obstacle_count == 1
        assert snap.last_error is not None and "obstacles[0].type" in snap.last_error

    def test_spliced_binary_cloud_rejected_and_counted(self) -> None:
        """A binary cloud whose payload does not match its crc32 (the tail of one payload run on
        into the next: a valid length) is rejected whole and counted; the cloud before it stays
        in force."""
        f = Fusion(FeedsConfig(), 1.0)
        good, attachment = encode_cloud(np.array([[1.0, 0.0, -2.0], [1.1, 0.0, -2.0]]), stamp=T)
        assert f.ingest("lidar", good, "application/octet-stream", attachment, T)
        spliced = good[:12] + np.array([[50.0, 50.0, -2.0]], "<f4").tobytes()
        assert not f.ingest("lidar", spliced, "application/octet-stream", attachment, T)
        snap = f.snapshot(T)
        assert snap.rejected_reports == 1 and snap.sources["lidar"].count == 2
        assert snap.last_error is not None and "attachment.crc32" in snap.last_error

    def test_ingest_decodes_and_accepts(self) -> None:
        """ingest() takes raw JSON bytes into the snapshot."""
        f = Fusion(FeedsConfig(), 1.0)
        assert f.ingest("a", encode_report([point(4, 4)], stamp=T), "application/json", None, T)
        assert centres(f, T) == [[4, 4, -2]]


class TestSnapshot:
    def test_cached_until_change(self) -> None:
        """With nothing new, snapshot() returns the very same object; a report makes a new one."""
        f = Fusion(FeedsConfig(), 1.0)
        f.accept("a", report(point(1, 0)), T)
        first = f.snapshot(T)
        assert f.snapshot(T + 0.1) is first
        f.accept("a", report(point(2, 0), stamp=T + 0.2), T + 0.2)
        second = f.snapshot(T + 0.2)
        assert second is not first and second.version > first.version

    def test_expiry_makes_new_snapshot(self) -> None:
        """An expiry is a change: new object, new version."""
        f = Fusion(FeedsConfig(), 1.0)
        f.accept("a", report(point(1, 0), ttl=0.5), T)
        first = f.snapshot(T)
        later = f.snapshot(T + 0.6)
        assert later is not first and later.version > first.version

    def test_nearest(self) -> None:
        """nearest() is the distance to the closest obstacle, inf with none."""
        f = Fusion(FeedsConfig(), 1.0)
        assert f.snapshot(T).nearest(np.array([0.0, 0.0, -2.0])) == math.inf
        f.accept("a", report(point(3, 4)), T)
        assert f.snapshot(T).nearest(np.array([0.0, 0.0, -2.0])) == pytest.approx(5.0)

    def test_age_at(self) -> None:
        """A source's age is now - stamp, also when the snapshot is a cached one."""
        f = Fusion(FeedsConfig(), 1.0)
        f.accept("a", report(point(1, 0), stamp=T - 0.2), T)
        status = f.snapshot(T).sources["a"]
        assert status.age_s == pytest.approx(0.2) and status.age_at(T + 0.3) == pytest.approx(0.5)


class TestRepeatsAndBuilds:
    def test_repeated_report_keeps_the_index(self) -> None:
        """A source republishing the same obstacles with a newer stamp builds nothing: the
        snapshot keeps its obstacle index and version; the source's stamp and expiry move on."""
        f = Fusion(FeedsConfig(), 1.0)
        prims = (point(1, 0), Primitive("segment", np.array([[0.0, 2.0], [3.0, 2.0]]), 0.2))
        f.accept("a", report(*prims, ttl=0.5), T)
        first = f.snapshot(T)
        builds = f.builds
        again = tuple(Primitive(p.kind, p.points.copy(), p.radius) for p in prims)  # new objects
        f.accept("a", report(*again, stamp=T + 0.4, ttl=0.5), T + 0.4)
        later = f.snapshot(T + 0.6)  # past the first report's expiry, within the repeat's
        assert f.builds == builds
        assert later.obstacles is first.obstacles and later.version == first.version
        assert later.sources["a"].stamp == T + 0.4 and later.obstacle_count == 2

    def test_changed_report_rebuilds_once(self) -> None:
        """Any change of a source's obstacles (here 1 mm) is a new index, built once for
        however many reports came before the snapshot is taken."""
        f = Fusion(FeedsConfig(), 1.0)
        f.accept("a", report(point(1, 0)), T)
        first = f.snapshot(T)
        builds = f.builds
        for k in range(1, 50):
            f.accept(f"s{k % 5}", report(point(5, k * 0.001), stamp=T + k * 1e-3), T + 0.05)
        f.accept("a", report(point(1, 0.001), stamp=T + 0.1), T + 0.1)
        later = f.snapshot(T + 0.1)
        assert f.builds == builds + 1 and later.version > first.version
        assert later.nearest(np.array([1.0, 0.001, -2.0])) == pytest.approx(0.0)

    @settings(max_examples=60, deadline=None)
    @given(
        prims=st.lists(primitives(), min_size=0, max_size=4),
        others=st.lists(primitives(), min_size=0, max_size=4),
        probe=st.one_of(point_of(2), point_of(3)),
    )
    def test_nearest_of_one_report_without_a_snapshot(
        self, prims: list[Primitive], others: list[Primitive], probe: list[float]
    ) -> None:
        """nearest_report is what a snapshot of that report alone answers (inf for none); the
        fused snapshot is at least as close."""
        f = Fusion(FeedsConfig(), 1.0)
        f.accept("a", report(*prims), T)
        f.accept("b", report(*others), T)
        here = np.array(probe)
        alone = ObstacleSet.build(prims, 1.0).distance(here) if prims else math.inf
        got = f.nearest_report("a", here)
        assert got == pytest.approx(alone, abs=1e-9) or got == alone == math.inf
        assert f.snapshot(T).nearest(here) <= got + 1e-9
        assert f.nearest_report("nobody", here) == math.inf

    def test_nearest_vehicle(self) -> None:
        """nearest_vehicle: the other vehicle's sphere seen from a position, inf if unknown."""
        f = Fusion(FeedsConfig(other_vehicle_radius_m=0.5), 1.0)
        f.other_vehicle("v2", np.array([3.0, 4.0, -2.0]), T)
        assert f.nearest_vehicle("v2", np.array([0.0, 0.0, -2.0])) == pytest.approx(4.5)
        assert f.nearest_vehicle("v3", np.array([0.0, 0.0, -2.0])) == math.inf


class TestPolicies:
    def test_required_never_heard_holds(self) -> None:
        """A required source that has never reported holds the snapshot."""
        snap = Fusion(required("lidar"), 1.0).snapshot(T)
        assert snap.held and snap.hold_reason is not None and "lidar" in snap.hold_reason
        assert snap.sources["lidar"].age_s is None

    def test_required_fresh_does_not_hold(self) -> None:
        """A required source with a report in force does not hold."""
        f = Fusion(required("lidar"), 1.0)
        f.accept("lidar", report(point(1, 0)), T)
        assert not f.snapshot(T).held

    def test_required_expired_holds(self) -> None:
        """A required source whose report expired holds, saying it went silent."""
        f = Fusion(required("lidar"), 1.0)
        f.accept("lidar", report(point(1, 0), ttl=0.5), T)
        snap = f.snapshot(T + 0.6)
        assert snap.held and "silent" in (snap.hold_reason or "")

    def test_optional_expired_does_not_hold(self) -> None:
        """An optional source's expiry just removes its obstacles."""
        f = Fusion(FeedsConfig(), 1.0)
        f.accept("cam", report(point(1, 0), ttl=0.5), T)
        snap = f.snapshot(T + 0.6)
        assert not snap.held and snap.obstacle_count == 0

    def test_required_dead_holds_at_once(self) -> None:
        """A required source whose liveliness token goes is dead at once, before its ttl."""
        f = Fusion(required("lidar"), 1.0)
        f.accept("lidar", report(point(1, 0), ttl=10.0), T)
        f.source_alive("lidar", False, T + 0.1)
        snap = f.snapshot(T + 0.1)
        assert snap.held and "dead" in (snap.hold_reason or "") and snap.obstacle_count == 0

    def test_dead_source_ignores_in_flight_report(self) -> None:
        """A report stamped before the death is not taken; a later one revives the source."""
        f = Fusion(FeedsConfig(), 1.0)
        f.source_alive("cam", False, T)
        assert not f.accept("cam", report(point(1, 0), stamp=T - 0.1), T)
        assert f.accept("cam", report(point(2, 0), stamp=T + 0.1), T + 0.1)
        assert centres(f, T + 0.1) == [[2, 0, -2]]


class TestBodyFrame:
    def test_rotated_by_heading_and_offset(self) -> None:
        """body_frd x forward at heading 90 deg (east) lands east of the vehicle."""
        f = Fusion(FeedsConfig(), 1.0)
        f.record_pose(T, np.array([10.0, 20.0, -5.0]), math.pi / 2)
        f.accept("cam", report(point(2, 0, 1), frame="body_frd"), T)
        np.testing.assert_allclose(centres(f, T), [[10, 22, -4]], atol=1e-9)

    def test_right_is_right(self) -> None:
        """body_frd y right at heading 0 (north) is +east."""
        f = Fusion(FeedsConfig(), 1.0)
        f.record_pose(T, np.array([0.0, 0.0, 0.0]), 0.0)
        f.accept("cam", report(point(0, 3, 0), frame="body_frd"), T)
        np.testing.assert_allclose(centres(f, T), [[0, 3, 0]], atol=1e-9)

    def test_late_report_placed_where_vehicle_was(self) -> None:
        """A report stamped between two poses uses the interpolated pose, not the latest."""
        f = Fusion(FeedsConfig(), 1.0)
        f.record_pose(T, np.array([0.0, 0.0, 0.0]), 0.0)
        f.record_pose(T + 1.0, np.array([10.0, 0.0, 0.0]), math.pi / 2)
        f.accept("cam", report(point(1, 0, 0), stamp=T + 0.5, ttl=5.0, frame="body_frd"), T + 1)
        # pose at T+0.5: x = 5, yaw = 45 deg
        s = math.sqrt(0.5)
        np.testing.assert_allclose(centres(f, T + 1.0), [[5 + s, s, 0]], atol=1e-9)

    def test_yaw_interpolates_across_pi(self) -> None:
        """Yaw from 170 deg to -170 deg passes through 180 deg, not 0."""
        f = Fusion(FeedsConfig(), 1.0)
        f.record_pose(T, np.zeros(3), math.radians(170))
        f.record_pose(T + 1.0, np.zeros(3), math.radians(-170))
        f.accept("cam", report(point(1, 0, 0), stamp=T + 0.5, frame="body_frd"), T + 0.5)
        np.testing.assert_allclose(centres(f, T + 0.5), [[-1, 0, 0]], atol=1e-9)

    def test_two_d_primitive_spans_altitudes(self) -> None:
        """A 2-D body-frame polygon is rotated and shifted in the plane, staying 2-D."""
        f = Fusion(FeedsConfig(), 1.0)
        f.record_pose(T, np.array([1.0, 1.0, -3.0]), math.pi)
        square = Primitive("polygon", np.array([[1.0, 0.0], [2.0, 0.0], [2.0, 1.0]]))
        f.accept("cam", report(square, frame="body_frd"), T)
        (got,) = f.snapshot(T).obstacles.primitives
        np.testing.assert_allclose(got.points, [[0, 1], [-1, 1], [-1, 0]], atol=1e-9)

    def test_repeated_pose_stamp_does_not_crowd_history(self) -> None:
        """The same pose stamp recorded on every tick keeps one entry, so older poses remain."""
        f = Fusion(FeedsConfig(), 1.0)
        f.record_pose(T, np.array([0.0, 0.0, 0.0]), 0.0)
        for _ in range(2000):
            f.record_pose(T + 1.0, np.array([10.0, 0.0, 0.0]), 0.0)
        f.accept("cam", report(point(0, 0, 0), stamp=T + 0.5, frame="body_frd"), T + 1.0)
        np.testing.assert_allclose(centres(f, T + 1.0), [[5, 0, 0]], atol=1e-9)

    def test_no_pose_near_stamp_is_rejected(self) -> None:
        """A body_frd report far outside the pose history is rejected with a clear error."""
        f = Fusion(FeedsConfig(), 1.0)
        f.record_pose(T, np.zeros(3), 0.0)
        assert not f.accept("cam", report(point(1, 0), stamp=T + 1.5, frame="body_frd"), T + 1.5)
        snap = f.snapshot(T + 1.5)
        assert snap.rejected_reports == 1 and "pose" in (snap.last_error or "")

    def test_placed_beyond_the_index_is_rejected(self) -> None:
        """A body-frame report that a far-out pose (garbage from the autopilot) places beyond
        what the obstacle index holds is rejected, counted and named; the last good report of
        that source stays and the snapshot is built (it does not fail on the bad one)."""
        f = Fusion(FeedsConfig(), 1.0)
        f.record_pose(T, np.zeros(3), 0.0)
        assert f.accept("cam", report(point(1, 0), frame="body_frd"), T)
        f.record_pose(T + 0.1, np.array([5e9, 0.0, -2.0]), 0.0)
        assert not f.accept("cam", report(point(1, 0), stamp=T + 0.1, frame="body_frd"), T + 0.1)
        snap = f.snapshot(T + 0.1)
        assert snap.rejected_reports == 1
        assert "cam: obstacles[0]" in (snap.last_error or "") and "planner.g0" in (
            snap.last_error or ""
        )
        assert centres(f, T + 0.1) == [[1, 0, -2]]

    def test_no_pose_at_all_is_rejected(self) -> None:
        """Before any pose, body_frd reports are rejected, local_ned ones are not."""
        f = Fusion(FeedsConfig(), 1.0)
        assert not f.accept("cam", report(point(1, 0), frame="body_frd"), T)
        assert f.accept("lidar", report(point(1, 0)), T)


class TestOtherVehicles:
    def test_neighbour_of_configured_radius_that_expires(self) -> None:
        """Another vehicle is a neighbour of other_vehicle_radius_m, with its velocity and
        stamp, until stamp + default ttl; it is not an obstacle of the planner's field, and
        it costs no index build nor version bump."""
        f = Fusion(FeedsConfig(other_vehicle_radius_m=2.5, default_ttl_s=1.0), 1.0)
        version, builds = f.version, f.builds
        f.other_vehicle("v2", np.array([5.0, 0.0, -5.0]), T, np.array([1.0, 0.0, 0.0]))
        snap = f.snapshot(T)
        (other,) = snap.vehicles
        assert other.vid == "v2" and other.radius_m == 2.5 and other.stamp == T
        assert other.velocity.tolist() == [1.0, 0.0, 0.0]
        assert snap.obstacles.primitives == () and snap.obstacle_count == 1
        assert f.version == version and f.builds == builds + 1  # the first (empty) build only
        assert f.snapshot(T + 1.0).obstacle_count == 0
        assert f.snapshot(T + 1.0).vehicles == ()

    def test_moves(self) -> None:
        """A newer state moves the vehicle; the snapshot is a new one."""
        f = Fusion(FeedsConfig(), 1.0)
        f.other_vehicle("v2", np.array([5.0, 0.0, -5.0]), T)
        first = f.snapshot(T)
        f.other_vehicle("v2", np.array([6.0, 0.0, -5.0]), T + 0.1)
        second = f.snapshot(T + 0.1)
        assert second is not first
        assert [v.position.tolist() for v in second.vehicles] == [[6, 0, -5]]

    def test_bad_velocity_is_dropped(self) -> None:
        """A velocity of the wrong shape or not finite drops the state, counted."""
        f = Fusion(FeedsConfig(), 1.0)
        f.other_vehicle("v2", np.array([5.0, 0.0, -5.0]), T, np.array([math.nan, 0.0, 0.0]))
        snap = f.snapshot(T)
        assert snap.vehicles == () and snap.dropped == {"bad_vehicle_velocity": 1}


class TestLimits:
    def test_local_report_beyond_a_fine_grid_is_rejected(self) -> None:
        """On a grid too fine for feeds.max_coordinate_m (g0 = 0.1 mm holds about 107 km), a
        local report inside that limit but beyond the index is rejected, not left to fail the
        snapshot; one within the index is kept."""
        f = Fusion(FeedsConfig(), 1e-4)
        assert ObstacleSet.max_coordinate_m(1e-4) < 2e5
        assert f.accept("a", report(point(1e5, 0)), T)
        assert not f.accept("a", report(point(5e5, 0), stamp=T + 0.1), T + 0.1)
        snap = f.snapshot(T + 0.1)
        assert snap.rejected_reports == 1 and "obstacles[0]" in (snap.last_error or "")
        assert centres(f, T + 0.1) == [[1e5, 0, -2]]

    def test_other_vehicle_beyond_the_index_is_dropped(self) -> None:
        """Another vehicle placed beyond what the index holds is dropped and counted."""
        f = Fusion(FeedsConfig(), 1e-4)
        f.other_vehicle("v2", np.array([3e5, 0.0, -5.0]), T)
        snap = f.snapshot(T)
        assert snap.obstacle_count == 0 and snap.dropped["bad_vehicle_position"] == 1

    def test_sources_over_limit_dropped_and_counted(self) -> None:
        """Sources beyond max_sources are refused and counted."""
        f = Fusion(FeedsConfig(max_sources=2), 1.0)
        for name in "abc":
            f.accept(name, report(point(1, 0)), T)
        snap = f.snapshot(T)
        assert set(snap.sources) == {"a", "b"} and snap.dropped["sources"] == 1

    def test_expired_source_frees_its_slot(self) -> None:
        """Once a source's report expired, a new source can take its place."""
        f = Fusion(FeedsConfig(max_sources=1), 1.0)
        f.accept("a", report(point(1, 0), ttl=0.1), T)
        f.snapshot(T + 0.2)
        assert f.accept("b", report(point(1, 0), stamp=T + 0.2), T + 0.2)

    @settings(max_examples=50, deadline=None)
    @given(st.lists(st.tuples(st.text(max_size=3), st.integers(0, 3)), max_size=200))
    def test_memory_bounded(self, events: list[tuple[str, int]]) -> None:
        """Whatever sources, vehicles and liveliness come, the tables stay within their limits."""
        f = Fusion(FeedsConfig(max_sources=4), 1.0)
        for i, (name, kind) in enumerate(events):
            now = T + i * 0.01
            if kind == 0:
                f.accept(name, report(point(1, 0), stamp=now), now)
            elif kind == 1:
                f.other_vehicle(name, np.array([1.0, 2.0, 3.0]), now)
            elif kind == 2:
                f.source_alive(name, i % 2 == 0, now)
            else:
                f.reject(name, ReportError("x", "bad"), now)
            f.record_pose(now, np.zeros(3), 0.0)
        snap = f.snapshot(T + len(events) * 0.01)
        assert len(snap.sources) <= 4 and len(snap.obstacles.primitives) <= 8


near = st.floats(-3.0, 3.0, allow_nan=False)
near_point = st.lists(near, min_size=3, max_size=3)
small_primitive = st.one_of(
    near_point.map(lambda p: Primitive("point", np.array([p]))),
    st.tuples(near_point, st.floats(0.1, 1.0)).map(
        lambda a: Primitive("sphere", np.array([a[0]]), a[1])
    ),
    st.lists(near_point, min_size=1, max_size=15).map(lambda ps: Primitive("cloud", np.array(ps))),
    st.lists(st.lists(near, min_size=2, max_size=2), min_size=1, max_size=15).map(
        lambda ps: Primitive("cloud", np.array(ps))
    ),
)
update = st.one_of(
    st.tuples(
        st.just("report"),
        st.sampled_from("abc"),
        st.lists(small_primitive, max_size=3),
        st.sampled_from((0.05, 5.0)),
    ),
    st.tuples(st.just("repeat"), st.sampled_from("abc"), st.sampled_from((0.05, 5.0))),
    st.tuples(st.just("dead"), st.sampled_from("abc")),
    st.tuples(st.just("vehicle"), st.sampled_from("xy"), near_point),
    st.tuples(st.just("wait"), st.sampled_from((0.02, 0.3))),
)


class TestIncrementalSnapshot:
    @settings(max_examples=60, deadline=None)
    @given(
        updates=st.lists(update, min_size=1, max_size=12),
        probes=st.lists(near_point, min_size=2, max_size=5),
    )
    def test_snapshot_answers_as_a_full_rebuild(
        self, updates: list[tuple], probes: list[list[float]]
    ) -> None:
        """After any sequence of reports, repeats, clears, deaths, other vehicles and expiries, the
        snapshot (which re-groups only the sources that changed) answers every distance,
        nearest point, clearance and within exactly as a build of every primitive in force."""
        feeds = FeedsConfig(default_ttl_s=1.0)
        f = Fusion(feeds, 1.0)
        entries: dict[str, tuple[list[Primitive], float]] = {}
        vehicles: dict[str, tuple[list[float], float]] = {}
        now = T
        for u in updates:
            now += 0.01  # every update is newer than the last, so none is refused as in flight
            if u[0] == "report":
                _, src, prims, ttl = u
                assert f.accept(src, report(*prims, stamp=now, ttl=ttl), now)
                entries[src] = (prims, now + ttl)
            elif u[0] == "repeat":
                # the same obstacles again (new objects, newer stamp): only the expiry moves
                _, src, ttl = u
                if src in entries:
                    prims = [Primitive(p.kind, p.points.copy(), p.radius) for p in entries[src][0]]
                    assert f.accept(src, report(*prims, stamp=now, ttl=ttl), now)
                    entries[src] = (entries[src][0], now + ttl)
            elif u[0] == "dead":
                f.source_alive(u[1], False, now)
                entries.pop(u[1], None)
            elif u[0] == "vehicle":
                f.other_vehicle(u[1], np.array(u[2]), now)
                vehicles[u[1]] = (u[2], now + feeds.default_ttl_s)
            else:
                now += u[1]
            for table in (entries, vehicles):
                for key in [k for k, (_, expires) in table.items() if expires <= now]:
                    del table[key]
            got = f.snapshot(now).obstacles
            want = ObstacleSet.build([p for ps, _ in entries.values() for p in ps], 1.0)
            assert_same_answers(got, want, probes)
            assert sorted(v.vid for v in f.snapshot(now).vehicles) == sorted(vehicles)


class TestPurity:
    def test_imports_neither_zenoh_nor_pymavlink(self) -> None:
        """fusion and the codec are pure: importing them loads no zenoh and no pymavlink."""
        import subprocess
        import sys

        code = (
            "import sys, apf_companion.fusion, apf_companion.codec.reports, "
            "apf_companion.codec.messages; "
            "print(sorted(m for m in ('zenoh', 'pymavlink') if m in sys.modules))"
        )
        out = subprocess.run(
            [sys.executable, "-c", code], capture_output=True, text=True, check=True
        ).stdout
        assert out.strip() == "[]"


@settings(max_examples=100, deadline=None)
@given(
    st.tuples(*[st.floats(-100, 100)] * 3),
    st.tuples(*[st.floats(-1000, 1000)] * 3),
    st.floats(-math.pi, math.pi),
)
def test_body_frame_keeps_range(body: tuple[float, float, float], pos: tuple, yaw: float) -> None:
    """A body_frd point lands at its body range from the vehicle and at its body bearing + yaw."""
    f = Fusion(FeedsConfig(), 1.0)
    f.record_pose(T, np.array(pos), yaw)
    f.accept("cam", report(point(*body), frame="body_frd"), T)
    (got,) = f.snapshot(T).obstacles.primitives
    offset = got.points[0] - np.array(pos)
    assert np.linalg.norm(offset) == pytest.approx(np.linalg.norm(body), abs=1e-6)
    assert offset[2] == pytest.approx(body[2], abs=1e-9)
    if math.hypot(body[0], body[1]) > 1e-3:
        bearing = math.atan2(offset[1], offset[0]) - math.atan2(body[1], body[0])
        assert math.cos(bearing - yaw) == pytest.approx(1.0, abs=1e-6)
