"""The daemon flying the real PX4 SITL, judged by PX4's own LOCAL_POSITION_NED.

`Px4Flight` owns one flight's parts, all on loopback: PX4 with its SIH quad (`peers.start_px4`,
parameters set with its own `px4-param` client), the observer on PX4's GCS link, a Zenoh router
for the test, the world's obstacle feed (what a range sensor on the vehicle would report, from the
position PX4 reports: the daemon learns the obstacles only from it), optionally a UDP relay on
the companion link that can cut it, and the daemon (in a thread, or as an `apf-companion run`
process for the signal tests). `FlightRecord.summary` turns the observer's samples into the
figures of the fidelity table.

PX4's local frame has its origin where the vehicle boots (the EKF's origin); a world's `start`
must be the origin, [0, 0], so that the world's frame is PX4's.
"""

from __future__ import annotations

import itertools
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
from collections.abc import Callable, Iterator, Mapping
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import yaml
import zenoh

from apf_companion.config import parse_config
from apf_companion.daemon import Daemon
from sitl.kinematics import VehicleState
from sitl.sensor import SensorParams, ZenohSensor, sense
from sitl.world import World, load_world
from tests.e2e.rig import REPO, StatusLog, deep_merge
from tests.helpers import free_tcp_port, free_udp_port, zenoh_config
from tests.sitl_real import peers
from tests.sitl_real.observer import Observer, PositionSample

VID = "vehicle1"
WORLDS = Path(__file__).parent / "worlds"
STARTUP_S = 90.0
SENSOR_RANGE_M = 10.0
SENSOR_RATE_HZ = 10.0
# What a vehicle flown by a companion without RC needs (README, "Real autopilots"): offboard
# loss holds where it is (COM_OBL_RC_ACT 5, Hold) instead of the default Position mode.
PX4_PARAMS: dict[str, float] = {"COM_OBL_RC_ACT": 5}
PX4_MAIN_OFFBOARD = 6
PX4_MAIN_AUTO, PX4_SUB_LOITER = 4, 3


def px4_mode(custom_mode: int) -> tuple[int, int]:
    """(main mode, sub mode) of a PX4 HEARTBEAT custom_mode (px4_custom_mode.h)."""
    return (custom_mode >> 16) & 0xFF, (custom_mode >> 24) & 0xFF


def daemon_config(
    companion_url: str, system_id: int, router_endpoint: str, goal: list[float], altitude_m: float
) -> dict[str, Any]:
    """The daemon's config for a PX4: the config file's defaults (radius 0.5 m, margin 0.5 m,
    2 m/s, 2 m/s^2, the planner's), auto mode and arming on, the world feed required."""
    return {
        "vehicle": {
            "id": VID,
            "mavlink_url": companion_url,
            "system_id": system_id,
            "target_system": system_id,
            "auto_mode": True,
            "auto_arm": True,
            "radius_m": 0.5,
        },
        "zenoh": {"listen": ["tcp/127.0.0.1:0"], "connect": [router_endpoint]},
        # the config file's planner (g0 1 m, step 0.1 m): the path closest to the obstacles,
        # where PX4's lag is felt most
        "planner": {"g0": 1.0, "step": 0.1, "goal_tolerance": 0.3},
        "control": {"safety_margin_m": 0.5, "max_speed_m_s": 2.0, "max_accel_m_s2": 2.0},
        "mission": {"goal": goal, "takeoff_altitude_m": altitude_m},
        "status": {"rate_hz": 5},
        "feeds": {"sources": {"world": {"policy": "required", "ttl_s": 1.0}}},
    }


class WorldFeed:
    """The world's obstacles within sensor range of where the vehicle says it is (``position``:
    PX4's LOCAL_POSITION_NED from the observer, or the stub's truth), published as reports on
    ``apf/<vid>/obstacles/world`` (a feed with a liveliness token, as the stub's own sensor)."""

    def __init__(
        self,
        world: World,
        position: Callable[[], tuple[float, float, float] | None],
        router_endpoint: str,
    ) -> None:
        self.world = world
        self.position = position
        self._sensor = ZenohSensor(
            f"apf/{VID}/obstacles/world", "primitives", ("tcp/127.0.0.1:0",), (router_endpoint,)
        )
        self._params = SensorParams(range_m=SENSOR_RANGE_M)
        self._rng = np.random.default_rng(0)
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, name="world-feed", daemon=True)
        self._thread.start()

    def _run(self) -> None:
        while not self._stop.wait(1.0 / SENSOR_RATE_HZ):
            position = self.position()
            if position is None:
                continue
            state = VehicleState(position=position, on_ground=False)
            self._sensor.publish(
                sense(self.world, state, self._params, self._rng), time.time(), 1.0
            )

    def close(self) -> None:
        self._stop.set()
        self._thread.join(2.0)
        self._sensor.close()


