"""The daemon's configuration: frozen dataclasses and the one loader (CONTRACT section 6). Pure.

``parse_config(data)`` turns a decoded YAML document into a :class:`Config`; ``load_config(path)``
reads the file first. Every problem is collected (unknown keys, wrong types, out-of-range values),
each a :class:`ConfigError` naming its key path, and all of them are raised together as one
:class:`ConfigErrors`, so that ``check-config`` can print every one. Files named in the config
(the Zenoh JSON5 config, the signing key) are only resolved against the config's directory here;
they are opened by the links that use them.
"""

from __future__ import annotations

import math
import re
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any, Literal

import yaml

from apf_companion.errors import ConfigError, InputError
from apf_companion.planner import PlannerParams

SourcePolicy = Literal["required", "optional"]
YawPolicy = Literal["hold", "travel"]
Point = tuple[float, ...]


class ConfigErrors(ConfigError):  # noqa: N818  # the name the brief and check-config use
    """Every problem found in one config document; ``errors`` lists them in document order."""

    def __init__(self, errors: Sequence[ConfigError]) -> None:
        self.errors: list[ConfigError] = list(errors)
        first = self.errors[0] if self.errors else ConfigError("", "invalid config")
        super().__init__(first.path, first.reason)
        # The message lists all of them, one a line, so a plain str(exc) is already complete.
        self.args = ("\n".join(str(error) for error in self.errors),)

    def __str__(self) -> str:
        return str(self.args[0])


@dataclass(frozen=True)
class SigningConfig:
    """MAVLink 2 message signing (``vehicle.signing.*``); off while ``key_file`` is None."""

    key_file: str | None = None  # 64 hex digits (32-byte secret key); never the key itself
    link_id: int = 0  # our signing link id, 0..255 (the MAVLink signing spec's link ID)

    @property
    def enabled(self) -> bool:
        return self.key_file is not None


@dataclass(frozen=True)
class VehicleConfig:
    """The vehicle and its MAVLink link (``vehicle.*``)."""

    id: str = "vehicle1"  # <vid> in Zenoh keys
    mavlink_url: str = (
        "udpin:127.0.0.1:14540"  # pymavlink URL: udpin:, udpout:, udp:, tcp:, /dev/tty*
    )
    baud: int = 921600  # serial URLs only, bit/s
    system_id: int = 1  # our MAVLink system id (a companion shares its vehicle's system)
    component_id: int = 191  # our component id: MAV_COMP_ID_ONBOARD_COMPUTER
    target_system: int = 1  # the autopilot's system id: only it is believed
    target_component: int = 1  # the autopilot's component id: MAV_COMP_ID_AUTOPILOT1
    link_timeout_s: float = 3.0  # no heartbeat for this long means the link is lost, s
    radius_m: float = 0.5  # the vehicle's own radius (a sphere around it), m
    auto_mode: bool = False  # switch to GUIDED (ArduPilot) / OFFBOARD (PX4) by itself
    auto_arm: bool = False  # arm and take off by itself
    signing: SigningConfig = field(default_factory=SigningConfig)


@dataclass(frozen=True)
class ZenohConfig:
    """The Zenoh session (``zenoh.*``). ``config_file`` (a Zenoh JSON5 file) is loaded first and
    ``mode``/``listen``/``connect`` override it when given; multicast scouting stays off unless the
    file turns it on."""

    prefix: str = "apf"  # first chunk of every key expression
    mode: Literal["peer", "client", "router"] = "peer"
    listen: tuple[str, ...] = ("tcp/127.0.0.1:0",)  # endpoints to listen on
    connect: tuple[str, ...] = ()  # endpoints to connect to (routers or peers)
    config_file: str | None = None  # a full Zenoh JSON5 config: TLS, access control, routers


@dataclass(frozen=True)
class SourceConfig:
    """Trust in one obstacle feed (``feeds.sources.<name>``)."""

    policy: SourcePolicy = "optional"  # required: the service holds while it is silent or expired
    ttl_s: float | None = None  # default ttl of its reports, s; None: feeds.default_ttl_s


