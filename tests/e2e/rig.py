"""The end-to-end rig: the SITL stub, a Zenoh router for the test, and the daemon, on loopback.

Topology (all explicit ``tcp/127.0.0.1:<free port>`` endpoints, multicast scouting off): the test
opens a Zenoh *router* on a free port; the stub's sensor and the daemon connect to it as peers, so
every sample between them is routed whatever the order in which they start. The stub sends
MAVLink to the daemon's ``udpin`` port (a free UDP port). The daemon runs either in a thread of the
test process (`Rig.start_daemon_thread`) or as a real `apf-companion run` subprocess
(`Rig.start_daemon_process`), where signals and exit codes are the point.
"""

from __future__ import annotations

import copy
import json
import os
import signal
import subprocess
import sys
import threading
import time
from collections.abc import Callable, Iterator, Mapping
from contextlib import contextmanager
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

import yaml
import zenoh

from apf_companion.config import parse_config
from apf_companion.daemon import Daemon
from sitl.runner import Sitl, SitlOptions
from tests.helpers import free_tcp_port, free_udp_port, zenoh_config

REPO = Path(__file__).resolve().parents[2]
SCENARIOS = REPO / "config" / "scenarios"
VID = "vehicle1"
TIMEOUT_S = 60.0  # generous: a flight of a few metres takes seconds


def deep_merge(base: dict[str, Any], extra: Mapping[str, Any]) -> dict[str, Any]:
    """``base`` with ``extra`` merged in, section by section (a new dict)."""
    out = copy.deepcopy(base)
    for key, value in extra.items():
        if isinstance(value, Mapping) and isinstance(out.get(key), dict):
            out[key] = deep_merge(out[key], value)
        else:
            out[key] = copy.deepcopy(value)
    return out


@dataclass
class StatusLog:
    """Every status message the daemon published, in order (thread-safe)."""

    messages: list[dict[str, Any]] = field(default_factory=list)
    lock: threading.Lock = field(default_factory=threading.Lock)
    event: threading.Event = field(default_factory=threading.Event)

    def add(self, sample: zenoh.Sample) -> None:
        message = json.loads(sample.payload.to_bytes())
        with self.lock:
            self.messages.append(message)
        self.event.set()

    def latest(self) -> dict[str, Any] | None:
        with self.lock:
            return self.messages[-1] if self.messages else None

    def all(self) -> list[dict[str, Any]]:
        with self.lock:
            return list(self.messages)


@dataclass
class Rig:
    """One vehicle's end-to-end set-up; see the module docstring."""

    tmp: Path
    sitl: Sitl
    session: zenoh.Session
    router_endpoint: str
    mavlink_port: int
    config: dict[str, Any]
    status: StatusLog
    daemon: Daemon | None = None
    daemon_thread: threading.Thread | None = None
    process: subprocess.Popen[str] | None = None
    sitl_options: SitlOptions | None = None

    # --- the daemon -------------------------------------------------------------------------

    def write_config(self, extra: Mapping[str, Any] | None = None) -> Path:
        path = self.tmp / "companion.yaml"
        path.write_text(yaml.safe_dump(deep_merge(self.config, extra or {})), encoding="utf-8")
        return path

    def start_daemon_thread(self, extra: Mapping[str, Any] | None = None) -> Daemon:
        config = parse_config(deep_merge(self.config, extra or {}))
        daemon = Daemon(config)
        errors: list[BaseException] = []

        def run() -> None:
            try:
                daemon.run()
            except BaseException as exc:
                errors.append(exc)
                raise

        self.daemon = daemon
        self.daemon_thread = threading.Thread(target=run, name="daemon", daemon=True)
        self.daemon_thread.start()
        assert daemon.ready.wait(10.0), f"daemon did not come up: {errors}"
        return daemon

    def start_daemon_process(
        self, extra: Mapping[str, Any] | None = None, env: Mapping[str, str] | None = None
    ) -> subprocess.Popen[str]:
        path = self.write_config(extra)
        self.process = subprocess.Popen(
            [sys.executable, "-m", "apf_companion", "run", "--config", str(path)],
            cwd=REPO,
            env={**os.environ, **(env or {})},
            stdout=subprocess.PIPE,
            stderr=subprocess.STDOUT,
            text=True,
        )
        return self.process

    def stop_daemon(self) -> None:
        if self.daemon is not None:
            self.daemon.stop_event.set()
            if self.daemon_thread is not None:
                self.daemon_thread.join(15.0)
            self.daemon = None
        if self.process is not None and self.process.poll() is None:
            self.process.send_signal(signal.SIGTERM)
            try:
                self.process.wait(15.0)
            except subprocess.TimeoutExpired:
                self.process.kill()
                self.process.wait(5.0)

    # --- the stub -----------------------------------------------------------------------------

    def restart_sitl(self, down_s: float) -> None:
        """Kill the stub, keep it down for ``down_s``, start a new one (the autopilot reboots)."""
        assert self.sitl_options is not None
        self.sitl.stop()
        time.sleep(down_s)
        self.sitl = Sitl(self.sitl_options).start()

    def sitl_log(self) -> list[dict[str, Any]]:
        assert self.sitl_options is not None and self.sitl_options.log_path is not None
        lines = self.sitl_options.log_path.read_text(encoding="utf-8").splitlines()
        return [json.loads(line) for line in lines if line.strip()]

    # --- Zenoh, as the operator and as a feed --------------------------------------------------

    def put(self, key: str, payload: bytes, encoding: str = "application/json") -> None:
        self.session.put(key, payload, encoding=zenoh.Encoding(encoding))

    def publish_goal(self, goal: Mapping[str, Any]) -> None:
        self.put(f"apf/{VID}/goal", json.dumps(goal).encode())

    def wait_status(
        self, predicate: Callable[[dict[str, Any]], bool], what: str, timeout_s: float = TIMEOUT_S
    ) -> dict[str, Any]:
        """The first status (from now on) that satisfies ``predicate``."""
        deadline = time.monotonic() + timeout_s
        while True:
            latest = self.status.latest()
            if latest is not None and predicate(latest):
                return latest
            remaining = deadline - time.monotonic()
            if remaining <= 0:
                raise AssertionError(f"timed out waiting for {what}; last status: {latest}")
            self.status.event.clear()
            self.status.event.wait(min(remaining, 0.5))

    def wait_state(self, state: str, timeout_s: float = TIMEOUT_S) -> dict[str, Any]:
        return self.wait_status(lambda s: s["state"] == state, f"state {state}", timeout_s)


