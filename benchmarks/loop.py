"""The control loop of the `apf-companion run` process: setpoint period jitter, report-to-setpoint
latency, CPU and resident memory at 20 and 50 Hz, and the daemon's CPU under obstacle feeds of
several shapes (sources x rate).

Everything on loopback, as in the end-to-end tests: a Zenoh router (this process), the SITL stub
(a thread of this process), and three other processes:

- the daemon, `apf-companion run`, auto mode and arming on;
- a sniffer between the stub and the daemon that relays MAVLink both ways and stamps every
  SET_POSITION_TARGET_LOCAL_NED on arrival (CLOCK_MONOTONIC, shared by all processes), so that
  jitter is what the autopilot would see, not what the daemon believes it sent;
- a feed that publishes small reports (3 primitives each, 50 m or more off the route: work, no
  replans) in one of the shapes of FEED_SHAPES: sources x reports/s over all of them, paced
  evenly and taken in turn; a fresh stamp in every report, except the one-source shape, which
  sends the same bytes every time; each source repeats its obstacles, except in the "each one
  moved" shape (not in issue 15's table), where every report moves them 1 mm, so every report is
  a change; and, in the last two shapes, a ROS 2 LaserScan (360 beams at 40 Hz on the rmw_zenoh
  key of ``/scan``, serialized by rosbags as tests/ros2_msgs.py does: returns at 25 m over the
  forward half, none behind), alone and with the reports. The scan's returns move on with the
  vehicle: ahead of it they only move away from where it was, so they are never "an obstacle
  coming closer" (returns behind it would be, at every scan, and replan once a period).

Per rate, two daemon runs in an empty world. First (status at 10 Hz): the daemon idles with no
goal (CPU, RSS), then flies north towards a goal 200 m away with the feed on at 1,000 reports/s
from 10 sources (jitter, CPU, RSS). Second (status at every tick, so that each setpoint has its
status): flying the same way with the same feed on, probe reports put an obstacle 1.6 m ahead of
the vehicle, 0.8 m to the side; the first setpoint that reflects a probe is the setpoint of the
first tick whose status lists it (the status carries ``setpoints_sent``, and the sniffer numbers
the setpoints it relays), and the latency is that setpoint's arrival minus the probe's
publication. Between probes an empty report clears it. Jitter is |interval between arrivals -
1/rate|; CPU is the daemon's utime + stime over wall time from /proc/<pid>/stat (100 % = one core;
only the daemon's own CPU, whatever else loads the machine); RSS is VmRSS. The machine's own
floor is measured in the same window: a bare process that only sleeps to a deadline at the same
rate, whose |interval - 1/rate| says how late the kernel (or the hypervisor) wakes anything at all.

The feed table (``--repeats`` daemon runs at 20 Hz, status at 10 Hz): the stub's world has posts
4 m either side of the route every 10 m and its range sensor reports them at 10 Hz (8 m range);
each run measures the daemon idle on the ground with no goal, then flies north and runs every
feed shape in turn (a settling second, then the measured window); then a second daemon run in
the same world with the MAVLink proximity input on (the stub's rangefinder and 360-degree ring,
DISTANCE_SENSOR / OBSTACLE_DISTANCE at 10 Hz, fused as the source ``mavlink``) measures idle and
flying with no feed. The table gives the median of the runs and their spread (least-most).

    .venv/bin/python benchmarks/loop.py [--quick] [--repeats N] [--only loop|feeds]
"""

from __future__ import annotations

import argparse
import json
import math
import multiprocessing as mp
import os
import select
import socket
import struct
import subprocess
import sys
import tempfile
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass
from multiprocessing.connection import Connection
from multiprocessing.synchronize import Event as EventType
from pathlib import Path
from typing import Any

import numpy as np
import yaml

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

from sitl.runner import Sitl, SitlOptions  # noqa: E402  # after the path set-up above
from tests.e2e.rig import VID, base_config, deep_merge  # noqa: E402
from tests.helpers import free_tcp_port, free_udp_port, zenoh_config  # noqa: E402

