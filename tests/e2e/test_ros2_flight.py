"""End-to-end flights where the only obstacles come from ROS 2 topics on the rmw_zenoh wire.

The stub's own sensor feed is off. The test plays the ROS 2 side: a LaserScan driver of a
scanner mounted on the vehicle (ranges cast from the stub's true pose onto its world), or a
mapping node's PointCloud2 of the world in ENU; each message serialized by rosbags (Jazzy) and
put on the exact rmw_zenoh data key with its RIHS01 type hash. The flight is judged by the
stub's truth: goal reached, no collision, and it went round the post.

The simulated scanner casts its beams in the horizontal plane and ignores the stub's small tilt
(the stub reports the roll and pitch of its acceleration); the daemon places the returns with
that tilt, which puts them a little closer than the truth (cos of a few degrees): conservative.
"""

from __future__ import annotations

import math
import threading
import time
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from apf_companion.daemon import Daemon
from apf_companion.geometry import Primitive
from tests import ros2_msgs
from tests.e2e.rig import Rig, rig, world_file

# A post 0.8 m off the straight line to the goal: flown straight, the vehicle (radius 0.3) would
# touch it; a return placed on the wrong side (left for right) sends it into the post.
POST_C, POST_R = np.array([4.0, 0.8]), 0.6
MOUNT = {"xyz": [0.10, 0.0, -0.05], "rpy_deg": [0.0, 0.0, 0.0]}
SENSOR_RANGE_M = 8.0
NO_SENSOR = {"sensor_range_m": None, "zenoh_connect": (), "zenoh_listen": ()}


def scan_entry(mount: dict[str, list[float]]) -> dict[str, Any]:
    """The config entry of the laser on /scan (source ``lidar``) at ``mount``."""
    return {
        "topic": "/scan",
        "type": "sensor_msgs/msg/LaserScan",
        "source": "lidar",
        "frame": "sensor",
        "mount": mount,
        "ttl_s": 0.5,
    }


def scan_ranges(position: np.ndarray, yaw: float, beams: int = 360) -> np.ndarray:
    """Ranges of a level scanner at ``position`` (NED x, y) facing ``yaw`` onto the post: beam i
    at -180 + i * 360 / beams degrees, counter-clockwise seen from above (REP-103)."""
    angles = -math.pi + 2.0 * math.pi * np.arange(beams) / beams
    heading = yaw - angles  # FLU's counter-clockwise is clockwise in NED (z down)
    d = np.column_stack((np.cos(heading), np.sin(heading)))
    rel = position - POST_C
    b = d @ rel
    disc = b * b - (rel @ rel - POST_R * POST_R)
    t = -b - np.sqrt(np.maximum(disc, 0.0))
    hit = (disc >= 0.0) & (t > 0.0) & (t <= SENSOR_RANGE_M)
    return np.where(hit, t, np.inf)


def post_cloud_enu() -> np.ndarray:
    """The post's surface as a mapping node would give it: ENU points (x east, y north, z up)."""
    a = np.linspace(0.0, 2.0 * math.pi, 48, endpoint=False)
    north = POST_C[0] + POST_R * np.cos(a)
    east = POST_C[1] + POST_R * np.sin(a)
    layers = [np.column_stack((east, north, np.full_like(a, z))) for z in (0.5, 1.5, 2.5, 3.5)]
    return np.vstack(layers)


@contextmanager
def publishing(r: Rig, key: str, make: Callable[[], bytes], rate_hz: float) -> Iterator[None]:
    """Put ``make()`` on ``key`` at ``rate_hz`` from a thread until the block ends."""
    publisher = r.session.declare_publisher(key)
    stop = threading.Event()
    errors: list[BaseException] = []

    def run() -> None:
        try:
            while not stop.wait(1.0 / rate_hz):
                publisher.put(make())
        except BaseException as exc:
            errors.append(exc)
            raise

    thread = threading.Thread(target=run, name="ros2-driver", daemon=True)
    thread.start()
    try:
        yield
    finally:
        stop.set()
        thread.join(5.0)
        publisher.undeclare()
    assert not errors, errors


def fly(r: Rig, entry: dict[str, Any]) -> tuple[list[dict[str, Any]], list[dict[str, Any]], Any]:
    daemon = r.start_daemon_thread({"mission": {"goal": [8.0, 0.0]}, "ros2": {"topics": [entry]}})
    reached = r.wait_state("reached")
    assert reached["state"] == "reached"
    assert daemon.last_error is None, daemon.last_error
    return r.status.all(), r.sitl_log(), r.sitl.truth()