@dataclass(frozen=True)
class FeedsConfig:
    """Obstacle feeds (``feeds.*``): default ttl, per-source policy, other vehicles, limits."""

    default_ttl_s: float = 1.0  # a report without ttl stays valid this long, s
    sources: dict[str, SourceConfig] = field(default_factory=dict)  # by source name (<src>)
    other_vehicle_radius_m: float = 1.0  # other vehicles are spheres of this radius, m
    max_sources: int = 64  # more distinct sources than this are refused and counted
    max_primitives: int = 20000  # primitives in one report
    max_points: int = 300000  # points in one report (a 128-beam 3-D lidar scan is ~262,000)
    max_payload_bytes: int = 8 * 1024 * 1024  # a larger payload is rejected before decoding
    max_future_s: float = 2.0  # a stamp further ahead of our clock than this is rejected, s
    max_coordinate_m: float = 1e6  # a coordinate or radius farther from 0 is rejected, m


@dataclass(frozen=True)
class GeofenceConfig:
    """Where setpoints may go (``control.geofence.*``); each part optional. Altitudes are
    metres up from the local origin (altitude = -z in NED)."""

    polygon: tuple[tuple[float, float], ...] | None = None  # local NED x/y vertices, m (>= 3)
    min_altitude_m: float | None = None  # lowest setpoint altitude, m up
    max_altitude_m: float | None = None  # highest setpoint altitude, m up


@dataclass(frozen=True)
class ControlConfig:
    """The setpoint stream and its safety limits (``control.*``)."""

    rate_hz: float = 20.0  # SET_POSITION_TARGET_LOCAL_NED rate, Hz
    max_speed_m_s: float = 2.0  # velocity feed-forward and travel speed limit, m/s
    max_accel_m_s2: float = 2.0  # braking the stopping distance is computed with, m/s^2
    position_timeout_s: float = 0.5  # a LOCAL_POSITION_NED older than this is stale (hold), s
    safety_margin_m: float = 0.5  # clearance kept beyond vehicle.radius_m, m
    yaw: YawPolicy = "hold"  # hold the current heading, or face the direction of travel
    geofence: GeofenceConfig = field(default_factory=GeofenceConfig)


@dataclass(frozen=True)
class MissionConfig:
    """Goals from the config (``mission.*``); Zenoh goal commands replace them at run time."""

    goal: Point | None = None  # one goal, local NED [x, y] or [x, y, z], m
    waypoints: tuple[Point, ...] = ()  # flown in order (instead of goal)
    goal_tolerance_m: float | None = None  # reached within this, m; None: the planner's tolerance
    takeoff_altitude_m: float = 5.0  # auto_arm on the ground takes off to this altitude, m up


@dataclass(frozen=True)
class StatusConfig:
    """The status publication (``status.*``)."""

    rate_hz: float = 5.0  # apf/<vid>/status rate, Hz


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
# The types whose messages say where the sensor saw free space (to clear a memory with).
_MEMORY_TYPES = ("sensor_msgs/msg/LaserScan", "sensor_msgs/msg/Image")
_ROS2_TOPIC = re.compile(r"(/[A-Za-z_][A-Za-z0-9_]*)+")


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


@dataclass(frozen=True)
class ProximityConfig:
    """MAVLink proximity both ways (``proximity.*``): OBSTACLE_DISTANCE to the autopilot and the
    autopilot's own DISTANCE_SENSOR / OBSTACLE_DISTANCE fused as the source ``mavlink``."""

    to_autopilot_hz: float = 10.0  # OBSTACLE_DISTANCE rate, Hz; 0 = not sent
    min_distance_m: float = 0.2  # the message's min_distance; closer surfaces read this, m
    max_distance_m: float = 30.0  # the message's max_distance; farther reads "no obstacle", m
    from_autopilot: bool = True  # fuse DISTANCE_SENSOR / OBSTACLE_DISTANCE from the link


