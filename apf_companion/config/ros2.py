"""The ``ros2`` section: ROS 2 topics read straight off rmw_zenoh as obstacle feeds (topic
names and types, the sensor mount, stamps, crop box, ground cut, memory), its records and its
parser, which also moves each topic's ``ttl_s`` shorthand into ``feeds.sources``.

Imports ``reader`` and ``feeds`` of the package; no other section.
"""

from __future__ import annotations

import re
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field, replace
from typing import Any, Literal

from apf_companion.config.feeds import FeedsConfig, SourceConfig
from apf_companion.config.reader import _kind, _Reader

Ros2Frame = Literal["sensor", "map_enu"]
Ros2Stamp = Literal["header", "receipt"]
# ROS 2 message types read from rmw_zenoh (codec/ros2.py decodes each).
ROS2_TYPES = (
    "sensor_msgs/msg/LaserScan",
    "sensor_msgs/msg/PointCloud2",
    "sensor_msgs/msg/Range",
    "sensor_msgs/msg/Image",  # depth: 16UC1 (mm) or 32FC1 (m), with its camera_info topic
)
# A fully qualified ROS 2 topic name (rcl's rules, without namespaces' ~ and {} substitutions):
# tokens of letters, digits and underscores, not starting with a digit, joined by single slashes.
_ROS2_TOPIC = re.compile(r"(/[A-Za-z_][A-Za-z0-9_]*)+")
# The types whose messages say where the sensor saw free space (to clear a memory with).
_MEMORY_TYPES = ("sensor_msgs/msg/LaserScan", "sensor_msgs/msg/Image")
# The types whose nearest return is read without placing the points (`reach_readable`).
_REACH_TYPES = ("sensor_msgs/msg/LaserScan", "sensor_msgs/msg/Image")


def reach_readable(kind: str, frame: str, memory_s: float | None) -> bool:
    """Whether a message of such a topic tells how near its returns are without placing its
    points (fusion.ros2.Ros2Returns.reach): a LaserScan or a depth Image mounted on the vehicle
    (``sensor``: a map_enu scan has no sensor position) without a memory (which keeps older
    points). Only these can be told not to bring an obstacle closer, so only these wait
    undecoded, and only these take a ``max_rate_hz``."""
    return kind in _REACH_TYPES and frame == "sensor" and memory_s is None


@dataclass(frozen=True)
class Mount:
    """Pose of a sensor's frame (its messages' ``header.frame_id``) in the vehicle's REP-103 body
    frame ``base_link`` (x forward, y left, z up): what ``tf2_echo base_link <frame_id>`` prints."""

    xyz: tuple[float, float, float] = (0.0, 0.0, 0.0)  # m, in base_link
    rpy_deg: tuple[float, float, float] = (0.0, 0.0, 0.0)  # roll, pitch, yaw about x, y, z, deg


@dataclass(frozen=True)
class Ros2TopicConfig:
    """One ROS 2 topic read as an obstacle feed (``ros2.topics[i]``)."""

    topic: str  # fully qualified, e.g. /scan
    type: str  # one of ROS2_TYPES
    source: str  # its source name: status `sources`, feeds.sources.<src> policy and ttl
    frame: Ros2Frame = "sensor"  # sensor: mounted (see mount); map_enu: world ENU, local origin
    mount: Mount = field(default_factory=Mount)
    stamp: Ros2Stamp = "header"  # header: header.stamp (unix time); receipt: time of arrival
    camera_info: str | None = None  # Image only: its sensor_msgs/msg/CameraInfo topic (K)
    # returns kept in the world frame this long after they leave the view, s (LaserScan and
    # Image on frame: sensor); None: each message replaces the last whole
    memory_s: float | None = None
    # returns inside this box of base_link (x forward, y left, z up; (min xyz, max xyz), m) are
    # the vehicle itself (legs, props, a gimbal): ignored
    crop_box: tuple[tuple[float, float, float], tuple[float, float, float]] | None = None
    # returns lower than this above the local origin (flat ground at its altitude) are the
    # ground: ignored; None: all kept
    min_height_m: float | None = None
    # at most this many of the topic's messages fused a second, a message that may bring an
    # obstacle closer excepted (which is fused at once); the others wait and a newer one
    # replaces them. Only where `reach_readable`. None: every control tick takes the newest
    # message
    max_rate_hz: float | None = None

    @property
    def reach_readable(self) -> bool:
        """`reach_readable` of this entry."""
        return reach_readable(self.type, self.frame, self.memory_s)

    @property
    def key_topic(self) -> str:
        """The topic as rmw_zenoh writes it in a key: without its leading slash."""
        return self.topic[1:]

    @property
    def dds_type(self) -> str:
        """The DDS type name rmw_zenoh puts in the key: pkg::msg::dds_::Name_."""
        package, kind, name = self.type.split("/")
        return f"{package}::{kind}::dds_::{name}_"


