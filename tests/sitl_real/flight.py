"""One flight of the daemon against a real ArduCopter SITL, judged by what the autopilot reports.

Topology, all on loopback with free ports: ArduCopter's SERIAL0 sends to a `Relay`, which passes
every datagram on to the daemon's `udpin` port and the daemon's answers back, recording what the
daemon sent (SET_POSITION_TARGET_LOCAL_NED, COMMAND_LONG) and able to black the link out in both
directions. A Zenoh router of the test's own carries a `WorldFeed`: the world's obstacles as JSON
reports, the daemon's only knowledge of them. The daemon runs as a real `apf-companion run`
process (SIGTERM is part of what is tested). The `Observer` (ArduCopter's SERIAL1, TCP
5762 + 10 N) records the autopilot's own LOCAL_POSITION_NED: flights are judged from that.
"""

from __future__ import annotations

import json
import math
import os
import select
import signal
import socket
import subprocess
import sys
import threading
import time
from collections.abc import Iterator, Mapping
from contextlib import contextmanager
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import yaml
import zenoh

from apf_companion.codec.reports import encode_report
from sitl.world import World, load_world
from tests.helpers import free_tcp_port, free_udp_port, zenoh_config
from tests.sitl_real import peers
from tests.sitl_real.observer import Observer, PositionSample

os.environ.setdefault("MAVLINK20", "1")

from pymavlink.dialects.v20 import ardupilotmega as mavlink

REPO = Path(__file__).resolve().parents[2]
VID = "vehicle1"
STARTUP_S = 90.0  # ArduCopter's EKF is ready 10-20 s after start; a loaded machine is slower
FEED_KEY = f"apf/{VID}/obstacles/world"
FEED_RATE_HZ = 5.0
FEED_TTL_S = 1.0


@dataclass(frozen=True)
class Sent:
    """One message the daemon sent the autopilot, as the relay saw it pass."""

    t: float  # our monotonic clock
    name: str  # SET_POSITION_TARGET_LOCAL_NED, COMMAND_LONG, ...
    command: int | None = None  # COMMAND_LONG's MAV_CMD


class Relay:
    """A UDP relay between ArduCopter (which sends to ``port``) and the daemon (``daemon_port``).

    The autopilot's datagrams go on to the daemon from a socket of the relay's own; the daemon's
    answers (pymavlink `udpin` answers whoever last sent to it) come back there and go on to
    the autopilot. While ``blackout`` is set nothing passes either way."""

    def __init__(self, port: int, daemon_port: int) -> None:
        self.port = port
        self.daemon_port = daemon_port
        self.sent: list[Sent] = []
        self.blackout = threading.Event()
        self._lock = threading.Lock()
        self._stop = threading.Event()
        self._vehicle_side = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self._vehicle_side.bind(("127.0.0.1", port))
        self._daemon_side = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self._daemon_side.bind(("127.0.0.1", 0))
        self._vehicle_addr: tuple[str, int] | None = None
        self._parser = mavlink.MAVLink(None)
        self._parser.robust_parsing = True
        self._thread = threading.Thread(target=self._run, name="relay", daemon=True)
        self._thread.start()

    def _run(self) -> None:
        sockets = [self._vehicle_side, self._daemon_side]
        while not self._stop.is_set():
            readable, _, _ = select.select(sockets, [], [], 0.1)
            for sock in readable:
                try:
                    data, addr = sock.recvfrom(65536)
                except OSError:
                    return
                if self.blackout.is_set():
                    continue
                if sock is self._vehicle_side:
                    self._vehicle_addr = addr
                    self._daemon_side.sendto(data, ("127.0.0.1", self.daemon_port))
                elif self._vehicle_addr is not None:
                    self._record(data)
                    self._vehicle_side.sendto(data, self._vehicle_addr)

    def _record(self, data: bytes) -> None:
        now = time.monotonic()
        try:
            messages = self._parser.parse_buffer(data) or []
        except mavlink.MAVError:
            return
        with self._lock:
            for msg in messages:
                name = msg.get_type()
                command = int(msg.command) if name == "COMMAND_LONG" else None
                self.sent.append(Sent(now, name, command))

    def messages(self) -> list[Sent]:
        with self._lock:
            return list(self.sent)

    def close(self) -> None:
        self._stop.set()
        self._thread.join(2.0)
        self._vehicle_side.close()
        self._daemon_side.close()