@dataclass(frozen=True)
class Config:
    """The whole daemon config. ``planner.robot_radius_m`` is ``vehicle.radius_m`` plus
    ``control.safety_margin_m``: the clearance every planner step keeps from obstacle surfaces."""

    vehicle: VehicleConfig = field(default_factory=VehicleConfig)
    zenoh: ZenohConfig = field(default_factory=ZenohConfig)
    # The default vehicle.radius_m + control.safety_margin_m, as parse_config sets it.
    planner: PlannerParams = field(default_factory=lambda: PlannerParams(robot_radius_m=1.0))
    control: ControlConfig = field(default_factory=ControlConfig)
    mission: MissionConfig = field(default_factory=MissionConfig)
    status: StatusConfig = field(default_factory=StatusConfig)
    feeds: FeedsConfig = field(default_factory=FeedsConfig)
    proximity: ProximityConfig = field(default_factory=ProximityConfig)
    ros2: Ros2Config = field(default_factory=Ros2Config)


_SECTIONS = (
    "vehicle", "zenoh", "planner", "control", "mission", "status", "feeds", "proximity", "ros2",
)  # fmt: skip
# Characters with a meaning in Zenoh key expressions: not allowed in one chunk of ours.
_KEYEXPR_SPECIAL = frozenset("/*$?#")


class _Reader:
    """Collects errors while reading values; each getter returns the default after an error, so
    that the rest of the document is still checked."""

    def __init__(self) -> None:
        self.errors: list[ConfigError] = []

    def fail(self, path: str, reason: str) -> None:
        self.errors.append(ConfigError(path, reason))

    def section(self, data: Any, path: str, keys: Sequence[str]) -> dict[str, Any]:
        if data is None:
            return {}
        if not isinstance(data, Mapping):
            self.fail(path, f"expected a mapping, got {_kind(data)}")
            return {}
        known: dict[str, Any] = {}
        for key, value in data.items():
            if not isinstance(key, str):
                self.fail(f"{path}.{key}", "keys must be strings")
            elif key not in keys:
                self.fail(f"{path}.{key}", f"unknown key (one of {', '.join(keys)})")
            else:
                known[key] = value
        return known

    def number(
        self,
        data: Mapping[str, Any],
        key: str,
        path: str,
        default: float,
        *,
        minimum: float | None = None,
        exclusive: bool = False,
        maximum: float | None = None,
    ) -> float:
        if key not in data:
            return default
        value = self.real(data[key], f"{path}.{key}", minimum=minimum, exclusive=exclusive)
        if value is None:
            return default
        if maximum is not None and value > maximum:
            self.fail(f"{path}.{key}", f"must be <= {maximum}, got {value}")
            return default
        return value

    def optional_number(
        self,
        data: Mapping[str, Any],
        key: str,
        path: str,
        *,
        minimum: float | None = None,
        exclusive: bool = False,
    ) -> float | None:
        if data.get(key) is None:
            return None
        return self.real(data[key], f"{path}.{key}", minimum=minimum, exclusive=exclusive)

    def real(
        self, value: Any, where: str, *, minimum: float | None = None, exclusive: bool = False
    ) -> float | None:
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            self.fail(where, f"expected a number, got {_kind(value)}")
            return None
        number = float(value)
        if not math.isfinite(number):
            self.fail(where, f"must be finite, got {number}")
            return None
        if minimum is not None:
            if exclusive and number <= minimum:
                self.fail(where, f"must be > {_fmt(minimum)}, got {_fmt(number)}")
                return None
            if not exclusive and number < minimum:
                self.fail(where, f"must be >= {_fmt(minimum)}, got {_fmt(number)}")
                return None
        return number

    def integer(
        self, data: Mapping[str, Any], key: str, path: str, default: int, low: int, high: int
    ) -> int:
        if key not in data:
            return default
        value = data[key]
        where = f"{path}.{key}"
        if isinstance(value, bool) or not isinstance(value, int):
            self.fail(where, f"expected a whole number, got {_kind(value)}")
            return default
        if not low <= value <= high:
            self.fail(where, f"must be in {low}..{high}, got {value}")
            return default
        return value

    def boolean(self, data: Mapping[str, Any], key: str, path: str, default: bool) -> bool:
        if key not in data:
            return default
        value = data[key]
        if not isinstance(value, bool):
            self.fail(f"{path}.{key}", f"must be true or false, got {_kind(value)}")
            return default
        return value

    def string(
        self, data: Mapping[str, Any], key: str, path: str, default: str, *, chunk: bool = False
    ) -> str:
        if key not in data:
            return default
        value = self.text(data[key], f"{path}.{key}", chunk=chunk)
        return default if value is None else value

    def text(self, value: Any, where: str, *, chunk: bool = False) -> str | None:
        if not isinstance(value, str):
            self.fail(where, f"expected a string, got {_kind(value)}")
            return None
        if not value.strip():
            self.fail(where, "must not be empty")
            return None
        if chunk and (_KEYEXPR_SPECIAL & set(value) or value != value.strip()):
            self.fail(where, f"must be one Zenoh key chunk (no / * $ ? # or spaces), got {value!r}")
            return None
        return value

    def choice(
        self, data: Mapping[str, Any], key: str, path: str, default: str, options: Sequence[str]
    ) -> str:
        if key not in data:
            return default
        value = data[key]
        if not isinstance(value, str) or value not in options:
            listed = " | ".join(options)
            self.fail(f"{path}.{key}", f"must be one of {listed}, got {value!r}")
            return default
        return value

    def strings(
        self, data: Mapping[str, Any], key: str, path: str, default: tuple[str, ...]
    ) -> tuple[str, ...]:
        if key not in data:
            return default
        value = data[key]
        where = f"{path}.{key}"
        if value is None:
            return ()
        if isinstance(value, str) or not isinstance(value, Sequence):
            self.fail(where, f"expected a list of strings, got {_kind(value)}")
            return default
        items: list[str] = []
        for index, item in enumerate(value):
            text = self.text(item, f"{where}[{index}]")
            if text is None:
                continue
            if "/" not in text:
                self.fail(
                    f"{where}[{index}]",
                    f"expected a Zenoh endpoint like tcp/host:port, got {text!r}",
                )
                continue
            items.append(text)
        return tuple(items)

    def point(self, value: Any, where: str) -> Point | None:
        if isinstance(value, str) or not isinstance(value, Sequence):
            self.fail(where, f"expected a point [x, y] or [x, y, z], got {_kind(value)}")
            return None
        if len(value) not in (2, 3):
            self.fail(where, f"expected 2 or 3 numbers, got {len(value)}")
            return None
        numbers = [self.real(item, f"{where}[{index}]") for index, item in enumerate(value)]
        if any(number is None for number in numbers):
            return None
        return tuple(float(number) for number in numbers if number is not None)


