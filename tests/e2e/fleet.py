"""A fleet on one Zenoh router, flown as an operator would (issue 26), judged from the stubs' logs.

N `apf-sitl` stubs and N `apf-companion run` daemons, each daemon a Zenoh *client* of one router
(a zenoh-python session in router mode, as `zenohd` would be), the vehicles on a circle round
the origin, each sent to the point opposite so that every path crosses the centre. Every stub
shares one home, so one local frame; its ``--log`` stamps each line with the wall clock
(``wall``), so the logs of all of them compare on one clock. The daemons take off and hold at
their start; once all hold, every goal is put at the same moment.

Used by tests/e2e/test_fleet.py (3 vehicles) and benchmarks/fleet.py (3 to 8, figures).
"""

from __future__ import annotations

import json
import math
import os
import signal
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

from tests.helpers import free_tcp_port, free_udp_port, zenoh_config

REPO = Path(__file__).resolve().parents[2]
CIRCLE_M = 10.0  # the circle's radius
RADIUS_M = 0.4  # each vehicle's radius (vehicle.radius_m and feeds.other_vehicle_radius_m)
ALTITUDE_M = 5.0  # mission.takeoff_altitude_m's default
ARRIVED_M = 0.2  # a stub within this of its goal has arrived (the daemon's tolerance is 0.1)
CLK_TCK = os.sysconf("SC_CLK_TCK")


@dataclass
class Vehicle:
    """One vehicle of the fleet: its id, start and goal (local NED), stub and daemon."""

    vid: str
    start: tuple[float, float, float]
    goal: tuple[float, float, float]
    log_path: Path
    stub: subprocess.Popen[bytes] | None = None
    daemon: subprocess.Popen[bytes] | None = None


@dataclass
class Track:
    """A stub's log: wall times and positions, collisions flagged."""

    wall: np.ndarray  # (T,) unix s
    position: np.ndarray  # (T, 3) local NED
    collisions: int


@dataclass
class FleetFlight:
    """What one flight of the fleet gave, from the stubs' logs and the router's view."""

    n: int
    start_rad: float
    goals_at: float  # wall clock the goals were put
    vehicles: list[Vehicle]
    tracks: dict[str, Track]
    arrival_s: dict[str, float | None]  # seconds from goals_at to arrival, None: never
    closest_m: float  # the closest two vehicles ever came (centre distance, 3-D)
    closest_pair: tuple[str, str]
    cpu_s: dict[str, float]  # each daemon's CPU seconds over the crossing
    hover_cpu_s: dict[str, float]  # each daemon's CPU seconds over ``hover_s``, all holding
    hover_s: float
    crossing_s: float  # goals_at to the last arrival (or the timeout)
    state_messages: dict[str, int]  # apf/<vid>/state samples the router saw over the crossing
    state_bytes: dict[str, int]
    statuses: dict[str, dict[str, Any]] = field(default_factory=dict)  # the last of each

    @property
    def all_arrived(self) -> bool:
        return all(a is not None for a in self.arrival_s.values())


class _Watch:
    """The router's subscriptions: the last status of each vehicle, state traffic counted."""

    def __init__(self, session: zenoh.Session) -> None:
        self.lock = threading.Lock()
        self.status: dict[str, dict[str, Any]] = {}
        self.counting = False
        self.messages: dict[str, int] = {}
        self.bytes: dict[str, int] = {}
        self._subs = [
            session.declare_subscriber("apf/*/status", self._on_status),
            session.declare_subscriber("apf/*/state", self._on_state),
        ]

    def _on_status(self, sample: zenoh.Sample) -> None:
        message = json.loads(sample.payload.to_bytes())
        with self.lock:
            self.status[str(message.get("vehicle"))] = message

    def _on_state(self, sample: zenoh.Sample) -> None:
        vid = str(sample.key_expr).split("/")[1]
        size = len(sample.payload.to_bytes())
        with self.lock:
            if self.counting:
                self.messages[vid] = self.messages.get(vid, 0) + 1
                self.bytes[vid] = self.bytes.get(vid, 0) + size

    def states(self) -> dict[str, str]:
        with self.lock:
            return {vid: str(s.get("state")) for vid, s in self.status.items()}

    def close(self) -> None:
        for sub in self._subs:
            sub.undeclare()


def circle(n: int, start_rad: float) -> list[tuple[tuple[float, float, float], ...]]:
    """(start, goal) of each of ``n`` vehicles evenly on the circle from ``start_rad``."""
    out = []
    for i in range(n):
        a = start_rad + 2.0 * math.pi * i / n
        x, y = CIRCLE_M * math.cos(a), CIRCLE_M * math.sin(a)
        out.append(((x, y, -ALTITUDE_M), (-x, -y, -ALTITUDE_M)))
    return out


