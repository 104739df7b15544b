"""OBSTACLE_DISTANCE to a real ArduCopter SITL with MAVLink proximity (PRX1_TYPE 2), judged by
what the autopilot itself reports back: its proximity sectors as DISTANCE_SENSOR on a second link.

ArduPilot's side, read in its source: AP_Proximity_MAV.cpp handle_obstacle_distance_msg takes
each element j at j x increment + angle_offset, ignores 0, 65535 and anything outside
[min_distance, max_distance], and keeps per 45-degree face (AP_Proximity_Boundary_3D::get_face:
face = wrap_360(yaw + 22.5) / 45) the nearest distance, the boundary reset by every message;
the backend reports NoData 500 ms after the last message (PROXIMITY_MAV_TIMEOUT_MS).
GCS_Common.cpp send_proximity then streams, while the status is Good, one DISTANCE_SENSOR per
face, id PROXIMITY_SENSOR_ID_START (10) + face, orientation = face (0 forward, 2 right), an
invalid face reading max_distance (get_layer_distances) once it has ever been valid.

The vehicle stays on the ground (the daemon neither arms nor changes mode): what is tested is
the picture, not a flight. The obstacles are placed about the vehicle's reported position and
heading, so the expected distances are exact: 5 m ahead, 3.5 m to the right.
"""

from __future__ import annotations

import math
import threading
import time
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Any

import numpy as np
import zenoh

from apf_companion.codec.reports import encode_report
from apf_companion.config import parse_config
from apf_companion.daemon import Daemon
from apf_companion.geometry import Primitive
from tests.helpers import free_tcp_port, zenoh_config
from tests.sitl_real import peers
from tests.sitl_real.observer import DistanceSample, Observer

VID = "vehicle1"
FEED_KEY = f"apf/{VID}/obstacles/lidar"
FEED_TTL_S = 1.0
STARTUP_S = 90.0  # ArduCopter's EKF is ready 10-20 s after start; a loaded machine is slower
DISTANCE_SENSOR = 132
MAX_CM = 3000  # proximity.max_distance_m = 30
# Our element is the surface distance floored to the cm; ArduPilot stores cm * 0.01f as a float
# and sends (uint16)(distance * 100), which may lose one more cm; the vehicle's position, which
# drifts by cm on the ground, is taken from the observer's report nearest in time (20 Hz).
QUANTISATION_CM = 3
AHEAD_CM = 500  # a sphere of 1 m radius 6 m ahead
RIGHT_CM = 350  # a sphere of 0.5 m radius 4 m to the right


class Feed:
    """Obstacles published whole on FEED_KEY at 5 Hz (ttl 1 s) until closed."""

    def __init__(self, session: zenoh.Session, primitives: list[Primitive]) -> None:
        self._publisher = session.declare_publisher(FEED_KEY)
        self._primitives = primitives
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, name="feed", daemon=True)
        self._thread.start()

    def _run(self) -> None:
        while not self._stop.is_set():
            payload = encode_report(self._primitives, "local_ned", time.time(), FEED_TTL_S)
            self._publisher.put(payload, encoding=zenoh.Encoding.APPLICATION_JSON)
            self._stop.wait(0.2)

    def close(self) -> None:
        self._stop.set()
        self._thread.join(2.0)
        self._publisher.undeclare()


@contextmanager
def companion_and_arducopter(tmp: Path) -> Iterator[tuple[Daemon, Observer, zenoh.Session]]:
    """ArduCopter (PRX1_TYPE 2) on the ground, its EKF ready, and the daemon on its SERIAL0."""
    binary = peers.arducopter()
    router = f"tcp/127.0.0.1:{free_tcp_port()}"
    session = zenoh.open(zenoh_config(listen=[router], mode="router"))
    sitl = peers.start_arducopter(binary, tmp / "arducopter", extra_params={"PRX1_TYPE": 2})
    observer = Observer(
        sitl.observer_url, target_system=sitl.system_id, extra_rates_hz={DISTANCE_SENSOR: 10.0}
    )
    config: dict[str, Any] = {
        "vehicle": {"id": VID, "mavlink_url": sitl.companion_url, "radius_m": 0.5},
        "zenoh": {"listen": ["tcp/127.0.0.1:0"], "connect": [router]},
        "feeds": {"default_ttl_s": FEED_TTL_S},
        "proximity": {"to_autopilot_hz": 10, "max_distance_m": MAX_CM / 100.0},
    }
    daemon = Daemon(parse_config(config))
    thread = threading.Thread(target=daemon.run, name="daemon", daemon=True)
    try:
        observer.wait_for(lambda s: True, STARTUP_S, "its first LOCAL_POSITION_NED")
        thread.start()
        assert daemon.ready.wait(15.0), "the daemon did not come up"
        yield daemon, observer, session
    finally:
        daemon.stop_event.set()
        thread.join(15.0)
        observer.close()
        sitl.stop()
        session.close()