@dataclass(frozen=True)
class Ros2Config:
    """ROS 2 topics read straight off rmw_zenoh (``ros2.*``)."""

    domain_id: int = 0  # ROS_DOMAIN_ID: the first chunk of every rmw_zenoh data key
    topics: tuple[Ros2TopicConfig, ...] = ()


_ROS2_TOPIC_KEYS = (
    "topic", "type", "source", "frame", "mount", "ttl_s", "stamp", "crop_box", "min_height_m",
    "camera_info", "memory_s", "max_rate_hz",
)  # fmt: skip


def _ros2(r: _Reader, data: Any, feeds: FeedsConfig) -> tuple[Ros2Config, FeedsConfig]:
    """The ``ros2`` section, and ``feeds`` with each entry's ``ttl_s`` moved to
    ``feeds.sources.<src>.ttl_s`` (its shorthand; giving both is an error)."""
    path = "ros2"
    d = r.section(data, path, ("domain_id", "topics"))
    # rmw_zenoh takes any ROS_DOMAIN_ID; DDS's port mapping (which rmw_zenoh does not use)
    # bounds it to 232, which is the range a ROS 2 user knows.
    domain_id = r.integer(d, "domain_id", path, 0, 0, 232)
    raw = d.get("topics")
    topics: list[Ros2TopicConfig] = []
    sources = dict(feeds.sources)
    used: dict[str, str] = {}  # source name -> where it was first given
    if raw is not None and (isinstance(raw, (str, Mapping)) or not isinstance(raw, Sequence)):
        r.fail(f"{path}.topics", f"expected a list of topic entries, got {_kind(raw)}")
        raw = None
    for index, item in enumerate(raw or ()):
        where = f"{path}.topics[{index}]"
        e = r.section(item, where, _ROS2_TOPIC_KEYS)
        if item is not None and not isinstance(item, Mapping):
            continue
        ok = True
        for key in ("topic", "type", "source"):
            if key not in e:
                r.fail(f"{where}.{key}", "required")
                ok = False
        topic = r.text(e["topic"], f"{where}.topic") if "topic" in e else None
        if topic is not None and not _ROS2_TOPIC.fullmatch(topic):
            r.fail(
                f"{where}.topic",
                f"expected a fully qualified ROS 2 topic name like /scan, got {topic!r}",
            )
            topic = None
        kind = r.choice(e, "type", where, "", ROS2_TYPES) if "type" in e else ""
        source = r.text(e["source"], f"{where}.source", chunk=True) if "source" in e else None
        if source is not None and source in used:
            r.fail(f"{where}.source", f"{source!r} is already the source of {used[source]}")
            source = None
        frame = r.choice(e, "frame", where, "sensor", ("sensor", "map_enu"))
        stamp = r.choice(e, "stamp", where, "header", ("header", "receipt"))
        mount = _mount(r, e.get("mount"), f"{where}.mount")
        if frame == "map_enu" and "mount" in e:
            r.fail(f"{where}.mount", "a map_enu topic is in the world frame: it has no mount")
        ttl = r.optional_number(e, "ttl_s", where, minimum=0.0, exclusive=True)
        crop = _crop_box(r, e.get("crop_box"), f"{where}.crop_box")
        if frame == "map_enu" and crop is not None:
            r.fail(f"{where}.crop_box", "a body-frame box: only for frame: sensor")
        min_height = r.optional_number(e, "min_height_m", where)
        memory = r.optional_number(e, "memory_s", where, minimum=0.0, exclusive=True)
        if memory is not None and (frame != "sensor" or kind not in _MEMORY_TYPES):
            r.fail(f"{where}.memory_s", "only for a LaserScan or an Image on frame: sensor")
        max_rate = r.optional_number(e, "max_rate_hz", where, minimum=0.0, exclusive=True)
        if max_rate is not None and not reach_readable(kind, frame, memory):
            r.fail(
                f"{where}.max_rate_hz",
                "only for a LaserScan or a depth Image on frame: sensor without memory_s "
                "(the messages whose nearest return is read without placing them)",
            )
            max_rate = None
        camera_info = None
        if kind == "sensor_msgs/msg/Image" and "camera_info" not in e:
            r.fail(f"{where}.camera_info", "required for a depth Image (its CameraInfo topic)")
            ok = False
        elif "camera_info" in e and kind != "sensor_msgs/msg/Image":
            r.fail(f"{where}.camera_info", "only a sensor_msgs/msg/Image has a camera_info")
        elif "camera_info" in e:
            camera_info = r.text(e["camera_info"], f"{where}.camera_info")
            if camera_info is not None and not _ROS2_TOPIC.fullmatch(camera_info):
                r.fail(
                    f"{where}.camera_info",
                    f"expected a fully qualified ROS 2 topic name, got {camera_info!r}",
                )
                ok = False
        if topic is None or not kind or source is None or not ok:
            continue
        used[source] = f"{where} ({topic})"
        if ttl is not None:
            conf = sources.get(source, SourceConfig())
            if conf.ttl_s is not None:
                r.fail(
                    f"{where}.ttl_s",
                    f"feeds.sources.{source}.ttl_s is given too: give the ttl in one place",
                )
            else:
                sources[source] = replace(conf, ttl_s=ttl)
        if max_rate is not None:
            # a held-back message ages: the one fused must not expire before the next is due
            held_ttl = replace(feeds, sources=sources).ttl_of(source)
            if 2.0 / max_rate > held_ttl:
                r.fail(
                    f"{where}.max_rate_hz",
                    f"{max_rate:g} Hz would fuse a message every {1.0 / max_rate:g} s, more "
                    f"than half the source's ttl of {held_ttl:g} s: at least {2.0 / held_ttl:g}",
                )
                max_rate = None
        topics.append(
            Ros2TopicConfig(
                topic=topic,
                type=kind,
                source=source,
                frame=frame,  # type: ignore[arg-type]  # checked by choice()
                mount=mount,
                stamp=stamp,  # type: ignore[arg-type]  # checked by choice()
                crop_box=crop,
                min_height_m=min_height,
                camera_info=camera_info,
                memory_s=memory,
                max_rate_hz=max_rate,
            )
        )
    return Ros2Config(domain_id=domain_id, topics=tuple(topics)), replace(feeds, sources=sources)