def daemon_config(
    vid: str,
    mavlink_port: int,
    router: str,
    start: tuple[float, float, float],
    members: list[str],
    extra: Mapping[str, Any] | None = None,
) -> dict[str, Any]:
    """Shipped defaults but for the fleet's: the radius, client mode to the router, the fleet's
    members, arming and take-off to hold at the start (the goal comes later, on Zenoh)."""
    config: dict[str, Any] = {
        "vehicle": {
            "id": vid,
            "mavlink_url": f"udpin:127.0.0.1:{mavlink_port}",
            "auto_mode": True,
            "auto_arm": True,
            "radius_m": RADIUS_M,
        },
        "zenoh": {"mode": "client", "connect": [router], "listen": []},
        "mission": {"goal": list(start)},
        "feeds": {"other_vehicle_radius_m": RADIUS_M},
        "fleet": {"members": members},
    }
    for key, value in (extra or {}).items():
        config.setdefault(key, {}).update(value)
    return config


@contextmanager
def fleet(
    tmp: Path, n: int, start_rad: float, seed: int, extra: Mapping[str, Any] | None = None
) -> Iterator[tuple[zenoh.Session, _Watch, list[Vehicle]]]:
    """The router, N stubs and N daemons, started; every process ended on exit."""
    router = f"tcp/127.0.0.1:{free_tcp_port()}"
    session = zenoh.open(zenoh_config(listen=[router], mode="router"))
    watch = _Watch(session)
    vehicles: list[Vehicle] = []
    vids = [f"v{i + 1}" for i in range(n)]
    try:
        for vid, (start, goal) in zip(vids, circle(n, start_rad), strict=True):
            port = free_udp_port()
            world = tmp / f"{vid}-world.yaml"
            world.write_text(
                yaml.safe_dump(
                    {
                        "name": vid,
                        "start": [start[0], start[1]],
                        "goal": [goal[0], goal[1]],
                        "robot_radius": RADIUS_M,
                        "obstacles": [],
                    }
                ),
                encoding="utf-8",
            )
            v = Vehicle(vid, start, goal, tmp / f"{vid}-sitl.jsonl")
            v.stub = subprocess.Popen(
                [
                    sys.executable,
                    "-m",
                    "sitl",
                    "--mavlink",
                    f"udpout:127.0.0.1:{port}",
                    "--world",
                    str(world),
                    "--log",
                    str(v.log_path),
                    "--ekf-delay-s",
                    "0.5",
                    "--seed",
                    str(seed),
                    "--vehicle-id",
                    vid,
                    "--log-level",
                    "WARNING",
                ],
                cwd=REPO,
            )
            conf = tmp / f"{vid}-companion.yaml"
            conf.write_text(
                yaml.safe_dump(daemon_config(vid, port, router, start, vids, extra)),
                encoding="utf-8",
            )
            log = (tmp / f"{vid}-daemon.log").open("wb")
            v.daemon = subprocess.Popen(
                [sys.executable, "-m", "apf_companion", "run", "--config", str(conf)],
                cwd=REPO,
                stdout=log,
                stderr=subprocess.STDOUT,
            )
            vehicles.append(v)
        yield session, watch, vehicles
    finally:
        for v in vehicles:
            for proc in (v.daemon, v.stub):
                if proc is not None and proc.poll() is None:
                    proc.send_signal(signal.SIGTERM)
        for v in vehicles:
            for proc in (v.daemon, v.stub):
                if proc is None:
                    continue
                try:
                    proc.wait(15.0)
                except subprocess.TimeoutExpired:
                    proc.kill()
                    proc.wait(5.0)
        watch.close()
        session.close()


