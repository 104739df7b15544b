"""ROS 2 feeds: the cost of each message decoded (CDR), placed (mount and attitude) and fused.

Each feed (a 360-beam LaserScan at 40 Hz, a 30,000-point PointCloud2 at 10 Hz, a 640 x 480
depth image at 30 Hz) is measured two ways. Messages are serialized beforehand by rosbags (the
dev extra), so only the service's side is timed.

In this process (the default): each feed is played at its rate against the real `Fusion`, the
way the daemon does it: `Fusion.ingest_ros2` for every message, then a snapshot (where the
obstacle index is rebuilt). Per feed: CPU per message (process time: 100 % is one core) and that
at the rate as a share of a core (target < 10 %), and the report-to-snapshot time, which is
what a message adds before the next control tick can plan on it (its p50 and p99). This isolates
the decoding and fusing from everything else the daemon does.

The daemon (``--daemon``): the whole path, as in benchmarks/loop.py. A Zenoh router (this
process), the SITL stub (a thread) behind loop.py's sniffer (a process that relays MAVLink and
stamps each SET_POSITION_TARGET_LOCAL_NED on arrival), the real `apf-companion run` process with
the three topics in its `ros2:` config, and a publisher process that puts each feed on its exact
rmw_zenoh key (`<domain>/<topic>/<DDS type>/<RIHS01 hash>`) at its rate, header.stamp the time of
publication. The vehicle flies north; with no feed, then each feed alone, then all three at once,
the daemon's CPU (utime + stime over wall time, /proc/<pid>/stat) is measured over a window; a
feed's cost is that minus the no-feed baseline. The status is published at every tick, so each
setpoint has its status: a message's report-to-setpoint latency is the arrival at the stub of
the setpoint of the first tick whose status holds it (the status's stamp minus the source's age
is the message's header.stamp), minus its publication (CLOCK_MONOTONIC, shared by the
processes). A message superseded before a tick planned on it (a 40 Hz scan against a 20 Hz
loop: latest wins) has no such setpoint and is counted apart. Each status's setpoint is checked
against the relayed one of its number. The feeds' walls, floor and ceiling move with the
vehicle (its sensors face aft), and they do bend its flight: the table gives how far north it
was at the start and the end of each latency window, and the ticks that sent no setpoint.

    .venv/bin/python benchmarks/ros2_feeds.py [--seconds S] [--daemon [--window S]]
"""

from __future__ import annotations

import argparse
import math
import struct
import sys
import tempfile
import time
from multiprocessing.connection import Connection
from multiprocessing.synchronize import Event as EventType
from pathlib import Path
from typing import Any

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from apf_companion.config import FeedsConfig, Mount, Ros2TopicConfig
from apf_companion.fusion import Fusion
from benchmarks.loop import DaemonBench
from sitl.runner import SitlOptions
from tests import ros2_msgs
from tests.helpers import zenoh_config

REPO = Path(__file__).resolve().parents[1]
T0 = 1765500000.0


def scans(count: int, rng: np.random.Generator) -> list[bytes]:
    """360-beam scans: a wall of returns over half the circle, no return elsewhere."""
    out = []
    for i in range(count):
        ranges = np.full(360, np.inf)
        ranges[90:270] = 3.0 + rng.random(180)
        out.append(ros2_msgs.laser_scan(ranges, T0 + i * 0.025))
    return out


def clouds(count: int, rng: np.random.Generator, open_aft: bool = False) -> list[bytes]:
    """30,000-point clouds of a 16-ring 3-D lidar (1,875 points a ring, rings 2 degrees apart)
    in a 12 m x 16 m room with a 4 m ceiling, the sensor off centre; 1 % of the returns missing
    (NaN), a centimetre of range noise. ``open_aft``: the wall behind the sensor (x = -4, ahead
    of an aft-facing mount) left open, no return there (NaN), so that the room, which moves with
    the vehicle, does not enclose the goal for the global route (benchmarks/budget.py)."""
    az = np.linspace(-math.pi, math.pi, 1875, endpoint=False)
    el = np.radians(np.arange(-15.0, 16.0, 2.0))
    a, e = np.meshgrid(az, el)
    d = np.stack((np.cos(e) * np.cos(a), np.cos(e) * np.sin(a), np.sin(e)), axis=-1).reshape(-1, 3)
    lo, hi = np.array([-4.0, -5.0, -1.5]), np.array([8.0, 11.0, 2.5])  # walls, floor, ceiling
    with np.errstate(divide="ignore"):
        each = np.where(d > 0, hi / d, np.where(d < 0, lo / d, np.inf))
    t = each.min(axis=1)
    opening = (each.argmin(axis=1) == 0) & (d[:, 0] < 0) if open_aft else np.zeros(t.shape, bool)
    out = []
    for i in range(count):
        ranges = t + rng.normal(0.0, 0.01, t.shape)
        pts = d * ranges[:, np.newaxis]
        pts[opening | (rng.random(pts.shape[0]) < 0.01)] = np.nan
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