def wait_until(predicate: Any, timeout_s: float, what: str, details: Any = None) -> None:
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        if predicate():
            return
        time.sleep(0.1)
    raise AssertionError(f"not within {timeout_s} s: {what}; {details() if details else ''}")


def sectors(samples: list[DistanceSample]) -> dict[int, list[int]]:
    """Distances (cm) of ArduPilot's proximity sectors by id, in order of receipt."""
    out: dict[int, list[int]] = {}
    for s in samples:
        if 10 <= s.sensor_id < 18:
            assert s.orientation == s.sensor_id - 10, s  # one per face, orientation = face
            out.setdefault(s.sensor_id, []).append(s.distance_cm)
    return out


def test_arducopter_reports_back_what_the_companion_learned_then_forgets_it(
    tmp_path: Path,
) -> None:
    """Obstacles known only from Zenoh come back in ArduCopter's own proximity stream: 5 m
    forward (id 10) and 3.5 m right (id 12) within a sector's quantisation, every other face
    free. When the feed stops, the companion forgets them (ttl) and so does the autopilot: no
    echo keeps them alive."""
    with companion_and_arducopter(tmp_path) as (daemon, observer, session):
        wait_until(
            lambda: daemon.counters.obstacle_distance_sent > 0,
            30.0,
            "the daemon sending OBSTACLE_DISTANCE (it needs the vehicle's position and heading)",
        )
        assert daemon._mav is not None
        vs = daemon._mav.state()
        assert vs.position_ned is not None and vs.yaw_rad is not None
        here = np.asarray(vs.position_ned)
        yaw = vs.yaw_rad
        ahead = np.array([math.cos(yaw), math.sin(yaw), 0.0])
        right = np.array([-math.sin(yaw), math.cos(yaw), 0.0])
        obstacles = [
            Primitive("sphere", (here + 6.0 * ahead)[None, :], 1.0),
            Primitive("sphere", (here + 4.0 * right)[None, :], 0.5),
        ]
        feed = Feed(session, obstacles)
        started = time.monotonic()

        def both_seen() -> bool:
            got = sectors(observer.distances_since(started))
            return bool(got.get(10)) and bool(got.get(12))

        def details() -> str:
            got = sectors(observer.distances_since(started))
            texts = [t for _, t in observer.statustexts[-10:]]
            return f"sectors { ({k: v[-3:] for k, v in got.items()}) }, STATUSTEXT {texts}"

        try:
            wait_until(both_seen, 30.0, "ArduCopter's proximity sectors 0 and 2", details)
            time.sleep(2.0)  # a few reports more, all in force
            seen = sectors(observer.distances_since(started + 1.0))
        finally:
            feed.close()
        positions = observer.since(started)
        checked = {10: 0, 12: 0}
        for s in observer.distances_since(started + 1.0):
            if s.sensor_id not in (10, 12):
                assert s.sensor_id < 10 or s.distance_cm >= MAX_CM, s  # every other face free
                continue
            obstacle = obstacles[0] if s.sensor_id == 10 else obstacles[1]
            pose = min(positions, key=lambda p: abs(p.t - s.t))
            centre = obstacle.points[0]
            expected = 100.0 * (
                math.hypot(centre[0] - pose.position[0], centre[1] - pose.position[1])
                - obstacle.radius
            )
            assert abs(s.distance_cm - expected) <= QUANTISATION_CM, (s, expected, details())
            checked[s.sensor_id] += 1
        assert min(checked.values()) >= 5, checked
        # and the drift is small: the pictures are the ones placed, 5 m ahead and 3.5 m right
        assert all(abs(cm - AHEAD_CM) <= 10 for cm in seen[10]), seen
        assert all(abs(cm - RIGHT_CM) <= 10 for cm in seen[12]), seen

        # The feed stopped: within its ttl the companion has no obstacle left, and from then on
        # the autopilot reports none (sectors at max_distance, or no proximity message at all).
        wait_until(
            lambda: daemon.fusion.snapshot(time.time()).obstacle_count == 0,
            10.0,
            "the companion forgetting the obstacles",
        )
        forgot = time.monotonic()
        sent_when_forgot = daemon.counters.obstacle_distance_sent
        time.sleep(3.0)
        after = sectors(observer.distances_since(forgot + 0.6))  # ArduPilot's 500 ms timeout
        assert all(cm >= MAX_CM for cms in after.values() for cm in cms), (after, details())
        # Still sending after the obstacles were forgotten (a fresh, empty picture), so the
        # autopilot's belief is ours, not stale.
        assert daemon.counters.obstacle_distance_sent > sent_when_forgot
        # No echo loop: ArduCopter's faces (ids from 10) came back all along and were never
        # fused (they hold our own picture), so nothing kept the obstacles alive.
        assert daemon.counters.inbound_dropped.get("proximity_echo", 0) > 0
        mavlink_source = daemon.fusion.snapshot(time.time()).sources.get("mavlink")
        assert mavlink_source is None or mavlink_source.count == 0, mavlink_source
