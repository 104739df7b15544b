"""Issue 25's table in one run: the daemon's CPU idle, flying with no feed, and over that
no-feed flight with each sensor feed, beside a bare zenoh-python subscriber of the same report
stream, and the report-to-setpoint latency of an obstacle coming closer.

Everything on loopback, as in benchmarks/loop.py (whose `DaemonBench` this uses): a Zenoh router
(this process), the SITL stub (a thread of this process) behind the sniffer, the daemon
(`apf-companion run`, 20 Hz, the rig's base config with the status at its default 5 Hz) as its own
process, and a publisher process.
The stub's world is loop.py's leg (posts 4 m either side of the route every 10 m, its range
sensor at 8 m and 10 Hz on Zenoh). The daemon reads five ROS 2 topics: loop.py's LaserScan
(360 beams at 40 Hz, returns at 25 m over the forward half), ros2_feeds.py's PointCloud2
(30,000 points at 10 Hz) and 640 x 480 16UC1 depth image (30 Hz, with its CameraInfo), both
mounted facing aft as there, so that no feed stands across the route, and the same scan and
depth image again on topics of their own whose entries say ``max_rate_hz: 10``.

Per run (``--repeats`` runs, one daemon each): idle on the ground with no goal; then flying north,
per shape in turn: no feed (the baseline), the scan, the scan at max_rate_hz 10, the depth image,
that at max_rate_hz 10, the cloud, and loop.py's
1,000 small reports/s from 10 sources (a fresh stamp in each, each source repeating its
obstacles). Each shape: a settling time, then a window over which the daemon's CPU is its utime +
stime from /proc/<pid>/stat, with its route planner's child process, over wall time (100 % =
one core). Over the same windows a bare
subscriber process (zenoh-python, connected to the router like the daemon, a Python callback
that only counts the samples on the report keys) is measured from /proc the same way: its cost
of the report stream is its CPU in the reports window minus its CPU in the no-feed window. The
feed rows give the daemon's CPU minus the no-feed window of the same run; the table gives the
median of the runs and their spread (least-most).

Then one more daemon run (loop.py's `Bench`: an empty world, status at every tick, 1,000 small
reports/s from 10 sources on): ``--probes`` probe reports each put an obstacle 1.6 m ahead of the
flying vehicle; the latency is the arrival at the stub of the first setpoint computed with it,
minus its publication (CLOCK_MONOTONIC, shared by the processes).

    .venv/bin/python benchmarks/budget.py [--repeats N] [--window S] [--probes N] [--profile DIR]
"""

from __future__ import annotations

import argparse
import json
import math
import os
import subprocess
import sys
import tempfile
import time
from multiprocessing.connection import Connection
from multiprocessing.synchronize import Event as EventType
from pathlib import Path
from typing import Any

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from apf_companion.config import FleetConfig, StatusConfig
from benchmarks import ros2_feeds  # after the path set-up above
from benchmarks.loop import (
    SCAN_RANGE_M,
    SCAN_TOPIC,
    SCAN_TYPE,
    SENSOR_RANGE_M,
    TARGET_FEED,
    Bench,
    DaemonBench,
    ProcStat,
    feed_payload,
    leg_world,
)
from sitl.runner import Sitl, SitlOptions
from tests import ros2_msgs
from tests.e2e.rig import VID
from tests.helpers import free_tcp_port, free_udp_port, zenoh_config

CONTROL_HZ = 20.0
# The daemon's own defaults for its status and its fleet state (the rig's base config asks
# for the status at 10 Hz, twice the default: "flying at the defaults" is at 5 Hz)
STATUS_HZ = StatusConfig().rate_hz
STATE_HZ = FleetConfig().state_rate_hz
SCAN_HZ = 40.0
SLOW_SCAN_TOPIC = "/scan_slow"  # the "scan10" shape's: its entry says max_rate_hz: 10
SLOW_DEPTH_TOPIC = "/depth_slow"  # the "depth10" shape's, likewise
SLOW_CAMERA_INFO_TOPIC = "/depth_slow/camera_info"
DEPTH = "sensor_msgs/msg/Image"
CLOUD = "sensor_msgs/msg/PointCloud2"
REPORTS_HZ = TARGET_FEED.rate_hz
REPORT_SOURCES = TARGET_FEED.sources
SETTLE_S = 1.5  # after a feed starts, and the last one's returns expired (ttl 1 s)
# (label, what the publisher puts, target over the no-feed flight in % of a core)
SHAPES: tuple[tuple[str, str, str], ...] = (
    ("flying at the defaults, no feed", "none", "<= 3 %"),
    ("+ ROS 2 LaserScan 360 beams at 40 Hz", "scan", "<= 3 %"),
    ("+ that LaserScan, max_rate_hz: 10", "scan10", "(a setting)"),
    ("+ depth 640 x 480 at 30 Hz", "depth", "<= 6 %"),
    ("+ that depth image, max_rate_hz: 10", "depth10", "(a setting)"),
    ("+ PointCloud2 30,000 points at 10 Hz", "cloud", "<= 6 %"),
    ("+ 1,000 small reports/s from 10 sources", "reports", "<= bare subscriber + 3 %"),
)