# --- the daemon: the whole path over Zenoh -------------------------------------------------

# The daemon's topics, source names and mounts (base_link: x forward, y left, z up): as in this
# process, but facing aft, so that the wall and the post a feed shows (which move with the
# vehicle) do not stand across its route and the leg is flown the same way under every feed.
DAEMON_TOPICS = {
    "sensor_msgs/msg/LaserScan": ("/scan", "scan", Mount((0.1, 0.0, 0.2), (0.0, 0.0, 180.0))),
    "sensor_msgs/msg/PointCloud2": (
        "/points",
        "points",
        Mount((0.1, 0.0, 0.2), (0.0, 5.0, 180.0)),
    ),
    "sensor_msgs/msg/Image": ("/depth", "depth", Mount((0.1, 0.0, 0.2), (-90.0, 0.0, 90.0))),
}
CAMERA_INFO_TOPIC = "/depth/camera_info"
POOL = 20  # messages made per feed, put in turn (each with a fresh stamp)
CONTROL_HZ = 20.0
GOAL_NORTH_M = 500.0  # far enough to fly every window of the run
SETTLE_S = 1.5  # after a feed starts (and the last one's returns expired: ttl 1 s)


def stamped(message: bytes, stamp: float) -> bytes:
    """``message`` (CDR) with its header.stamp set to ``stamp``: the header's Time (int32 sec,
    uint32 nanosec) opens the body, right after the 4-byte encapsulation header."""
    out = bytearray(message)
    order = "<" if message[1] == 1 else ">"  # encapsulation 0001: little-endian, 0000: big
    sec = math.floor(stamp)
    struct.pack_into(order + "iI", out, 4, sec, min(round((stamp - sec) * 1e9), 999_999_999))
    return bytes(out)


def publisher(endpoint: str, conn: Connection, stop: EventType) -> None:
    """For each list of feed types received: publish those feeds on their rmw_zenoh keys at
    their rates (the CameraInfo at 1 Hz with the depth images) until "stop" comes, then send
    back (type, header.stamp, CLOCK_MONOTONIC just before the put) of every message."""
    import zenoh

    rng = np.random.default_rng(2)
    pools = {typename: make(POOL, rng) for _, typename, _, make in FEEDS}
    rates = {typename: rate_hz for _, typename, rate_hz, _ in FEEDS}
    info_message = ros2_msgs.camera_info(*CAMERA)
    with zenoh.open(zenoh_config(connect=[endpoint])) as session:
        keys = {t: ros2_msgs.key(0, DAEMON_TOPICS[t][0], t) for t in pools}
        pubs = {t: session.declare_publisher(k) for t, k in keys.items()}
        info = session.declare_publisher(
            ros2_msgs.key(0, CAMERA_INFO_TOPIC, "sensor_msgs/msg/CameraInfo")
        )
        conn.send("ready")
        while not stop.is_set():
            if not conn.poll(0.1):
                continue
            names: list[str] = conn.recv()
            start = time.monotonic()
            due = dict.fromkeys(names, start)
            if "sensor_msgs/msg/Image" in names:
                due["info"] = start
                due["sensor_msgs/msg/Image"] = start + 0.2  # its CameraInfo first
            count = dict.fromkeys(names, 0)
            sent: list[tuple[str, float, float]] = []
            while not conn.poll(0 if due else 0.1):
                if not due:
                    continue  # the baseline: nothing to publish
                name = min(due, key=due.__getitem__)
                wait_s = due[name] - time.monotonic()
                if wait_s > 0:
                    time.sleep(min(wait_s, 0.05))
                    continue
                if name == "info":
                    info.put(stamped(info_message, time.time()))
                    due[name] += 1.0
                    continue
                stamp = time.time()
                payload = stamped(pools[name][count[name] % POOL], stamp)
                published = time.monotonic()
                pubs[name].put(payload)
                sent.append((name, stamp, published))
                count[name] += 1
                due[name] += 1.0 / rates[name]
            conn.recv()  # "stop"
            conn.send(sent)


