"""MAVLink proximity, both ways: one responsibility, three modules, bottom to top (each may
import only those listed before it):

- `out`: OBSTACLE_DISTANCE from the fused picture (`obstacle_distance`, `SectorMap`); pure;
- `inbound`: the autopilot's DISTANCE_SENSOR / OBSTACLE_DISTANCE validated and placed as the
  fusion's source ``mavlink`` (`distance_sensor`, `obstacle_distance`, `BootClock`,
  `Readings`); pure;
- `bridge`: `ProximityBridge`, the daemon's side: moves them between the MAVLink link and the
  fusion, with the echo rule (never fuse our own picture back); imports the link and the
  fusion, never zenoh nor the loop (`daemon.core`).

The out side's public names are importable from here (``from apf_companion.proximity import
SectorMap``); this package's ``__init__`` imports only `out`, so the pure users (the benchmarks,
the tests) load no link.
"""

from apf_companion.proximity.out import (
    INCREMENT_DEG,
    MAVLINK_SOURCE,
    SECTORS,
    UINT16_MAX,
    ObstacleDistance,
    SectorMap,
    obstacle_distance,
)

__all__ = [
    "INCREMENT_DEG",
    "MAVLINK_SOURCE",
    "SECTORS",
    "UINT16_MAX",
    "ObstacleDistance",
    "SectorMap",
    "obstacle_distance",
]