SET_POSITION_TARGET_LOCAL_NED = 84
SETPOINT_PAYLOAD_LEN = 53  # MAVLink 2 truncates trailing zero bytes: pad back to this
MOVING_M_S = 1.0  # flying: at altitude and at least this fast (the rig's limit is 3 m/s)
PROBE_AHEAD_M = 1.6  # probe centre ahead of the vehicle, m
PROBE_SIDE_M = 0.8  # and to its side (east), m
PROBE_RADIUS_M = 0.3
TARGETS = {
    "jitter_p99_ms": 5.0,
    "latency_p99_ms": 20.0,
    "idle_cpu_pct": 3.0,
    "rss_mb": 100.0,
    "feed_cpu_pct": 10.0,  # flying with 1,000 small reports/s from 10 sources
}
FEED_OFF_ROUTE_M = 50.0  # the feed's obstacles lie this far east of the route, and beyond
SENSOR_RANGE_M = 8.0  # the stub's range sensor in the feed table's world
POST_SPACING_M = 10.0  # posts beside the route, every this far north
POST_OFFSET_M = 4.0  # ... this far either side of it
GOAL_NORTH_M = 200.0


@dataclass(frozen=True)
class FeedShape:
    """A feed: ``sources`` report keys taking turns, ``rate_hz`` reports/s over all of them;
    ``same_payload``: identical bytes every time (no stamp), else a fresh stamp in each;
    ``moving``: every report's obstacles 1 mm on from the last (each report a change), else
    each source repeats its obstacles."""

    sources: int
    rate_hz: float
    same_payload: bool = False
    moving: bool = False
    scan_hz: float = 0.0  # a ROS 2 LaserScan at this rate besides the reports (0: none)

    @property
    def label(self) -> str:
        scan = f"LaserScan {self.scan_hz:g} Hz" if self.scan_hz else ""
        if self.sources == 0:
            return scan or "none (the stub's sensor only)"
        same = " (same payload)" if self.same_payload else ""
        moving = ", each one moved" if self.moving else ""
        reports = f"{self.rate_hz:,.0f}/s from {self.sources}{same}{moving}"
        return f"{scan} + {reports}" if scan else reports


NO_FEED = FeedShape(0, 0.0)
TARGET_FEED = FeedShape(10, 1000.0)  # the shape of the flying-CPU target, and of the runs above
FEED_SHAPES = (
    NO_FEED,
    FeedShape(10, 100.0),
    FeedShape(1, 1000.0, same_payload=True),
    TARGET_FEED,
    FeedShape(100, 1000.0),
    FeedShape(10, 1000.0, moving=True),  # not in the table: the cost of real changes
    FeedShape(0, 0.0, scan_hz=40.0),  # the ROS 2 input (issue 15's last bullet)
    FeedShape(10, 1000.0, scan_hz=40.0),
)
PROXIMITY_INPUT = ("rangefinder", "ring")  # the stub's own sensors (sitl/proximity.py), 10 Hz
SCAN_TOPIC = "/scan"
SCAN_TYPE = "sensor_msgs/msg/LaserScan"
SCAN_RANGE_M = 25.0  # the returns of the forward half: beyond the posts


# --- the sniffer process ---------------------------------------------------------------------


def _setpoints(datagram: bytes, now: float) -> list[tuple[float, ...]]:
    """(arrival, x, y, z, vx, vy, vz) of each SET_POSITION_TARGET_LOCAL_NED frame in a datagram."""
    out: list[tuple[float, ...]] = []
    i = 0
    while i < len(datagram):
        magic = datagram[i]
        if magic == 0xFD and i + 10 <= len(datagram):
            length, incompat = datagram[i + 1], datagram[i + 2]
            msgid = int.from_bytes(datagram[i + 7 : i + 10], "little")
            payload = datagram[i + 10 : i + 10 + length]
            i += 12 + length + (13 if incompat & 1 else 0)
        elif magic == 0xFE and i + 6 <= len(datagram):
            length, msgid = datagram[i + 1], datagram[i + 5]
            payload = datagram[i + 6 : i + 6 + length]
            i += 8 + length
        else:
            return out
        if msgid == SET_POSITION_TARGET_LOCAL_NED:
            padded = payload.ljust(SETPOINT_PAYLOAD_LEN, b"\0")
            out.append((now, *struct.unpack_from("<6f", padded, 4)))
    return out