def _kind(value: Any) -> str:
    if value is None:
        return "null"
    if isinstance(value, bool):
        return f"boolean {value}".lower()
    if isinstance(value, (int, float, str)):
        return f"{type(value).__name__} {value!r}"
    return type(value).__name__


def _fmt(number: float) -> str:
    return f"{number:g}"


def _resolve(path_text: str | None, base_dir: Path | None) -> str | None:
    if path_text is None or base_dir is None:
        return path_text
    path = Path(path_text).expanduser()
    return str(path if path.is_absolute() else base_dir / path)


def _vehicle(r: _Reader, data: Any, base_dir: Path | None) -> VehicleConfig:
    path = "vehicle"
    keys = (
        "id", "mavlink_url", "baud", "system_id", "component_id", "target_system",
        "target_component", "link_timeout_s", "radius_m", "auto_mode", "auto_arm", "signing",
    )  # fmt: skip
    d = r.section(data, path, keys)
    base = VehicleConfig()
    url = r.string(d, "mavlink_url", path, base.mavlink_url)
    if "mavlink_url" in d and url != base.mavlink_url:
        _check_url(r, url, f"{path}.mavlink_url")
    signing_data = r.section(d.get("signing"), f"{path}.signing", ("key_file", "link_id"))
    key_file: str | None = None
    if signing_data.get("key_file") is not None:
        key_file = r.text(signing_data["key_file"], f"{path}.signing.key_file")
    return VehicleConfig(
        id=r.string(d, "id", path, base.id, chunk=True),
        mavlink_url=url,
        baud=r.integer(d, "baud", path, base.baud, 50, 20_000_000),
        system_id=r.integer(d, "system_id", path, base.system_id, 1, 255),
        component_id=r.integer(d, "component_id", path, base.component_id, 1, 255),
        target_system=r.integer(d, "target_system", path, base.target_system, 1, 255),
        target_component=r.integer(d, "target_component", path, base.target_component, 1, 255),
        link_timeout_s=r.number(
            d, "link_timeout_s", path, base.link_timeout_s, minimum=0.0, exclusive=True
        ),
        radius_m=r.number(d, "radius_m", path, base.radius_m, minimum=0.0),
        auto_mode=r.boolean(d, "auto_mode", path, base.auto_mode),
        auto_arm=r.boolean(d, "auto_arm", path, base.auto_arm),
        signing=SigningConfig(
            key_file=_resolve(key_file, base_dir),
            link_id=r.integer(signing_data, "link_id", f"{path}.signing", 0, 0, 255),
        ),
    )


