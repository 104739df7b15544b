"""Obstacle-report ingest over Zenoh on loopback: reports/s decoded, validated and fused, and the
CPU it costs the service process.

A second process publishes (small JSON reports, JSON clouds of 1,000 points, binary clouds of
10,000 points) to this process, which runs the real `ZenohLink` and `Fusion` the way the daemon
does: wait for the link's wake-up, drain, `Fusion.ingest` every report, and take a snapshot at the
control rate (20 Hz), which is where the obstacle index is rebuilt. CPU is this process's CPU
time (all its threads, Zenoh's included) over wall time: 100 % is one core.

    .venv/bin/python benchmarks/zenoh_ingest.py [--quick]
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from apf_companion.codec.reports import encode_cloud, encode_report
from apf_companion.config import FeedsConfig, ZenohConfig
from apf_companion.fusion import Fusion
from apf_companion.geometry import Primitive
from apf_companion.links.zenoh import ZenohLink
from tests.helpers import free_tcp_port

VID = "bench"
SOURCES = 100  # small reports rotate over this many sources
SNAPSHOT_PERIOD_S = 0.05  # the control rate, 20 Hz


# --- the publishing process --------------------------------------------------------------------


def small_payloads(count: int) -> list[tuple[str, bytes, bytes | None]]:
    t0 = time.time()
    out: list[tuple[str, bytes, bytes | None]] = []
    for i in range(count):
        prims = [
            Primitive("sphere", np.array([[i % 50, 1.0, -2.0]]), 0.5),
            Primitive("point", np.array([[3.0, i % 7, -2.0]])),
            Primitive("segment", np.array([[4.0, 4.0], [4.0, 7.0]]), 0.2),
        ]
        out.append((f"s{i % SOURCES}", encode_report(prims, stamp=t0 + i * 1e-6, ttl=60.0), None))
    return out


def publish(kind: str, endpoint: str, count: int, rate_hz: float) -> None:
    import zenoh

    conf = zenoh.Config()
    conf.insert_json5("mode", '"peer"')
    conf.insert_json5("connect/endpoints", json.dumps([endpoint]))
    conf.insert_json5("listen/endpoints", "[]")
    conf.insert_json5("scouting/multicast/enabled", "false")
    rng = np.random.default_rng(0)
    with zenoh.open(conf) as session:
        block = zenoh.CongestionControl.BLOCK
        pubs: dict[str, zenoh.Publisher] = {}

        def pub_for(source: str, encoding: str) -> zenoh.Publisher:
            if source not in pubs:
                pubs[source] = session.declare_publisher(
                    f"apf/{VID}/obstacles/{source}",
                    encoding=zenoh.Encoding(encoding),
                    congestion_control=block,
                )
            return pubs[source]

        if kind == "small":
            items = small_payloads(count)
            encoding = "application/json"
        elif kind == "cloud1k":
            t0 = time.time()
            cloud = rng.uniform(-20, 20, size=(1000, 3))
            # 50 sources, each always sending its one payload: equal stamps are in order
            report = encode_report([Primitive("cloud", cloud)], stamp=t0, ttl=60.0)
            items = [(f"c{j}", report, None) for j in range(50)]
            encoding = "application/json"
        else:
            cloud = rng.uniform(-20, 20, size=(10_000, 3))
            items = []
            encoding = "application/octet-stream"
        done = session.declare_publisher(f"apf/{VID}/goal", congestion_control=block)
        first = pub_for(items[0][0] if items else "lidar", encoding)
        deadline = time.monotonic() + 10
        while not getattr(first.matching_status, "matching", False):
            if time.monotonic() > deadline:
                raise SystemExit("no subscriber")
            time.sleep(0.01)
        period = 1.0 / rate_hz if rate_hz > 0 else 0.0
        start = time.monotonic()
        attachment: bytes | None
        for i in range(count):
            if kind == "binary10k":
                payload, attachment = encode_cloud(cloud, stamp=time.time(), ttl=60.0)
                source = "lidar"
            else:
                source, payload, attachment = items[i % len(items)]
            pub_for(source, encoding).put(payload, attachment=attachment)
            if period:
                # sleep only when a millisecond or more ahead: finer sleeps overshoot
                sleep = start + (i + 1) * period - time.monotonic()
                if sleep > 1e-3:
                    time.sleep(sleep)
        done.put(json.dumps({"cancel": True}).encode())
        time.sleep(0.2)


# --- the service process -----------------------------------------------------------------------


@dataclass
class Result:
    name: str
    sent: int
    fused: int
    superseded: int
    rejected: int
    wall_s: float
    cpu_s: float
    snapshot_cpu_s: float

    @property
    def rate(self) -> float:
        return self.fused / self.wall_s

    def row(self) -> str:
        cpu = 100 * self.cpu_s / self.wall_s
        snap = 100 * self.snapshot_cpu_s / self.wall_s
        # CPU per fused report outside the snapshot (callbacks of superseded samples included)
        per_report_us = 1e6 * (self.cpu_s - self.snapshot_cpu_s) / max(self.fused, 1)
        return (
            f"| {self.name} | {self.sent} | {self.fused} | {self.superseded} | {self.rejected} "
            f"| {self.rate:,.0f} | {cpu:.1f} % | {snap:.1f} % | {per_report_us:,.0f} |"
        )


def run_in_process(count: int) -> Result:
    """Decode, validate and fuse small reports with no Zenoh in between: the code's own cost."""
    items = small_payloads(count)
    fusion = Fusion(FeedsConfig(max_sources=256), 1.0)
    wall0, cpu0 = time.perf_counter(), time.process_time()
    now = time.time()
    fused = sum(fusion.ingest(s, p, "application/json", a, now) for s, p, a in items)
    wall, cpu = time.perf_counter() - wall0, time.process_time() - cpu0
    return Result(
        "small JSON, in process (no Zenoh, no snapshot)", count, fused, 0, 0, wall, cpu, 0.0
    )