def sniff(daemon_port: int, conn: Connection, stop: EventType) -> None:
    """Relay stub <-> daemon; send back the setpoints seen when asked ("dump")."""
    stub_side = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    stub_side.bind(("127.0.0.1", 0))
    daemon_side = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    daemon_side.bind(("127.0.0.1", 0))
    conn.send(stub_side.getsockname()[1])
    stub_addr: tuple[str, int] | None = None
    seen: list[tuple[float, ...]] = []
    count = 0  # setpoints relayed so far: the n-th is the one of setpoints_sent == n
    sources: list[Any] = [stub_side, daemon_side, conn]
    while not stop.is_set():
        readable, _, _ = select.select(sources, [], [], 0.2)
        now = time.monotonic()
        for sock in readable:
            if sock is conn:
                conn.recv()
                conn.send(seen)
                seen = []
            elif sock is stub_side:
                data, stub_addr = stub_side.recvfrom(65535)
                daemon_side.sendto(data, ("127.0.0.1", daemon_port))
            else:
                data, _ = daemon_side.recvfrom(65535)
                for setpoint in _setpoints(data, now):
                    count += 1
                    seen.append((count, *setpoint))
                if stub_addr is not None:
                    stub_side.sendto(data, stub_addr)


# --- the feed process -------------------------------------------------------------------------


def feed_payload(source: int, stamp: float | None, north_m: float = 0.0) -> bytes:
    """A report of a sphere, a point and a segment 50 m and more east of the route (each source
    another metre east, all ``north_m`` further north), with ``stamp`` (left out when None) and
    a 5 s ttl."""
    east = FEED_OFF_ROUTE_M + source
    body: dict[str, Any] = {
        "ttl": 5.0,
        "obstacles": [
            {"type": "sphere", "c": [north_m, east], "r": 0.5},
            {"type": "point", "p": [20.0 + north_m, east, -2.0], "r": 0.2},
            {"type": "segment", "a": [40.0 + north_m, east], "b": [45.0 + north_m, east + 1.0]},
        ],
    }
    if stamp is not None:
        body["stamp"] = stamp
    return json.dumps(body).encode()


def feed(endpoint: str, run: EventType, stop: EventType, conn: Connection) -> None:
    """On each `FeedShape` received, publish in that shape while ``run`` is set, then send back
    (reports sent, seconds spent publishing)."""
    import zenoh

    from tests import ros2_msgs

    publishers: list[Any] = []
    scan_pub: Any = None
    scan_ranges = np.full(360, np.inf)  # beam i at -180 + i degrees: no return behind
    scan_ranges[90:270] = SCAN_RANGE_M
    with zenoh.open(zenoh_config(connect=[endpoint])) as session:
        conn.send("ready")
        while not stop.is_set():
            if not conn.poll(0.1):
                continue
            shape: FeedShape = conn.recv()
            while len(publishers) < shape.sources:
                publishers.append(
                    session.declare_publisher(
                        f"apf/{VID}/obstacles/feed{len(publishers)}",
                        encoding=zenoh.Encoding.APPLICATION_JSON,
                        congestion_control=zenoh.CongestionControl.DROP,
                    )
                )
            if shape.scan_hz and scan_pub is None:
                scan_pub = session.declare_publisher(ros2_msgs.key(0, SCAN_TOPIC, SCAN_TYPE))
            fixed = [feed_payload(i, None) for i in range(shape.sources)]
            start, count, scans = time.monotonic(), 0, 0
            period_s = 1.0 / shape.rate_hz if shape.sources else math.inf
            scan_period_s = 1.0 / shape.scan_hz if shape.scan_hz else math.inf
            while (shape.sources or shape.scan_hz) and run.is_set() and not stop.is_set():
                elapsed = time.monotonic() - start
                if shape.sources and count * period_s <= elapsed:
                    i = count % shape.sources
                    if shape.same_payload:
                        payload = fixed[i]
                    else:
                        north_m = 0.001 * count if shape.moving else 0.0
                        payload = feed_payload(i, time.time(), north_m)
                    publishers[i].put(payload)
                    count += 1
                if shape.scan_hz and scans * scan_period_s <= elapsed:
                    scan_pub.put(ros2_msgs.laser_scan(scan_ranges, time.time()))
                    scans += 1
                due = min(
                    count * period_s if shape.sources else math.inf,
                    scans * scan_period_s if shape.scan_hz else math.inf,
                )
                ahead_s = due - (time.monotonic() - start)
                if ahead_s > 0:
                    time.sleep(ahead_s)
            conn.send((count + scans, time.monotonic() - start))


