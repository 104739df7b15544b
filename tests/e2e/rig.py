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
import socket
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

from apf_companion.codec.obstacles import primitive_to_dict
from apf_companion.config import parse_config
from apf_companion.daemon import Daemon
from apf_companion.geometry import Primitive
from apf_companion.service import Decision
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


class NotifySocket:
    """A unix datagram socket bound to a path, listening as systemd does on ``NOTIFY_SOCKET``;
    every datagram's ``KEY=VALUE`` lines are kept in order of arrival, with when they came."""

    def __init__(self, directory: Path) -> None:
        # A short path: unix socket addresses are limited to 107 bytes.
        self.path = str(directory / "notify.sock")
        self._sock = socket.socket(socket.AF_UNIX, socket.SOCK_DGRAM)
        self._sock.bind(self.path)
        self._sock.settimeout(0.2)
        self._lines: list[str] = []
        self._arrivals: list[tuple[float, str]] = []  # (monotonic s, line)
        self._lock = threading.Lock()
        self._closed = threading.Event()
        self._thread = threading.Thread(target=self._receive, name="notify", daemon=True)
        self._thread.start()

    def _receive(self) -> None:
        while not self._closed.is_set():
            try:
                data = self._sock.recv(4096)
            except TimeoutError:
                continue
            except OSError:
                return
            at = time.monotonic()
            with self._lock:
                lines = data.decode("utf-8").split("\n")
                self._lines.extend(lines)
                self._arrivals.extend((at, line) for line in lines)

    def lines(self) -> list[str]:
        with self._lock:
            return list(self._lines)

    def arrivals(self) -> list[tuple[float, str]]:
        """Every line with the monotonic time its datagram arrived."""
        with self._lock:
            return list(self._arrivals)

    def wait_line(self, line: str, timeout_s: float = TIMEOUT_S) -> None:
        """Until ``line`` has arrived (exactly, as one line of a datagram)."""
        deadline = time.monotonic() + timeout_s
        while line not in self.lines():
            if time.monotonic() > deadline:
                raise AssertionError(f"no {line!r} on the notify socket; got {self.lines()}")
            time.sleep(0.05)

    def close(self) -> None:
        self._closed.set()
        self._thread.join(2.0)
        self._sock.close()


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
    process_output: list[str] = field(default_factory=list)  # the subprocess's lines so far
    output_thread: threading.Thread | None = None

    # --- the daemon -------------------------------------------------------------------------

    def write_config(self, extra: Mapping[str, Any] | None = None) -> Path:
        path = self.tmp / "companion.yaml"
        path.write_text(yaml.safe_dump(deep_merge(self.config, extra or {})), encoding="utf-8")
        return path

    def start_daemon_thread(
        self,
        extra: Mapping[str, Any] | None = None,
        on_tick: Callable[[Daemon, Decision], None] | None = None,
    ) -> Daemon:
        config = parse_config(deep_merge(self.config, extra or {}))
        daemon = Daemon(config, on_tick=on_tick)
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
        self,
        extra: Mapping[str, Any] | None = None,
        env: Mapping[str, str] | None = None,
        watchdog_usec: int | None = None,
    ) -> subprocess.Popen[str]:
        """`apf-companion run` on the rig's config; its output is collected in
        ``process_output``. With ``watchdog_usec`` the environment holds WATCHDOG_USEC and a
        WATCHDOG_PID that is the daemon's own pid, as systemd sets them (a shell exports its
        ``$$`` and execs the daemon in its place, so the pid is known before the daemon starts)."""
        path = self.write_config(extra)
        command = [sys.executable, "-m", "apf_companion", "run", "--config", str(path)]
        full_env = {**os.environ, **(env or {})}
        if watchdog_usec is not None:
            full_env["WATCHDOG_USEC"] = str(watchdog_usec)
            command = ["/bin/sh", "-c", 'WATCHDOG_PID=$$; export WATCHDOG_PID; exec "$@"', "sh"]
            command += [sys.executable, "-m", "apf_companion", "run", "--config", str(path)]
        self.process = subprocess.Popen(
            command,
            cwd=REPO,
            env=full_env,
            stdout=subprocess.PIPE,
            stderr=subprocess.STDOUT,
            text=True,
        )
        # Read the output as it comes, so a full pipe never blocks the daemon's logging.
        self.output_thread = threading.Thread(
            target=self._collect_output, args=(self.process,), name="daemon-output", daemon=True
        )
        self.output_thread.start()
        return self.process

    def _collect_output(self, process: subprocess.Popen[str]) -> None:
        assert process.stdout is not None
        for line in process.stdout:
            self.process_output.append(line.rstrip("\n"))

    def wait_process(self, timeout_s: float = 15.0) -> int:
        """The subprocess's exit code, once it has exited and its output has been read."""
        assert self.process is not None
        code = self.process.wait(timeout_s)
        if self.output_thread is not None:
            self.output_thread.join(5.0)
        return code

    def kill_daemon_process(self) -> None:
        """SIGKILL the daemon subprocess: no final hold, no goodbye (a crash or an OOM kill)."""
        assert self.process is not None
        self.process.send_signal(signal.SIGKILL)
        self.process.wait(10.0)
        self.process = None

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

    def restart_sitl(self, down_s: float, **changes: Any) -> list[tuple[float, Any]]:
        """Kill the stub, keep it down for ``down_s``, start a new one (the autopilot reboots),
        with ``changes`` to its options (e.g. ``sensor_range_m=None``: no sensor feed).

        While it is down, a socket on the dead stub's port keeps what the daemon still sends
        there; returns those MAVLink messages with the seconds since the kill at which each
        arrived (the vehicle's side of the outage)."""
        assert self.sitl_options is not None
        port = self.sitl.local_port
        self.sitl.stop()
        heard = listen_udp(port, down_s)
        self.sitl_options = replace(self.sitl_options, **changes)
        self.sitl = Sitl(self.sitl_options).start()
        return heard

    def setpoints_received(self) -> int:
        """SET_POSITION_TARGET_LOCAL_NED messages the stub has handled, whatever their outcome."""
        return sum(self.sitl.truth().setpoint_outcomes.values())

    def sitl_log(self) -> list[dict[str, Any]]:
        assert self.sitl_options is not None and self.sitl_options.log_path is not None
        lines = self.sitl_options.log_path.read_text(encoding="utf-8").splitlines()
        return [json.loads(line) for line in lines if line.strip()]

    def setpoint_events(self) -> list[dict[str, Any]]:
        """Every SET_POSITION_TARGET_LOCAL_NED the stub handled, in order, as its log has them:
        simulated ``t``, ``type_mask``, ``target``, ``target_velocity``, ``outcome``."""
        return [line for line in self.sitl_log() if line.get("event") == "setpoint"]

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

    def next_status(self, timeout_s: float = TIMEOUT_S) -> dict[str, Any]:
        """The first status published after this call (not the last one already received)."""
        with self.status.lock:
            seen = len(self.status.messages)
        deadline = time.monotonic() + timeout_s
        while True:
            with self.status.lock:
                if len(self.status.messages) > seen:
                    return self.status.messages[seen]
            remaining = deadline - time.monotonic()
            if remaining <= 0:
                raise AssertionError(f"no status within {timeout_s} s")
            self.status.event.clear()
            self.status.event.wait(min(remaining, 0.5))

    def wait_state(self, state: str, timeout_s: float = TIMEOUT_S) -> dict[str, Any]:
        return self.wait_status(lambda s: s["state"] == state, f"state {state}", timeout_s)


