"""The ``proximity`` section: MAVLink proximity both ways (OBSTACLE_DISTANCE to the autopilot,
the autopilot's own sensors fused as the source ``mavlink``), its record and its parser.

Imports ``reader`` of the package; no other section.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

from apf_companion.config.reader import _Reader


@dataclass(frozen=True)
class ProximityConfig:
    """MAVLink proximity both ways (``proximity.*``): OBSTACLE_DISTANCE to the autopilot and the
    autopilot's own DISTANCE_SENSOR / OBSTACLE_DISTANCE fused as the source ``mavlink``."""

    to_autopilot_hz: float = 10.0  # OBSTACLE_DISTANCE rate, Hz; 0 = not sent
    min_distance_m: float = 0.2  # the message's min_distance; closer surfaces read this, m
    max_distance_m: float = 30.0  # the message's max_distance; farther reads "no obstacle", m
    from_autopilot: bool = True  # fuse DISTANCE_SENSOR / OBSTACLE_DISTANCE from the link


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