def _arrivals(statuses: list[dict[str, Any]], seen: np.ndarray) -> tuple[list[float | None], int]:
    """For each status, the arrival at the stub of its tick's setpoint: the relayed setpoint of
    its number (``setpoints_sent``), checked against the status's own ``setpoint`` (within
    1 mm, float32 on the wire); else the one nearest that number that matches (counted), else
    None. Also how many were found at another number."""
    numbers = seen[:, 0].astype(int)
    remapped = 0
    out: list[float | None] = []
    for status in statuses:
        setpoint = status["setpoint"]
        if setpoint is None:
            out.append(None)
            continue
        near = np.abs(numbers - status["setpoints_sent"]) <= 60
        same = near & (np.abs(seen[:, 2:5] - np.asarray(setpoint)) < 1e-3).all(axis=1)
        if not same.any():
            out.append(None)
            continue
        k = int(np.flatnonzero(same)[np.argmin(np.abs(numbers[same] - status["setpoints_sent"]))])
        remapped += int(numbers[k] != status["setpoints_sent"])
        out.append(float(seen[k, 1]))
    return out, remapped


class DaemonRun(DaemonBench):
    """loop.py's daemon bench with this script's publisher as the feed: the daemon reads the
    three topics and flies north at CONTROL_HZ, its status at ``status_hz`` (above the control
    rate: at every tick)."""

    def __init__(self, tmp: Path, status_hz: float) -> None:
        super().__init__(GOAL_NORTH_M)
        self.feed_conn, feed_child = self.ctx.Pipe()
        self.feeder = self.ctx.Process(
            target=publisher, args=(self.endpoint, feed_child, self.stop)
        )
        self.feeder.start()
        sitl = SitlOptions(
            mavlink_url=f"udpout:127.0.0.1:{self.relay_port}", ekf_delay_s=0.5, max_speed_m_s=5.0
        )
        topics = []
        for typename, (topic, source, mount) in DAEMON_TOPICS.items():
            entry: dict[str, Any] = {
                "topic": topic,
                "type": typename,
                "source": source,
                "mount": {"xyz": list(mount.xyz), "rpy_deg": list(mount.rpy_deg)},
            }
            if typename == "sensor_msgs/msg/Image":
                entry["camera_info"] = CAMERA_INFO_TOPIC
            topics.append(entry)
        config = {
            "control": {"rate_hz": CONTROL_HZ},
            "status": {"rate_hz": status_hz},
            "ros2": {"topics": topics},
        }
        self.start(sitl, config, tmp / f"companion-ros2-{status_hz:g}.yaml")
        assert self.feed_conn.recv() == "ready"

    def fly(self) -> None:
        """From idle, give the goal and wait until the vehicle flies at altitude."""
        self.wait(lambda s: s["state"] == "idle", "idle")
        super().fly()

    def window(self, names: list[str], window_s: float) -> dict[str, Any]:
        """The feeds ``names`` on: the daemon's CPU % over ``window_s`` (after SETTLE_S), and each
        feed's latencies (s) of the messages a tick planned on, and how many it published."""
        self.feed_conn.send(names)
        time.sleep(SETTLE_S)
        with self._lock:
            self.statuses, self.recording = [], True
        self.setpoints()
        start = time.monotonic()
        cpu, rss_mb = self.proc.measure(window_s)
        end = time.monotonic()
        self.feed_conn.send("stop")
        sent: list[tuple[str, float, float]] = self.feed_conn.recv()
        time.sleep(0.5)  # the ticks that plan on the window's last messages
        with self._lock:
            statuses, self.recording = list(self.statuses), False
        seen = self.setpoints()
        arrival, remapped = _arrivals(statuses, seen)
        out: dict[str, Any] = {
            "cpu_pct": cpu,
            "rss_mb": rss_mb,
            "states": {s["state"] for s in statuses},
            "rejected": (statuses[-1]["rejected_reports"], statuses[-1]["last_error"]),
            "north_m": (statuses[0]["position"][0], statuses[-1]["position"][0]),
            "no_setpoint": sum(1 for s in statuses if s["setpoint"] is None),
            "ticks": len(statuses),
        }
        for typename in names:
            source = DAEMON_TOPICS[typename][1]
            # the stamp each tick planned on (the status's stamp minus the source's age), in
            # tick order, with the number of that tick's setpoint
            planned = [
                (s["stamp"] - s["sources"][source]["age"], arrival[k])
                for k, s in enumerate(statuses)
                if source in s["sources"] and arrival[k] is not None
            ]
            stamps = np.array([p[0] for p in planned]).reshape(-1)
            latencies: list[float] = []
            published = early = 0
            for name, stamp, t_pub in sent:
                if name != typename or not start <= t_pub <= end:
                    continue
                published += 1
                # the first tick that planned on it: its setpoint arrived first
                ticks = [planned[int(k)][1] for k in np.flatnonzero(np.abs(stamps - stamp) < 1e-3)]
                if ticks:
                    latency = min(ticks) - t_pub
                    if latency < 0:
                        early += 1  # a setpoint before its message: a mismatch, not a latency
                    else:
                        latencies.append(latency)
            out[typename] = (latencies, published)
        if remapped:
            print(f"{remapped} statuses' setpoints were found at another number than theirs")
            if early:
                print(f"{typename}: {early} messages matched a setpoint sent before them")
        return out