_URL_PREFIXES = ("udpin:", "udpout:", "udp:", "tcp:")


def _check_url(r: _Reader, url: str, where: str) -> None:
    if url.startswith("/dev/") or url.upper().startswith("COM"):
        return
    for prefix in _URL_PREFIXES:
        if url.startswith(prefix):
            host, sep, port = url[len(prefix) :].rpartition(":")
            if not sep or not host or not port.isdigit() or not 0 < int(port) < 65536:
                r.fail(where, f"expected {prefix}HOST:PORT, got {url!r}")
            return
    r.fail(where, f"expected udpin:, udpout:, udp:, tcp: HOST:PORT or a serial device, got {url!r}")


def _zenoh(r: _Reader, data: Any, base_dir: Path | None) -> ZenohConfig:
    path = "zenoh"
    d = r.section(data, path, ("prefix", "mode", "listen", "connect", "config_file"))
    base = ZenohConfig()
    config_file: str | None = None
    if d.get("config_file") is not None:
        config_file = r.text(d["config_file"], f"{path}.config_file")
    mode = r.choice(d, "mode", path, base.mode, ("peer", "client", "router"))
    return ZenohConfig(
        prefix=r.string(d, "prefix", path, base.prefix, chunk=True),
        mode=mode,  # type: ignore[arg-type]  # checked by choice()
        listen=r.strings(d, "listen", path, base.listen),
        connect=r.strings(d, "connect", path, base.connect),
        config_file=_resolve(config_file, base_dir),
    )


def _control(r: _Reader, data: Any) -> ControlConfig:
    path = "control"
    keys = (
        "rate_hz", "max_speed_m_s", "max_accel_m_s2", "position_timeout_s", "safety_margin_m",
        "yaw", "geofence",
    )  # fmt: skip
    d = r.section(data, path, keys)
    base = ControlConfig()

    def positive(key: str, default: float, maximum: float | None = None) -> float:
        return r.number(d, key, path, default, minimum=0.0, exclusive=True, maximum=maximum)

    return ControlConfig(
        rate_hz=positive("rate_hz", base.rate_hz, maximum=1000.0),
        max_speed_m_s=positive("max_speed_m_s", base.max_speed_m_s),
        max_accel_m_s2=positive("max_accel_m_s2", base.max_accel_m_s2),
        position_timeout_s=positive("position_timeout_s", base.position_timeout_s),
        safety_margin_m=r.number(d, "safety_margin_m", path, base.safety_margin_m, minimum=0.0),
        yaw=r.choice(d, "yaw", path, base.yaw, ("hold", "travel")),  # type: ignore[arg-type]
        geofence=_geofence(r, d.get("geofence"), f"{path}.geofence"),
    )


