"""The ``feeds`` section: trust in each obstacle source (policy, ttl) and the limits every
report is held to, its records and its parser; the ``fleet`` section (the other vehicles: who
belongs, and the deconfliction's horizon and keep-right turn).

Imports ``reader`` of the package; no other section (``ros2`` adds its sources' ttl to it).
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any, Literal

from apf_companion.config.reader import _kind, _Reader

SourcePolicy = Literal["required", "optional"]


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

    def ttl_of(self, source: str) -> float:
        """The ttl of ``source``'s reports that carry none: its ``sources`` entry's, else the
        default."""
        conf = self.sources.get(source)
        if conf is not None and conf.ttl_s is not None:
            return conf.ttl_s
        return self.default_ttl_s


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


@dataclass(frozen=True)
class FleetConfig:
    """The fleet (``fleet.*``): its members and the deconfliction's parameters
    (`apf_companion.fleet`)."""

    # Vehicle ids whose apf/<vid>/state is taken; () takes every vehicle's. A state of another
    # vehicle is ignored and counted (status "fleet.ignored_states").
    members: tuple[str, ...] = ()
    horizon_s: float = 3.0  # another vehicle is kept outside the keep-out for this long ahead, s
    keep_right_deg: float = 15.0  # the preferred velocity turns right this much in a conflict
    # apf/<vid>/state is published at this rate (at most the control rate): receivers move it on
    # by its velocity for its age, so 5 Hz places a vehicle at 2 m/s within centimetres (its
    # acceleration over 0.2 s: 4 cm at 2 m/s^2); each daemon takes N - 1 of them
    state_rate_hz: float = 5.0


def _fleet(r: _Reader, data: Any) -> FleetConfig:
    path = "fleet"
    d = r.section(data, path, ("members", "horizon_s", "keep_right_deg", "state_rate_hz"))
    base = FleetConfig()
    members: list[str] = []
    raw = d.get("members")
    if raw is not None and (isinstance(raw, str) or not isinstance(raw, list)):
        r.fail(f"{path}.members", f"expected a list of vehicle ids, got {_kind(raw)}")
    elif raw is not None:
        for index, item in enumerate(raw):
            where = f"{path}.members[{index}]"
            text = r.text(item, where, chunk=True)
            if text is None:
                continue
            if text in members:
                r.fail(where, f"{text!r} is listed twice")
                continue
            members.append(text)
    return FleetConfig(
        members=tuple(members),
        horizon_s=r.number(d, "horizon_s", path, base.horizon_s, minimum=0.0, exclusive=True),
        keep_right_deg=r.number(
            d, "keep_right_deg", path, base.keep_right_deg, minimum=0.0, maximum=45.0
        ),
        state_rate_hz=r.number(
            d, "state_rate_hz", path, base.state_rate_hz, minimum=0.0, exclusive=True
        ),
    )