# --- the floor: a bare loop at the same rate ---------------------------------------------------


def bare_loop(rate_hz: float, seconds: float, conn: Connection) -> None:
    """Sleep to a deadline every 1/rate for ``seconds``; send back |interval - period|, s."""
    period_s = 1.0 / rate_hz
    start = last = time.monotonic()
    deadline = start + period_s
    deviations: list[float] = []
    while last - start < seconds:
        time.sleep(max(deadline - time.monotonic(), 0.0))
        now = time.monotonic()
        deviations.append(abs(now - last - period_s))
        last, deadline = now, deadline + period_s
    conn.send(deviations)


# --- measuring the daemon ---------------------------------------------------------------------


class ProcStat:
    """CPU time and resident memory of one process, from /proc. Its CPU counts its live child
    processes too (the daemon's route planner runs in one: its plans are the daemon's cost)."""

    def __init__(self, pid: int) -> None:
        self.pid = pid
        self.ticks_per_s = os.sysconf("SC_CLK_TCK")

    def cpu_s(self) -> float:
        return sum(self._own_cpu_s(pid) for pid in (self.pid, *self.children()))

    def children(self) -> list[int]:
        """The process's live children (/proc/<pid>/task/<tid>/children of each thread)."""
        found: list[int] = []
        for task in Path(f"/proc/{self.pid}/task").iterdir():
            try:
                found += [int(c) for c in (task / "children").read_text().split()]
            except OSError:
                continue  # a thread that ended meanwhile
        return found

    def _own_cpu_s(self, pid: int) -> float:
        try:
            with open(f"/proc/{pid}/stat", encoding="ascii") as f:
                fields = f.read().rsplit(")", 1)[1].split()
        except OSError:
            if pid == self.pid:
                raise
            return 0.0  # a child that ended meanwhile
        return (int(fields[11]) + int(fields[12])) / self.ticks_per_s  # utime, stime

    def rss_mb(self) -> float:
        with open(f"/proc/{self.pid}/status", encoding="ascii") as f:
            for line in f:
                if line.startswith("VmRSS:"):
                    return int(line.split()[1]) / 1024.0
        raise RuntimeError(f"no VmRSS for pid {self.pid}")

    def measure(self, seconds: float) -> tuple[float, float]:
        """(CPU % of one core, RSS MB at the end) over ``seconds``."""
        cpu0, t0 = self.cpu_s(), time.monotonic()
        time.sleep(seconds)
        cpu1, t1 = self.cpu_s(), time.monotonic()
        return 100.0 * (cpu1 - cpu0) / (t1 - t0), self.rss_mb()


@dataclass
class Row:
    rate_hz: float
    jitter_ms: tuple[float, float, float]  # p50, p99, max
    floor_ms: tuple[float, float]  # p99, max of the bare loop in the same window
    latency_ms: tuple[float, float]  # p50, p99
    probes: int
    idle_cpu_pct: float
    idle_rss_mb: float
    flying_cpu_pct: float
    flying_rss_mb: float
    feed_hz: float
    dropped_ticks: int


def leg_world(path: Path) -> Path:
    """A world with posts beside the route north, for the stub's sensor to report."""
    posts = [
        {"type": "sphere", "c": [float(x), side * POST_OFFSET_M], "r": 0.5}
        for x in np.arange(POST_SPACING_M, GOAL_NORTH_M, POST_SPACING_M)
        for side in (-1.0, 1.0)
    ]
    world = {
        "name": "leg",
        "start": [0.0, 0.0],
        "goal": [GOAL_NORTH_M, 0.0],
        "robot_radius": 0.3,
        "obstacles": posts,
    }
    path.write_text(yaml.safe_dump(world), encoding="utf-8")
    return path