def judge(statuses: list[dict[str, Any]], log: list[dict[str, Any]], truth: Any, src: str) -> None:
    assert np.linalg.norm(np.array(truth.position[:2]) - [8.0, 0.0]) < 0.6
    # the ROS 2 topic was the one source, and it showed the post on the way
    assert all(set(s["sources"]) <= {src} for s in statuses)
    seen = [s for s in statuses if s["sources"].get(src, {}).get("count", 0) >= 1]
    assert seen and min(s["nearest_obstacle"] or np.inf for s in seen) < 3.0
    # a driver publishes from boot: scans before the daemon knows a pose are rejected (counted,
    # named); none once it flies
    flying = [s for s in statuses if s["state"] == "navigating"]
    assert flying[0]["rejected_reports"] == statuses[-1]["rejected_reports"], statuses[-1]
    last_error = statuses[-1]["last_error"] or ""
    assert not last_error or "no vehicle pose" in last_error or "no CameraInfo" in last_error
    ticks = [line for line in log if "collision" in line]
    assert ticks and not any(line["collision"] for line in ticks)
    assert truth.collisions == 0
    # it went round the post, on the side away from it
    ys = np.array([line["position"][1] for line in ticks])
    assert np.max(np.abs(ys - POST_C[1])) > POST_R + 0.3


def post_world(tmp: Path) -> Path:
    return world_file(tmp, "post", [Primitive("sphere", POST_C[np.newaxis, :], POST_R)])


@pytest.mark.parametrize(("rate_hz", "max_rate_hz"), [(20.0, None), (40.0, 4.0)])
def test_flies_round_a_post_seen_only_by_a_mounted_ros2_laser_scan(
    tmp_path: Path, rate_hz: float, max_rate_hz: float | None
) -> None:
    """The scanner at 20 Hz, and at 40 Hz on an entry with ``max_rate_hz: 4``: flying at the
    post, scans that bring it no closer than the picture's wait for the topic's turn (decoded,
    measured exactly: the look at the nearest range alone cannot clear a scan of a surface
    the vehicle flies at), and the flight is as safe."""
    with rig(tmp_path, post_world(tmp_path), sitl_extra=NO_SENSOR) as r:
        mount_frd = np.array([MOUNT["xyz"][0], -MOUNT["xyz"][1]])

        def scan() -> bytes:
            truth = r.sitl.truth()
            yaw = truth.yaw_rad
            c, s = math.cos(yaw), math.sin(yaw)
            offset = np.array(
                [c * mount_frd[0] - s * mount_frd[1], s * mount_frd[0] + c * mount_frd[1]]
            )
            at = np.array(truth.position[:2]) + offset
            return ros2_msgs.laser_scan(scan_ranges(at, yaw), time.time(), frame_id="laser")

        key = ros2_msgs.key(0, "/scan", "sensor_msgs/msg/LaserScan")
        entry = scan_entry(MOUNT)
        if max_rate_hz is not None:
            entry["max_rate_hz"] = max_rate_hz
        with publishing(r, key, scan, rate_hz=rate_hz):
            statuses, log, truth = fly(r, entry)

    judge(statuses, log, truth, "lidar")
    if max_rate_hz is None:
        return
    flying = [s for s in statuses if s["state"] == "navigating" and "lidar" in s["sources"]]
    stamps = {round(s["stamp"] - s["sources"]["lidar"]["age"], 3) for s in flying}
    span_s = flying[-1]["stamp"] - flying[0]["stamp"]
    # at most about 4 scans a second fused, but those that came closer (on its way in)
    assert len(stamps) < 0.8 * len(flying), (len(stamps), len(flying), span_s)
    # more than half of the scans published while it flew waited and were replaced
    assert statuses[-1]["dropped"].get("ros2_superseded", 0) > span_s * rate_hz / 2


def test_flies_round_a_post_from_a_ros2_point_cloud2_in_map_enu(tmp_path: Path) -> None:
    with rig(tmp_path, post_world(tmp_path), sitl_extra=NO_SENSOR) as r:
        cloud = post_cloud_enu()
        key = ros2_msgs.key(0, "/map/obstacles", "sensor_msgs/msg/PointCloud2")
        with publishing(r, key, lambda: ros2_msgs.point_cloud2(cloud, time.time()), 10.0):
            entry = {
                "topic": "/map/obstacles",
                "type": "sensor_msgs/msg/PointCloud2",
                "source": "map",
                "frame": "map_enu",
            }
            statuses, log, truth = fly(r, entry)
    judge(statuses, log, truth, "map")


CAM_W, CAM_H = 64, 48
CAM_F = (CAM_W / 2) / math.tan(math.radians(30.0))  # a 60-degree horizontal field of view