def _geofence(r: _Reader, data: Any, path: str) -> GeofenceConfig:
    d = r.section(data, path, ("polygon", "min_altitude_m", "max_altitude_m"))
    polygon: tuple[tuple[float, float], ...] | None = None
    raw = d.get("polygon")
    if raw is not None:
        where = f"{path}.polygon"
        if isinstance(raw, str) or not isinstance(raw, Sequence):
            r.fail(where, f"expected a list of [x, y] points, got {_kind(raw)}")
        elif len(raw) < 3:
            r.fail(where, f"needs at least 3 points, got {len(raw)}")
        else:
            vertices: list[tuple[float, float]] = []
            for index, item in enumerate(raw):
                point = r.point(item, f"{where}[{index}]")
                if point is not None and len(point) != 2:
                    r.fail(f"{where}[{index}]", "a geofence vertex is [x, y] (local NED, m)")
                elif point is not None:
                    vertices.append((point[0], point[1]))
            polygon = tuple(vertices) if len(vertices) == len(raw) else None
    low = r.optional_number(d, "min_altitude_m", path)
    high = r.optional_number(d, "max_altitude_m", path)
    if low is not None and high is not None and low >= high:
        r.fail(f"{path}.max_altitude_m", f"must be > min_altitude_m ({low:g}), got {high:g}")
    return GeofenceConfig(polygon=polygon, min_altitude_m=low, max_altitude_m=high)


def _mission(r: _Reader, data: Any) -> MissionConfig:
    path = "mission"
    d = r.section(data, path, ("goal", "waypoints", "goal_tolerance_m", "takeoff_altitude_m"))
    base = MissionConfig()
    goal = None if d.get("goal") is None else r.point(d["goal"], f"{path}.goal")
    waypoints: list[Point] = []
    raw = d.get("waypoints")
    if raw is not None:
        where = f"{path}.waypoints"
        if isinstance(raw, str) or not isinstance(raw, Sequence):
            r.fail(where, f"expected a list of points, got {_kind(raw)}")
        else:
            for index, item in enumerate(raw):
                point = r.point(item, f"{where}[{index}]")
                if point is not None:
                    waypoints.append(point)
            if goal is not None and raw:
                r.fail(where, "give mission.goal or mission.waypoints, not both")
    return MissionConfig(
        goal=goal,
        waypoints=tuple(waypoints),
        goal_tolerance_m=r.optional_number(
            d, "goal_tolerance_m", path, minimum=0.0, exclusive=True
        ),
        takeoff_altitude_m=r.number(
            d, "takeoff_altitude_m", path, base.takeoff_altitude_m, minimum=0.0, exclusive=True
        ),
    )


def _status(r: _Reader, data: Any) -> StatusConfig:
    d = r.section(data, "status", ("rate_hz",))
    rate = r.number(d, "rate_hz", "status", 5.0, minimum=0.0, exclusive=True, maximum=1000.0)
    return StatusConfig(rate_hz=rate)