class DaemonBench:
    """The router (this process's Zenoh session, with the daemon's status subscribed), the
    sniffer in front of the stub, and, once `start` is called, the stub and the daemon as a
    process: what every daemon benchmark runs (this one and `ros2_feeds.py`). A subclass starts
    its feed as ``self.feeder`` between the two."""

    feeder: Any  # the feed's process, set by the subclass before `start`

    def __init__(self, goal_north_m: float = GOAL_NORTH_M) -> None:
        import zenoh

        self.goal_north_m = goal_north_m
        self.endpoint = f"tcp/127.0.0.1:{free_tcp_port()}"
        self.session = zenoh.open(zenoh_config(listen=[self.endpoint], mode="router"))
        self._lock = threading.Lock()
        self.status: dict[str, Any] = {}
        self.statuses: list[dict[str, Any]] = []  # every status while ``recording``
        self.recording = False
        self.session.declare_subscriber(f"apf/{VID}/status", self._on_status)
        self.ctx = mp.get_context("spawn")  # fresh interpreters: no forked Zenoh runtime
        self.stop = self.ctx.Event()
        self.daemon_port = free_udp_port()
        self.sniffer_conn, child = self.ctx.Pipe()
        self.sniffer = self.ctx.Process(target=sniff, args=(self.daemon_port, child, self.stop))
        self.sniffer.start()
        self.relay_port: int = self.sniffer_conn.recv()

    def start(self, sitl: SitlOptions, config: dict[str, Any], path: Path) -> None:
        """The stub (``sitl``, its MAVLink to the sniffer's relay port) and the daemon, with the
        rig's base config merged with ``config`` (written to ``path``)."""
        self.sitl = Sitl(sitl).start()
        merged = deep_merge(base_config(self.daemon_port, self.endpoint), config)
        path.write_text(yaml.safe_dump(merged), encoding="utf-8")
        command = [sys.executable, "-m", "apf_companion", "run", "--config", str(path)]
        self.daemon = subprocess.Popen(
            [*command, "--log-level", "warning"], cwd=REPO, stdout=subprocess.DEVNULL
        )
        self.proc = ProcStat(self.daemon.pid)

    def _on_status(self, sample: Any) -> None:
        message = json.loads(sample.payload.to_bytes())
        with self._lock:
            self.status = message
            if self.recording:
                self.statuses.append(message)

    def latest(self) -> dict[str, Any]:
        with self._lock:
            return self.status

    def wait(self, predicate: Callable[[dict[str, Any]], bool], what: str) -> None:
        deadline = time.monotonic() + 60.0
        while not (self.latest() and predicate(self.latest())):
            if time.monotonic() > deadline:
                raise RuntimeError(f"timed out waiting for {what}; last status {self.latest()}")
            time.sleep(0.02)

    def setpoints(self) -> np.ndarray:
        """(N, 8) number, arrival, x, y, z, vx, vy, vz of the setpoints relayed since the last
        call."""
        self.sniffer_conn.send("dump")
        rows = self.sniffer_conn.recv()
        return np.array(rows, dtype=np.float64).reshape(-1, 8)

    def fly(self) -> None:
        """Give the goal, wait until the vehicle flies at altitude."""
        goal = json.dumps({"position": [self.goal_north_m, 0.0, -2.0]}).encode()
        self.session.put(f"apf/{VID}/goal", goal)
        self.wait(
            lambda s: (
                s["state"] == "navigating"
                and s["position"][2] < -1.5
                and float(np.linalg.norm(s["velocity"])) > MOVING_M_S
            ),
            "flying north at altitude",
        )

    def close(self) -> None:
        """Stop everything."""
        self.daemon.terminate()
        self.daemon.wait(15.0)
        self.stop.set()
        self.feeder.join(10.0)
        self.sniffer.join(10.0)
        self.sitl.stop()
        self.session.close()