def _cpu_s(proc: subprocess.Popen[bytes]) -> float:
    """User + system CPU seconds of a running process (/proc/<pid>/stat)."""
    fields = Path(f"/proc/{proc.pid}/stat").read_text().rsplit(")", 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / CLK_TCK


def _wait(predicate: Any, what: str, timeout_s: float) -> None:
    deadline = time.monotonic() + timeout_s
    while not predicate():
        if time.monotonic() > deadline:
            raise AssertionError(f"timed out waiting for {what}")
        time.sleep(0.1)


def read_track(path: Path, since_wall: float) -> Track:
    """The stub's tick lines from ``since_wall`` on (its own log, CONTRACT section 5)."""
    walls, positions, collisions = [], [], 0
    with path.open(encoding="utf-8") as lines:
        for line in lines:
            record = json.loads(line)
            if "position" not in record or record["wall"] < since_wall:
                continue
            walls.append(record["wall"])
            positions.append(record["position"])
            collisions += bool(record.get("collision"))
    return Track(np.asarray(walls), np.asarray(positions, dtype=np.float64), collisions)


def closest_pair(tracks: Mapping[str, Track], step_s: float = 0.02) -> tuple[float, str, str]:
    """The least centre distance of any two vehicles on one clock: every track sampled at the
    same wall times (linear between its log lines) over the span all of them cover."""
    begin = max(t.wall[0] for t in tracks.values())
    end = min(t.wall[-1] for t in tracks.values())
    grid = np.arange(begin, end, step_s)
    at = {
        vid: np.stack([np.interp(grid, t.wall, t.position[:, k]) for k in range(3)], axis=1)
        for vid, t in tracks.items()
    }
    best, pair = math.inf, ("", "")
    vids = sorted(at)
    for i, a in enumerate(vids):
        for b in vids[i + 1 :]:
            d = float(np.min(np.linalg.norm(at[a] - at[b], axis=1)))
            if d < best:
                best, pair = d, (a, b)
    return best, pair[0], pair[1]


def fly(
    tmp: Path,
    n: int,
    start_rad: float = 0.0,
    seed: int = 0,
    timeout_s: float = 90.0,
    extra: Mapping[str, Any] | None = None,
    hover_s: float = 0.0,
    intruder: tuple[float, float, float] | None = None,
) -> FleetFlight:
    """Fly ``n`` vehicles across the circle once; see the module docstring. With ``hover_s``
    each daemon's CPU is measured that long too while all hold at their start. With
    ``intruder``, the router's session puts the state of a vehicle ``intruder`` (no fleet
    member) standing there at 10 Hz over the crossing."""
    tmp.mkdir(parents=True, exist_ok=True)
    with fleet(tmp, n, start_rad, seed, extra) as (session, watch, vehicles):
        vids = [v.vid for v in vehicles]
        _wait(
            lambda: all(watch.states().get(vid) == "reached" for vid in vids),
            f"all {n} vehicles holding at their start ({watch.states()})",
            120.0 + 10.0 * n,
        )
        hover0 = {v.vid: _cpu_s(v.daemon) for v in vehicles if v.daemon is not None}
        time.sleep(hover_s)
        cpu0 = {v.vid: _cpu_s(v.daemon) for v in vehicles if v.daemon is not None}
        hover = {vid: cpu0[vid] - hover0[vid] for vid in cpu0}
        with watch.lock:
            watch.counting = True
        goals_at = time.time()
        for v in vehicles:
            session.put(f"apf/{v.vid}/goal", json.dumps({"position": list(v.goal)}))
        done = threading.Event()
        if intruder is not None:
            where = list(intruder)

            def intrude() -> None:
                while not done.wait(0.1):
                    state = {"position": where, "velocity": [0.0, 0.0, 0.0], "stamp": time.time()}
                    session.put("apf/intruder/state", json.dumps(state))

            threading.Thread(target=intrude, name="intruder", daemon=True).start()
        time.sleep(1.0)  # the statuses leave "reached" once the goal is in force

        def all_in() -> bool:
            return all(watch.states().get(vid) == "reached" for vid in vids)

        deadline = time.monotonic() + timeout_s
        while not all_in() and time.monotonic() < deadline:
            time.sleep(0.1)
        crossing_s = time.time() - goals_at
        done.set()
        with watch.lock:
            watch.counting = False
            messages, sizes = dict(watch.messages), dict(watch.bytes)
            statuses = dict(watch.status)
        cpu = {v.vid: _cpu_s(v.daemon) - cpu0[v.vid] for v in vehicles if v.daemon is not None}
    tracks = {v.vid: read_track(v.log_path, 0.0) for v in vehicles}
    arrival: dict[str, float | None] = {}
    for v in vehicles:
        track = tracks[v.vid]
        off = np.linalg.norm(track.position - np.asarray(v.goal), axis=1)
        inside = np.nonzero((off <= ARRIVED_M) & (track.wall >= goals_at))[0]
        arrival[v.vid] = float(track.wall[inside[0]] - goals_at) if inside.size else None
    closest, a, b = closest_pair(tracks)
    return FleetFlight(
        n=n,
        start_rad=start_rad,
        goals_at=goals_at,
        vehicles=vehicles,
        tracks=tracks,
        arrival_s=arrival,
        closest_m=closest,
        closest_pair=(a, b),
        cpu_s=cpu,
        hover_cpu_s=hover,
        hover_s=hover_s,
        crossing_s=crossing_s,
        state_messages=messages,
        state_bytes=sizes,
        statuses=statuses,
    )
