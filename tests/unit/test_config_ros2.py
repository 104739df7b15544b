"""The ``ros2`` config section: defaults, a full entry, every error by its key path."""

from __future__ import annotations

from typing import Any

import pytest
from hypothesis import given
from hypothesis import strategies as st

from apf_companion.config import ConfigErrors, Mount, Ros2Config, parse_config

SCAN: dict[str, Any] = {
    "topic": "/scan",
    "type": "sensor_msgs/msg/LaserScan",
    "source": "lidar",
    "frame": "sensor",
    "mount": {"xyz": [0.10, 0.0, -0.05], "rpy_deg": [0.0, 10.0, 90.0]},
    "ttl_s": 0.5,
    "stamp": "receipt",
}


def errors_of(data: dict[str, Any]) -> dict[str, str]:
    with pytest.raises(ConfigErrors) as info:
        parse_config(data)
    return {e.path: e.reason for e in info.value.errors}


def test_default_is_no_topics() -> None:
    assert parse_config({}).ros2 == Ros2Config(domain_id=0, topics=())


def test_full_entry_and_its_ttl_moves_to_the_source() -> None:
    config = parse_config({"ros2": {"domain_id": 7, "topics": [SCAN]}})
    (entry,) = config.ros2.topics
    assert config.ros2.domain_id == 7
    assert (entry.topic, entry.source, entry.frame, entry.stamp) == (
        "/scan",
        "lidar",
        "sensor",
        "receipt",
    )
    assert entry.mount == Mount((0.10, 0.0, -0.05), (0.0, 10.0, 90.0))
    assert entry.key_topic == "scan"
    assert entry.dds_type == "sensor_msgs::msg::dds_::LaserScan_"
    assert config.feeds.sources["lidar"].ttl_s == 0.5


def test_policy_in_feeds_and_ttl_in_the_entry_combine() -> None:
    config = parse_config(
        {"feeds": {"sources": {"lidar": {"policy": "required"}}}, "ros2": {"topics": [SCAN]}}
    )
    assert config.feeds.sources["lidar"].policy == "required"
    assert config.feeds.sources["lidar"].ttl_s == 0.5


def test_ttl_in_both_places_is_an_error() -> None:
    errors = errors_of(
        {"feeds": {"sources": {"lidar": {"ttl_s": 1.0}}}, "ros2": {"topics": [SCAN]}}
    )
    assert "feeds.sources.lidar.ttl_s" in errors["ros2.topics[0].ttl_s"]


def test_a_source_used_twice_is_an_error() -> None:
    other = {"topic": "/cloud", "type": "sensor_msgs/msg/PointCloud2", "source": "lidar"}
    errors = errors_of({"ros2": {"topics": [SCAN, other]}})
    assert errors == {
        "ros2.topics[1].source": "'lidar' is already the source of ros2.topics[0] (/scan)"
    }


@pytest.mark.parametrize(
    ("change", "path"),
    [
        ({"bogus": 1}, "ros2.topics[0].bogus"),
        ({"topic": "scan"}, "ros2.topics[0].topic"),
        ({"topic": "/a//b"}, "ros2.topics[0].topic"),
        ({"topic": "/scan/*"}, "ros2.topics[0].topic"),
        ({"type": "sensor_msgs/msg/Imu"}, "ros2.topics[0].type"),
        ({"source": "a/b"}, "ros2.topics[0].source"),
        ({"frame": "odom"}, "ros2.topics[0].frame"),
        ({"stamp": "now"}, "ros2.topics[0].stamp"),
        ({"ttl_s": 0}, "ros2.topics[0].ttl_s"),
        ({"mount": {"xyz": [1, 2]}}, "ros2.topics[0].mount.xyz"),
        ({"mount": {"rpy_deg": [0, float("nan"), 0]}}, "ros2.topics[0].mount.rpy_deg[1]"),
        ({"mount": {"quat": [0, 0, 0, 1]}}, "ros2.topics[0].mount.quat"),
        ({"frame": "map_enu"}, "ros2.topics[0].mount"),
    ],
)
def test_each_bad_key_is_named(change: dict[str, Any], path: str) -> None:
    entry = {**SCAN, **change}
    assert path in errors_of({"ros2": {"topics": [entry]}})


def test_missing_keys_and_bad_shapes() -> None:
    errors = errors_of({"ros2": {"domain_id": 300, "topics": [{}, 3], "extra": 1}})
    assert set(errors) == {
        "ros2.domain_id",
        "ros2.extra",
        "ros2.topics[0].topic",
        "ros2.topics[0].type",
        "ros2.topics[0].source",
        "ros2.topics[1]",
    }
    assert "ros2.topics" in errors_of({"ros2": {"topics": {"topic": "/scan"}}})


def test_map_enu_without_mount_is_fine() -> None:
    entry = {k: v for k, v in SCAN.items() if k != "mount"}
    config = parse_config({"ros2": {"topics": [{**entry, "frame": "map_enu"}]}})
    assert config.ros2.topics[0].frame == "map_enu"


@given(st.lists(st.floats(-1e3, 1e3), min_size=3, max_size=3), st.integers(0, 232))
def test_mount_values_round_trip(xyz: list[float], domain: int) -> None:
    entry = {**SCAN, "mount": {"xyz": xyz}}
    config = parse_config({"ros2": {"domain_id": domain, "topics": [entry]}})
    assert config.ros2.topics[0].mount.xyz == tuple(xyz)
    assert config.ros2.topics[0].mount.rpy_deg == (0.0, 0.0, 0.0)
    assert config.ros2.domain_id == domain