def daemon_table(window_s: float) -> bool:
    """The whole path, in two daemon runs as benchmarks/loop.py measures it: the daemon's CPU per
    feed over the no-feed baseline (status at 10 Hz), then each feed's report-to-setpoint
    latency (status at every tick); whether every feed met the CPU target."""
    phases: list[tuple[str, list[str]]] = [("none", [])]
    # the cloud last of the three: its floor and ceiling, which follow the vehicle, bend the
    # flight most (held ticks, a lower and slower vehicle) for a while after it
    alone = sorted(FEEDS, key=lambda f: f[1] == "sensor_msgs/msg/PointCloud2")
    phases += [(name, [typename]) for name, typename, _, _ in alone]
    phases.append(("all three at once", [t for _, t, _, _ in FEEDS]))
    runs: list[list[dict[str, Any]]] = []
    with tempfile.TemporaryDirectory(prefix="apf-ros2-") as tmp:
        for status_hz in (10.0, 1000.0):
            run = DaemonRun(Path(tmp), status_hz)
            try:
                run.fly()
                runs.append([run.window(names, window_s) for _, names in phases])
            finally:
                run.close()
    cpu_run, latency_run = runs
    base = cpu_run[0]["cpu_pct"]
    print(
        f"the daemon (`apf-companion run`, {CONTROL_HZ:g} Hz, flying; windows of {window_s:g} s; "
        "CPU: 100 % = one core, status at 10 Hz; latency: publication to the arrival at the stub "
        "of the first setpoint planned with the message, status at every tick)"
    )
    print(
        f"{'feed':28s} {'daemon CPU':>10s} {'feed CPU':>9s} {'planned':>9s} "
        f"{'p50':>8s} {'p99':>8s} {'max':>8s}  north m  held  states"
    )
    ok = True
    for (name, names), c, r in zip(phases, cpu_run, latency_run, strict=True):
        lat = [x for t in names for x in r[t][0]]
        published = sum(r[t][1] for t in names)
        feed = c["cpu_pct"] - base
        if len(names) == 1:
            ok &= feed < 10.0
        cols = (
            f"{np.percentile(lat, 50) * 1e3:6.1f}ms {np.percentile(lat, 99) * 1e3:6.1f}ms "
            f"{max(lat) * 1e3:6.1f}ms"
            if lat
            else f"{'-':>8s} {'-':>8s} {'-':>8s}"
        )
        planned = f"{len(lat)}/{published}" if names else "-"
        states = ",".join(sorted(c["states"] | r["states"]))
        print(
            f"{name:28s} {c['cpu_pct']:9.1f}% {feed if names else 0.0:8.1f}% {planned:>9s} "
            f"{cols}  {r['north_m'][0]:3.0f}-{r['north_m'][1]:<3.0f} "
            f"{r['no_setpoint']:2d}/{r['ticks']:<3d} {states}"
        )
    print(f"daemon RSS at the end: {cpu_run[-1]['rss_mb']:.0f} MB")
    for label, run_results in (("CPU", cpu_run), ("latency", latency_run)):
        rejected, last_error = run_results[-1]["rejected"]
        print(f"rejected messages ({label} run): {rejected}, last error: {last_error}")
    return ok


def main() -> int:
    parser = argparse.ArgumentParser(description=(__doc__ or "").splitlines()[0])
    parser.add_argument("--seconds", type=float, default=10.0, help="feed time played, s")
    parser.add_argument(
        "--daemon", action="store_true", help="the whole path: the daemon over Zenoh instead"
    )
    parser.add_argument("--window", type=float, default=8.0, help="--daemon: window per feed, s")
    args = parser.parse_args()
    if args.daemon:
        return 0 if daemon_table(args.window) else 1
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
