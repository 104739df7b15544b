"""The soak: the full stack flying back and forth for minutes, with the resources it uses over time.

The SITL stub (in this process) flies a world of two posts and a long wall; the daemon is a real
`apf-companion run` subprocess at 50 Hz (the end-to-end rig of `tests/e2e/rig.py`); a second
process is the feed: the posts as a JSON report at 100 Hz and the wall as a 10,000-point binary
cloud at 10 Hz. The daemon flies between two waypoints 8 m apart, again and again.

Between the stub and the daemon sits a UDP relay that stamps every SET_POSITION_TARGET_LOCAL_NED
on arrival: the loop jitter is the spread of those periods around 1 / rate (it includes the
relay's own scheduling, so it is an upper bound on the daemon's). Every 10 s the daemon's resident
memory (/proc/<pid>/status VmRSS) and CPU time (/proc/<pid>/stat utime + stime) are sampled, and
its status gives ``dropped_ticks``. Targets: no dropped ticks, resident memory growth under 2 MB
over 30 minutes (the growth after a one-minute warm-up, extrapolated by a straight-line fit).

    .venv/bin/python benchmarks/soak.py --minutes N [--cloud-points P]
"""

from __future__ import annotations

import argparse
import json
import math
import os
import select
import socket
import struct
import subprocess
import sys
import tempfile
import threading
import time
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import yaml

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

RATE_HZ = 50
REPORT_HZ = 100.0
CLOUD_HZ = 10.0
CLOUD_POINTS = 10_000
WAYPOINTS = ([8.0, 0.0], [0.0, 0.0])
POSTS = (
    {"type": "sphere", "c": [3.0, 2.2], "r": 0.5},
    {"type": "sphere", "c": [5.5, -2.2], "r": 0.5},
)
WALL_Y_M = 4.0  # the cloud's wall runs along x at this y, from x = -2 to 10, 0 to 4 m high
SAMPLE_PERIOD_S = 10.0
WARM_UP_S = 60.0
SET_POSITION_TARGET_LOCAL_NED = 84
MAVLINK2_MAGIC = 0xFD
TARGET_RSS_GROWTH_MB_PER_30_MIN = 2.0


