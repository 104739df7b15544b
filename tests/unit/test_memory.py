"""Memory for narrow sensors (memory.py through Fusion.ingest_ros2): returns outlive the view
for memory_s, and are cleared where the sensor now sees free space through them."""

from __future__ import annotations

import math

import numpy as np

from apf_companion.config import FeedsConfig, Mount, Ros2TopicConfig
from apf_companion.fusion import Fusion
from tests import ros2_msgs

T0 = 1765500000.0
W, H, F = 64, 48, 55.4  # a 60-degree camera: fx = 32 / tan(30 deg)
DEPTH = Ros2TopicConfig(
    "/cam/depth",
    "sensor_msgs/msg/Image",
    "depth",
    mount=Mount((0.0, 0.0, 0.0), (-90.0, 0.0, -90.0)),
    camera_info="/cam/camera_info",
    memory_s=3.0,
)
HERE = np.array([0.0, 0.0, -2.0])


def camera(feeds: FeedsConfig | None = None, entry: Ros2TopicConfig = DEPTH) -> Fusion:
    f = Fusion(feeds or FeedsConfig(default_ttl_s=10.0), 1.0)
    assert f.ros2_camera_info(entry, ros2_msgs.camera_info(W, H, F, F, W / 2, H / 2), T0)
    return f


def image(depth_m: float, columns: slice = slice(28, 36)) -> np.ndarray:
    """A far wall (no reading: +inf) with a post of ``depth_m`` in the middle columns."""
    out = np.full((H, W), np.inf, dtype=np.float64)
    out[20:28, columns] = depth_m
    return out


def seen(f: Fusion, now: float) -> np.ndarray:
    snap = f.snapshot(now)
    if not snap.obstacles.primitives:
        return np.empty((0, 3))
    (cloud,) = snap.obstacles.primitives
    return cloud.points


def test_a_return_outlives_the_view_for_memory_s() -> None:
    f = camera()
    f.record_pose(T0, HERE, 0.0)
    assert f.ingest_ros2(DEPTH, ros2_msgs.depth_image(image(3.0), T0), T0)
    post = seen(f, T0)
    assert post.shape[0] > 0 and np.allclose(post[:, 0], 3.0, atol=0.2)  # 3 m north
    # turned east: the post is out of the 60-degree view, and still there
    f.record_pose(T0 + 1.0, HERE, math.pi / 2)
    empty = np.full((H, W), np.inf)
    assert f.ingest_ros2(DEPTH, ros2_msgs.depth_image(empty, T0 + 1.0), T0 + 1.0)
    np.testing.assert_allclose(seen(f, T0 + 1.0), post)
    # until memory_s after it was last seen
    f.record_pose(T0 + 3.5, HERE, math.pi / 2)
    assert f.ingest_ros2(DEPTH, ros2_msgs.depth_image(empty, T0 + 3.5), T0 + 3.5)
    assert seen(f, T0 + 3.5).shape[0] == 0


def test_free_space_through_a_remembered_return_clears_it() -> None:
    f = camera()
    f.record_pose(T0, HERE, 0.0)
    assert f.ingest_ros2(DEPTH, ros2_msgs.depth_image(image(3.0), T0), T0)
    # the post moved away: the camera sees through where it was
    f.record_pose(T0 + 0.5, HERE, 0.0)
    gone = np.full((H, W), np.inf)
    assert f.ingest_ros2(DEPTH, ros2_msgs.depth_image(gone, T0 + 0.5), T0 + 0.5)
    assert seen(f, T0 + 0.5).shape[0] == 0


def test_a_return_behind_a_nearer_one_is_kept() -> None:
    f = camera()
    f.record_pose(T0, HERE, 0.0)
    assert f.ingest_ros2(DEPTH, ros2_msgs.depth_image(image(3.0), T0), T0)
    far = seen(f, T0)
    # something passes in front at 1.5 m: the post behind it is not seen through
    assert f.ingest_ros2(DEPTH, ros2_msgs.depth_image(image(1.5), T0 + 0.2), T0 + 0.2)
    now = seen(f, T0 + 0.2)
    assert np.isclose(now[:, 0], 3.0, atol=0.2).sum() == far.shape[0]
    assert np.isclose(now[:, 0], 1.5, atol=0.2).any()


def test_without_memory_the_report_is_replaced_whole() -> None:
    entry = Ros2TopicConfig(
        "/cam/depth",
        "sensor_msgs/msg/Image",
        "depth",
        mount=DEPTH.mount,
        camera_info="/cam/camera_info",
    )
    f = camera(entry=entry)
    f.record_pose(T0, HERE, 0.0)
    assert f.ingest_ros2(entry, ros2_msgs.depth_image(image(3.0), T0), T0)
    f.record_pose(T0 + 1.0, HERE, math.pi / 2)
    empty = np.full((H, W), np.inf)
    assert f.ingest_ros2(entry, ros2_msgs.depth_image(empty, T0 + 1.0), T0 + 1.0)
    assert seen(f, T0 + 1.0).shape[0] == 0


def test_a_narrow_scan_remembers_and_clears_too() -> None:
    entry = Ros2TopicConfig("/scan", "sensor_msgs/msg/LaserScan", "lidar", memory_s=2.0)
    f = Fusion(FeedsConfig(default_ttl_s=10.0), 1.0)

    def scan(hit: float | None, stamp: float) -> bytes:
        # a 60-degree scan, 61 beams a degree apart, the middle one straight ahead
        ranges = np.full(61, np.inf)
        if hit is not None:
            ranges[30] = hit
        msg = ros2_msgs.T["sensor_msgs/msg/LaserScan"](
            header=ros2_msgs.header(stamp, "laser"),
            angle_min=-math.radians(30),
            angle_max=math.radians(30),
            angle_increment=math.radians(1),
            time_increment=0.0,
            scan_time=0.1,
            range_min=0.1,
            range_max=10.0,
            ranges=ranges.astype(np.float32),
            intensities=np.zeros(61, dtype=np.float32),
        )
        return ros2_msgs.cdr(msg)

    f.record_pose(T0, HERE, 0.0)
    assert f.ingest_ros2(entry, scan(4.0, T0), T0)
    f.record_pose(T0 + 0.5, HERE, math.pi)  # facing south: the return is behind
    assert f.ingest_ros2(entry, scan(None, T0 + 0.5), T0 + 0.5)
    np.testing.assert_allclose(seen(f, T0 + 0.5), [[4, 0, -2]], atol=1e-5)
    f.record_pose(T0 + 1.0, HERE, 0.0)  # north again, and nothing there now (+inf: free)
    assert f.ingest_ros2(entry, scan(None, T0 + 1.0), T0 + 1.0)
    assert seen(f, T0 + 1.0).shape[0] == 0