def test_crop_box_and_min_height() -> None:
    entry = {**SCAN, "crop_box": {"min": [-0.3, -0.3, -0.2], "max": [0.3, 0.3, 0.1]}}
    config = parse_config({"ros2": {"topics": [{**entry, "min_height_m": 0.3}]}})
    (topic,) = config.ros2.topics
    assert topic.crop_box == ((-0.3, -0.3, -0.2), (0.3, 0.3, 0.1))
    assert topic.min_height_m == 0.3
    assert parse_config({"ros2": {"topics": [SCAN]}}).ros2.topics[0].crop_box is None


@pytest.mark.parametrize(
    ("box", "path"),
    [
        ({"min": [0, 0, 0]}, "ros2.topics[0].crop_box.max"),
        ({"min": [0, 0, 0], "max": [1, 0, 1]}, "ros2.topics[0].crop_box.max"),
        ({"min": [0, 0], "max": [1, 1, 1]}, "ros2.topics[0].crop_box.min"),
        ({"min": [0, 0, "a"], "max": [1, 1, 1]}, "ros2.topics[0].crop_box.min[2]"),
        ({"min": [0, 0, 0], "max": [1, 1, 1], "size": 1}, "ros2.topics[0].crop_box.size"),
    ],
)
def test_bad_crop_boxes_are_named(box: dict[str, Any], path: str) -> None:
    assert path in errors_of({"ros2": {"topics": [{**SCAN, "crop_box": box}]}})


def test_crop_box_is_for_sensor_frames_only() -> None:
    entry = {k: v for k, v in SCAN.items() if k != "mount"}
    box = {"min": [0, 0, 0], "max": [1, 1, 1]}
    errors = errors_of({"ros2": {"topics": [{**entry, "frame": "map_enu", "crop_box": box}]}})
    assert "ros2.topics[0].crop_box" in errors


def test_depth_image_needs_its_camera_info() -> None:
    depth = {"topic": "/camera/depth", "type": "sensor_msgs/msg/Image", "source": "depth"}
    assert "ros2.topics[0].camera_info" in errors_of({"ros2": {"topics": [depth]}})
    config = parse_config({"ros2": {"topics": [{**depth, "camera_info": "/camera/camera_info"}]}})
    assert config.ros2.topics[0].camera_info == "/camera/camera_info"
    bad = {**SCAN, "camera_info": "/camera/camera_info"}
    assert "ros2.topics[0].camera_info" in errors_of({"ros2": {"topics": [bad]}})
    wrong = {**depth, "camera_info": "camera_info"}
    assert "ros2.topics[0].camera_info" in errors_of({"ros2": {"topics": [wrong]}})


def test_memory_only_for_scans_and_images_in_the_sensor_frame() -> None:
    assert (
        parse_config({"ros2": {"topics": [{**SCAN, "memory_s": 2.0}]}}).ros2.topics[0].memory_s
        == 2.0
    )
    cloud = {**SCAN, "type": "sensor_msgs/msg/PointCloud2", "memory_s": 2.0}
    assert "ros2.topics[0].memory_s" in errors_of({"ros2": {"topics": [cloud]}})
    assert "ros2.topics[0].memory_s" in errors_of({"ros2": {"topics": [{**SCAN, "memory_s": 0}]}})


def test_max_rate_only_where_the_nearest_return_is_read_unplaced() -> None:
    topics = parse_config({"ros2": {"topics": [{**SCAN, "max_rate_hz": 10}]}}).ros2.topics
    assert topics[0].max_rate_hz == 10.0
    assert parse_config({"ros2": {"topics": [SCAN]}}).ros2.topics[0].max_rate_hz is None
    depth = {
        "topic": "/camera/depth",
        "type": "sensor_msgs/msg/Image",
        "source": "depth",
        "camera_info": "/camera/camera_info",
        "max_rate_hz": 15,
    }
    assert parse_config({"ros2": {"topics": [depth]}}).ros2.topics[0].max_rate_hz == 15.0
    for bad in (
        {**SCAN, "type": "sensor_msgs/msg/PointCloud2"},
        {**SCAN, "memory_s": 2.0},
        {**{k: v for k, v in SCAN.items() if k != "mount"}, "frame": "map_enu"},
        {**SCAN, "max_rate_hz": 0},
        {**SCAN, "max_rate_hz": -5},
        {**SCAN, "max_rate_hz": "fast"},
    ):
        errors = errors_of({"ros2": {"topics": [{"max_rate_hz": 10, **bad}]}})
        assert list(errors) == ["ros2.topics[0].max_rate_hz"], (bad, errors)


@given(ttl=st.floats(0.05, 5.0), rate=st.floats(0.1, 100.0))
def test_max_rate_must_fuse_twice_a_ttl(ttl: float, rate: float) -> None:
    """A held-back message ages: the message fused must not expire before the next is due, by
    the topic's ttl_s, the source's feeds.sources ttl, or feeds.default_ttl_s."""
    entry = {k: v for k, v in SCAN.items() if k != "ttl_s"}
    shapes = [
        {"ros2": {"topics": [{**entry, "ttl_s": ttl, "max_rate_hz": rate}]}},
        {
            "feeds": {"sources": {SCAN["source"]: {"ttl_s": ttl}}},
            "ros2": {"topics": [{**entry, "max_rate_hz": rate}]},
        },
        {"feeds": {"default_ttl_s": ttl}, "ros2": {"topics": [{**entry, "max_rate_hz": rate}]}},
    ]
    for data in shapes:
        if 2.0 / rate > ttl:
            errors = errors_of(data)
            assert list(errors) == ["ros2.topics[0].max_rate_hz"], errors
            assert "ttl" in errors["ros2.topics[0].max_rate_hz"]
        else:
            assert parse_config(data).ros2.topics[0].max_rate_hz == rate