def wall_cloud(points: int = CLOUD_POINTS) -> np.ndarray:
    """About ``points`` points on a vertical wall (points / 20 along x by 20 up), local NED."""
    xs = np.linspace(-2.0, 10.0, max(points // 20, 1))
    zs = np.linspace(-4.0, 0.0, 20)
    gx, gz = np.meshgrid(xs, zs)
    return np.stack([gx.ravel(), np.full(gx.size, WALL_Y_M), gz.ravel()], axis=1)


def world_yaml() -> dict[str, Any]:
    """The stub's world: the posts and the wall as the feed reports them (for collisions)."""
    wall = {"type": "segment", "a": [-2.0, WALL_Y_M], "b": [10.0, WALL_Y_M]}
    return {
        "name": "soak",
        "start": [0.0, 0.0],
        "goal": WAYPOINTS[0],
        "robot_radius": 0.3,
        "obstacles": [*POSTS, wall],
    }


# --- the feed process ------------------------------------------------------------------------


def run_feed(endpoint: str, vid: str, cloud_points: int) -> int:
    """The feed: posts at REPORT_HZ, the wall cloud at CLOUD_HZ (none with no points), until
    stdin closes."""
    import zenoh

    from apf_companion.codec.reports import encode_cloud
    from tests.helpers import zenoh_config

    cloud = wall_cloud(cloud_points)
    stop = threading.Event()

    def watch_stdin() -> None:
        sys.stdin.read()
        stop.set()

    threading.Thread(target=watch_stdin, daemon=True).start()
    drop = zenoh.CongestionControl.DROP
    with zenoh.open(zenoh_config(listen=["tcp/127.0.0.1:0"], connect=[endpoint])) as session:
        posts = session.declare_publisher(
            f"apf/{vid}/obstacles/posts",
            encoding=zenoh.Encoding.APPLICATION_JSON,
            congestion_control=drop,
        )
        lidar = session.declare_publisher(
            f"apf/{vid}/obstacles/lidar",
            encoding=zenoh.Encoding.APPLICATION_OCTET_STREAM,
            congestion_control=drop,
        )
        period = 1.0 / REPORT_HZ
        every = round(REPORT_HZ / CLOUD_HZ)
        sent = 0
        deadline = time.monotonic()
        while not stop.is_set():
            now = time.time()
            posts.put(json.dumps({"stamp": now, "ttl": 0.5, "obstacles": list(POSTS)}))
            if cloud_points and sent % every == 0:
                payload, attachment = encode_cloud(cloud, stamp=now, ttl=0.5)
                lidar.put(payload, attachment=attachment)
            sent += 1
            deadline += period
            pause = deadline - time.monotonic()
            if pause > 0:
                stop.wait(pause)
            else:
                deadline = time.monotonic()
    print(json.dumps({"reports": sent, "clouds": (sent + every - 1) // every}), flush=True)
    return 0


# --- the relay between the stub and the daemon -------------------------------------------------


class SetpointRelay:
    """UDP both ways between the stub (which sends to ``port``) and the daemon's ``udpin`` port;
    the arrival time of every SET_POSITION_TARGET_LOCAL_NED from the daemon is kept."""

    def __init__(self, daemon_port: int) -> None:
        self.stub_side = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.stub_side.bind(("127.0.0.1", 0))
        self.port = int(self.stub_side.getsockname()[1])
        self.daemon_side = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.daemon_side.bind(("127.0.0.1", 0))
        self.daemon_addr = ("127.0.0.1", daemon_port)
        self.stub_addr: tuple[str, int] | None = None
        self.arrivals: list[float] = []
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, name="relay", daemon=True)

    def start(self) -> SetpointRelay:
        self._thread.start()
        return self

    def _run(self) -> None:
        sockets = [self.stub_side, self.daemon_side]
        while not self._stop.is_set():
            ready, _, _ = select.select(sockets, [], [], 0.2)
            for sock in ready:
                data, addr = sock.recvfrom(65535)
                if sock is self.stub_side:
                    self.stub_addr = addr
                    self.daemon_side.sendto(data, self.daemon_addr)
                    continue
                now = time.monotonic()
                if self.stub_addr is not None:
                    self.stub_side.sendto(data, self.stub_addr)
                if len(data) >= 10 and data[0] == MAVLINK2_MAGIC:
                    msgid = struct.unpack_from("<I", data[7:10] + b"\0")[0]
                    if msgid == SET_POSITION_TARGET_LOCAL_NED:
                        self.arrivals.append(now)

    def stop(self) -> None:
        self._stop.set()
        self._thread.join(2.0)
        self.stub_side.close()
        self.daemon_side.close()


# --- /proc ---------------------------------------------------------------------------------


def rss_kb(pid: int) -> int:
    """Resident memory of ``pid`` (VmRSS), kB."""
    for line in Path(f"/proc/{pid}/status").read_text().splitlines():
        if line.startswith("VmRSS:"):
            return int(line.split()[1])
    raise RuntimeError(f"no VmRSS for pid {pid}")


def cpu_s(pid: int) -> float:
    """User + system CPU time of ``pid`` so far, s."""
    stat = Path(f"/proc/{pid}/stat").read_text()
    fields = stat[stat.rindex(")") + 2 :].split()
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")


@dataclass
class Sample:
    t_s: float
    rss_kb: int
    cpu_s: float
    dropped_ticks: int
    legs: int


@dataclass
class SoakResult:
    minutes: float
    cloud_points: int
    samples: list[Sample] = field(default_factory=list)
    periods_s: np.ndarray = field(default_factory=lambda: np.zeros(0))
    legs: int = 0
    collisions: int = 0
    last_status: dict[str, Any] = field(default_factory=dict)
    feed_cpu_s: float = math.nan


def percentiles_ms(values: np.ndarray) -> str:
    if not len(values):
        return "none"
    p50, p99 = np.percentile(values, [50, 99])
    return f"p50 {p50 * 1e3:.2f} ms, p99 {p99 * 1e3:.2f} ms, max {values.max() * 1e3:.2f} ms"


def soak(minutes: float, out: Path, cloud_points: int = CLOUD_POINTS) -> SoakResult:
    """Fly the soak for ``minutes``; sample the daemon every SAMPLE_PERIOD_S."""
    from tests.e2e.rig import VID, rig
    from tests.helpers import free_udp_port

    world_path = out / "soak.yaml"
    world_path.write_text(yaml.safe_dump(world_yaml()), encoding="utf-8")
    result = SoakResult(minutes, cloud_points)
    daemon_port = free_udp_port()
    relay = SetpointRelay(daemon_port).start()
    stub = {"mavlink_url": f"udpout:127.0.0.1:{relay.port}", "sensor_range_m": None}
    try:
        with rig(out, world_path, sitl_extra=stub) as r:
            r.mavlink_port = daemon_port
            r.config["vehicle"]["mavlink_url"] = f"udpin:127.0.0.1:{daemon_port}"
            feed = subprocess.Popen(
                [
                    *(sys.executable, __file__, "--feed", r.router_endpoint, "--vid", VID),
                    *("--cloud-points", str(cloud_points)),
                ],
                stdin=subprocess.PIPE,
                stdout=subprocess.PIPE,
                text=True,
            )
            try:
                _fly(r, result, minutes)
                result.feed_cpu_s = cpu_s(feed.pid)
            finally:
                assert feed.stdin is not None
                feed.stdin.close()
                feed.wait(10.0)
            result.collisions = r.sitl.truth().collisions
    finally:
        relay.stop()
    arrivals = np.asarray(relay.arrivals)
    warm = arrivals[arrivals > arrivals[0] + WARM_UP_S] if len(arrivals) else arrivals
    result.periods_s = np.diff(warm)
    return result


def _fly(r: Any, result: SoakResult, minutes: float) -> None:
    process = r.start_daemon_process(
        {
            "control": {"rate_hz": RATE_HZ},
            "feeds": {"default_ttl_s": 1.0},
        }
    )
    pid = process.pid
    r.wait_state("idle", 60.0)
    started = time.monotonic()
    end = started + minutes * 60.0
    next_sample = started
    legs = 0
    goal_index = 0
    r.publish_goal({"position": WAYPOINTS[goal_index]})
    while time.monotonic() < end:
        if process.poll() is not None:
            raise RuntimeError(f"the daemon exited with {process.returncode}")
        status = r.status.latest() or {}
        goal = status.get("goal") or []
        at = WAYPOINTS[goal_index]
        if status.get("state") == "reached" and goal[:2] == at:
            legs += 1
            goal_index = 1 - goal_index
            r.publish_goal({"position": WAYPOINTS[goal_index]})
            r.wait_status(lambda s, g=WAYPOINTS[goal_index]: (s.get("goal") or [])[:2] == g, "goal")
        now = time.monotonic()
        if now >= next_sample:
            result.samples.append(
                Sample(now - started, rss_kb(pid), cpu_s(pid), status.get("dropped_ticks", 0), legs)
            )
            next_sample += SAMPLE_PERIOD_S
        time.sleep(0.05)
    result.legs = legs
    result.last_status = r.status.latest() or {}


def report(result: SoakResult) -> tuple[str, bool]:
    """The table over time and the figures against the targets."""
    lines = [
        f"soak: {result.minutes:g} min at {RATE_HZ} Hz, feed {REPORT_HZ:g} Hz JSON + "
        f"{CLOUD_HZ:g} Hz {result.cloud_points}-point binary cloud",
        f"{'t s':>6} {'RSS MB':>8} {'CPU % (interval)':>17} {'dropped ticks':>14} {'legs':>5}",
    ]
    previous: Sample | None = None
    for s in result.samples:
        cpu = (
            100.0 * (s.cpu_s - previous.cpu_s) / (s.t_s - previous.t_s)
            if previous is not None and s.t_s > previous.t_s
            else math.nan
        )
        lines.append(
            f"{s.t_s:>6.0f} {s.rss_kb / 1024:>8.2f} {cpu:>17.1f} {s.dropped_ticks:>14} {s.legs:>5}"
        )
        previous = s
    period = 1.0 / RATE_HZ
    deviation = np.abs(result.periods_s - period)
    extra = int(np.sum(result.periods_s < 0.5 * period))
    lines.append(
        f"setpoint period after warm-up ({len(result.periods_s)} periods): |period - "
        f"{period * 1e3:.0f} ms| {percentiles_ms(deviation)}; {extra} shorter than half a period"
    )
    late = [s for s in result.samples if s.t_s >= WARM_UP_S]
    growth_30 = math.nan
    if len(late) >= 2:
        t = np.array([s.t_s for s in late])
        rss = np.array([s.rss_kb for s in late]) / 1024.0
        slope_mb_s = float(np.polyfit(t, rss, 1)[0])
        growth_30 = slope_mb_s * 1800.0
        lines.append(
            f"RSS after warm-up: {rss[0]:.2f} -> {rss[-1]:.2f} MB over {t[-1] - t[0]:.0f} s "
            f"(fit {slope_mb_s * 60 * 1024:.1f} kB/min, {growth_30:.2f} MB per 30 min)"
        )
    total = result.samples[-1] if result.samples else None
    if total is not None and total.t_s > 0:
        lines.append(
            f"daemon CPU overall {100.0 * (total.cpu_s - result.samples[0].cpu_s) / total.t_s:.1f}"
            f" % of one core; feed process {result.feed_cpu_s:.1f} s CPU"
        )
    status = result.last_status
    dropped = int(status.get("dropped_ticks", -1))
    lines.append(
        f"legs flown {result.legs}, collisions {result.collisions}, dropped ticks {dropped}, "
        f"rejected reports {status.get('rejected_reports')}, dropped samples "
        f"{status.get('dropped')}, obstacle count {status.get('obstacle_count')}"
    )
    ok = dropped == 0 and result.collisions == 0 and growth_30 < TARGET_RSS_GROWTH_MB_PER_30_MIN
    lines.append(
        f"targets: no dropped ticks: {'met' if dropped == 0 else 'MISSED'}; RSS growth < 2 MB "
        f"per 30 min: {'met' if growth_30 < 2.0 else 'MISSED'}; collisions 0: "
        f"{'met' if result.collisions == 0 else 'MISSED'}"
    )
    return "\n".join(lines), ok


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--minutes", type=float, default=3.0, help="soak length (3)")
    parser.add_argument(
        "--cloud-points", type=int, default=CLOUD_POINTS, help="points in the cloud (10000)"
    )
    parser.add_argument("--feed", metavar="ENDPOINT", help=argparse.SUPPRESS)
    parser.add_argument("--vid", default="vehicle1", help=argparse.SUPPRESS)
    args = parser.parse_args(argv)
    if args.feed:
        return run_feed(args.feed, args.vid, args.cloud_points)
    if args.minutes * 60.0 <= WARM_UP_S + 2 * SAMPLE_PERIOD_S:
        parser.error(f"--minutes: more than {(WARM_UP_S + 2 * SAMPLE_PERIOD_S) / 60:g} needed")
    with tempfile.TemporaryDirectory(prefix="apf-soak-") as tmp:
        text, ok = report(soak(args.minutes, Path(tmp), args.cloud_points))
    print(text)
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