def publisher(endpoint: str, conn: Connection, stop: EventType) -> None:
    """For each shape name received ("none", "scan", "scan10", "depth", "depth10", "cloud",
    "reports"): publish it at its rate until "stop" comes, then send back how many messages went
    out."""
    import zenoh

    rng = np.random.default_rng(2)
    depth_pool = ros2_feeds.depths(ros2_feeds.POOL, rng)
    cloud_pool = ros2_feeds.clouds(ros2_feeds.POOL, rng, open_aft=True)
    scan_ranges = np.full(360, np.inf)  # beam i at -180 + i degrees: no return behind
    scan_ranges[90:270] = SCAN_RANGE_M
    info_message = ros2_msgs.camera_info(*ros2_feeds.CAMERA)
    with zenoh.open(zenoh_config(connect=[endpoint])) as session:
        topics = ros2_feeds.DAEMON_TOPICS
        pubs = {
            "scan": session.declare_publisher(ros2_msgs.key(0, SCAN_TOPIC, SCAN_TYPE)),
            "scan10": session.declare_publisher(ros2_msgs.key(0, SLOW_SCAN_TOPIC, SCAN_TYPE)),
            "depth": session.declare_publisher(ros2_msgs.key(0, topics[DEPTH][0], DEPTH)),
            "depth10": session.declare_publisher(ros2_msgs.key(0, SLOW_DEPTH_TOPIC, DEPTH)),
            "cloud": session.declare_publisher(ros2_msgs.key(0, topics[CLOUD][0], CLOUD)),
        }
        infos = {
            shape: session.declare_publisher(ros2_msgs.key(0, topic, "sensor_msgs/msg/CameraInfo"))
            for shape, topic in (
                ("depth", ros2_feeds.CAMERA_INFO_TOPIC),
                ("depth10", SLOW_CAMERA_INFO_TOPIC),
            )
        }
        reports = [
            session.declare_publisher(
                f"apf/{VID}/obstacles/feed{i}",
                encoding=zenoh.Encoding.APPLICATION_JSON,
                congestion_control=zenoh.CongestionControl.DROP,
            )
            for i in range(REPORT_SOURCES)
        ]
        rates = {
            "scan": SCAN_HZ,
            "scan10": SCAN_HZ,
            "depth": 30.0,
            "depth10": 30.0,
            "cloud": 10.0,
            "reports": REPORTS_HZ,
        }
        conn.send("ready")
        while not stop.is_set():
            if not conn.poll(0.1):
                continue
            shape: str = conn.recv()
            start = time.monotonic()
            due: dict[str, float] = {} if shape == "none" else {shape: start}
            if shape in infos:
                due = {"info": start, shape: start + 0.2}  # its CameraInfo first
            count = 0
            while not conn.poll(0) and not stop.is_set():
                if not due:
                    time.sleep(0.05)
                    continue
                name = min(due, key=due.__getitem__)
                wait_s = due[name] - time.monotonic()
                if wait_s > 0:
                    time.sleep(min(wait_s, 0.05))
                    continue
                stamp = time.time()
                if name == "info":
                    infos[shape].put(ros2_feeds.stamped(info_message, stamp))
                    due[name] += 1.0
                    continue
                if name in ("scan", "scan10"):
                    pubs[name].put(ros2_msgs.laser_scan(scan_ranges, stamp))
                elif name in infos:
                    pubs[name].put(ros2_feeds.stamped(depth_pool[count % len(depth_pool)], stamp))
                elif name == "cloud":
                    pubs["cloud"].put(
                        ros2_feeds.stamped(cloud_pool[count % len(cloud_pool)], stamp)
                    )
                else:
                    i = count % REPORT_SOURCES
                    reports[i].put(feed_payload(i, stamp))
                count += 1
                due[name] += 1.0 / rates[name]
            if stop.is_set():
                break
            conn.recv()  # "stop"
            conn.send(count)