# POSITION_TARGET_TYPEMASK bits (common.xml): a set bit means "ignore this field".
MASK_IGNORE_POSITION = 0x0007
MASK_IGNORE_VELOCITY = 0x0038


def wait_truth(r: Rig, predicate: Any, what: str, timeout_s: float = 30.0) -> Any:
    """The stub's truth once ``predicate`` holds for it (polled every 20 ms), or a failure
    naming ``what`` after ``timeout_s``."""
    deadline = time.monotonic() + timeout_s
    while not predicate(truth := r.sitl.truth()):
        assert time.monotonic() < deadline, f"timed out waiting for {what}: {truth}"
        time.sleep(0.02)
    return truth


def is_hold(setpoint_event: dict[str, Any]) -> bool:
    """A logged setpoint that carries a position and no velocity (a hold, whatever its yaw)."""
    mask = int(setpoint_event["type_mask"])
    return not mask & MASK_IGNORE_POSITION and mask & MASK_IGNORE_VELOCITY == MASK_IGNORE_VELOCITY


def is_motion(setpoint_event: dict[str, Any]) -> bool:
    """A logged setpoint with a velocity the vehicle followed (motion, not a hold)."""
    mask = int(setpoint_event["type_mask"])
    followed = setpoint_event["outcome"] == "followed"
    return followed and mask & MASK_IGNORE_VELOCITY != MASK_IGNORE_VELOCITY


@dataclass(frozen=True)
class TickRecord:
    """One control tick as the daemon saw it: its input and its decision."""

    at_s: float  # monotonic
    state: str
    reason: str | None
    setpoint: tuple[float, ...] | None
    motion: bool  # a setpoint with a velocity feed-forward (not a hold)
    position: tuple[float, ...] | None
    position_age_s: float
    heartbeat_age_s: float


@dataclass
class TickLog:
    """Every tick of an in-thread daemon (pass ``record`` as ``on_tick``); thread-safe."""

    ticks: list[TickRecord] = field(default_factory=list)
    lock: threading.Lock = field(default_factory=threading.Lock)

    def record(self, daemon: Daemon, decision: Decision) -> None:
        vin = daemon.last_input
        assert vin is not None
        record = TickRecord(
            time.monotonic(),
            decision.state,
            decision.reason,
            None if decision.setpoint is None else tuple(float(v) for v in decision.setpoint),
            decision.setpoint is not None and not decision.is_hold,
            None if vin.position is None else tuple(float(v) for v in vin.position),
            vin.position_age_s,
            vin.heartbeat_age_s,
        )
        with self.lock:
            self.ticks.append(record)

    def all(self) -> list[TickRecord]:
        with self.lock:
            return list(self.ticks)

    def since(self, at_s: float) -> list[TickRecord]:
        return [t for t in self.all() if t.at_s >= at_s]