def _crop_box(
    r: _Reader, data: Any, path: str
) -> tuple[tuple[float, float, float], tuple[float, float, float]] | None:
    if data is None:
        return None
    d = r.section(data, path, ("min", "max"))
    corners: list[tuple[float, float, float]] = []
    for key in ("min", "max"):
        raw = d.get(key)
        where = f"{path}.{key}"
        if isinstance(raw, str) or not isinstance(raw, Sequence) or len(raw) != 3:
            got = f"{len(raw)} items" if isinstance(raw, Sequence) else _kind(raw)
            r.fail(where, f"expected 3 numbers [x, y, z] in base_link, got {got}")
            return None
        numbers = [r.real(item, f"{where}[{i}]") for i, item in enumerate(raw)]
        if any(n is None for n in numbers):
            return None
        x, y, z = (float(n) for n in numbers if n is not None)
        corners.append((x, y, z))
    low, high = corners
    if any(a >= b for a, b in zip(low, high, strict=True)):
        r.fail(f"{path}.max", f"must exceed min on every axis, got min {low} max {high}")
        return None
    return low, high


def _mount(r: _Reader, data: Any, path: str) -> Mount:
    d = r.section(data, path, ("xyz", "rpy_deg"))
    values: list[tuple[float, float, float]] = []
    for key in ("xyz", "rpy_deg"):
        raw = d.get(key)
        if raw is None:
            values.append((0.0, 0.0, 0.0))
            continue
        where = f"{path}.{key}"
        if isinstance(raw, str) or not isinstance(raw, Sequence) or len(raw) != 3:
            got = f"{len(raw)} items" if isinstance(raw, Sequence) else _kind(raw)
            r.fail(where, f"expected 3 numbers, got {got}")
            values.append((0.0, 0.0, 0.0))
            continue
        numbers = [r.real(item, f"{where}[{i}]") for i, item in enumerate(raw)]
        x, y, z = (0.0 if n is None else n for n in numbers)
        values.append((x, y, z))
    return Mount(xyz=values[0], rpy_deg=values[1])