def bare_subscriber(endpoint: str, conn: Connection, stop: EventType) -> None:
    """A zenoh-python session subscribed to the report keys with a Python callback that only
    counts; sends "ready", then the count whenever asked."""
    import zenoh

    count = [0]

    def on_sample(_sample: Any) -> None:
        count[0] += 1

    # a peer that listens, as the daemon does: the feed's peer then puts to it directly
    with zenoh.open(zenoh_config(connect=[endpoint], listen=["tcp/127.0.0.1:0"])) as session:
        subscriber = session.declare_subscriber(f"apf/{VID}/obstacles/**", on_sample)
        conn.send("ready")
        while not stop.is_set():
            if conn.poll(0.2):
                conn.recv()
                conn.send(count[0])
        subscriber.undeclare()


FLOOR_VID = "floor"  # the I/O floor's vehicle id (its state and status keys)


def io_floor(port: int, endpoint: str, status: bytes, conn: Connection, stop: EventType) -> None:
    """The flying daemon's I/O and nothing else, as a floor for the no-feed row: a udpin MAVLink
    link on ``port`` with a reader thread that parses every datagram with pymavlink and keeps the
    latest LOCAL_POSITION_NED (the daemon's telemetry rates asked once the vehicle is heard);
    every 1/CONTROL_HZ a SET_POSITION_TARGET_LOCAL_NED, at 10 Hz an OBSTACLE_DISTANCE, the state
    JSON on Zenoh at STATE_HZ and ``status`` (a real status message of the daemon) at
    STATUS_HZ, a HEARTBEAT at 1 Hz; the stub's sensor reports taken as bytes by a subscriber
    callback. No planning, no fusion: what any companion with these rates pays in Python."""
    import select
    import threading

    os.environ["MAVLINK20"] = "1"
    import zenoh
    from pymavlink import mavutil

    from apf_companion.daemon.core import TELEMETRY_RATES_HZ

    link = mavutil.mavlink_connection(
        f"udpin:127.0.0.1:{port}", source_system=1, source_component=191
    )
    latest: dict[str, Any] = {}
    heard = threading.Event()

    def read() -> None:
        sock = link.port
        while not stop.is_set():
            readable, _, _ = select.select([sock], [], [], 0.5)
            if not readable:
                continue
            data, address = sock.recvfrom(65535)
            latest["address"] = address
            for msg in link.mav.parse_buffer(data) or []:
                latest[msg.get_type()] = (time.monotonic(), msg)
                if msg.get_type() == "HEARTBEAT":
                    heard.set()

    reader = threading.Thread(target=read, daemon=True)
    reader.start()
    reports: dict[str, bytes] = {}

    def on_report(sample: Any) -> None:
        reports[str(sample.key_expr)] = sample.payload.to_bytes()

    with zenoh.open(zenoh_config(connect=[endpoint], listen=["tcp/127.0.0.1:0"])) as session:
        subscriber = session.declare_subscriber(f"apf/{VID}/obstacles/sitl", on_report)
        state_pub = session.declare_publisher(f"apf/{FLOOR_VID}/state")
        status_pub = session.declare_publisher(f"apf/{FLOOR_VID}/status")
        heard.wait(30.0)
        mav = link.mav
        link.port.connect(latest["address"])  # as the daemon: to the vehicle's address only
        for msg_id, hz in TELEMETRY_RATES_HZ.items():
            mav.command_long_send(1, 1, 511, 0, float(msg_id), 1e6 / hz, 0, 0, 0, 0, 0)
        conn.send("ready")
        period_s = 1.0 / CONTROL_HZ
        deadline = time.monotonic()
        ticks = 0
        while not stop.is_set():
            deadline += period_s
            time.sleep(max(deadline - time.monotonic(), 0.0))
            position = (0.0, 0.0, 0.0)
            if "LOCAL_POSITION_NED" in latest:
                lpn = latest["LOCAL_POSITION_NED"][1]
                position = (lpn.x, lpn.y, lpn.z)
            mav.set_position_target_local_ned_send(
                int(time.monotonic() * 1e3) & 0xFFFFFFFF, 1, 1, 1, 0xDF8, *position,
                0, 0, 0, 0, 0, 0, 0.0, 0.0,
            )  # fmt: skip
            if ticks % round(CONTROL_HZ / STATE_HZ) == 0:
                body = {"position": position, "velocity": [0.0, 0.0, 0.0], "stamp": time.time()}
                state_pub.put(json.dumps(body, separators=(",", ":")).encode())
            if ticks % 2 == 0:
                mav.obstacle_distance_send(
                    int(time.time() * 1e6), 0, [65535] * 72, 5, 20, 3000, 0.0, 5.0, 12
                )
            if ticks % round(CONTROL_HZ / STATUS_HZ) == 0:
                status_pub.put(status)
            if ticks % int(CONTROL_HZ) == 0:
                mav.heartbeat_send(18, 8, 0, 0, 4)
            ticks += 1
        subscriber.undeclare()