def depth_of_post(position: np.ndarray, yaw: float) -> np.ndarray:
    """A forward depth camera's image (m; +inf: nothing) of the post, a vertical cylinder: each
    column is one horizontal ray, every row of it meets the post at the same depth."""
    across = (np.arange(CAM_W) - CAM_W / 2) / CAM_F  # x / z of the column (right positive)
    heading = yaw + np.arctan(across)  # NED: right of the camera is clockwise from above
    d = np.column_stack((np.cos(heading), np.sin(heading)))
    rel = position - POST_C
    b = d @ rel
    disc = b * b - (rel @ rel - POST_R * POST_R)
    t = -b - np.sqrt(np.maximum(disc, 0.0))
    hit = (disc >= 0.0) & (t > 0.0) & (t <= SENSOR_RANGE_M)
    depth = np.where(hit, t / np.sqrt(1.0 + across * across), np.inf)
    return np.repeat(depth[np.newaxis, :], CAM_H, axis=0)


def test_flies_round_a_post_only_a_60_degree_depth_camera_sees(tmp_path: Path) -> None:
    """The camera loses the post from view as the vehicle (heading held north) comes abreast of
    it; its memory keeps the post while the vehicle goes round."""
    with rig(tmp_path, post_world(tmp_path), sitl_extra=NO_SENSOR) as r:
        info_key = ros2_msgs.key(0, "/cam/camera_info", "sensor_msgs/msg/CameraInfo")
        image_key = ros2_msgs.key(0, "/cam/depth", "sensor_msgs/msg/Image")
        cx, cy = CAM_W / 2, CAM_H / 2

        def info() -> bytes:
            return ros2_msgs.camera_info(CAM_W, CAM_H, CAM_F, CAM_F, cx, cy, time.time())

        def image() -> bytes:
            truth = r.sitl.truth()
            depth = depth_of_post(np.array(truth.position[:2]), truth.yaw_rad)
            mm = np.where(np.isfinite(depth), depth * 1000.0, 0.0)  # 16UC1: 0 is no reading
            return ros2_msgs.depth_image(mm, time.time(), "16UC1")

        with publishing(r, info_key, info, 2.0), publishing(r, image_key, image, 15.0):
            entry = {
                "topic": "/cam/depth",
                "type": "sensor_msgs/msg/Image",
                "camera_info": "/cam/camera_info",
                "source": "depth",
                # tf2_echo base_link camera_depth_optical_frame of a forward camera
                "mount": {"xyz": [0.0, 0.0, 0.0], "rpy_deg": [-90.0, 0.0, -90.0]},
                "memory_s": 5.0,
            }
            statuses, log, truth = fly(r, entry)
    judge(statuses, log, truth, "depth")
    # The heading was held (north) all the way, so abreast of the post the camera could not
    # see it: the picture kept it there all the same (memory), near enough to act on.
    assert abs(truth.yaw_rad) < math.radians(5.0)
    abreast = []
    for s in statuses:
        if s["position"] is None:
            continue
        rel = POST_C - np.array(s["position"][:2])
        if np.hypot(*rel) < 2.5 and abs(math.atan2(rel[1], rel[0])) > math.radians(40.0):
            abreast.append(s)
    assert abreast, "the vehicle never had the post out of the camera's view"
    assert all(s["sources"].get("depth", {}).get("count", 0) > 0 for s in abreast)
    assert all(s["nearest_obstacle"] is not None and s["nearest_obstacle"] < 2.5 for s in abreast)