class UdpRelay:
    """A relay on the companion link, PX4 <-> daemon, that can be cut (the link dying).

    PX4's onboard link sends to 14540 + N, where the relay listens; the relay forwards to the
    daemon's own port and sends the daemon's answers on to PX4's port 14580 + N.
    """

    def __init__(self, px4_listen_port: int, relay_port: int) -> None:
        self.daemon_port = free_udp_port()
        self._px4 = ("127.0.0.1", px4_listen_port)
        self._daemon = ("127.0.0.1", self.daemon_port)
        self._from_px4 = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self._from_px4.bind(("127.0.0.1", relay_port))
        self._to_daemon = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self._to_daemon.bind(("127.0.0.1", 0))
        self.cut = threading.Event()
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, name="relay", daemon=True)
        self._thread.start()

    def _run(self) -> None:
        socks = [self._from_px4, self._to_daemon]
        while not self._stop.is_set():
            ready, _, _ = select.select(socks, [], [], 0.1)
            for sock in ready:
                data, _ = sock.recvfrom(65535)
                if self.cut.is_set():
                    continue
                if sock is self._from_px4:
                    self._to_daemon.sendto(data, self._daemon)
                else:
                    self._from_px4.sendto(data, self._px4)

    def close(self) -> None:
        self._stop.set()
        self._thread.join(2.0)
        self._from_px4.close()
        self._to_daemon.close()


@dataclass(frozen=True)
class FlightSummary:
    """The fidelity table's figures of one flight (what PX4 reported)."""

    reached: bool
    time_to_goal_s: float  # from the first sample at the take-off altitude to the goal
    path_length_m: float  # horizontal, over the same stretch
    min_clearance_m: float  # vehicle centre to the nearest surface, whole flight
    peak_speed_m_s: float  # horizontal
    max_intrusion_m: float  # deepest into radius + margin (0: never inside)
    collided: bool


def summarise(
    samples: list[PositionSample],
    world: World,
    goal: tuple[float, float],
    altitude_m: float,
    keep_out_m: float,
    tolerance_m: float = 0.5,
) -> FlightSummary:
    """The figures of a flight from PX4's own samples."""
    airborne = [s for s in samples if -s.position[2] > altitude_m - 0.5]
    clearances = [world.clearance(s.position) for s in samples]
    min_clearance = min(clearances) if clearances else math.inf
    start = airborne[0] if airborne else None
    arrival = next((s for s in airborne if math.dist(s.position[:2], goal) <= tolerance_m), None)
    stretch = [s for s in airborne if arrival is None or s.t <= arrival.t]
    length = sum(math.dist(a.position[:2], b.position[:2]) for a, b in itertools.pairwise(stretch))
    peak = max((math.hypot(s.velocity[0], s.velocity[1]) for s in samples), default=0.0)
    return FlightSummary(
        reached=arrival is not None,
        time_to_goal_s=(arrival.t - start.t) if (arrival and start) else math.inf,
        path_length_m=length,
        min_clearance_m=min_clearance,
        peak_speed_m_s=peak,
        max_intrusion_m=max(0.0, keep_out_m - min_clearance),
        collided=min_clearance < world.robot_radius_m,
    )


@dataclass
class Px4Flight:
    """One flight's parts; see the module docstring."""

    sitl: peers.RunningSitl
    observer: Observer
    world: World
    goal: tuple[float, float]
    altitude_m: float
    router: zenoh.Session
    router_endpoint: str
    status: StatusLog
    feed: WorldFeed | None
    config: dict[str, Any]
    tmp: Path
    relay: UdpRelay | None = None
    daemon: Daemon | None = None
    daemon_thread: threading.Thread | None = None
    process: subprocess.Popen[str] | None = None

    @property
    def keep_out_m(self) -> float:
        return float(self.config["vehicle"]["radius_m"] + self.config["control"]["safety_margin_m"])

    def start_daemon_thread(self, extra: Mapping[str, Any] | None = None) -> Daemon:
        daemon = Daemon(parse_config(deep_merge(self.config, extra or {})))
        self.daemon = daemon
        self.daemon_thread = threading.Thread(target=daemon.run, name="daemon", daemon=True)
        self.daemon_thread.start()
        assert daemon.ready.wait(15.0), "the daemon did not come up"
        return daemon

    def start_daemon_process(self, extra: Mapping[str, Any] | None = None) -> None:
        path = self.tmp / "companion.yaml"
        path.write_text(yaml.safe_dump(deep_merge(self.config, extra or {})), encoding="utf-8")
        command = [sys.executable, "-m", "apf_companion", "run", "--config", str(path)]
        log = (self.tmp / "daemon.log").open("w", encoding="utf-8")
        self.process = subprocess.Popen(
            command, cwd=REPO, stdout=log, stderr=subprocess.STDOUT, text=True, env=os.environ
        )

    def sigterm_daemon(self, timeout_s: float = 15.0) -> int:
        assert self.process is not None
        self.process.send_signal(signal.SIGTERM)
        return self.process.wait(timeout_s)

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

    def wait_airborne(self, timeout_s: float = 60.0) -> PositionSample:
        return self.observer.wait_for(
            lambda s: -s.position[2] > self.altitude_m - 0.3, timeout_s, "the take-off altitude"
        )

    def wait_goal(self, timeout_s: float = 90.0, tolerance_m: float = 0.5) -> PositionSample:
        return self.observer.wait_for(
            lambda s: (
                math.dist(s.position[:2], self.goal) <= tolerance_m
                and abs(-s.position[2] - self.altitude_m) < 0.5
            ),
            timeout_s,
            f"the goal {self.goal}",
        )

    def mode(self) -> tuple[int, int]:
        return px4_mode(self.observer.wait_heartbeat().custom_mode)

    def summary(self, since: float = 0.0) -> FlightSummary:
        return summarise(
            self.observer.since(since), self.world, self.goal, self.altitude_m, self.keep_out_m
        )

    def describe(self) -> str:
        """What to print when a flight fails: the daemon's last status, PX4's last words."""
        texts = [text for _, text in self.observer.statustexts[-8:]]
        return f"status {self.status.latest()}; PX4 STATUSTEXT {texts}"


