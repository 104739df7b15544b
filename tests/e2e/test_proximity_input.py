"""Inbound proximity messages with bad fields, from the vehicle's own address: each rejected
whole, counted and named in last_error, the service running on; good ones from another
component of the vehicle (a sensor board) fused."""

from __future__ import annotations

import math
import time
from typing import Any

from tests.e2e.rig import rig


def wait_until(predicate: Any, what: str, timeout_s: float = 20.0) -> None:
    deadline = time.monotonic() + timeout_s
    while not predicate():
        if time.monotonic() > deadline:
            raise AssertionError(f"not within {timeout_s} s: {what}")
        time.sleep(0.05)


BAD = [
    (
        lambda m: m.distance_sensor_encode(0, 20, 2000, 300, 0, 0, 77, 0),
        "mavlink: DISTANCE_SENSOR.orientation: unknown MAV_SENSOR_ORIENTATION 77",
    ),
    (
        lambda m: m.distance_sensor_encode(
            0, 20, 2000, 300, 0, 0, 100, 0, 0, 0, [math.nan, 0, 0, 1]
        ),
        "mavlink: DISTANCE_SENSOR.quaternion: must be four finite numbers",
    ),
    (
        lambda m: m.distance_sensor_encode(0, 900, 200, 300, 0, 1, 0, 0),
        "mavlink: DISTANCE_SENSOR.min_distance: 900 cm is above max_distance 200 cm",
    ),
    (
        lambda m: m.obstacle_distance_encode(0, 0, [500] * 72, 10, 20, 3000, 10.0, 0.0, 12),
        "mavlink: OBSTACLE_DISTANCE.distances: 72 sectors of 10 deg do not fit in 360 deg",
    ),
]


def test_bad_fields_rejected_named_and_counted_good_ones_fused(tmp_path: Any) -> None:
    with rig(tmp_path) as r:
        daemon = r.start_daemon_thread({"proximity": {"to_autopilot_hz": 0}})
        wait_until(lambda: daemon.fusion.snapshot(time.time()).obstacle_count == 0, "a snapshot")
        wait_until(lambda: daemon.last_input is not None and daemon.last_input.position is not None,
                   "the vehicle's position")  # fmt: skip
        for count, (build, message) in enumerate(BAD, start=1):
            r.sitl.inject(build)
            wait_until(lambda n=count: daemon.fusion.rejected_reports == n, message)
            assert (daemon.fusion.last_error or "").startswith(message), daemon.fusion.last_error
        ticks = daemon.counters.ticks
        # a rangefinder on a sensor board (component 158) 3 m ahead, in range: fused
        r.sitl.inject(lambda m: m.distance_sensor_encode(0, 20, 2000, 300, 0, 0, 0, 0), 158)
        wait_until(
            lambda: (
                daemon.fusion.snapshot(time.time()).sources.get("mavlink") is not None
                and daemon.fusion.snapshot(time.time()).sources["mavlink"].count == 1
            ),
            "the rangefinder's point",
        )
        nearest = daemon.fusion.snapshot(time.time()).nearest(
            daemon.last_input.position  # type: ignore[union-attr]
        )
        assert abs(nearest - 3.0) < 0.2, nearest
        status = r.wait_status(lambda s: s["rejected_reports"] >= len(BAD), "the count")
        assert status["last_error"].startswith(BAD[-1][1]), status["last_error"]
        # the loop runs on (waited for: on a fast run the status came within one period)
        wait_until(lambda: daemon.counters.ticks > ticks, "a tick after the rejections")
        # a downward rangefinder is the ground: ignored and counted, not an obstacle
        r.sitl.inject(lambda m: m.distance_sensor_encode(0, 20, 2000, 150, 0, 2, 25, 0), 158)
        wait_until(
            lambda: daemon.counters.inbound_dropped.get("proximity_downward", 0) == 1,
            "the downward reading counted",
        )