def floor_cpu(status: bytes, window_s: float) -> float:
    """The I/O floor (`io_floor`) against a stub of its own, behind a router of its own: its
    CPU % over ``window_s`` once it is up and the telemetry flows at its rates."""
    import multiprocessing as mp

    import zenoh

    ctx = mp.get_context("spawn")
    stop = ctx.Event()
    endpoint = f"tcp/127.0.0.1:{free_tcp_port()}"
    router = zenoh.open(zenoh_config(listen=[endpoint], mode="router"))
    port = free_udp_port()
    stub = Sitl(SitlOptions(mavlink_url=f"udpout:127.0.0.1:{port}", ekf_delay_s=0.5)).start()
    conn, child = ctx.Pipe()
    floor = ctx.Process(target=io_floor, args=(port, endpoint, status, child, stop))
    floor.start()
    try:
        if not conn.poll(40.0) or conn.recv() != "ready":
            raise RuntimeError("the I/O floor heard no vehicle")
        time.sleep(SETTLE_S)
        cpu, _ = ProcStat(floor.pid).measure(window_s)  # type: ignore[arg-type]
    finally:
        stop.set()
        floor.join(10.0)
        stub.stop()
        router.close()
    return cpu


def thread_cpu_s(pid: int) -> dict[str, float]:
    """CPU seconds (utime + stime) of each thread of ``pid`` by name, from
    /proc/<pid>/task/*/stat: the main thread (the control loop) as "main", Zenoh's runtime
    threads by their names, and Python's other threads (the MAVLink reader, zenoh-python's
    callback relays: all named "python" by the kernel) summed as "python"; its child processes
    (the route planner's) as "route"."""
    ticks_per_s = os.sysconf("SC_CLK_TCK")
    out: dict[str, float] = {}
    for task in Path(f"/proc/{pid}/task").iterdir():
        try:
            stat = (task / "stat").read_text(encoding="ascii")
        except OSError:
            continue  # a thread that ended meanwhile
        name = "main" if task.name == str(pid) else stat[stat.index("(") + 1 : stat.rindex(")")]
        fields = stat.rsplit(")", 1)[1].split()
        out[name] = out.get(name, 0.0) + (int(fields[11]) + int(fields[12])) / ticks_per_s
    proc = ProcStat(pid)
    for child in proc.children():  # the route planner's process, as "route"
        out["route"] = out.get("route", 0.0) + proc._own_cpu_s(child)
    return out


