"""ROS 2 topics on the rmw_zenoh wire, over real Zenoh sessions on 127.0.0.1: a publisher puts
rosbags-serialized CDR on the exact data key rmw_zenoh uses (domain, topic, DDS type, RIHS01
hash), the service's link receives it and the fusion places it."""

from __future__ import annotations

import math
import time

import numpy as np
import pytest
import zenoh

from apf_companion.config import FeedsConfig, Mount, Ros2Config, Ros2TopicConfig, ZenohConfig
from apf_companion.fusion import Fusion
from apf_companion.links.zenoh import ZenohLink
from tests import ros2_msgs
from tests.helpers import free_tcp_port, zenoh_config

VID = "vehicle1"
TIMEOUT_S = 5.0  # generous: a route on loopback takes milliseconds
SCAN = Ros2TopicConfig("/robot/scan", "sensor_msgs/msg/LaserScan", "lidar")
CLOUD = Ros2TopicConfig("/map_cloud", "sensor_msgs/msg/PointCloud2", "map", frame="map_enu")
DEPTH = Ros2TopicConfig(
    "/cam/depth",
    "sensor_msgs/msg/Image",
    "depth",
    mount=Mount((0.0, 0.0, 0.0), (-90.0, 0.0, -90.0)),
    camera_info="/cam/camera_info",
)
ROS2 = Ros2Config(domain_id=3, topics=(SCAN, CLOUD, DEPTH))


def wait_route(pub: zenoh.Publisher) -> None:
    deadline = time.monotonic() + TIMEOUT_S
    while True:
        status = pub.matching_status
        if bool(getattr(status, "matching", status)):
            return
        assert time.monotonic() < deadline, f"no subscriber matched {pub.key_expr}"
        time.sleep(0.005)


def pump_until(link: ZenohLink, fusion: Fusion, source: str, count: int) -> None:
    """Drain and fuse until ``source`` holds ``count`` points."""
    deadline = time.monotonic() + TIMEOUT_S
    while True:
        inbound = link.drain()
        assert not inbound.reports, "a ROS 2 sample must not arrive as a report"
        for raw in inbound.ros2:
            if raw.camera_info:
                fusion.ros2_camera_info(ROS2.topics[raw.index], raw.payload, raw.received_at)
            else:
                fusion.ingest_ros2(ROS2.topics[raw.index], raw.payload, raw.received_at)
        status = fusion.snapshot(time.time()).sources.get(source)
        if status is not None and status.count == count:
            return
        assert time.monotonic() < deadline, f"{source}: {status}, {fusion.last_error}"
        link.wakeup.wait(0.05)


@pytest.fixture
def endpoint() -> str:
    return f"tcp/127.0.0.1:{free_tcp_port()}"


@pytest.fixture
def fusion() -> Fusion:
    f = Fusion(FeedsConfig(), 1.0)
    now = time.time()
    f.record_pose(now - 5.0, np.array([0.0, 0.0, -5.0]), 0.0)
    f.record_pose(now + 60.0, np.array([0.0, 0.0, -5.0]), 0.0)
    return f


def test_laser_scan_and_cloud_on_the_rmw_zenoh_keys(endpoint: str, fusion: Fusion) -> None:
    with (
        ZenohLink(ZenohConfig(listen=(endpoint,)), VID, ros2=ROS2) as link,
        zenoh.open(zenoh_config(connect=[endpoint])) as ros,
    ):
        scan_key = ros2_msgs.key(3, "/robot/scan", "sensor_msgs/msg/LaserScan")
        assert scan_key.startswith("3/robot/scan/sensor_msgs::msg::dds_::LaserScan_/RIHS01_")
        scan_pub = ros.declare_publisher(scan_key)
        cloud_pub = ros.declare_publisher(
            ros2_msgs.key(3, "/map_cloud", "sensor_msgs/msg/PointCloud2")
        )
        wait_route(scan_pub)
        wait_route(cloud_pub)
        ranges = np.full(360, np.inf)
        ranges[270] = 4.0  # +90 deg: on the left of a vehicle facing north, so west
        # rmw_zenoh's attachment (sequence number, timestamp, gid) rides along, unread
        scan_pub.put(ros2_msgs.laser_scan(ranges, time.time()), attachment=bytes(33))
        pump_until(link, fusion, "lidar", 1)
        (p,) = fusion.snapshot(time.time()).obstacles.primitives
        np.testing.assert_allclose(p.points, [[0, -4, -5]], atol=1e-5)
        cloud_pub.put(ros2_msgs.point_cloud2(np.arange(15.0).reshape(5, 3), time.time()))
        pump_until(link, fusion, "map", 5)