def base_config(mavlink_port: int, router_endpoint: str) -> dict[str, Any]:
    """A daemon config for the rig: everything on loopback, auto mode and arming on."""
    return {
        "vehicle": {
            "id": VID,
            "mavlink_url": f"udpin:127.0.0.1:{mavlink_port}",
            "auto_mode": True,
            "auto_arm": True,
            "radius_m": 0.3,
            "link_timeout_s": 1.5,
        },
        # A peer must listen too, or the router leaves peer-to-peer traffic to a direct link
        # that cannot form (seen with zenoh 1.x): loopback, port picked by the OS.
        "zenoh": {"listen": ["tcp/127.0.0.1:0"], "connect": [router_endpoint]},
        "planner": {"g0": 2.0, "step": 0.2, "goal_tolerance": 0.3},
        "control": {
            "rate_hz": 20,
            "max_speed_m_s": 3.0,
            "max_accel_m_s2": 3.0,
            "safety_margin_m": 0.3,
            "position_timeout_s": 0.5,
        },
        "mission": {"takeoff_altitude_m": 2.0},
        "status": {"rate_hz": 10},
        "feeds": {"default_ttl_s": 1.0},
    }


@contextmanager
def rig(
    tmp: Path,
    world: str | Path | None = None,
    flavor: str = "ardupilot",
    sitl_extra: Mapping[str, Any] | None = None,
) -> Iterator[Rig]:
    """A stub (with ``world`` and its range sensor), a router for the test, a config to start
    the daemon with; everything closed on exit."""
    router_endpoint = f"tcp/127.0.0.1:{free_tcp_port()}"
    mavlink_port = free_udp_port()
    session = zenoh.open(zenoh_config(listen=[router_endpoint], mode="router"))
    status = StatusLog()
    subscriber = session.declare_subscriber(f"apf/{VID}/status", status.add)
    world_path = SCENARIOS / f"{world}.yaml" if isinstance(world, str) else world
    options = SitlOptions(
        mavlink_url=f"udpout:127.0.0.1:{mavlink_port}",
        flavor="px4" if flavor == "px4" else "ardupilot",
        world=world_path,
        sensor_range_m=8.0 if world_path is not None else None,
        zenoh_connect=(router_endpoint,) if world_path is not None else (),
        zenoh_listen=("tcp/127.0.0.1:0",) if world_path is not None else (),
        log_path=tmp / "sitl.jsonl",
        ekf_delay_s=0.5,
        max_speed_m_s=5.0,
    )
    options = replace(options, **dict(sitl_extra or {}))
    sitl = Sitl(options).start()
    the_rig = Rig(
        tmp=tmp,
        sitl=sitl,
        session=session,
        router_endpoint=router_endpoint,
        mavlink_port=mavlink_port,
        config=base_config(mavlink_port, router_endpoint),
        status=status,
        sitl_options=options,
    )
    try:
        yield the_rig
    finally:
        the_rig.stop_daemon()
        the_rig.sitl.stop()
        subscriber.undeclare()
        session.close()