class BudgetBench(DaemonBench):
    """The daemon reading the three ROS 2 topics in the leg world, this script's publisher, and
    the bare subscriber."""

    def __init__(self, tmp: Path) -> None:
        super().__init__()
        self.threads: dict[str, dict[str, float]] = {}  # shape -> thread name -> CPU %
        self.feed_conn, feed_child = self.ctx.Pipe()
        self.feeder = self.ctx.Process(
            target=publisher, args=(self.endpoint, feed_child, self.stop)
        )
        self.feeder.start()
        self.bare_conn, bare_child = self.ctx.Pipe()
        self.bare = self.ctx.Process(
            target=bare_subscriber, args=(self.endpoint, bare_child, self.stop)
        )
        self.bare.start()
        world = leg_world(tmp / "leg.yaml")
        sitl = SitlOptions(
            mavlink_url=f"udpout:127.0.0.1:{self.relay_port}",
            world=world,
            sensor_range_m=SENSOR_RANGE_M,
            zenoh_connect=(self.endpoint,),
            zenoh_listen=("tcp/127.0.0.1:0",),
            ekf_delay_s=0.5,
            max_speed_m_s=5.0,
        )
        topics: list[dict[str, Any]] = [
            {"topic": SCAN_TOPIC, "type": SCAN_TYPE, "source": "scan"},
            # the same scanner on a topic of its own, fused at most 10 times a second
            {"topic": SLOW_SCAN_TOPIC, "type": SCAN_TYPE, "source": "scan10", "max_rate_hz": 10.0},
        ]
        for typename in (DEPTH, CLOUD):
            topic, source, mount = ros2_feeds.DAEMON_TOPICS[typename]
            entry: dict[str, Any] = {
                "topic": topic,
                "type": typename,
                "source": source,
                "mount": {"xyz": list(mount.xyz), "rpy_deg": list(mount.rpy_deg)},
            }
            if typename == DEPTH:
                entry["camera_info"] = ros2_feeds.CAMERA_INFO_TOPIC
                # the same camera on topics of its own, fused at most 10 times a second
                slow = {"topic": SLOW_DEPTH_TOPIC, "source": "depth10", "max_rate_hz": 10.0}
                topics.append({**entry, **slow, "camera_info": SLOW_CAMERA_INFO_TOPIC})
            topics.append(entry)
        config = {
            "control": {"rate_hz": CONTROL_HZ},
            "status": {"rate_hz": STATUS_HZ},
            "ros2": {"topics": topics},
        }
        self.start(sitl, config, tmp / "companion-budget.yaml")
        assert self.feed_conn.recv() == "ready"
        assert self.bare_conn.recv() == "ready"
        self.bare_proc = ProcStat(self.bare.pid)  # type: ignore[arg-type]  # started: has a pid

    def window(
        self, shape: str, window_s: float, profile: Path | None = None
    ) -> tuple[float, float, float]:
        """The shape on: (daemon CPU %, bare subscriber CPU %, messages/s the publisher sent);
        with ``profile``, py-spy samples the daemon over the window (the thread holding the GIL:
        Python's CPU, not its waits; /proc gives the split by thread) into
        ``profile/<shape>.txt`` (collapsed stacks, one line a stack and its count)."""
        self.feed_conn.send(shape)
        time.sleep(SETTLE_S)
        spy = None
        if profile is not None:
            spy = subprocess.Popen(
                [str(Path(sys.executable).parent / "py-spy"), "record", "--pid",
                 str(self.daemon.pid), "--duration", f"{window_s:g}", "--rate", "500",
                 "--nonblocking", "--gil", "--threads", "--format", "raw",
                 "--output", str(profile / f"{shape}.txt")],
                stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
            )  # fmt: skip
        self.bare_conn.send("count")
        heard0 = self.bare_conn.recv()
        threads0 = thread_cpu_s(self.daemon.pid)
        bare0, daemon0, t0 = self.bare_proc.cpu_s(), self.proc.cpu_s(), time.monotonic()
        time.sleep(window_s)
        bare1, daemon1, t1 = self.bare_proc.cpu_s(), self.proc.cpu_s(), time.monotonic()
        threads1 = thread_cpu_s(self.daemon.pid)
        self.threads[shape] = {
            name: 100.0 * (cpu - threads0.get(name, 0.0)) / (t1 - t0)
            for name, cpu in threads1.items()
        }
        if spy is not None:
            spy.wait(window_s + 30.0)
        self.bare_conn.send("count")
        heard = self.bare_conn.recv() - heard0
        if shape == "reports" and heard < 0.9 * REPORTS_HZ * (t1 - t0):
            raise RuntimeError(f"the bare subscriber heard only {heard} reports in the window")
        started = time.monotonic()
        self.feed_conn.send("stop")
        sent = self.feed_conn.recv()
        wall = t1 - t0
        status = self.latest()
        if status["state"] != "navigating":
            raise RuntimeError(f"no longer flying the leg after {shape}: {status}")
        source = {"cloud": "points", "none": None, "reports": None}.get(shape, shape)
        if source is not None and source not in status["sources"]:
            raise RuntimeError(f"the daemon did not take {shape} in: {status}")
        rate = sent / (started - t0 + SETTLE_S) if shape != "none" else 0.0
        return (
            100.0 * (daemon1 - daemon0) / wall,
            100.0 * (bare1 - bare0) / wall,
            rate,
        )

    def run_shapes(
        self, idle_s: float, window_s: float, profile: Path | None = None
    ) -> tuple[float, list[tuple[float, float, float]]]:
        self.wait(lambda s: s["state"] == "idle", "idle")
        time.sleep(1.0)
        idle_cpu, _ = self.proc.measure(idle_s)
        self.fly()
        rows = [self.window(shape, window_s, profile) for _, shape, _ in SHAPES]
        return idle_cpu, rows

    def close(self) -> None:
        super().close()
        self.bare.join(10.0)


