"""One flight of the daemon against a real autopilot SITL (ArduCopter or PX4), judged by what the
autopilot itself reports.

`real_flight` owns one flight's parts, all on loopback with free ports: the autopilot
(`peers.start_arducopter` / `peers.start_px4`), the `Observer` on its second link (ArduCopter's
SERIAL1, PX4's GCS link) recording its own LOCAL_POSITION_NED (flights are judged from that), a
Zenoh router of the test's own, the `WorldFeed` (the world's obstacles as reports, the daemon's
only knowledge of them: the whole world, or what a range sensor would see from the position the
autopilot reports), optionally a `Relay` on the companion link that records what the daemon sent
and can black the link out, and the daemon, started by the test (in a thread, or as an
`apf-companion run` process when signals are the point) with `tests/e2e/rig.py`'s `Rig`, of which
`Flight` is the real-autopilot kind. `flight_metrics` turns the samples into the figures of the
fidelity table.

Per autopilot: PX4's parameters are set with its own `px4-param` client once its estimator is up
(`set_px4_params`), and its HEARTBEAT custom_mode is decoded by `px4_mode`. Both autopilots put
the local origin where the vehicle boots: a world's `start` must be [0, 0] (`resolve_world`).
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
import threading
import time
from collections.abc import Callable, Iterator, Mapping
from contextlib import ExitStack, contextmanager
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Literal

import numpy as np
import yaml
import zenoh

from apf_companion.daemon import Daemon
from apf_companion.service import Decision
from sitl.kinematics import VehicleState
from sitl.sensor import Scan, SensorParams, ZenohSensor, sense
from sitl.world import World, load_world
from tests.e2e.rig import REPO, VID, Rig, StatusLog, base_config, deep_merge
from tests.helpers import free_tcp_port, free_udp_port, zenoh_config
from tests.sitl_real import peers
from tests.sitl_real.observer import Observer, PositionSample

os.environ.setdefault("MAVLINK20", "1")

from pymavlink.dialects.v20 import ardupilotmega as mavlink  # MAVLINK20 set before the import

Autopilot = Literal["arducopter", "px4"]
WORLDS = Path(__file__).parent / "worlds"
STARTUP_S = 90.0  # estimator ready: ArduCopter 10-20 s, PX4 a few seconds; loaded CI slower
FEED_KEY = f"apf/{VID}/obstacles/world"
FEED_RATE_HZ = 10.0
FEED_TTL_S = 1.0
SENSOR_RANGE_M = 10.0  # the range-limited feed: what a range sensor on the vehicle would see
AIRBORNE_BELOW_M = 0.5  # a sample this close below the take-off altitude (or higher) is airborne
MOVING_M = 0.2  # the flight's clock starts once the vehicle is this far from where it climbed
# The config file's planner (g0 1 m, step 0.1 m): the path closest to the obstacles, where PX4's
# lag is felt most; and the world feed required (a silent feed holds the vehicle).
CLOSE_PASS: dict[str, Any] = {
    "planner": {"g0": 1.0, "step": 0.1},
    "feeds": {"sources": {"world": {"policy": "required", "ttl_s": FEED_TTL_S}}},
}


# --- the companion link --------------------------------------------------------------------------


@dataclass(frozen=True)
class Sent:
    """One message the daemon sent the autopilot, as the relay saw it pass."""

    t: float  # our monotonic clock
    name: str  # SET_POSITION_TARGET_LOCAL_NED, COMMAND_LONG, ...
    command: int | None = None  # COMMAND_LONG's MAV_CMD


class Relay:
    """A UDP relay between the autopilot (which sends to ``port``: ArduCopter's SERIAL0, PX4's
    onboard link on 14540 + N) and the daemon (``daemon_port``).

    The autopilot's datagrams go on to the daemon from a socket of the relay's own; the daemon's
    answers (pymavlink `udpin` answers whoever last sent to it) come back there and go on to
    the port the autopilot sends from (PX4's 14580 + N). What the daemon sent is recorded. While
    ``blackout`` is set nothing passes either way (the link dying)."""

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


# --- the obstacle feed ---------------------------------------------------------------------------


class WorldFeed:
    """The world's obstacles as primitive reports on FEED_KEY at FEED_RATE_HZ, from a Zenoh
    session of the feed's own with a liveliness token (as the stub's sensor). With ``range_m``
    only those within range of ``position()`` (what the vehicle reports: the observer's latest
    LOCAL_POSITION_NED, or the stub's truth; nothing is sent while it is None); without, the
    whole world."""

    def __init__(
        self,
        world: World,
        router_endpoint: str,
        range_m: float | None = None,
        position: Callable[[], tuple[float, float, float] | None] | None = None,
    ) -> None:
        if range_m is not None and position is None:
            raise ValueError("a range-limited WorldFeed needs the vehicle's position")
        self.world = world
        self.range_m = range_m
        self.position = position
        self._sensor = ZenohSensor(FEED_KEY, "primitives", ("tcp/127.0.0.1:0",), (router_endpoint,))
        self._rng = np.random.default_rng(0)
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, name="world-feed", daemon=True)
        self._thread.start()

    def _scan(self) -> Scan | None:
        if self.range_m is None or self.position is None:
            return Scan("local_ned", self.world.primitives, None)
        position = self.position()
        if position is None:
            return None
        state = VehicleState(position=position, on_ground=False)
        return sense(self.world, state, SensorParams(range_m=self.range_m), self._rng)

    def _run(self) -> None:
        while not self._stop.wait(1.0 / FEED_RATE_HZ):
            scan = self._scan()
            if scan is not None:
                self._sensor.publish(scan, time.time(), FEED_TTL_S)

    def close(self) -> None:
        self._stop.set()
        self._thread.join(2.0)
        self._sensor.close()


# --- the daemon's config -------------------------------------------------------------------------


def daemon_config(
    mavlink_port: int,
    router_endpoint: str,
    goal: tuple[float, ...],
    altitude_m: float,
    system_id: int = 1,
) -> dict[str, Any]:
    """The rig's config (tests/e2e/rig.py) made a real vehicle's: radius 0.5 m, margin 0.5 m
    (keep-out 1 m), 2 m/s, 2 m/s^2, link timeout 3 s, planner g0 3 m; the daemon shares the
    autopilot's system id (ArduCopter 1, PX4 N + 1) and listens (`udpin`) on ``mavlink_port``."""
    return deep_merge(
        base_config(mavlink_port, router_endpoint),
        {
            "vehicle": {
                "system_id": system_id,
                "target_system": system_id,
                "radius_m": 0.5,
                "link_timeout_s": 3.0,
            },
            "planner": {"g0": 3.0},
            "control": {"max_speed_m_s": 2.0, "max_accel_m_s2": 2.0, "safety_margin_m": 0.5},
            "mission": {"goal": list(goal), "takeoff_altitude_m": altitude_m},
            "status": {"rate_hz": 5},
        },
    )


# --- the figures of a flight ---------------------------------------------------------------------


@dataclass(frozen=True)
class FlightMetrics:
    """A flight as the vehicle reported it (the fidelity table's figures)."""

    reached: bool
    time_to_goal_s: float  # from the first horizontal motion after the climb to the goal
    path_length_m: float  # horizontal, over the same stretch
    min_clearance_m: float  # vehicle centre to the nearest obstacle surface, up to the goal
    peak_speed_m_s: float  # horizontal, after the climb, up to the goal
    max_intrusion_m: float  # deepest point inside the keep-out (radius + margin), 0 if none
    collided: bool  # came closer than the radius


def flight_metrics(
    samples: list[PositionSample],
    world: World,
    goal: tuple[float, ...],
    altitude_m: float,
    radius_m: float,
    keep_out_m: float,
    tolerance_m: float = 0.5,
) -> FlightMetrics:
    """The figures of a flight from its samples (the autopilot's reports, or the stub's truth
    by `stub_samples`). The climb ends at the first sample within AIRBORNE_BELOW_M of the
    take-off altitude; the goal is reached at the first sample after it within ``tolerance_m``
    (horizontally); clearance counts every sample up to the goal, the climb's too."""
    start = next(
        (i for i, s in enumerate(samples) if -s.position[2] > altitude_m - AIRBORNE_BELOW_M),
        len(samples),
    )
    arrival = next(
        (
            i
            for i in range(start, len(samples))
            if math.dist(samples[i].position[:2], goal[:2]) <= tolerance_m
        ),
        None,
    )
    flown = samples[: len(samples) if arrival is None else arrival + 1]
    stretch = flown[start:]
    moved = [s for s in stretch if math.dist(s.position[:2], stretch[0].position[:2]) > MOVING_M]
    t0 = (moved or stretch)[0].t if stretch else math.inf
    clearances = [world.clearance(s.position) for s in flown]
    min_clearance = min(clearances, default=math.inf)
    return FlightMetrics(
        reached=arrival is not None,
        time_to_goal_s=math.inf if arrival is None else samples[arrival].t - t0,
        path_length_m=sum(
            math.dist(a.position[:2], b.position[:2]) for a, b in itertools.pairwise(stretch)
        ),
        min_clearance_m=min_clearance,
        peak_speed_m_s=max((math.hypot(*s.velocity[:2]) for s in stretch), default=0.0),
        max_intrusion_m=max(0.0, keep_out_m - min_clearance),
        collided=min_clearance < radius_m,
    )


def stub_samples(log_path: Path) -> list[PositionSample]:
    """The stub's truth from its JSON-lines log (its ticks, not its events), as samples."""
    samples = []
    for line in log_path.read_text(encoding="utf-8").splitlines():
        entry = json.loads(line) if line.strip() else {}
        if "position" in entry and "event" not in entry:
            samples.append(
                PositionSample(entry["t"], tuple(entry["position"]), tuple(entry["velocity"]))
            )
    return samples


# --- PX4's own pieces ----------------------------------------------------------------------------

# What a vehicle flown by a companion without RC needs (README, "Real autopilots"): offboard
# loss holds where it is (COM_OBL_RC_ACT 5, Hold) instead of the default Position mode.
PX4_PARAMS: dict[str, float] = {"COM_OBL_RC_ACT": 5}
PX4_MAIN_OFFBOARD = 6
PX4_MAIN_AUTO, PX4_SUB_LOITER = 4, 3


def px4_mode(custom_mode: int) -> tuple[int, int]:
    """(main mode, sub mode) of a PX4 HEARTBEAT custom_mode (px4_custom_mode.h)."""
    return (custom_mode >> 16) & 0xFF, (custom_mode >> 24) & 0xFF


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


# --- the flight ----------------------------------------------------------------------------------


def resolve_world(name: str | Path) -> tuple[Path, tuple[float, float]]:
    """A world file (a path, a name in tests/sitl_real/worlds or config/scenarios) and its goal.
    Its start must be [0, 0]: where the autopilot boots is its local origin."""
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
    assert [float(v) for v in doc["start"][:2]] == [0.0, 0.0], (
        f"{path}: the autopilot starts at [0, 0]"
    )
    return path, (float(doc["goal"][0]), float(doc["goal"][1]))


class Flight(Rig):
    """A flight on a real autopilot: the rig's router, status log, config and daemon (thread or
    process), with the real SITL in place of the stub (so the rig's stub-log methods do not
    apply), its observer, the world, the goal and the optional relay."""

    sitl: peers.RunningSitl  # the real autopilot in the place of the rig's stub

    def __init__(
        self,
        tmp: Path,
        autopilot: Autopilot,
        sitl: peers.RunningSitl,
        session: zenoh.Session,
        router_endpoint: str,
        mavlink_port: int,
        config: dict[str, Any],
        status: StatusLog,
        observer: Observer,
        world: World,
        goal: tuple[float, float],
        altitude_m: float,
        relay: Relay | None,
    ) -> None:
        super().__init__(tmp, sitl, session, router_endpoint, mavlink_port, config, status)
        self.autopilot = autopilot
        self.observer = observer
        self.world = world
        self.goal = goal
        self.altitude_m = altitude_m
        self.relay = relay
        self.started_m = time.monotonic()  # when the daemon was started

    @property
    def radius_m(self) -> float:
        return float(self.config["vehicle"]["radius_m"])

    @property
    def keep_out_m(self) -> float:
        return self.radius_m + float(self.config["control"]["safety_margin_m"])

    def start_daemon_thread(
        self,
        extra: Mapping[str, Any] | None = None,
        on_tick: Callable[[Daemon, Decision], None] | None = None,
    ) -> Daemon:
        self.started_m = time.monotonic()
        return super().start_daemon_thread(extra, on_tick)

    def start_daemon_process(
        self,
        extra: Mapping[str, Any] | None = None,
        env: Mapping[str, str] | None = None,
        watchdog_usec: int | None = None,
    ) -> subprocess.Popen[str]:
        self.started_m = time.monotonic()
        return super().start_daemon_process(extra, env, watchdog_usec)

    def sigterm_daemon(self, timeout_s: float = 15.0) -> int:
        """SIGTERM to the daemon process; its exit code."""
        assert self.process is not None
        self.process.send_signal(signal.SIGTERM)
        return self.wait_process(timeout_s)

    def wait_airborne(self, timeout_s: float = 60.0) -> PositionSample:
        return self.observer.wait_for(
            lambda s: -s.position[2] > self.altitude_m - 0.3, timeout_s, "the take-off altitude"
        )

    def wait_goal(self, timeout_s: float, tolerance_m: float = 0.5) -> PositionSample:
        """The first reported position within ``tolerance_m`` of the goal (horizontally) at the
        take-off altitude (within 0.5 m)."""
        return self.observer.wait_for(
            lambda s: (
                math.dist(s.position[:2], self.goal) <= tolerance_m
                and abs(-s.position[2] - self.altitude_m) < 0.5
            ),
            timeout_s,
            f"the goal {self.goal}",
        )

    def metrics(self, since: float | None = None) -> FlightMetrics:
        """The figures of the reported samples from ``since`` (default: the daemon's start)."""
        samples = self.observer.since(self.started_m if since is None else since)
        return flight_metrics(
            samples, self.world, self.goal, self.altitude_m, self.radius_m, self.keep_out_m
        )

    def diagnostics(self) -> str:
        """What to print when a flight fails: the daemon's last status and output, the
        autopilot's last STATUSTEXT."""
        texts = [text for _, text in self.observer.statustexts[-15:]]
        output = "\n".join(self.process_output[-30:])
        return (
            f"daemon status {self.status.latest()}\ndaemon output:\n{output}\n"
            f"autopilot STATUSTEXT: {texts}"
        )


def _start_sitl(autopilot: Autopilot, tmp: Path) -> peers.RunningSitl:
    if autopilot == "arducopter":
        return peers.start_arducopter(peers.arducopter(), tmp / "arducopter")
    return peers.start_px4(peers.px4(), tmp / "px4")


@contextmanager
def real_flight(
    tmp: Path,
    autopilot: Autopilot,
    world: str | Path,
    altitude_m: float = 3.0,
    relay: bool = False,
    feed_range_m: float | None = None,
    config_extra: Mapping[str, Any] | None = None,
) -> Iterator[Flight]:
    """The autopilot on the ground, its estimator streaming a position (and PX4's parameters
    set), the router and the world's feed up (range-limited with ``feed_range_m``), the relay
    with ``relay``; the daemon's config is `daemon_config` with ``config_extra`` merged in. The
    daemon is the test's to start; everything is stopped on exit."""
    world_path, goal = resolve_world(world)
    the_world = load_world(world_path)
    with ExitStack() as stack:
        router_endpoint = f"tcp/127.0.0.1:{free_tcp_port()}"
        session = zenoh.open(zenoh_config(listen=[router_endpoint], mode="router"))
        stack.callback(session.close)
        status = StatusLog()
        subscriber = session.declare_subscriber(f"apf/{VID}/status", status.add)
        stack.callback(subscriber.undeclare)
        sitl = _start_sitl(autopilot, tmp)
        stack.callback(sitl.stop)
        companion_port = int(sitl.companion_url.rsplit(":", 1)[1])
        the_relay = None
        daemon_port = companion_port
        if relay:
            daemon_port = free_udp_port()
            the_relay = Relay(companion_port, daemon_port)
            stack.callback(the_relay.close)
        observer = Observer(sitl.observer_url, target_system=sitl.system_id)
        stack.callback(observer.close)
        observer.wait_for(lambda s: True, STARTUP_S, "its first LOCAL_POSITION_NED")
        if autopilot == "px4":
            set_px4_params(sitl, PX4_PARAMS)

        def reported() -> tuple[float, float, float] | None:
            sample = observer.latest()
            return None if sample is None else sample.position

        feed = WorldFeed(the_world, router_endpoint, feed_range_m, reported)
        stack.callback(feed.close)
        config = deep_merge(
            daemon_config(daemon_port, router_endpoint, goal, altitude_m, sitl.system_id),
            config_extra or {},
        )
        flight = Flight(
            tmp,
            autopilot,
            sitl,
            session,
            router_endpoint,
            daemon_port,
            config,
            status,
            observer,
            the_world,
            goal,
            altitude_m,
            the_relay,
        )
        stack.callback(flight.stop_daemon)
        try:
            yield flight
        finally:
            with (tmp / "samples.json").open("w", encoding="utf-8") as out:
                json.dump([(s.t, s.position, s.velocity) for s in observer.since(0.0)], out)
