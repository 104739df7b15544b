"""ROS 2 messages in the fusion (Fusion.ingest_ros2): placed with the mount and the vehicle's full
attitude at the stamp, ENU turned into NED, the stamp rules, rejection of malformed messages."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays

from apf_companion.config import FeedsConfig, Mount, Ros2TopicConfig, SourceConfig
from apf_companion.fusion import ROS2_VOXEL_M, Fusion, _thin
from tests import ros2_msgs

T0 = 1765500000.0
SCAN = Ros2TopicConfig("/scan", "sensor_msgs/msg/LaserScan", "lidar")
CLOUD = Ros2TopicConfig("/map_cloud", "sensor_msgs/msg/PointCloud2", "map", frame="map_enu")


def beams(**hits: float) -> np.ndarray:
    """A 360-beam scan (beam i at -180 + i degrees) with returns at the given degrees."""
    ranges = np.full(360, np.inf)
    for deg, distance in hits.items():
        ranges[int(deg.lstrip("d").replace("m", "-")) + 180] = distance
    return ranges


def points_of(fusion: Fusion, now: float, source: str) -> np.ndarray:
    snap = fusion.snapshot(now)
    assert source in snap.sources
    (cloud,) = snap.obstacles.primitives
    return cloud.points


def fusion_at(yaw: float = 0.0, roll: float = 0.0, pitch: float = 0.0) -> Fusion:
    f = Fusion(FeedsConfig(), 1.0)
    f.record_pose(T0 - 0.1, np.array([10.0, 20.0, -5.0]), yaw, roll, pitch)
    f.record_pose(T0 + 0.1, np.array([10.0, 20.0, -5.0]), yaw, roll, pitch)
    return f


def test_a_return_at_plus_90_degrees_is_on_the_left() -> None:
    f = fusion_at()  # facing north: the left is west (-y)
    assert f.ingest_ros2(SCAN, ros2_msgs.laser_scan(beams(d90=3.0), T0), T0)
    np.testing.assert_allclose(points_of(f, T0, "lidar"), [[10, 17, -5]], atol=1e-5)
    f = fusion_at(yaw=math.pi / 2)  # facing east: the left is north (+x)
    assert f.ingest_ros2(SCAN, ros2_msgs.laser_scan(beams(d90=3.0), T0), T0)
    np.testing.assert_allclose(points_of(f, T0, "lidar"), [[13, 20, -5]], atol=1e-5)


def test_mount_offset_and_yaw() -> None:
    # a scanner 0.5 m ahead and 0.2 m up, turned to look right (yaw -90 deg in base_link)
    entry = Ros2TopicConfig(
        "/scan", "sensor_msgs/msg/LaserScan", "lidar", mount=Mount((0.5, 0.0, 0.2), (0, 0, -90))
    )
    f = fusion_at()
    assert f.ingest_ros2(entry, ros2_msgs.laser_scan(beams(d0=2.0), T0), T0)
    # its forward beam: 2 m to the vehicle's right (east), from 0.5 m ahead, 0.2 m above
    np.testing.assert_allclose(points_of(f, T0, "lidar"), [[10.5, 22, -5.2]], atol=1e-5)


def test_the_vehicles_pitch_and_roll_place_the_returns() -> None:
    # nose up 10 deg (MAVLink pitch > 0): a return 10 m ahead is 10 sin(10 deg) m higher
    f = fusion_at(pitch=math.radians(10.0))
    assert f.ingest_ros2(SCAN, ros2_msgs.laser_scan(beams(d0=10.0), T0), T0)
    (p,) = points_of(f, T0, "lidar")
    np.testing.assert_allclose(p, [10 + 10 * math.cos(0.1745329), 20, -5 - 1.7364818], atol=1e-4)
    # rolled right 20 deg: a return on the left is lifted
    f = fusion_at(roll=math.radians(20.0))
    assert f.ingest_ros2(SCAN, ros2_msgs.laser_scan(beams(d90=5.0), T0), T0)
    (p,) = points_of(f, T0, "lidar")
    np.testing.assert_allclose(p[2], -5 - 5 * math.sin(math.radians(20.0)), atol=1e-4)


def test_attitude_is_interpolated_at_the_stamp() -> None:
    f = Fusion(FeedsConfig(), 1.0)
    f.record_pose(T0 - 1.0, np.array([0.0, 0.0, -5.0]), 0.0)
    f.record_pose(T0 + 1.0, np.array([2.0, 0.0, -5.0]), math.pi / 2)
    assert f.ingest_ros2(SCAN, ros2_msgs.laser_scan(beams(d0=1.0), T0), T0)
    # half way: at x = 1, heading 45 deg
    h = math.sqrt(0.5)
    np.testing.assert_allclose(points_of(f, T0, "lidar"), [[1 + h, h, -5]], atol=1e-5)


def test_map_enu_cloud_is_turned_into_ned() -> None:
    f = Fusion(FeedsConfig(), 1.0)  # needs no pose
    payload = ros2_msgs.point_cloud2(np.array([[1.0, 2.0, 3.0], [4.0, 0.0, 0.0]]), T0)
    assert f.ingest_ros2(CLOUD, payload, T0)
    np.testing.assert_allclose(points_of(f, T0, "map"), [[2, 1, -3], [0, 4, 0]])
    assert f.snapshot(T0).sources["map"].count == 2


def test_stamps() -> None:
    f = fusion_at()
    sim_time = 12.5  # a sender on simulated time: stale by decades
    assert not f.ingest_ros2(SCAN, ros2_msgs.laser_scan(beams(d0=1.0), sim_time), T0)
    assert f.rejected_reports == 1
    assert "stale" in (f.last_error or "") and "stamp: receipt" in (f.last_error or "")
    assert not f.ingest_ros2(SCAN, ros2_msgs.laser_scan(beams(d0=1.0), T0 + 5.0), T0)
    assert "future" in (f.last_error or "")
    receipt = Ros2TopicConfig("/scan", "sensor_msgs/msg/LaserScan", "lidar", stamp="receipt")
    assert f.ingest_ros2(receipt, ros2_msgs.laser_scan(beams(d0=1.0), sim_time), T0)
    assert f.snapshot(T0).sources["lidar"].stamp == T0


def test_the_sources_ttl_applies() -> None:
    f = Fusion(FeedsConfig(sources={"lidar": SourceConfig(ttl_s=0.2)}), 1.0)
    f.record_pose(T0, np.array([0.0, 0.0, -5.0]), 0.0)
    assert f.ingest_ros2(SCAN, ros2_msgs.laser_scan(beams(d0=1.0), T0), T0)
    assert "lidar" in f.snapshot(T0 + 0.1).sources
    assert "lidar" not in f.snapshot(T0 + 0.25).sources
    assert not f.ingest_ros2(SCAN, ros2_msgs.laser_scan(beams(d0=1.0), T0), T0 + 0.3)
    assert "stale" in (f.last_error or "")


def test_malformed_and_unplaceable_messages_are_rejected_whole() -> None:
    f = fusion_at()
    good = ros2_msgs.laser_scan(beams(d0=1.0), T0)
    assert f.ingest_ros2(SCAN, good, T0)
    assert not f.ingest_ros2(SCAN, good[:-30], T0)
    assert f.last_error is not None and f.last_error.startswith("lidar: intensities")
    assert f.snapshot(T0).sources["lidar"].count == 1  # the previous report stays
    empty = Fusion(FeedsConfig(), 1.0)
    assert not empty.ingest_ros2(SCAN, good, T0)
    assert "no vehicle pose" in (empty.last_error or "")
    far = ros2_msgs.point_cloud2(np.array([[3e6, 0.0, 0.0]]), T0)
    assert not empty.ingest_ros2(CLOUD, far, T0)
    assert "beyond" in (empty.last_error or "")


def test_all_no_return_clears_the_source() -> None:
    f = fusion_at()
    assert f.ingest_ros2(SCAN, ros2_msgs.laser_scan(beams(d0=1.0), T0), T0)
    assert f.ingest_ros2(SCAN, ros2_msgs.laser_scan(beams(), T0 + 0.05), T0 + 0.05)
    snap = f.snapshot(T0 + 0.05)
    assert snap.sources["lidar"].count == 0 and math.isinf(snap.nearest(np.zeros(3)))


@pytest.mark.parametrize("little", [True, False])
def test_either_byte_order(little: bool) -> None:
    f = fusion_at()
    msg = ros2_msgs.T["sensor_msgs/msg/Range"](
        header=ros2_msgs.header(T0, "sonar"),
        radiation_type=0,
        field_of_view=0.5,
        min_range=0.2,
        max_range=4.0,
        range=2.0,
        variance=0.0,
    )
    entry = Ros2TopicConfig("/sonar", "sensor_msgs/msg/Range", "sonar")
    assert f.ingest_ros2(entry, ros2_msgs.cdr(msg, little), T0)
    pts = points_of(f, T0, "sonar")
    np.testing.assert_allclose(np.linalg.norm(pts - [10, 20, -5], axis=1), 2.0, rtol=1e-5)
    assert (pts[:, 0] > 10).all()  # ahead (north)


def test_roll_and_pitch_are_interpolated_at_the_stamp() -> None:
    f = Fusion(FeedsConfig(), 1.0)
    f.record_pose(T0 - 1.0, np.array([0.0, 0.0, -5.0]), 0.0, 0.0, 0.0)
    f.record_pose(T0 + 1.0, np.array([0.0, 0.0, -5.0]), 0.0, math.radians(40), math.radians(20))
    assert f.ingest_ros2(SCAN, ros2_msgs.laser_scan(beams(d90=5.0, d0=5.0), T0), T0)
    ahead, left = sorted(points_of(f, T0, "lidar").tolist(), key=lambda p: -p[0])
    # at the stamp: roll 20 deg lifts the left return (then pitched 10 deg), pitch lifts the one
    # ahead
    lift = 5 * math.sin(math.radians(20)) * math.cos(math.radians(10))
    assert math.isclose(left[2], -5 - lift, abs_tol=1e-4)
    assert math.isclose(ahead[2], -5 - 5 * math.sin(math.radians(10)), abs_tol=1e-4)


@settings(max_examples=50, deadline=None)
@given(
    arrays(np.float64, st.tuples(st.integers(0, 300), st.just(3)), elements=st.floats(-5, 5)),
    st.sampled_from([0.05, 0.1, 0.5]),
)
def test_thinning_keeps_real_returns_one_a_voxel(points: np.ndarray, voxel: float) -> None:
    kept = _thin(points, voxel)
    # every kept point is one of the returns, never moved
    assert all((points == p).all(axis=1).any() for p in kept)
    # one a voxel, and every voxel that had a return still has one
    cells = {tuple(c) for c in np.floor(points / voxel).astype(int).tolist()}
    kept_cells = [tuple(c) for c in np.floor(kept / voxel).astype(int).tolist()]
    assert len(kept_cells) == len(set(kept_cells)) and set(kept_cells) == cells


def test_thinning_of_voxels_too_many_for_one_key_keeps_the_first_of_each() -> None:
    # 1e6 m apart on three axes at 0.1 m: 1e21 voxels, past what one int64 key can number
    far = np.array([[0.0, 0.0, 0.0], [1e6, -1e6, 1e6], [0.01, 0.02, 0.03], [1e6, -1e6, 1e6]])
    assert _thin(far, 0.1).tolist() == far[:2].tolist()
    near = np.array([[0.0, 0.0, 0.0], [0.35, 0.0, 0.0], [0.01, 0.02, 0.03], [0.32, 0.0, 0.01]])
    assert _thin(near, 0.1).tolist() == near[:2].tolist()


def test_a_dense_cloud_is_thinned_before_it_is_indexed() -> None:
    f = Fusion(FeedsConfig(), 1.0)
    wall = np.column_stack((np.full(2000, 5.0), np.linspace(0.0, 2.0, 2000), np.zeros(2000)))
    assert f.ingest_ros2(CLOUD, ros2_msgs.point_cloud2(wall, T0), T0)
    count = f.snapshot(T0).sources["map"].count
    assert count == pytest.approx(2.0 / ROS2_VOXEL_M, abs=2)


def test_crop_box_ignores_the_vehicles_own_parts() -> None:
    # a scanner at base_link's origin sees a prop arm 0.3 m to its left and a post 3 m ahead
    box = ((-0.5, -0.5, -0.2), (0.5, 0.5, 0.2))
    entry = Ros2TopicConfig("/scan", "sensor_msgs/msg/LaserScan", "lidar", crop_box=box)
    f = fusion_at(yaw=math.pi / 2)
    assert f.ingest_ros2(entry, ros2_msgs.laser_scan(beams(d90=0.3, d0=3.0), T0), T0)
    np.testing.assert_allclose(points_of(f, T0, "lidar"), [[10, 23, -5]], atol=1e-5)
    # the box is in base_link, whichever way the vehicle faces: the arm at 0.6 m is kept
    assert f.ingest_ros2(entry, ros2_msgs.laser_scan(beams(d90=0.6), T0 + 0.01), T0)
    np.testing.assert_allclose(points_of(f, T0, "lidar"), [[10.6, 20, -5]], atol=1e-5)


def test_min_height_ignores_the_ground() -> None:
    # a scanner pitched 30 deg down at 5 m altitude: its forward beam meets the ground 10 m out
    entry = Ros2TopicConfig(
        "/scan",
        "sensor_msgs/msg/LaserScan",
        "lidar",
        mount=Mount((0.0, 0.0, 0.0), (0.0, 30.0, 0.0)),
        min_height_m=0.3,
    )
    f = fusion_at()
    assert f.ingest_ros2(entry, ros2_msgs.laser_scan(beams(d0=10.0, d90=4.0), T0), T0)
    (p,) = points_of(f, T0, "lidar")  # only the return on the left, 2 m up the slant
    assert p[2] == pytest.approx(-5.0, abs=1e-5) and p[1] == pytest.approx(
        20 - 4.0 * math.cos(0), abs=1e-4
    )


def test_a_depth_camera_on_its_optical_frame() -> None:
    # tf2_echo base_link camera_optical for a forward camera: rpy (-90, 0, -90) degrees
    entry = Ros2TopicConfig(
        "/camera/depth",
        "sensor_msgs/msg/Image",
        "depth",
        mount=Mount((0.2, 0.0, 0.0), (-90.0, 0.0, -90.0)),
        camera_info="/camera/camera_info",
    )
    f = fusion_at()
    image = np.zeros((6, 8), dtype=np.float64)
    image[3, 4] = 3000.0  # mm, the principal point: straight ahead
    image[3, 7] = 3000.0  # three pixels right: to the vehicle's right (east, facing north)
    payload = ros2_msgs.depth_image(image, T0, "16UC1")
    assert not f.ingest_ros2(entry, payload, T0)
    assert "no CameraInfo" in (f.last_error or "")
    assert f.ros2_camera_info(entry, ros2_msgs.camera_info(8, 6, 4.0, 4.0, 4.0, 3.0), T0)
    assert f.ingest_ros2(entry, payload, T0)
    got = sorted(points_of(f, T0, "depth").tolist())
    np.testing.assert_allclose(got, [[13.2, 20, -5], [13.2, 22.25, -5]], atol=1e-6)
    assert not f.ros2_camera_info(entry, b"\x00\x01\x00\x00", T0)
    assert (f.last_error or "").startswith("depth: camera_info.")


def test_resolution_is_the_voxel_diagonal_for_returns_and_zero_for_reports() -> None:
    """A source's resolution is what the daemon's "came closer" rule allows a new sample of the
    same surfaces: ROS 2 returns are thinned to a voxel, so a rescan may move its nearest return
    by up to the voxel's diagonal; a report's primitives are its surfaces."""
    f = fusion_at()
    assert f.resolution_m("lidar") == 0.0  # nothing in force yet
    assert f.ingest_ros2(SCAN, ros2_msgs.laser_scan(beams(d90=3.0), T0), T0)
    assert f.resolution_m("lidar") == pytest.approx(ROS2_VOXEL_M * math.sqrt(3.0))
    assert f.ingest(
        "sonar",
        b'{"stamp": %.1f, "obstacles": [{"type": "point", "p": [1, 2]}]}' % T0,
        "application/json",
        None,
        T0,
    )
    assert f.resolution_m("sonar") == 0.0


reading = st.one_of(
    st.floats(0.0, 40.0, width=32), st.sampled_from([math.inf, -math.inf, math.nan])
)
angle = st.floats(-math.pi, math.pi)


@settings(max_examples=120, deadline=None)
@given(
    st.sampled_from(["scan", "depth"]),
    st.lists(reading, min_size=48, max_size=120),
    st.tuples(*[st.floats(-1.0, 1.0)] * 3),
    st.tuples(*[st.floats(-180.0, 180.0)] * 3),
    st.tuples(angle, st.floats(-0.5, 0.5), st.floats(-0.5, 0.5)),
    st.tuples(*[st.floats(-3.0, 3.0)] * 3),
    st.booleans(),
    st.sampled_from([None, 0.3]),
)
def test_reach_is_never_beyond_what_the_ingest_then_measures(
    kind: str,
    readings: list[float],
    xyz: tuple[float, float, float],
    rpy: tuple[float, float, float],
    attitude: tuple[float, float, float],
    offset: tuple[float, float, float],
    cropped: bool,
    min_height: float | None,
) -> None:
    """`Fusion.ros2_reach` of a scan or a depth image (8 x 6, its first 48 readings), told from
    its nearest range or least depth alone, is at most the nearest return + the resolution
    that the ingest of the same message then measures (the daemon's "came closer" rule),
    whatever the mount, the attitude (interpolated at the stamp), the crop box and the
    minimum height; a message it tells is one the ingest accepts."""
    crop = ((-0.5, -0.5, -0.5), (0.5, 0.5, 0.5)) if cropped else None
    f = Fusion(FeedsConfig(), 1.0)
    if kind == "scan":
        entry = Ros2TopicConfig(
            "/scan",
            "sensor_msgs/msg/LaserScan",
            "lidar",
            mount=Mount(xyz, rpy),
            crop_box=crop,
            min_height_m=min_height,
        )
        payload = ros2_msgs.laser_scan(np.array(readings), T0)
    else:
        entry = Ros2TopicConfig(
            "/depth",
            "sensor_msgs/msg/Image",
            "depth",
            mount=Mount(xyz, rpy),
            camera_info="/depth/camera_info",
            crop_box=crop,
            min_height_m=min_height,
        )
        assert f.ros2_camera_info(entry, ros2_msgs.camera_info(8, 6, 4.0, 3.0, 4.5, 2.0), T0)
        payload = ros2_msgs.depth_image(np.array(readings[:48]).reshape(6, 8), T0)
    reach_then_ingest(f, entry, payload, attitude, offset)


def reach_then_ingest(
    f: Fusion,
    entry: Ros2TopicConfig,
    payload: bytes,
    attitude: tuple[float, float, float],
    offset: tuple[float, float, float],
) -> None:
    """The reach of ``payload`` at a position ``offset`` from the vehicle's, its attitude
    interpolated between two poses at the stamp: told, and never beyond the nearest return +
    the resolution that the ingest of the same message then measures."""
    yaw, roll, pitch = attitude
    f.record_pose(T0 - 0.1, np.array([10.0, 20.0, -5.0]), yaw, roll, pitch)
    f.record_pose(T0 + 0.1, np.array([11.0, 19.0, -4.0]), -yaw, pitch, roll)
    here = np.array([10.5, 19.5, -4.5]) + np.array(offset)
    reach = f.ros2_reach(entry, payload, T0, here)
    assert reach > -math.inf  # a well-formed message of a sensor topic with a pose is told
    assert f.ingest_ros2(entry, payload, T0), f.last_error
    assert f.nearest_report(entry.source, here) + f.resolution_m(entry.source) >= reach - 1e-9


def test_a_depth_image_before_its_camera_info_cannot_be_told() -> None:
    entry = Ros2TopicConfig(
        "/depth", "sensor_msgs/msg/Image", "depth", camera_info="/depth/camera_info"
    )
    f = fusion_at()
    here = np.array([10.0, 20.0, -5.0])
    image = ros2_msgs.depth_image(np.full((6, 8), 2.0), T0)
    assert f.ros2_reach(entry, image, T0, here) == -math.inf  # K unknown: the ingest rejects it
    assert f.ros2_camera_info(entry, ros2_msgs.camera_info(8, 6, 4.0, 4.0, 4.0, 3.0), T0)
    # a camera at the vehicle's position: its least depth
    assert f.ros2_reach(entry, image, T0, here) == pytest.approx(2.0 + ROS2_VOXEL_M * math.sqrt(3))
    bad = ros2_msgs.depth_image(np.full((5, 8), 2.0), T0)  # not the CameraInfo's size
    assert f.ros2_reach(entry, bad, T0, here) == -math.inf
    assert not f.ingest_ros2(entry, bad, T0)


@settings(max_examples=40, deadline=None)
@given(
    st.lists(reading, min_size=1, max_size=120),
    st.tuples(*[st.floats(-3.0, 3.0)] * 3),
    st.floats(-math.pi, math.pi),
)
def test_a_report_made_then_accepted_is_the_ingest_of_the_message(
    readings: list[float], offset: tuple[float, float, float], yaw: float
) -> None:
    """`ros2_report` then `accept_ros2` (a held-back message decoded to be measured, made the
    report in force later) is `ingest_ros2`, and `nearest_ros2` of the report before the
    accept is what `nearest_report` + `resolution_m` measure after it."""
    payload = ros2_msgs.laser_scan(np.array(readings), T0)
    here = np.array([10.0, 20.0, -5.0]) + np.array(offset)
    whole, halves = fusion_at(yaw), fusion_at(yaw)
    assert whole.ingest_ros2(SCAN, payload, T0)
    report = halves.ros2_report(SCAN, payload, T0)
    assert report is not None
    measured = halves.nearest_ros2(report, here)
    assert halves.nearest_report("lidar", here) == math.inf  # not in force yet
    assert halves.accept_ros2(SCAN, report, T0)
    assert measured == halves.nearest_report("lidar", here) + halves.resolution_m("lidar")
    assert measured == whole.nearest_report("lidar", here) + whole.resolution_m("lidar")
    a, b = whole.snapshot(T0).obstacles, halves.snapshot(T0).obstacles
    assert [p.points.tolist() for p in a.primitives] == [p.points.tolist() for p in b.primitives]
    # a message the ingest rejects is rejected (counted) by the first half alone
    assert halves.ros2_report(SCAN, payload[:-30], T0) is None
    assert halves.rejected_reports == 1


def test_reach_of_a_centred_scanner_is_its_nearest_range() -> None:
    f = fusion_at()
    payload = ros2_msgs.laser_scan(beams(d90=3.0, d0=7.0, dm90=math.nan), T0)
    reach = f.ros2_reach(SCAN, payload, T0, np.array([10.0, 20.0, -5.0]))
    assert reach == pytest.approx(3.0 + ROS2_VOXEL_M * math.sqrt(3.0))  # + the voxel diagonal
    # 1 m from the scanner: up to 1 m nearer
    reach = f.ros2_reach(SCAN, payload, T0, np.array([10.0, 21.0, -5.0]))
    assert reach == pytest.approx(2.0 + ROS2_VOXEL_M * math.sqrt(3.0))
    # no return: nothing placed
    assert f.ros2_reach(SCAN, ros2_msgs.laser_scan(beams(), T0), T0, np.zeros(3)) == math.inf


def test_reach_cannot_tell_and_says_so() -> None:
    """-inf (decode it now) for what the ranges alone cannot tell, and for every message the
    ingest would reject, so that its error is counted as it comes."""
    f = fusion_at()
    here = np.array([10.0, 20.0, -5.0])
    good = ros2_msgs.laser_scan(beams(d0=3.0), T0)
    assert f.ros2_reach(SCAN, good, T0, here) > 0
    remembering = Ros2TopicConfig("/scan", "sensor_msgs/msg/LaserScan", "lidar", memory_s=2.0)
    in_map = Ros2TopicConfig("/scan", "sensor_msgs/msg/LaserScan", "lidar", frame="map_enu")
    cloud = ros2_msgs.point_cloud2(np.array([[3.0, 0.0, 0.0]]), T0)
    told = {
        "a memory": f.ros2_reach(remembering, good, T0, here),
        "map_enu": f.ros2_reach(in_map, good, T0, here),
        "a cloud": f.ros2_reach(CLOUD, cloud, T0, here),
        "a 2-D position": f.ros2_reach(SCAN, good, T0, here[:2]),
        "truncated": f.ros2_reach(SCAN, good[:-30], T0, here),
        "stale": f.ros2_reach(SCAN, ros2_msgs.laser_scan(beams(d0=3.0), T0 - 5.0), T0, here),
        "no pose": Fusion(FeedsConfig(), 1.0).ros2_reach(SCAN, good, T0, here),
    }
    assert all(v == -math.inf for v in told.values()), told
    # a return beyond feeds.max_coordinate_m of the origin: the ingest rejects it
    near_edge = Fusion(FeedsConfig(max_coordinate_m=40.0), 1.0)
    near_edge.record_pose(T0 - 0.1, np.array([15.0, 20.0, -5.0]), 0.0)
    far = ros2_msgs.laser_scan(beams(d0=29.0), T0)  # north to x = 44 m
    assert near_edge.ros2_reach(SCAN, far, T0, here) == -math.inf
    assert not near_edge.ingest_ros2(SCAN, far, T0)
    assert near_edge.ros2_reach(SCAN, good, T0, here) > -math.inf
