"""ROS 2 feeds: the cost of each message decoded (CDR), placed (mount and attitude) and fused.

Each feed (a 360-beam LaserScan at 40 Hz, a 30,000-point PointCloud2 at 10 Hz, a 640 x 480
depth image at 30 Hz) is played at its rate against the real `Fusion` in this process, the way
the daemon does it: `Fusion.ingest_ros2` for every message, then a snapshot (where the obstacle
index is rebuilt). Messages are serialized beforehand by rosbags (the dev extra), so only the
service's side is timed. Per feed: CPU per message (process time: 100 % is one core) and that
at the rate as a share of a core (target < 10 %), and the report-to-snapshot time, which is
what a message adds before the next control tick can plan on it (its p50 and p99).

    .venv/bin/python benchmarks/ros2_feeds.py [--seconds S]
"""

from __future__ import annotations

import argparse
import math
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from apf_companion.config import FeedsConfig, Mount, Ros2TopicConfig
from apf_companion.fusion import Fusion
from tests import ros2_msgs

T0 = 1765500000.0


def scans(count: int, rng: np.random.Generator) -> list[bytes]:
    """360-beam scans: a wall of returns over half the circle, no return elsewhere."""
    out = []
    for i in range(count):
        ranges = np.full(360, np.inf)
        ranges[90:270] = 3.0 + rng.random(180)
        out.append(ros2_msgs.laser_scan(ranges, T0 + i * 0.025))
    return out


def clouds(count: int, rng: np.random.Generator) -> list[bytes]:
    """30,000-point clouds of a 16-ring 3-D lidar (1,875 points a ring, rings 2 degrees apart)
    in a 12 m x 16 m room with a 4 m ceiling, the sensor off centre; 1 % of the returns missing
    (NaN), a centimetre of range noise."""
    az = np.linspace(-math.pi, math.pi, 1875, endpoint=False)
    el = np.radians(np.arange(-15.0, 16.0, 2.0))
    a, e = np.meshgrid(az, el)
    d = np.stack((np.cos(e) * np.cos(a), np.cos(e) * np.sin(a), np.sin(e)), axis=-1).reshape(-1, 3)
    lo, hi = np.array([-4.0, -5.0, -1.5]), np.array([8.0, 11.0, 2.5])  # walls, floor, ceiling
    with np.errstate(divide="ignore"):
        t = np.where(d > 0, hi / d, np.where(d < 0, lo / d, np.inf)).min(axis=1)
    out = []
    for i in range(count):
        ranges = t + rng.normal(0.0, 0.01, t.shape)
        pts = d * ranges[:, np.newaxis]
        pts[rng.random(pts.shape[0]) < 0.01] = np.nan
        out.append(ros2_msgs.point_cloud2(pts, T0 + i * 0.1, frame_id="lidar"))
    return out


CAMERA = (640, 480, 385.0, 385.0, 320.0, 240.0)  # a RealSense D435's depth stream at VGA


def depths(count: int, rng: np.random.Generator) -> list[bytes]:
    """640 x 480 16UC1 depth images of a wall 3 m ahead with a post at 1.5 m, 2 % holes (0)."""
    out = []
    for i in range(count):
        mm = np.full((480, 640), 3000.0) + rng.normal(0.0, 10.0, (480, 640))
        mm[100:400, 250:330] = 1500.0
        mm[rng.random((480, 640)) < 0.02] = 0.0
        out.append(ros2_msgs.depth_image(mm, T0 + i / 30.0, "16UC1"))
    return out


FEEDS = [
    ("LaserScan, 360 beams", "sensor_msgs/msg/LaserScan", 40.0, scans),
    ("PointCloud2, 30,000 points", "sensor_msgs/msg/PointCloud2", 10.0, clouds),
    ("Image, 640 x 480 16UC1", "sensor_msgs/msg/Image", 30.0, depths),
]


def play(typename: str, rate_hz: float, messages: list[bytes], seconds: float) -> dict[str, float]:
    image = typename == "sensor_msgs/msg/Image"
    entry = Ros2TopicConfig(
        "/feed",
        typename,
        "feed",
        # an optical frame (z forward) for the camera, a level-ish scanner otherwise
        mount=Mount((0.1, 0.0, 0.2), (-90.0, 0.0, -90.0) if image else (0.0, 5.0, 0.0)),
        camera_info="/feed/camera_info" if image else None,
    )
    fusion = Fusion(FeedsConfig(default_ttl_s=1.0), 2.0)
    if image:
        assert fusion.ros2_camera_info(entry, ros2_msgs.camera_info(*CAMERA), T0)
    period = 1.0 / rate_hz
    n = int(seconds * rate_hz)
    latencies = []
    cpu0 = time.process_time()
    for i in range(n):
        now = T0 + i * period + 0.01  # a message 10 ms old on arrival
        # the vehicle's poses (the daemon records one per LOCAL_POSITION_NED), not timed
        fusion.record_pose(now, np.array([0.01 * i, 0.0, -5.0]), 0.3, 0.02, -0.05)
        start = time.perf_counter()
        accepted = fusion.ingest_ros2(entry, messages[i], now)
        fusion.snapshot(now)
        latencies.append(time.perf_counter() - start)
        assert accepted, fusion.last_error
    cpu = time.process_time() - cpu0
    per_message = cpu / n
    return {
        "cpu_ms": per_message * 1e3,
        "core_pct": per_message * rate_hz * 100.0,
        "p50_ms": float(np.percentile(latencies, 50)) * 1e3,
        "p99_ms": float(np.percentile(latencies, 99)) * 1e3,
    }


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seconds", type=float, default=10.0, help="feed time played, s")
    args = parser.parse_args()
    rng = np.random.default_rng(1)
    ok = True
    print(f"{'feed':28s} {'rate':>6s} {'CPU/msg':>9s} {'core':>7s} {'p50':>8s} {'p99':>8s}")
    for name, typename, rate_hz, make in FEEDS:
        messages = make(math.ceil(args.seconds * rate_hz), rng)
        r = play(typename, rate_hz, messages, args.seconds)
        ok &= r["core_pct"] < 10.0
        print(
            f"{name:28s} {rate_hz:4.0f}Hz {r['cpu_ms']:7.2f}ms {r['core_pct']:6.1f}% "
            f"{r['p50_ms']:6.2f}ms {r['p99_ms']:6.2f}ms"
        )
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