class WorldFeed:
    """The world's obstacles, published whole as a JSON report at FEED_RATE_HZ on FEED_KEY."""

    def __init__(self, session: zenoh.Session, world: World) -> None:
        self._publisher = session.declare_publisher(FEED_KEY)
        self._primitives = world.primitives
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, name="world-feed", daemon=True)
        self._thread.start()

    def _run(self) -> None:
        while not self._stop.is_set():
            payload = encode_report(self._primitives, "local_ned", time.time(), FEED_TTL_S)
            self._publisher.put(payload, encoding=zenoh.Encoding.APPLICATION_JSON)
            self._stop.wait(1.0 / FEED_RATE_HZ)

    def close(self) -> None:
        self._stop.set()
        self._thread.join(2.0)
        self._publisher.undeclare()


def daemon_config(
    mavlink_port: int, router: str, goal: tuple[float, ...], altitude_m: float
) -> dict[str, Any]:
    """The daemon's config for a real flight: radius 0.5 m, margin 0.5 m (keep-out 1 m), 2 m/s."""
    return {
        "vehicle": {
            "id": VID,
            "mavlink_url": f"udpin:127.0.0.1:{mavlink_port}",
            "auto_mode": True,
            "auto_arm": True,
            "radius_m": 0.5,
            "link_timeout_s": 3.0,
        },
        "zenoh": {"listen": ["tcp/127.0.0.1:0"], "connect": [router]},
        "planner": {"g0": 3.0, "step": 0.2, "goal_tolerance": 0.3},
        "control": {
            "rate_hz": 20,
            "max_speed_m_s": 2.0,
            "max_accel_m_s2": 2.0,
            "safety_margin_m": 0.5,
            "position_timeout_s": 0.5,
        },
        "mission": {"goal": list(goal), "takeoff_altitude_m": altitude_m},
        "status": {"rate_hz": 5},
        "feeds": {"default_ttl_s": FEED_TTL_S},
    }


@dataclass
class RealFlight:
    """A running flight: the autopilot, the relay, the observer, the daemon process."""

    sitl: peers.RunningSitl
    relay: Relay
    observer: Observer
    world: World
    goal: tuple[float, ...]
    altitude_m: float
    config: dict[str, Any]
    process: subprocess.Popen[str] | None = None
    output: list[str] = field(default_factory=list)
    statuses: list[dict[str, Any]] = field(default_factory=list)
    started_m: float = 0.0

    @property
    def keep_out_m(self) -> float:
        return float(self.config["vehicle"]["radius_m"] + self.config["control"]["safety_margin_m"])

    def start_daemon(self, config_path: Path) -> None:
        config_path.write_text(yaml.safe_dump(self.config), encoding="utf-8")
        self.process = subprocess.Popen(
            [sys.executable, "-m", "apf_companion", "run", "--config", str(config_path)],
            cwd=REPO,
            stdout=subprocess.PIPE,
            stderr=subprocess.STDOUT,
            text=True,
        )
        self.started_m = time.monotonic()
        threading.Thread(target=self._collect, daemon=True).start()

    def _collect(self) -> None:
        assert self.process is not None and self.process.stdout is not None
        for line in self.process.stdout:
            self.output.append(line.rstrip("\n"))

    def sigterm(self, timeout_s: float = 15.0) -> int:
        assert self.process is not None
        self.process.send_signal(signal.SIGTERM)
        return self.process.wait(timeout_s)

    def stop(self) -> None:
        if self.process is not None and self.process.poll() is None:
            self.process.send_signal(signal.SIGTERM)
            try:
                self.process.wait(15.0)
            except subprocess.TimeoutExpired:
                self.process.kill()
                self.process.wait(5.0)

    def wait_reached(self, timeout_s: float) -> PositionSample:
        """The first autopilot-reported position within 0.5 m of the goal (horizontally) at
        the take-off altitude."""
        gx, gy = self.goal[0], self.goal[1]

        def there(s: PositionSample) -> bool:
            near = math.hypot(s.position[0] - gx, s.position[1] - gy) < 0.5
            return near and abs(-s.position[2] - self.altitude_m) < 0.5

        return self.observer.wait_for(there, timeout_s, f"the goal {self.goal}")

    def climb_end_m(self, tolerance_m: float) -> float | None:
        """When the autopilot first reported the take-off altitude within ``tolerance_m``."""
        for s in self.observer.since(self.started_m):
            if abs(-s.position[2] - self.altitude_m) <= tolerance_m:
                return s.t
        return None

    def diagnostics(self) -> str:
        texts = [text for _, text in self.observer.statustexts[-15:]]
        return "daemon:\n" + "\n".join(self.output[-30:]) + f"\nautopilot STATUSTEXT: {texts}"