def noisy_scanner(r: Rig, rng: np.random.Generator, nearer: threading.Event) -> Callable[[], bytes]:
    """A scanner at the vehicle's true pose (no mount offset) seeing the post with +-3 cm of
    range noise; once ``nearer`` is set, one of its returns 1 m nearer than the post."""

    def scan() -> bytes:
        truth = r.sitl.truth()
        ranges = scan_ranges(np.array(truth.position[:2]), truth.yaw_rad)
        ranges = ranges + rng.uniform(-0.03, 0.03, ranges.shape)
        if nearer.is_set():
            hit = np.flatnonzero(np.isfinite(ranges))
            ranges[hit[len(hit) // 2]] -= 1.0
        return ros2_msgs.laser_scan(ranges, time.time(), frame_id="laser")

    return scan


def hover(r: Rig, extra: dict[str, Any]) -> Daemon:
    """The daemon (a thread) hovering 1 m from the start with the unmounted lidar on /scan
    (its entry with ``extra``), once it has reached the goal and taken a scan in."""
    entry = {**scan_entry({"xyz": [0.0, 0.0, 0.0], "rpy_deg": [0.0, 0.0, 0.0]}), **extra}
    daemon = r.start_daemon_thread({"mission": {"goal": [1.0, 0.0]}, "ros2": {"topics": [entry]}})
    r.wait_state("reached")
    r.wait_status(lambda s: s["sources"].get("lidar", {}).get("count", 0) > 0, "scans")
    return daemon


def replans_for_a_nearer_return(daemon: Daemon, nearer: threading.Event) -> int:
    """The ticks of their own the daemon gave the scans (`noisy_scanner`'s) once one of their
    returns came 1 m nearer: waits up to 30 s for the first."""
    replans = daemon.counters.replans
    nearer.set()
    deadline = time.monotonic() + 30.0
    while daemon.counters.replans == replans and time.monotonic() < deadline:
        time.sleep(0.01)
    return daemon.counters.replans - replans


def test_a_rescanned_surface_earns_no_extra_tick_and_a_nearer_return_does(tmp_path: Path) -> None:
    """Hovering, a mounted lidar at 40 Hz with +-3 cm of range noise sees the same post over and
    over: no scan earns an immediate tick of its own (each lands in the next periodic tick), and
    a scan its ranges show brings nothing closer waits for that tick undecoded, where the next
    scan of the period supersedes it (counted in the status's dropped). A return 1 m nearer than
    the post earns a tick at once."""
    nearer = threading.Event()
    with rig(tmp_path, post_world(tmp_path), sitl_extra=NO_SENSOR) as r:
        scan = noisy_scanner(r, np.random.default_rng(13), nearer)
        key = ros2_msgs.key(0, "/scan", "sensor_msgs/msg/LaserScan")
        with publishing(r, key, scan, rate_hz=40.0):
            daemon = hover(r, {})
            replans, ticks = daemon.counters.replans, daemon.counters.ticks
            superseded = daemon.counters.inbound_dropped.get("ros2_superseded", 0)
            # 60 periods of scans at twice the control rate, counted, however long they take
            deadline = time.monotonic() + 60.0
            while daemon.counters.ticks - ticks < 60:
                assert time.monotonic() < deadline, "the loop made no 60 ticks in a minute"
                time.sleep(0.05)
            rescanned = daemon.counters.replans - replans, daemon.counters.ticks - ticks
            total = daemon.counters.inbound_dropped.get("ros2_superseded", 0)
            waited = total - superseded
            r.wait_status(
                lambda s: s["dropped"].get("ros2_superseded", 0) >= total, "superseded scans"
            )
            answered = replans_for_a_nearer_return(daemon, nearer)
    # ~120 scans in ~60 periods: the noise alone earned a tick in 17 of 77 (a 1 cm rule)
    assert rescanned[1] >= 60 and rescanned[0] <= 2, rescanned
    # two scans a period: the first superseded as it waited (each decoded on its wake before)
    assert waited >= rescanned[1] // 3, (waited, rescanned)
    assert answered >= 1


def test_a_max_rate_holds_a_fast_scanner_back_but_not_a_nearer_return(tmp_path: Path) -> None:
    """Hovering with a 40 Hz lidar whose entry says ``max_rate_hz: 4``: its scans are fused
    about four times a second, not at every tick (the report in force, by its stamp in the
    statuses, changes less than half as often as the 10 Hz status), the source never
    expires in between (ttl 0.5 s), and a return 1 m nearer than the post is still fused
    at once with a tick of its own."""
    nearer = threading.Event()
    with rig(tmp_path, post_world(tmp_path), sitl_extra=NO_SENSOR) as r:
        scan = noisy_scanner(r, np.random.default_rng(17), nearer)
        key = ros2_msgs.key(0, "/scan", "sensor_msgs/msg/LaserScan")
        with publishing(r, key, scan, rate_hz=40.0):
            daemon = hover(r, {"max_rate_hz": 4.0})
            first = len(r.status.all())
            deadline = time.monotonic() + 60.0
            while len(r.status.all()) - first < 40:
                assert time.monotonic() < deadline, "no 40 statuses in a minute"
                time.sleep(0.05)
            window = r.status.all()[first:]
            answered = replans_for_a_nearer_return(daemon, nearer)
            after = r.wait_status(
                lambda s: (
                    (s["nearest_obstacle"] or math.inf) < window[-1]["nearest_obstacle"] - 0.5
                ),
                "the nearer return in the picture",
            )
    lidar = [s["sources"].get("lidar") for s in window]
    assert all(src is not None and src["count"] > 0 for src in lidar), lidar
    stamps = {round(s["stamp"] - src["age"], 3) for s, src in zip(window, lidar, strict=True)}
    span_s = window[-1]["stamp"] - window[0]["stamp"]
    # about 4 a second were fused over the window (every status would show a new one without
    # the rate: 10 a second), and the fusing went on throughout
    assert 2.0 * span_s <= len(stamps) <= 6.0 * span_s, (len(stamps), span_s)
    assert max(src["age"] for src in lidar) < 0.5
    assert answered >= 1
    assert after["sources"]["lidar"]["count"] > 0