class Bench(DaemonBench):
    """This benchmark's run: the feed of small reports (`feed`) and the probe publisher;
    ``world``: the stub's world and its range sensor (empty and none without)."""

    def __init__(
        self,
        rate_hz: float,
        status_hz: float,
        tmp: Path,
        world: Path | None = None,
        proximity: tuple[str, ...] = (),
    ) -> None:
        import zenoh

        super().__init__()
        self.rate_hz = rate_hz
        self.probe = self.session.declare_publisher(
            f"apf/{VID}/obstacles/probe", encoding=zenoh.Encoding.APPLICATION_JSON
        )
        self.feed_run = self.ctx.Event()
        self.feed_conn, feed_child = self.ctx.Pipe()
        self.feeder = self.ctx.Process(
            target=feed, args=(self.endpoint, self.feed_run, self.stop, feed_child)
        )
        self.feeder.start()
        sitl = SitlOptions(
            mavlink_url=f"udpout:127.0.0.1:{self.relay_port}",
            world=world,
            sensor_range_m=SENSOR_RANGE_M if world is not None else None,
            zenoh_connect=(self.endpoint,) if world is not None else (),
            zenoh_listen=("tcp/127.0.0.1:0",) if world is not None else (),
            ekf_delay_s=0.5,
            max_speed_m_s=5.0,
            proximity=proximity,  # type: ignore[arg-type]  # checked by SitlOptions
        )
        scan = {"topic": SCAN_TOPIC, "type": SCAN_TYPE, "source": "scan"}
        config = {
            "control": {"rate_hz": rate_hz},
            "status": {"rate_hz": status_hz},
            "ros2": {"topics": [scan]},
        }
        self.start(sitl, config, tmp / f"companion-{rate_hz:g}-{status_hz:g}.yaml")
        assert self.feed_conn.recv() == "ready"

    def start_feed(self, shape: FeedShape) -> None:
        self.feed_run.set()
        self.feed_conn.send(shape)

    def stop_feed(self) -> float:
        """Stop the feed; the reports/s it sent."""
        self.feed_run.clear()
        sent, seconds = self.feed_conn.recv()
        return float(sent / seconds) if seconds > 0 else 0.0

    def timing(self, idle_s: float, flying_s: float) -> Row:
        """Idle CPU and RSS; then jitter, CPU and RSS flying with the feed on."""
        self.wait(lambda s: s["state"] == "idle", "idle")
        time.sleep(1.0)
        idle_cpu, idle_rss = self.proc.measure(idle_s)
        self.fly()
        self.start_feed(TARGET_FEED)
        time.sleep(0.5)
        measured: list[tuple[float, float]] = []
        meter = threading.Thread(target=lambda: measured.append(self.proc.measure(flying_s)))
        floor_conn, floor_child = self.ctx.Pipe()
        floor = self.ctx.Process(target=bare_loop, args=(self.rate_hz, flying_s, floor_child))
        floor.start()
        time.sleep(0.5)  # the bare loop's interpreter is up
        self.setpoints()
        meter.start()
        time.sleep(flying_s)
        arrivals = self.setpoints()[:, 1]
        meter.join()
        floor_ms = np.array(floor_conn.recv()) * 1e3
        floor.join(10.0)
        feed_hz = self.stop_feed()
        deviations_ms = np.abs(np.diff(arrivals) - 1.0 / self.rate_hz) * 1e3
        flying_cpu, flying_rss = measured[0]
        return Row(
            rate_hz=self.rate_hz,
            jitter_ms=(
                float(np.percentile(deviations_ms, 50)),
                float(np.percentile(deviations_ms, 99)),
                float(deviations_ms.max()),
            ),
            floor_ms=(float(np.percentile(floor_ms, 99)), float(floor_ms.max())),
            latency_ms=(math.nan, math.nan),
            probes=0,
            idle_cpu_pct=idle_cpu,
            idle_rss_mb=idle_rss,
            flying_cpu_pct=flying_cpu,
            flying_rss_mb=flying_rss,
            feed_hz=feed_hz,
            dropped_ticks=int(self.latest().get("dropped_ticks", -1)),
        )

    def probe_latency(self) -> float | None:
        """One probe: its publication to the arrival of the first setpoint computed with it in
        the picture, s (None if no status listed it within the wait)."""
        truth = self.sitl.truth()
        centre = [truth.position[0] + PROBE_AHEAD_M, truth.position[1] + PROBE_SIDE_M]
        payload = json.dumps(
            {"obstacles": [{"type": "sphere", "c": centre, "r": PROBE_RADIUS_M}]}
        ).encode()
        with self._lock:
            self.statuses, self.recording = [], True
        self.setpoints()
        published = time.monotonic()
        self.probe.put(payload)
        time.sleep(0.15)
        self.probe.put(b'{"obstacles": []}')
        seen = self.setpoints()
        with self._lock:
            statuses, self.recording = list(self.statuses), False
        for status in statuses:
            probe = status["sources"].get("probe")
            if probe is not None and probe["count"] >= 1:
                match = seen[seen[:, 0] == status["setpoints_sent"]]
                return None if match.shape[0] == 0 else float(match[0, 1] - published)
        return None

    def latency(self, probes: int) -> tuple[list[float], int]:
        """Report-to-setpoint latencies (s) of ``probes`` probes flying with the feed on, and
        how many probes went unmatched."""
        self.wait(lambda s: s["state"] == "idle", "idle")
        self.fly()
        self.start_feed(TARGET_FEED)
        time.sleep(0.5)
        rng = np.random.default_rng(0)
        latencies: list[float] = []
        misses = 0
        for _ in range(probes):
            # Publish at a random phase of the control period, not in step with it.
            time.sleep(0.1 + float(rng.uniform(0.0, 1.0 / self.rate_hz)))
            latency = self.probe_latency()
            if latency is None:
                misses += 1
            else:
                latencies.append(latency)
        self.stop_feed()
        return latencies, misses

    def feed_cpu(
        self,
        idle_s: float,
        settle_s: float,
        window_s: float,
        shapes: tuple[FeedShape, ...] = FEED_SHAPES,
    ) -> tuple[float, list[tuple[float, float, int]]]:
        """CPU idle on the ground with no goal; then flying, per shape of ``shapes``: (CPU %,
        reports/s the feed sent, ticks dropped)."""
        self.wait(lambda s: s["state"] == "idle", "idle")
        time.sleep(1.0)
        idle_cpu, _ = self.proc.measure(idle_s)
        self.fly()
        out: list[tuple[float, float, int]] = []
        for shape in shapes:
            dropped = int(self.latest()["dropped_ticks"])
            self.start_feed(shape)
            time.sleep(settle_s)
            cpu, _ = self.proc.measure(window_s)
            sent_hz = self.stop_feed()
            status = self.latest()
            if status["state"] != "navigating":
                raise RuntimeError(f"no longer flying the leg after {shape.label}: {status}")
            if shape.scan_hz and "scan" not in status["sources"]:
                raise RuntimeError(f"the daemon did not take the scans in: {status}")
            out.append((cpu, sent_hz, int(status["dropped_ticks"]) - dropped))
        return idle_cpu, out


