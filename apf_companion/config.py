"""The daemon's configuration: frozen dataclasses and the one loader (CONTRACT section 6). Pure."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Literal

SourcePolicy = Literal["required", "optional"]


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