def _feeds(r: _Reader, data: Any) -> FeedsConfig:
    path = "feeds"
    keys = (
        "default_ttl_s", "sources", "other_vehicle_radius_m", "max_sources", "max_primitives",
        "max_points", "max_payload_bytes", "max_future_s", "max_coordinate_m",
    )  # fmt: skip
    d = r.section(data, path, keys)
    base = FeedsConfig()
    sources: dict[str, SourceConfig] = {}
    raw = d.get("sources")
    if raw is not None and not isinstance(raw, Mapping):
        r.fail(f"{path}.sources", f"expected a mapping of source names, got {_kind(raw)}")
    elif raw is not None:
        for name, body in raw.items():
            where = f"{path}.sources.{name}"
            if r.text(name, where, chunk=True) is None:
                continue
            s = r.section(body, where, ("policy", "ttl_s"))
            sources[name] = SourceConfig(
                policy=r.choice(s, "policy", where, "optional", ("required", "optional")),  # type: ignore[arg-type]
                ttl_s=r.optional_number(s, "ttl_s", where, minimum=0.0, exclusive=True),
            )
    big = 2**31 - 1
    return FeedsConfig(
        default_ttl_s=r.number(
            d, "default_ttl_s", path, base.default_ttl_s, minimum=0.0, exclusive=True
        ),
        sources=sources,
        other_vehicle_radius_m=r.number(
            d, "other_vehicle_radius_m", path, base.other_vehicle_radius_m, minimum=0.0
        ),
        max_sources=r.integer(d, "max_sources", path, base.max_sources, 1, big),
        max_primitives=r.integer(d, "max_primitives", path, base.max_primitives, 1, big),
        max_points=r.integer(d, "max_points", path, base.max_points, 1, big),
        max_payload_bytes=r.integer(d, "max_payload_bytes", path, base.max_payload_bytes, 1, big),
        max_future_s=r.number(d, "max_future_s", path, base.max_future_s, minimum=0.0),
        max_coordinate_m=r.number(
            d, "max_coordinate_m", path, base.max_coordinate_m, minimum=0.0, exclusive=True
        ),
    )


# OBSTACLE_DISTANCE carries distances as uint16 cm, UINT16_MAX meaning "unknown"; max_distance + 1
# must stay below it (MAVLink common.xml, OBSTACLE_DISTANCE).
_PROXIMITY_MAX_M = 655.0


def _proximity(r: _Reader, data: Any) -> ProximityConfig:
    path = "proximity"
    keys = ("to_autopilot_hz", "min_distance_m", "max_distance_m", "from_autopilot")
    d = r.section(data, path, keys)
    base = ProximityConfig()
    low = r.number(
        d, "min_distance_m", path, base.min_distance_m, minimum=0.01, maximum=_PROXIMITY_MAX_M
    )
    high = r.number(
        d, "max_distance_m", path, base.max_distance_m, minimum=0.01, maximum=_PROXIMITY_MAX_M
    )
    if high <= low:
        r.fail(f"{path}.max_distance_m", f"must be > min_distance_m ({low:g}), got {high:g}")
    return ProximityConfig(
        to_autopilot_hz=r.number(
            d, "to_autopilot_hz", path, base.to_autopilot_hz, minimum=0.0, maximum=100.0
        ),
        min_distance_m=low,
        max_distance_m=high,
        from_autopilot=r.boolean(d, "from_autopilot", path, base.from_autopilot),
    )