def spread(values: list[float]) -> str:
    """Median and least-most of ``values``, e.g. ``4.1 (3.9-4.6)``."""
    return f"{float(np.median(values)):.1f} ({min(values):.1f}-{max(values):.1f})"


def loop_rows(tmp: Path, idle_s: float, flying_s: float, probes: int) -> list[Row]:
    """Per rate: idle and flying timing, then report-to-setpoint latency (two daemon runs)."""
    rows: list[Row] = []
    for rate in (20.0, 50.0):
        bench = Bench(rate, 10.0, tmp)
        try:
            row = bench.timing(idle_s, flying_s)
        finally:
            bench.close()
        bench = Bench(rate, 1000.0, tmp)
        try:
            latencies, misses = bench.latency(probes)
        finally:
            bench.close()
        if misses:
            print(f"{rate:g} Hz: {misses} of {probes} probes matched no setpoint")
        lat_ms = np.array(latencies) * 1e3
        row.latency_ms = (float(np.percentile(lat_ms, 50)), float(np.percentile(lat_ms, 99)))
        row.probes = len(latencies)
        rows.append(row)
    return rows


def print_loop(rows: list[Row], idle_s: float, flying_s: float, probes: int, quick: bool) -> None:
    print(
        f"control loop of `apf-companion run` ({'quick' if quick else 'full'}: idle "
        f"{idle_s:g} s, flying {flying_s:g} s with {TARGET_FEED.label}, {probes} probes per rate)"
    )
    header = (
        "rate Hz | jitter p50/p99/max ms | floor p99/max ms | latency p50/p99 ms (n) "
        "| idle CPU % | idle RSS MB | flying CPU % | flying RSS MB | feed /s | dropped ticks"
    )
    print(header)
    print("-" * len(header))
    for r in rows:
        print(
            f"{r.rate_hz:7g} | {r.jitter_ms[0]:5.2f} / {r.jitter_ms[1]:5.2f} / "
            f"{r.jitter_ms[2]:6.2f} | {r.floor_ms[0]:5.2f} / {r.floor_ms[1]:6.2f} | "
            f"{r.latency_ms[0]:5.2f} / {r.latency_ms[1]:5.2f} "
            f"({r.probes}) | {r.idle_cpu_pct:10.1f} | {r.idle_rss_mb:11.1f} | "
            f"{r.flying_cpu_pct:12.1f} | {r.flying_rss_mb:13.1f} | {r.feed_hz:7.0f} | "
            f"{r.dropped_ticks}"
        )
    print(
        f"targets: p99 jitter < {TARGETS['jitter_p99_ms']:g} ms, p99 latency < "
        f"{TARGETS['latency_p99_ms']:g} ms, idle CPU < {TARGETS['idle_cpu_pct']:g} %, "
        f"RSS < {TARGETS['rss_mb']:g} MB"
    )