def run(name: str, kind: str, count: int, rate_hz: float) -> Result:
    endpoint = f"tcp/127.0.0.1:{free_tcp_port()}"
    feeds = FeedsConfig(max_sources=256)
    fusion = Fusion(feeds, 1.0)
    with ZenohLink(ZenohConfig(listen=(endpoint,)), VID, max_sources=256) as link:
        proc = subprocess.Popen(
            [sys.executable, __file__, "--publish", kind, "--connect", endpoint,
             "--count", str(count), "--rate", str(rate_hz)]
        )  # fmt: skip
        fused = superseded = 0
        snapshot_cpu = 0.0
        started = False
        wall0 = cpu0 = 0.0
        last_snapshot = 0.0
        finished = False
        deadline = time.monotonic() + 300
        while not finished and time.monotonic() < deadline:
            link.wakeup.wait(0.1)
            inbound = link.drain()
            if inbound.reports and not started:
                started = True
                wall0, cpu0 = time.perf_counter(), time.process_time()
            now = time.time()
            for r in inbound.reports:
                if fusion.ingest(r.source, r.payload, r.encoding, r.attachment, now, r.shared):
                    fused += 1
            superseded += inbound.dropped.get("reports_superseded", 0)
            if inbound.goals:
                finished = True
            if started and time.perf_counter() - last_snapshot >= SNAPSHOT_PERIOD_S:
                last_snapshot = time.perf_counter()
                c = time.process_time()
                fusion.snapshot(time.time())
                snapshot_cpu += time.process_time() - c
        wall, cpu = time.perf_counter() - wall0, time.process_time() - cpu0
        proc.wait(timeout=30)
    rejected = fusion.snapshot(time.time()).rejected_reports
    return Result(name, count, fused, superseded, rejected, wall, cpu, snapshot_cpu)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="fewer reports, shorter runs")
    parser.add_argument("--publish", help=argparse.SUPPRESS)
    parser.add_argument("--connect", help=argparse.SUPPRESS)
    parser.add_argument("--count", type=int, help=argparse.SUPPRESS)
    parser.add_argument("--rate", type=float, default=0.0, help=argparse.SUPPRESS)
    args = parser.parse_args(argv)
    if args.publish:
        publish(args.publish, args.connect, args.count, args.rate)
        return 0
    scale = 0.2 if args.quick else 1.0
    runs = [
        ("small JSON (3 primitives), max rate", "small", int(100_000 * scale), 0.0),
        ("small JSON (3 primitives), 20,000/s", "small", int(100_000 * scale), 20_000.0),
        ("JSON cloud 1,000 points, max rate", "cloud1k", int(2_000 * scale), 0.0),
        ("binary cloud 10,000 points, max rate", "binary10k", int(1_000 * scale), 0.0),
        ("binary cloud 10,000 points, 20 Hz", "binary10k", int(200 * scale), 20.0),
    ]
    print("| run | sent | fused | superseded | rejected | fused/s | CPU | snapshot | us/report |")
    print("|---|---:|---:|---:|---:|---:|---:|---:|---:|")
    print(run_in_process(int(50_000 * scale)).row(), flush=True)
    for name, kind, count, rate in runs:
        print(run(name, kind, count, rate).row(), flush=True)
    print(
        "CPU: this process (link callbacks + decode + fusion + 20 Hz snapshots) / wall, "
        "100 % = one core; snapshot: the part spent rebuilding the obstacle index; superseded: "
        "replaced by a newer report of the same source before the loop drained it (latest-wins)."
    )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