def resolve_world(name: str) -> tuple[Path, tuple[float, float]]:
    """A world file (a path, a name in tests/sitl_real/worlds or config/scenarios) and its goal."""
    path = Path(name)
    for candidate in (
        path,
        WORLDS / f"{name}.yaml",
        REPO / "config" / "scenarios" / f"{name}.yaml",
    ):
        if candidate.is_file():
            path = candidate
            break
    doc = yaml.safe_load(path.read_text(encoding="utf-8"))
    assert [float(v) for v in doc["start"][:2]] == [0.0, 0.0], f"{path}: PX4 starts at [0, 0]"
    return path, (float(doc["goal"][0]), float(doc["goal"][1]))


def set_px4_params(sitl: peers.RunningSitl, params: Mapping[str, float]) -> None:
    """Set parameters with PX4's own client (`px4-param --instance N set`), on the running
    instance."""
    client = sitl.workdir / "bin" / "px4-param"
    for name, value in params.items():
        subprocess.run(
            [str(client), "--instance", str(sitl.instance), "set", name, str(value)],
            cwd=sitl.workdir,
            check=True,
            capture_output=True,
            timeout=20,
        )


@contextmanager
def px4_flight(
    tmp: Path,
    world_name: str,
    altitude_m: float = 3.0,
    relay: bool = False,
    speed_factor: float = 1.0,
    params: Mapping[str, float] | None = None,
    feed: bool = True,
) -> Iterator[Px4Flight]:
    """PX4 up and ready (its estimator streaming a position), the feed (unless ``feed`` is
    False: the caller brings its own on ``router``) and the router running; the daemon is the
    test's to start."""
    world_path, goal = resolve_world(world_name)
    world = load_world(world_path)
    sitl = peers.start_px4(peers.px4(), tmp / "px4", speed_factor=speed_factor)
    parts: list[Any] = []
    try:
        observer = Observer(sitl.observer_url, target_system=sitl.system_id)
        parts.append(observer)
        observer.wait_for(lambda s: True, STARTUP_S, "LOCAL_POSITION_NED")
        set_px4_params(sitl, {**PX4_PARAMS, **(params or {})})
        router_endpoint = f"tcp/127.0.0.1:{free_tcp_port()}"
        router = zenoh.open(zenoh_config(listen=[router_endpoint], mode="router"))
        parts.append(router)
        status = StatusLog()
        subscriber = router.declare_subscriber(f"apf/{VID}/status", status.add)

        def reported() -> tuple[float, float, float] | None:
            sample = observer.latest()
            return None if sample is None else sample.position

        world_feed = WorldFeed(world, reported, router_endpoint) if feed else None
        if world_feed is not None:
            parts.append(world_feed)
        the_relay = None
        companion_url = sitl.companion_url
        if relay:
            the_relay = UdpRelay(14580 + sitl.instance, 14540 + sitl.instance)
            parts.append(the_relay)
            companion_url = f"udpin:127.0.0.1:{the_relay.daemon_port}"
        config = daemon_config(
            companion_url, sitl.system_id, router_endpoint, list(goal), altitude_m
        )
        flight = Px4Flight(
            sitl,
            observer,
            world,
            goal,
            altitude_m,
            router,
            router_endpoint,
            status,
            feed,
            config,
            tmp,
            the_relay,
        )
        try:
            yield flight
        finally:
            flight.stop_daemon()
            subscriber.undeclare()
            with (tmp / "px4-samples.json").open("w", encoding="utf-8") as out:
                json.dump([(s.t, s.position, s.velocity) for s in observer.since(0.0)], out)
    finally:
        for part in reversed(parts):
            part.close()
        sitl.stop()