def feed_table(tmp: Path, repeats: int, idle_s: float, settle_s: float, window_s: float) -> None:
    """The daemon's CPU per feed shape over ``repeats`` runs: median and spread."""
    world = leg_world(tmp / "leg.yaml")
    idle: list[float] = []
    cpu: list[list[float]] = [[] for _ in FEED_SHAPES]
    sent: list[list[float]] = [[] for _ in FEED_SHAPES]
    dropped = [0 for _ in FEED_SHAPES]
    proximity_idle: list[float] = []
    proximity_cpu: list[float] = []
    for _ in range(repeats):
        bench = Bench(20.0, 10.0, tmp, world=world)
        try:
            idle_cpu, rows = bench.feed_cpu(idle_s, settle_s, window_s)
        finally:
            bench.close()
        idle.append(idle_cpu)
        for k, (c, hz, d) in enumerate(rows):
            cpu[k].append(c)
            sent[k].append(hz)
            dropped[k] += d
        # The MAVLink proximity input: the stub's rangefinder and 360-degree ring, streamed as
        # DISTANCE_SENSOR / OBSTACLE_DISTANCE at 10 Hz, fused as the source "mavlink".
        bench = Bench(20.0, 10.0, tmp, world=world, proximity=PROXIMITY_INPUT)
        try:
            idle_cpu, rows = bench.feed_cpu(idle_s, settle_s, window_s, (NO_FEED,))
            if "mavlink" not in bench.latest()["sources"]:
                raise RuntimeError(f"the stub's proximity was not fused: {bench.latest()}")
        finally:
            bench.close()
        proximity_idle.append(idle_cpu)
        proximity_cpu.append(rows[0][0])
    print(
        f"daemon CPU under obstacle feeds (20 Hz, the stub's sensor at {SENSOR_RANGE_M:g} m; "
        f"{repeats} runs, each idle {idle_s:g} s, then flying {window_s:g} s per shape; "
        "median (least-most), 100 % = one core)"
    )
    header = "feed while flying | daemon CPU % | feed sent /s (reports + scans) | dropped ticks"
    print(header)
    print("-" * len(header))
    for shape, c, hz, d in zip(FEED_SHAPES, cpu, sent, dropped, strict=True):
        print(f"{shape.label:40} | {spread(c):>15} | {float(np.median(hz)):7.0f} | {d}")
    print(f"{'idle on the ground, no feed':40} | {spread(idle):>15} |         |")
    label = "MAVLink proximity in (rangefinder + ring)"
    print(f"{label:40} | {spread(proximity_cpu):>15} |         |")
    print(f"{'idle on the ground, with it':40} | {spread(proximity_idle):>15} |         |")
    print(
        f"targets: {TARGET_FEED.label} < {TARGETS['feed_cpu_pct']:g} %, idle < "
        f"{TARGETS['idle_cpu_pct']:g} %"
    )


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=(__doc__ or "").split("\n\n")[0])
    parser.add_argument("--quick", action="store_true", help="short windows, few probes")
    parser.add_argument(
        "--repeats", type=int, default=3, help="daemon runs of the feed table (default 3)"
    )
    parser.add_argument(
        "--only",
        choices=("loop", "feeds"),
        help="only the per-rate jitter/latency table, or only the feed table",
    )
    args = parser.parse_args(argv)
    if args.repeats < 1:
        parser.error("--repeats must be >= 1")
    idle_s, flying_s, probes = (2.0, 3.0, 15) if args.quick else (15.0, 10.0, 60)
    feed_idle_s, settle_s, window_s = (3.0, 1.0, 3.0) if args.quick else (10.0, 1.0, 8.0)
    with tempfile.TemporaryDirectory(prefix="apf-loop-") as tmp:
        if args.only != "feeds":
            rows = loop_rows(Path(tmp), idle_s, flying_s, probes)
            print_loop(rows, idle_s, flying_s, probes, args.quick)
        if args.only != "loop":
            feed_table(Path(tmp), args.repeats, feed_idle_s, settle_s, window_s)
    return 0


if __name__ == "__main__":
    sys.exit(main())