def spread(values: list[float]) -> str:
    return f"{float(np.median(values)):5.1f} ({min(values):.1f}-{max(values):.1f})"


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=(__doc__ or "").split("\n\n")[0])
    parser.add_argument("--repeats", type=int, default=3, help="daemon runs (default 3)")
    parser.add_argument("--idle", type=float, default=8.0, help="idle window, s (default 8)")
    parser.add_argument("--window", type=float, default=8.0, help="window per shape, s")
    # 150: the 60 of before were too few for a p99 (a tail of 5 in 150 went unseen in 60)
    parser.add_argument("--probes", type=int, default=150, help="latency probes (0: none)")
    parser.add_argument(
        "--profile",
        type=Path,
        help="py-spy each shape's window of the first run into this directory (its CPU figures "
        "then include py-spy's pauses: read them from a run without)",
    )
    args = parser.parse_args(argv)
    if args.repeats < 1:
        parser.error("--repeats must be >= 1")
    idle: list[float] = []
    cpu: list[list[float]] = [[] for _ in SHAPES]
    over: list[list[float]] = [[] for _ in SHAPES]
    sent: list[list[float]] = [[] for _ in SHAPES]
    bare_cost: list[float] = []
    floor: list[float] = []
    threads: list[dict[str, dict[str, float]]] = []
    with tempfile.TemporaryDirectory(prefix="apf-budget-") as tmp:
        if args.profile is not None:
            args.profile.mkdir(parents=True, exist_ok=True)
        for run in range(args.repeats):
            bench = BudgetBench(Path(tmp))
            try:
                profile = args.profile if run == 0 else None
                idle_cpu, rows = bench.run_shapes(args.idle, args.window, profile)
            finally:
                bench.close()
            idle.append(idle_cpu)
            threads.append(bench.threads)
            base, bare_base = rows[0][0], rows[0][1]
            status = json.dumps(bench.latest()).encode()
            floor.append(floor_cpu(status, args.window))
            for k, (c, _bare, hz) in enumerate(rows):
                cpu[k].append(c)
                over[k].append(c - base)
                sent[k].append(hz)
            bare_cost.append(rows[-1][1] - bare_base)
        latencies: list[float] = []
        misses = 0
        if args.probes:
            probe_bench = Bench(CONTROL_HZ, 1000.0, Path(tmp))
            try:
                latencies, misses = probe_bench.latency(args.probes)
            finally:
                probe_bench.close()
    print(
        f"issue 25's table: the daemon at {CONTROL_HZ:g} Hz on the stub, {args.repeats} runs, "
        f"idle {args.idle:g} s, each shape {SETTLE_S:g} s to settle then {args.window:g} s; "
        "median (least-most), 100 % = one core, from /proc"
    )
    header = f"{'shape':42} | {'daemon CPU %':>17} | {'over no-feed %':>17} | sent /s | target"
    print(header)
    print("-" * len(header))
    print(f"{'idle on the ground':42} | {spread(idle):>17} | {'':>17} | {'':>7} | < 3 %")
    for (label, _, target), cpus, o, s in zip(SHAPES, cpu, over, sent, strict=True):
        extra = spread(o) if label.startswith("+") else ""
        print(f"{label:42} | {spread(cpus):>17} | {extra:>17} | {np.median(s):7.0f} | {target}")
    print(f"{'  the bare subscriber of those reports':42} | {'':>17} | {spread(bare_cost):>17} |")
    print(f"{'the I/O floor of the no-feed flight':42} | {spread(floor):>17} | {'':>17} |")
    print("by thread (CPU %, the median run of each shape; threads of one name summed):")
    for k, (_label, shape, _) in enumerate(SHAPES):
        run = int(np.argsort(cpu[k])[len(cpu[k]) // 2])
        split = sorted(threads[run][shape].items(), key=lambda kv: -kv[1])
        print(f"  {shape:8} " + ", ".join(f"{name} {pct:.1f}" for name, pct in split if pct >= 0.1))
    if args.probes:
        lat_ms = np.array(latencies) * 1e3
        p50 = float(np.percentile(lat_ms, 50)) if latencies else math.nan
        p99 = float(np.percentile(lat_ms, 99)) if latencies else math.nan
        print(
            f"report -> setpoint, an obstacle coming closer (1,000 reports/s from 10 on): "
            f"p50 {p50:.2f} ms, p99 {p99:.2f} ms over {len(latencies)} probes "
            f"({misses} unmatched); target p99 < 20 ms"
        )
    return 0


if __name__ == "__main__":
    sys.exit(main())
