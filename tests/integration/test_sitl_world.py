"""The stub's world over real transports: collisions logged, the range sensor on real Zenoh."""

from __future__ import annotations

import json
import threading
import time
import zlib
from pathlib import Path
from typing import Any

import zenoh

from apf_companion.codec.reports import ReportLimits, decode_report
from sitl.autopilot import TYPE_MASK_POSITION_ONLY
from sitl.runner import Sitl, SitlOptions
from tests.helpers import free_tcp_port, free_udp_port, zenoh_config
from tests.integration.test_sitl_mavlink import Client, airborne_guided

WORLD = """\
name: pillar
start: [0.0, 0.0]
goal: [10.0, 0.0]
robot_radius: 0.3
obstacles:
  - {type: sphere, c: [5.0, 0.0], r: 1.0}
  - {type: segment, a: [40.0, -5.0], b: [40.0, 5.0]}
"""
KEY = "apf/vehicle1/obstacles/sitl"


def write_world(tmp_path: Path) -> Path:
    path = tmp_path / "pillar.yaml"
    path.write_text(WORLD)
    return path


def test_collision_logged_and_flagged(tmp_path: Path) -> None:
    """Flying through a pillar: a collision event, collision true in tick lines, and the count."""
    log_path = tmp_path / "run.jsonl"
    port = free_udp_port()
    opts = SitlOptions(
        mavlink_url=f"udpin:127.0.0.1:{port}",
        world=write_world(tmp_path),
        log_path=log_path,
        speedup=4.0,
        ekf_delay_s=0.5,
    )
    sitl = Sitl(opts).start()
    client = Client(port)
    try:
        airborne_guided(client, 3.0)
        client.setpoint(TYPE_MASK_POSITION_ONLY, (10.0, 0.0, -3.0))
        client.wait_position(lambda p: p[0] > 9.5, 10.0)
        assert sitl.truth().collisions == 1
    finally:
        client.close()
        sitl.stop()
    records = [json.loads(line) for line in log_path.read_text().splitlines()]
    events = [r for r in records if "event" in r]
    ticks = [r for r in records if "event" not in r]
    assert [e["event"] for e in events if e["event"].startswith("collision")] == [
        "collision",
        "collision_end",
    ]
    hit = next(e for e in events if e["event"] == "collision")
    assert 3.6 < hit["position"][0] < 4.0 and hit["clearance"] < 0.3
    flagged = [t for t in ticks if t["collision"]]
    assert flagged and all(3.6 < t["position"][0] < 6.4 for t in flagged)
    assert set(ticks[0]) == {"t", "wall", "position", "velocity", "mode", "armed", "collision"}
    assert events[0]["event"] == "start" and events[-1]["event"] == "stop"
    # every line carries the wall clock beside the simulated one, in order (several stubs' logs
    # compare on it), and the simulated clock runs at the asked speed-up against it
    walls = [r["wall"] for r in records]
    assert walls == sorted(walls) and all(abs(w - time.time()) < 600.0 for w in walls)
    sim_s, wall_s = ticks[-1]["t"] - ticks[0]["t"], ticks[-1]["wall"] - ticks[0]["wall"]
    assert wall_s > 0.0 and sim_s / wall_s > 1.0


def test_vehicle_starts_at_world_start(tmp_path: Path) -> None:
    """The first LOCAL_POSITION_NED is the world's start, on the ground."""
    path = tmp_path / "w.yaml"
    path.write_text("name: w\nstart: [2.0, -3.0]\ngoal: [9, 9]\nobstacles: []\n")
    port = free_udp_port()
    sitl = Sitl(
        SitlOptions(mavlink_url=f"udpin:127.0.0.1:{port}", world=path, speedup=4.0, ekf_delay_s=0.2)
    ).start()
    client = Client(port)
    try:
        assert client.position() == (2.0, -3.0, 0.0)
    finally:
        client.close()
        sitl.stop()


class Listener:
    """A Zenoh peer listening on loopback, subscribed to the sensor key."""

    def __init__(self) -> None:
        self.endpoint = f"tcp/127.0.0.1:{free_tcp_port()}"
        self.session = zenoh.open(zenoh_config(listen=[self.endpoint]))
        self.samples: list[tuple[bytes, str, bytes | None]] = []
        self.got = threading.Event()
        self.sub = self.session.declare_subscriber(KEY, self._on)

    def _on(self, sample: Any) -> None:
        attachment = sample.attachment.to_bytes() if sample.attachment is not None else None
        self.samples.append((sample.payload.to_bytes(), str(sample.encoding), attachment))
        self.got.set()

    def close(self) -> None:
        self.sub.undeclare()
        self.session.close()


def run_sensor(tmp_path: Path, listener: Listener, fmt: str) -> Sitl:
    return Sitl(
        SitlOptions(
            mavlink_url=f"udpin:127.0.0.1:{free_udp_port()}",
            world=write_world(tmp_path),
            speedup=2.0,
            sensor_range_m=10.0,
            sensor_rate_hz=10.0,
            sensor_format=fmt,  # type: ignore[arg-type]
            zenoh_connect=(listener.endpoint,),
        )
    ).start()


def test_sensor_publishes_obstacles_in_range(tmp_path: Path) -> None:
    """primitives: JSON reports with the pillar (in range) and not the far wall; a live token."""
    listener = Listener()
    sitl = run_sensor(tmp_path, listener, "primitives")
    try:
        assert listener.got.wait(10.0)
        payload, encoding, _ = listener.samples[-1]
        assert encoding == "application/json"
        report = decode_report(payload, encoding, None, time.time(), ReportLimits())
        assert [p.kind for p in report.obstacles] == ["sphere"]
        tokens = list(listener.session.liveliness().get(KEY, timeout=5.0))
        assert any(str(r.ok.key_expr) == KEY for r in tokens if r.ok is not None)
    finally:
        sitl.stop()
        listener.close()


def test_sensor_binary_cloud(tmp_path: Path) -> None:
    """cloud-binary: octet-stream float32 xyz with JSON metadata in the attachment."""
    listener = Listener()
    sitl = run_sensor(tmp_path, listener, "cloud-binary")
    try:
        assert listener.got.wait(10.0)
        payload, encoding, attachment = listener.samples[-1]
        assert encoding == "application/octet-stream" and attachment is not None
        assert json.loads(attachment)["crc32"] == zlib.crc32(payload)  # the stub sends it
        report = decode_report(payload, encoding, attachment, time.time(), ReportLimits())
        assert report.count > 10 and report.frame == "local_ned"
    finally:
        sitl.stop()
        listener.close()
