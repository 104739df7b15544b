"""The control loop of the `apf-companion run` process: setpoint period jitter, report-to-setpoint
latency, CPU and resident memory, at 20 and 50 Hz.

Everything on loopback, as in the end-to-end tests: a Zenoh router (this process), the SITL stub
(a thread of this process, empty world), and three other processes:

- the daemon, `apf-companion run`, auto mode and arming on;
- a sniffer between the stub and the daemon that relays MAVLink both ways and stamps every
  SET_POSITION_TARGET_LOCAL_NED on arrival (CLOCK_MONOTONIC, shared by all processes), so that
  jitter is what the autopilot would see, not what the daemon believes it sent;
- a feed that publishes 1,000 small reports/s (one sphere 50 m away: work, no replans).

Per rate, two daemon runs. First (status at 10 Hz): the daemon idles with no goal (CPU, RSS),
then flies north towards a goal 200 m away with the feed on (jitter, CPU, RSS). Second (status at
every tick, so that each setpoint has its status): flying the same way with the feed on, probe
reports put an obstacle 1.6 m ahead of the vehicle, 0.8 m to the side; the first setpoint that
reflects a probe is the setpoint of the first tick whose status lists it (the status carries
``setpoints_sent``, and the sniffer numbers the setpoints it relays), and the latency is that
setpoint's arrival minus the probe's publication. Between probes an empty report clears it.
Jitter is |interval between arrivals - 1/rate|; CPU is the daemon's utime + stime over wall time
(100 % = one core); RSS is VmRSS. The machine's own floor is measured in the same window: a bare
process that only sleeps to a deadline at the same rate, whose |interval - 1/rate| says how late
the kernel (or the hypervisor) wakes anything at all.

    .venv/bin/python benchmarks/loop.py [--quick]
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
FEED_RATE_HZ = 1000.0
TARGETS = {"jitter_p99_ms": 5.0, "latency_p99_ms": 20.0, "idle_cpu_pct": 3.0, "rss_mb": 100.0}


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


def feed(endpoint: str, rate_hz: float, run: EventType, stop: EventType, conn: Connection) -> None:
    """Publish small reports at ``rate_hz`` while ``run`` is set; report (sent, seconds) at stop."""
    import zenoh

    payload = json.dumps(
        {"ttl": 5.0, "obstacles": [{"type": "sphere", "c": [0.0, 50.0], "r": 0.5}]}
    ).encode()
    sent, active_s = 0, 0.0
    with zenoh.open(zenoh_config(connect=[endpoint])) as session:
        pub = session.declare_publisher(
            f"apf/{VID}/obstacles/feed",
            encoding=zenoh.Encoding.APPLICATION_JSON,
            congestion_control=zenoh.CongestionControl.DROP,
        )
        conn.send("ready")
        while not stop.is_set():
            if not run.wait(0.1):
                continue
            start, count = time.monotonic(), 0
            while run.is_set() and not stop.is_set():
                for _ in range(10):
                    pub.put(payload)
                count += 10
                ahead_s = count / rate_hz - (time.monotonic() - start)
                if ahead_s > 0:
                    time.sleep(ahead_s)
            sent += count
            active_s += time.monotonic() - start
    conn.send((sent, active_s))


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
    """CPU time and resident memory of one process, from /proc."""

    def __init__(self, pid: int) -> None:
        self.pid = pid
        self.ticks_per_s = os.sysconf("SC_CLK_TCK")

    def cpu_s(self) -> float:
        with open(f"/proc/{self.pid}/stat", encoding="ascii") as f:
            fields = f.read().rsplit(")", 1)[1].split()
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


class Bench:
    """The router, the stub, the sniffer, the feed and the daemon, for one run."""

    def __init__(self, rate_hz: float, status_hz: float, tmp: Path) -> None:
        import zenoh

        self.rate_hz = rate_hz
        self.endpoint = f"tcp/127.0.0.1:{free_tcp_port()}"
        self.session = zenoh.open(zenoh_config(listen=[self.endpoint], mode="router"))
        self._lock = threading.Lock()
        self.status: dict[str, Any] = {}
        self.statuses: list[dict[str, Any]] = []  # every status while ``recording``
        self.recording = False
        self.session.declare_subscriber(f"apf/{VID}/status", self._on_status)
        self.probe = self.session.declare_publisher(
            f"apf/{VID}/obstacles/probe", encoding=zenoh.Encoding.APPLICATION_JSON
        )
        ctx = mp.get_context("spawn")  # fresh interpreters: no forked Zenoh runtime
        self.ctx = ctx
        self.stop = ctx.Event()
        daemon_port = free_udp_port()
        self.sniffer_conn, child = ctx.Pipe()
        self.sniffer = ctx.Process(target=sniff, args=(daemon_port, child, self.stop))
        self.sniffer.start()
        relay_port = self.sniffer_conn.recv()
        self.feed_run = ctx.Event()
        self.feed_conn, feed_child = ctx.Pipe()
        self.feeder = ctx.Process(
            target=feed, args=(self.endpoint, FEED_RATE_HZ, self.feed_run, self.stop, feed_child)
        )
        self.feeder.start()
        self.sitl = Sitl(
            SitlOptions(
                mavlink_url=f"udpout:127.0.0.1:{relay_port}", ekf_delay_s=0.5, max_speed_m_s=5.0
            )
        ).start()
        config = deep_merge(
            base_config(daemon_port, self.endpoint),
            {"control": {"rate_hz": rate_hz}, "status": {"rate_hz": status_hz}},
        )
        path = tmp / f"companion-{rate_hz:g}-{status_hz:g}.yaml"
        path.write_text(yaml.safe_dump(config), encoding="utf-8")
        command = [sys.executable, "-m", "apf_companion", "run", "--config", str(path)]
        self.daemon = subprocess.Popen(
            [*command, "--log-level", "warning"], cwd=REPO, stdout=subprocess.DEVNULL
        )
        self.proc = ProcStat(self.daemon.pid)
        assert self.feed_conn.recv() == "ready"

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
        """Give the goal, wait until the vehicle flies at altitude, start the feed."""
        goal = json.dumps({"position": [200.0, 0.0, -2.0]}).encode()
        self.session.put(f"apf/{VID}/goal", goal)
        self.wait(
            lambda s: (
                s["state"] == "navigating"
                and s["position"][2] < -1.5
                and float(np.linalg.norm(s["velocity"])) > MOVING_M_S
            ),
            "flying north at altitude",
        )
        self.feed_run.set()
        time.sleep(0.5)

    def timing(self, idle_s: float, flying_s: float) -> Row:
        """Idle CPU and RSS; then jitter, CPU and RSS flying with the feed on."""
        self.wait(lambda s: s["state"] == "idle", "idle")
        time.sleep(1.0)
        idle_cpu, idle_rss = self.proc.measure(idle_s)
        self.fly()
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
        self.feed_run.clear()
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
            feed_hz=0.0,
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
        self.feed_run.clear()
        return latencies, misses

    def close(self) -> tuple[int, float]:
        """Stop everything; (reports the feed sent, seconds it was publishing)."""
        self.daemon.terminate()
        self.daemon.wait(15.0)
        self.stop.set()
        sent: tuple[int, float] = self.feed_conn.recv()
        self.feeder.join(10.0)
        self.sniffer.join(10.0)
        self.sitl.stop()
        self.session.close()
        return sent


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=(__doc__ or "").split("\n\n")[0])
    parser.add_argument("--quick", action="store_true", help="short windows, few probes")
    args = parser.parse_args(argv)
    idle_s, flying_s, probes = (2.0, 3.0, 15) if args.quick else (15.0, 10.0, 60)
    rows: list[Row] = []
    with tempfile.TemporaryDirectory(prefix="apf-loop-") as tmp:
        for rate in (20.0, 50.0):
            bench = Bench(rate, 10.0, Path(tmp))
            try:
                row = bench.timing(idle_s, flying_s)
            finally:
                sent, active_s = bench.close()
            row.feed_hz = sent / active_s if active_s else 0.0
            bench = Bench(rate, 1000.0, Path(tmp))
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
    print(
        f"control loop of `apf-companion run` ({'quick' if args.quick else 'full'}: idle "
        f"{idle_s:g} s, flying {flying_s:g} s, {probes} probes per rate)"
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
    return 0


if __name__ == "__main__":
    sys.exit(main())