@contextmanager
def real_flight(
    tmp: Path,
    world_path: Path,
    goal: tuple[float, ...],
    altitude_m: float = 3.0,
    speedup: float = 1.0,
    config_extra: Mapping[str, Any] | None = None,
) -> Iterator[RealFlight]:
    """A real ArduCopter on the ground with the world's feed and the relay up, its EKF ready
    (LOCAL_POSITION_NED on the observer's link); the daemon is started by the caller
    (`RealFlight.start_daemon`) so that it may change the config first."""
    binary = peers.arducopter()
    world = load_world(world_path)
    router = f"tcp/127.0.0.1:{free_tcp_port()}"
    session = zenoh.open(zenoh_config(listen=[router], mode="router"))
    sitl = peers.start_arducopter(binary, tmp / "arducopter", speedup=speedup)
    relay_port = int(sitl.companion_url.rsplit(":", 1)[1])
    daemon_port = free_udp_port()
    relay = Relay(relay_port, daemon_port)
    observer = Observer(sitl.observer_url, target_system=sitl.system_id)
    feed = WorldFeed(session, world)
    statuses: list[dict[str, Any]] = []
    subscriber = session.declare_subscriber(
        f"apf/{VID}/status", lambda sample: statuses.append(json.loads(sample.payload.to_bytes()))
    )
    config = daemon_config(daemon_port, router, goal, altitude_m)
    for key, value in (config_extra or {}).items():
        config[key] = {**config.get(key, {}), **value}
    flight = RealFlight(sitl, relay, observer, world, goal, altitude_m, config, statuses=statuses)
    try:
        observer.wait_for(lambda s: True, STARTUP_S, "its first LOCAL_POSITION_NED")
        yield flight
    finally:
        flight.stop()
        subscriber.undeclare()
        feed.close()
        observer.close()
        relay.close()
        sitl.stop()
        session.close()


@dataclass(frozen=True)
class FlightMetrics:
    """A flight as the vehicle reported it: from the end of the climb to the goal."""

    reached: bool
    time_to_goal_s: float  # from the first horizontal motion after the climb
    path_length_m: float  # horizontal
    min_clearance_m: float  # vehicle centre to the nearest obstacle surface
    peak_speed_m_s: float  # horizontal
    max_intrusion_m: float  # deepest point inside the keep-out (radius + margin), 0 if none
    collided: bool  # came closer than the radius


def flight_metrics(
    times_s: np.ndarray,
    positions: np.ndarray,
    world: World,
    goal: tuple[float, ...],
    keep_out_m: float,
    radius_m: float,
    velocities: np.ndarray,
    tolerance_m: float = 0.5,
) -> FlightMetrics:
    """Metrics of a flight from its (N,) times, (N, 3) local NED positions and velocities (the
    autopilot's reports, or the stub's truth), taken after the climb."""
    xy = positions[:, :2]
    steps = np.linalg.norm(np.diff(xy, axis=0), axis=1)
    speeds = np.linalg.norm(velocities[:, :2], axis=1)
    to_goal = np.linalg.norm(xy - np.asarray(goal[:2]), axis=1)
    at_goal = np.nonzero(to_goal < tolerance_m)[0]
    moving = np.nonzero(np.linalg.norm(xy - xy[0], axis=1) > 0.2)[0]
    t0 = times_s[moving[0]] if moving.size else times_s[0]
    end = int(at_goal[0]) if at_goal.size else len(times_s) - 1
    clearances = np.array([world.clearance(tuple(p)) for p in positions[: end + 1]])
    min_clearance = float(clearances.min()) if clearances.size else math.inf
    return FlightMetrics(
        reached=bool(at_goal.size),
        time_to_goal_s=float(times_s[end] - t0) if at_goal.size else math.inf,
        path_length_m=float(steps[:end].sum()),
        min_clearance_m=min_clearance,
        peak_speed_m_s=float(np.max(speeds[: end + 1])),
        max_intrusion_m=max(0.0, keep_out_m - min_clearance),
        collided=min_clearance < radius_m,
    )


def samples_after(
    samples: list[PositionSample], t: float
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(times, positions, velocities) of the samples from ``t`` on."""
    kept = [s for s in samples if s.t >= t]
    return (
        np.array([s.t for s in kept], dtype=np.float64),
        np.array([s.position for s in kept], dtype=np.float64).reshape(-1, 3),
        np.array([s.velocity for s in kept], dtype=np.float64).reshape(-1, 3),
    )