def test_other_domains_topics_and_types_are_not_read(endpoint: str, fusion: Fusion) -> None:
    with (
        ZenohLink(ZenohConfig(listen=(endpoint,)), VID, ros2=ROS2) as link,
        zenoh.open(zenoh_config(connect=[endpoint])) as ros,
    ):
        wrong = [
            ros2_msgs.key(0, "/robot/scan", "sensor_msgs/msg/LaserScan"),  # domain
            ros2_msgs.key(3, "/scan", "sensor_msgs/msg/LaserScan"),  # topic
            ros2_msgs.key(3, "/robot/scan", "sensor_msgs/msg/PointCloud2"),  # type
        ]
        right = ros.declare_publisher(ros2_msgs.key(3, "/robot/scan", "sensor_msgs/msg/LaserScan"))
        wait_route(right)
        ranges = np.full(360, 20.0)
        ranges[:10] = np.inf
        right.put(ros2_msgs.laser_scan(ranges, time.time()))
        pump_until(link, fusion, "lidar", 350)
        # the wrong keys, then a sample on the other topic: samples of one session arrive in
        # order, so once it is in, the wrong ones were delivered (or not subscribed) too
        for key in wrong:
            ros.put(key, ros2_msgs.laser_scan(np.full(360, 20.0), time.time()))
        cloud = ros.declare_publisher(ros2_msgs.key(3, "/map_cloud", "sensor_msgs/msg/PointCloud2"))
        wait_route(cloud)
        cloud.put(ros2_msgs.point_cloud2(np.arange(6.0).reshape(2, 3), time.time()))
        pump_until(link, fusion, "map", 2)
        assert fusion.snapshot(time.time()).sources["lidar"].count == 350


def test_through_a_router_as_ros2_deployments_run_it(fusion: Fusion) -> None:
    router_ep = f"tcp/127.0.0.1:{free_tcp_port()}"
    with zenoh.open(zenoh_config(listen=[router_ep], mode="router")):
        client = ZenohConfig(mode="client", listen=(), connect=(router_ep,))
        with (
            ZenohLink(client, VID, ros2=ROS2) as link,
            zenoh.open(zenoh_config(connect=[router_ep], mode="client")) as ros,
        ):
            pub = ros.declare_publisher(
                ros2_msgs.key(3, "/robot/scan", "sensor_msgs/msg/LaserScan")
            )
            wait_route(pub)
            # 20 m out, the returns lie 0.35 m apart: none thinned away
            pub.put(ros2_msgs.laser_scan(np.full(360, 20.0), time.time()))
            pump_until(link, fusion, "lidar", 360)


def test_a_malformed_sample_is_rejected_and_counted(endpoint: str, fusion: Fusion) -> None:
    with (
        ZenohLink(ZenohConfig(listen=(endpoint,)), VID, ros2=ROS2) as link,
        zenoh.open(zenoh_config(connect=[endpoint])) as ros,
    ):
        pub = ros.declare_publisher(ros2_msgs.key(3, "/robot/scan", "sensor_msgs/msg/LaserScan"))
        wait_route(pub)
        good = ros2_msgs.laser_scan(np.full(360, 3.0), time.time())
        pub.put(good[:100])
        deadline = time.monotonic() + TIMEOUT_S
        while fusion.rejected_reports == 0:
            for raw in link.drain().ros2:
                fusion.ingest_ros2(ROS2.topics[raw.index], raw.payload, raw.received_at)
            assert time.monotonic() < deadline
            link.wakeup.wait(0.05)
        assert (fusion.last_error or "").startswith("lidar: ranges")
        assert math.isinf(fusion.snapshot(time.time()).nearest(np.zeros(3)))


def test_depth_image_with_its_camera_info(endpoint: str, fusion: Fusion) -> None:
    with (
        ZenohLink(ZenohConfig(listen=(endpoint,)), VID, ros2=ROS2) as link,
        zenoh.open(zenoh_config(connect=[endpoint])) as ros,
    ):
        info = ros.declare_publisher(
            ros2_msgs.key(3, "/cam/camera_info", "sensor_msgs/msg/CameraInfo")
        )
        image = ros.declare_publisher(ros2_msgs.key(3, "/cam/depth", "sensor_msgs/msg/Image"))
        wait_route(info)
        wait_route(image)
        depth = np.zeros((48, 64))
        depth[24, 32] = 2.5  # the principal point, 2.5 m: straight ahead (north)
        info.put(ros2_msgs.camera_info(64, 48, 50.0, 50.0, 32.0, 24.0, time.time()))
        # a camera driver streams: an image that came before its CameraInfo is rejected and
        # the next one is placed
        deadline = time.monotonic() + TIMEOUT_S
        while "depth" not in fusion.snapshot(time.time()).sources:
            image.put(ros2_msgs.depth_image(depth, time.time()))
            assert time.monotonic() < deadline, fusion.last_error
            link.wakeup.wait(0.05)
            for raw in link.drain().ros2:
                if raw.camera_info:
                    fusion.ros2_camera_info(ROS2.topics[raw.index], raw.payload, raw.received_at)
                else:
                    fusion.ingest_ros2(ROS2.topics[raw.index], raw.payload, raw.received_at)
        (p,) = fusion.snapshot(time.time()).obstacles.primitives
        np.testing.assert_allclose(p.points, [[2.5, 0, -5]], atol=1e-6)