def listen_udp(port: int, seconds: float) -> list[tuple[float, Any]]:
    """The MAVLink messages that arrive on 127.0.0.1:``port`` within ``seconds``, each with the
    seconds from the start at which it came."""
    from pymavlink.dialects.v20 import ardupilotmega as mavlink2

    parser = mavlink2.MAVLink(None)
    parser.robust_parsing = True
    messages: list[tuple[float, Any]] = []
    start = time.monotonic()
    deadline = start + seconds
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as sock:
        sock.bind(("127.0.0.1", port))
        while (remaining := deadline - time.monotonic()) > 0:
            sock.settimeout(remaining)
            try:
                data = sock.recv(65535)
            except TimeoutError:
                break
            at = time.monotonic() - start
            decoded = parser.parse_buffer(data) or []
            messages += [(at, m) for m in decoded if m.get_type() != "BAD_DATA"]
    return messages


def world_file(
    directory: Path,
    name: str,
    obstacles: list[Primitive],
    goal: tuple[float, float] = (8.0, 0.0),
) -> Path:
    """A scenario file for the stub's world with ``obstacles`` (start at the origin, the rig's
    robot radius), so a test can give the vehicle the same obstacle it reports on Zenoh."""
    path = directory / f"{name}.yaml"
    scenario = {
        "name": name,
        "start": [0.0, 0.0],
        "goal": list(goal),
        "robot_radius": 0.3,
        "obstacles": [primitive_to_dict(p) for p in obstacles],
    }
    path.write_text(yaml.safe_dump(scenario), encoding="utf-8")
    return path


def send_udp(port: int, datagrams: list[bytes]) -> None:
    """Each of ``datagrams`` to 127.0.0.1:``port``, from a socket of its own (not the vehicle's)."""
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as sock:
        for data in datagrams:
            sock.sendto(data, ("127.0.0.1", port))


# The flood's last report, two far points where the flood's reports have one: the status shows
# it (``count`` 2) once the daemon has read everything the flood sent before it.
FLOOD_LAST = (
    b'{"obstacles": [{"type": "point", "p": [30, 30, -2]}, {"type": "point", "p": [31, 30, -2]}]}'
)
FLOOD_SCRIPT = """
import sys, time, zenoh
from tests.helpers import zenoh_config
endpoint, key, rate_hz, seconds = sys.argv[1], sys.argv[2], float(sys.argv[3]), float(sys.argv[4])
with zenoh.open(zenoh_config(connect=[endpoint])) as session:
    pub = session.declare_publisher(key, congestion_control=zenoh.CongestionControl.DROP)
    time.sleep(0.5)  # routes settle
    payload = b'{"obstacles": [{"type": "point", "p": [30, 30, -2]}]}'
    print("flooding", flush=True)
    sent, start = 0, time.monotonic()
    while (elapsed := time.monotonic() - start) < seconds:
        for _ in range(100):
            pub.put(payload)
        sent += 100
        ahead = sent / rate_hz - elapsed
        if ahead > 0:
            time.sleep(ahead)
    # queued behind the flood's backlog (same priority, FIFO) and never dropped
    session.put(key, sys.argv[5].encode(), congestion_control=zenoh.CongestionControl.BLOCK)
    print(sent, time.monotonic() - start, flush=True)
    sys.stdin.read()  # the session closes when the test closes stdin
"""


def start_flood(endpoint: str, key: str, rate_hz: float, seconds: float) -> subprocess.Popen[str]:
    """Another process that puts small reports on ``key`` at up to ``rate_hz`` for ``seconds``
    (outside the test's process, so its loop does not take the daemon thread's GIL), then
    FLOOD_LAST; prints ``flooding`` when it starts, then the number sent and the seconds it took.
    It closes its session only when its stdin is closed (``communicate()``): close it once the
    daemon has FLOOD_LAST, when the flood's link is idle. zenoh 1.x cuts a write in progress at
    close and then writes the rest of its queue on the same stream, so a session closed while
    its link is backed up delivers one sample whose payload runs on into the next batch's header
    (experiments/zenoh_payload_check.py; zenoh's io/zenoh-transport/src/unicast/universal/link.rs,
    `write_loop`: `run_until_cancelled`, then "Drain the transmission pipeline")."""
    return subprocess.Popen(
        [
            sys.executable,
            "-c",
            FLOOD_SCRIPT,
            endpoint,
            key,
            str(rate_hz),
            str(seconds),
            FLOOD_LAST.decode(),
        ],
        cwd=REPO,
        stdin=subprocess.PIPE,
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
        text=True,
    )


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
    try:
        sitl = Sitl(options).start()
    except BaseException:
        # An unclosed session keeps the interpreter from exiting: close it on every path.
        subscriber.undeclare()
        session.close()
        raise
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