_ROS2_TOPIC_KEYS = (
    "topic", "type", "source", "frame", "mount", "ttl_s", "stamp", "crop_box", "min_height_m",
    "camera_info", "memory_s",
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


# The keys of the stopping-distance rule, and the rounding below which g0 still meets it.
_STOPPING_KEYS = ("planner.g0", "control.max_speed_m_s", "control.max_accel_m_s2")
_STOPPING_RTOL = 1e-9


def _given(data: Mapping[str, Any], path: str) -> bool:
    section, key = path.split(".")
    body = data.get(section)
    return isinstance(body, Mapping) and key in body


def _check_stopping_distance(
    r: _Reader, data: Mapping[str, Any], planner: PlannerParams, control: ControlConfig
) -> None:
    """g0 >= max_speed^2 / (2 max_accel) (the paper's section-2 rule, corrected in ALGORITHM.md:
    it prints G0 >= V_max / 2A_max, not a length). The field acts within g0 beyond the keep-out;
    a vehicle entering it at full speed must be able to brake to rest before the keep-out, or
    the repulsion starts too late to turn it and only the service's braking keeps it out.

    The error's path is the first of the three keys the document gives (a default stands for the
    others; the defaults alone meet the rule). Not judged when one of them is itself wrong."""
    if any(e.path in _STOPPING_KEYS for e in r.errors):
        return
    speed, accel = control.max_speed_m_s, control.max_accel_m_s2
    stopping_m = speed * speed / (2.0 * accel)
    if planner.g0 >= stopping_m * (1.0 - _STOPPING_RTOL):
        return
    given = [path for path in _STOPPING_KEYS if _given(data, path)] or ["planner.g0"]
    g0_m = f"{planner.g0:g} m"
    what = g0_m if given[0] == "planner.g0" else f"the default planner.g0 ({g0_m})"
    r.fail(
        given[0],
        f"{what} is below the stopping distance control.max_speed_m_s^2 / "
        f"(2 control.max_accel_m_s2) = {speed:g}^2 / (2 x {accel:g}) = {stopping_m:g} m: "
        "raise planner.g0, lower control.max_speed_m_s or raise control.max_accel_m_s2",
    )


def parse_config(data: Any, base_dir: str | Path | None = None) -> Config:
    """A decoded YAML document -> Config. Relative file names in it (``zenoh.config_file``,
    ``vehicle.signing.key_file``) are taken relative to ``base_dir`` when given. Raises
    :class:`ConfigErrors` with every problem found."""
    if data is None:
        raise ConfigErrors(
            [ConfigError("", "the config is empty (expected a mapping of sections)")]
        )
    if not isinstance(data, Mapping):
        raise ConfigErrors([ConfigError("", f"the top level must be a mapping, got {_kind(data)}")])
    base = None if base_dir is None else Path(base_dir)
    r = _Reader()
    for key in data:
        if key not in _SECTIONS:
            r.fail(str(key), f"unknown section (one of {', '.join(_SECTIONS)})")
    vehicle = _vehicle(r, data.get("vehicle"), base)
    control = _control(r, data.get("control"))
    planner = PlannerParams(robot_radius_m=vehicle.radius_m + control.safety_margin_m)
    planner_data = data.get("planner")
    if planner_data is not None and not isinstance(planner_data, Mapping):
        r.fail("planner", f"expected a mapping, got {_kind(planner_data)}")
    elif planner_data is not None:
        # PlannerParams.from_mapping stops at the first problem; give it one key at a time so
        # that every bad planner key is reported, then build from the good ones.
        good: dict[str, Any] = {}
        for key, value in planner_data.items():
            try:
                PlannerParams.from_mapping({key: value}, "planner", ConfigError)
            except InputError as error:
                r.errors.append(ConfigError(error.path, error.reason))
            else:
                good[key] = value
        planner = PlannerParams.from_mapping(
            good, "planner", ConfigError, robot_radius_m=planner.robot_radius_m
        )
    _check_stopping_distance(r, data, planner, control)
    zenoh = _zenoh(r, data.get("zenoh"), base)
    mission = _mission(r, data.get("mission"))
    status = _status(r, data.get("status"))
    ros2, feeds = _ros2(r, data.get("ros2"), _feeds(r, data.get("feeds")))
    config = Config(
        vehicle=vehicle,
        zenoh=zenoh,
        planner=planner,
        control=control,
        mission=mission,
        status=status,
        feeds=feeds,
        proximity=_proximity(r, data.get("proximity")),
        ros2=ros2,
    )
    if r.errors:
        raise ConfigErrors(r.errors)
    return config


def load_config(path: str | Path) -> Config:
    """Read and parse a YAML config file; YAML syntax errors name the line and column."""
    file = Path(path)
    try:
        text = file.read_text(encoding="utf-8")
    except OSError as error:
        raise ConfigErrors([ConfigError("", f"cannot read {file}: {error.strerror}")]) from error
    except UnicodeDecodeError as error:
        raise ConfigErrors([ConfigError("", f"{file} is not UTF-8 text")]) from error
    try:
        data = yaml.safe_load(text)
    except yaml.MarkedYAMLError as error:
        mark = error.problem_mark or error.context_mark
        where = f" at line {mark.line + 1}, column {mark.column + 1}" if mark else ""
        problem = error.problem or error.context or "invalid YAML"
        raise ConfigErrors(
            [ConfigError("", f"{file}: YAML syntax error{where}: {problem}")]
        ) from error
    except yaml.YAMLError as error:
        raise ConfigErrors([ConfigError("", f"{file}: YAML error: {error}")]) from error
    return parse_config(data, base_dir=file.parent)
