"""Stub fidelity: the same missions flown by the daemon on the SITL stub and on real autopilots.

Three missions (the demo forest, a wall across the way, a U pocket), each flown by the real
daemon process with the same config (radius 0.5 m, margin 0.5 m: keep-out 1 m; 2 m/s, 2 m/s^2;
take-off to 3 m), the world's obstacles known to it only from a Zenoh feed. Each flight is judged
by what the vehicle reports (the stub's own log; a real autopilot's LOCAL_POSITION_NED on a
second link), from the end of the climb: time to goal, horizontal path length, minimum clearance
(vehicle centre to the nearest surface), peak horizontal speed, and the largest intrusion into
the keep-out.

    .venv/bin/python benchmarks/fidelity.py [--backend NAME ...] [--mission NAME ...] [--json]

Backends are pluggable: `BACKENDS` maps a name to a `Backend` (a `fly` method). `stub-ardupilot`
and `stub-px4` need nothing; `arducopter` needs APF_ARDUCOPTER_SITL (tests/sitl_real/peers.py).
`px4` needs APF_PX4_SITL. A backend is a class whose `fly` starts the vehicle, the daemon and an
observer, and returns what the vehicle reported (`PositionSample`s).
"""

from __future__ import annotations

import argparse
import contextlib
import json
import math
import os
import subprocess
import sys
import tempfile
import time
from collections.abc import Callable
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Protocol

import yaml
import zenoh

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from sitl.runner import Sitl, SitlOptions
from sitl.world import load_world
from tests.helpers import free_tcp_port, free_udp_port, zenoh_config
from tests.sitl_real.flight import (
    REPO,
    Autopilot,
    FlightMetrics,
    WorldFeed,
    daemon_config,
    flight_metrics,
    real_flight,
    resolve_world,
    stub_samples,
)
from tests.sitl_real.observer import PositionSample

WORLDS = Path(__file__).resolve().parent / "worlds"
ALTITUDE_M = 3.0
FLIGHT_TIMEOUT_S = 180.0
GAP_FRACTION = 0.2  # stub and autopilot differ "by more than 20 %"


@dataclass(frozen=True)
class Mission:
    name: str
    world: Path

    @property
    def goal(self) -> tuple[float, float]:
        """The world file's goal (its start is the origin, where the autopilots boot)."""
        return resolve_world(self.world)[1]


MISSIONS = {
    "demo-forest": Mission("demo-forest", REPO / "config/scenarios/demo-forest.yaml"),
    "wall": Mission("wall", WORLDS / "wall.yaml"),
    "u-pocket": Mission("u-pocket", WORLDS / "u-pocket.yaml"),
}


class Backend(Protocol):
    """A vehicle the daemon can fly a mission on: ``fly`` returns what it reported."""

    def fly(self, mission: Mission, tmp: Path) -> list[PositionSample]: ...


class StubBackend:
    """The SITL stub (`sitl/`) of a flavour, in this process; the daemon as a subprocess."""

    def __init__(self, flavor: str) -> None:
        self.flavor = flavor

    def fly(self, mission: Mission, tmp: Path) -> list[PositionSample]:
        router = f"tcp/127.0.0.1:{free_tcp_port()}"
        port = free_udp_port()
        log_path = tmp / "sitl.jsonl"
        options = SitlOptions(
            mavlink_url=f"udpout:127.0.0.1:{port}",
            flavor="px4" if self.flavor == "px4" else "ardupilot",
            world=mission.world,
            log_path=log_path,
        )
        world = load_world(mission.world)
        session = zenoh.open(zenoh_config(listen=[router], mode="router"))
        feed = WorldFeed(world, router)
        sitl = Sitl(options).start()
        config_path = tmp / "companion.yaml"
        config = daemon_config(port, router, mission.goal, ALTITUDE_M)
        config_path.write_text(yaml.safe_dump(config), encoding="utf-8")
        process = subprocess.Popen(
            [sys.executable, "-m", "apf_companion", "run", "--config", str(config_path)],
            cwd=REPO,
            stdout=subprocess.DEVNULL,
            stderr=subprocess.DEVNULL,
        )
        try:
            deadline = time.monotonic() + FLIGHT_TIMEOUT_S
            while time.monotonic() < deadline:
                truth = sitl.truth()
                near = math.hypot(
                    truth.position[0] - mission.goal[0], truth.position[1] - mission.goal[1]
                )
                if near < 0.5 and abs(-truth.position[2] - ALTITUDE_M) < 0.5:
                    break
                time.sleep(0.1)
        finally:
            process.terminate()
            process.wait(15.0)
            sitl.stop()
            feed.close()
            session.close()
        return stub_samples(log_path)


class RealBackend:
    """A real autopilot SITL at speed 1 (ArduCopter: APF_ARDUCOPTER_SITL, judged by its own
    LOCAL_POSITION_NED on SERIAL1; PX4: APF_PX4_SITL with its SIH quad, on its GCS link), flown
    by `tests/sitl_real/flight.py` with this benchmark's config and whole-world feed, as on the
    stubs: only the daemon's link and ids are the autopilot's."""

    def __init__(self, autopilot: Autopilot) -> None:
        self.autopilot: Autopilot = autopilot

    def fly(self, mission: Mission, tmp: Path) -> list[PositionSample]:
        with real_flight(tmp, self.autopilot, mission.world, ALTITUDE_M) as flight:
            flight.start_daemon_process()
            try:
                flight.wait_goal(FLIGHT_TIMEOUT_S)
            except AssertionError as exc:
                print(f"  {mission.name}: {exc}", file=sys.stderr)
            return flight.observer.since(flight.started_m)


BACKENDS: dict[str, Callable[[], Backend]] = {
    "stub-ardupilot": lambda: StubBackend("ardupilot"),
    "stub-px4": lambda: StubBackend("px4"),
    "arducopter": lambda: RealBackend("arducopter"),
    "px4": lambda: RealBackend("px4"),
}


def measure(backend: str, mission: Mission) -> FlightMetrics:
    world = load_world(mission.world)
    with tempfile.TemporaryDirectory(prefix=f"fidelity-{backend}-") as tmp:
        samples = BACKENDS[backend]().fly(mission, Path(tmp))
    return flight_metrics(samples, world, mission.goal, ALTITUDE_M, radius_m=0.5, keep_out_m=1.0)


COLUMNS = (
    ("time to goal s", "time_to_goal_s"),
    ("path m", "path_length_m"),
    ("min clearance m", "min_clearance_m"),
    ("peak speed m/s", "peak_speed_m_s"),
    ("max intrusion m", "max_intrusion_m"),
)


def table(results: dict[str, dict[str, FlightMetrics]], reference: str) -> str:
    """A markdown table; a figure more than 20 % away from ``reference``'s is marked with *."""
    lines = [
        "| mission | vehicle | reached | " + " | ".join(c for c, _ in COLUMNS) + " |",
        "| --- | --- | --- | " + " | ".join("---" for _ in COLUMNS) + " |",
    ]
    for mission, by_backend in results.items():
        ref = by_backend.get(reference)
        for backend, m in by_backend.items():
            cells = []
            for _, key in COLUMNS:
                value = getattr(m, key)
                mark = ""
                if ref is not None and backend != reference and key != "max_intrusion_m":
                    base = getattr(ref, key)
                    finite = math.isfinite(base) and base != 0
                    if finite and abs(value - base) > GAP_FRACTION * abs(base):
                        mark = " *"
                cells.append(f"{value:.2f}{mark}")
            reached = "yes" if m.reached else "**no**"
            lines.append(f"| {mission} | {backend} | {reached} | " + " | ".join(cells) + " |")
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--backend", action="append", choices=sorted(BACKENDS))
    parser.add_argument("--mission", action="append", choices=sorted(MISSIONS))
    parser.add_argument("--reference", default="arducopter", help="backend the others are held to")
    parser.add_argument("--json", action="store_true", help="also print the figures as JSON")
    args = parser.parse_args(argv)
    backends = args.backend or (
        ["stub-ardupilot", "stub-px4"]
        + (["arducopter"] if os.environ.get("APF_ARDUCOPTER_SITL") else [])
        + (["px4"] if os.environ.get("APF_PX4_SITL") else [])
    )
    results: dict[str, dict[str, FlightMetrics]] = {}
    for name in args.mission or list(MISSIONS):
        mission = MISSIONS[name]
        results[name] = {}
        for backend in backends:
            started = time.monotonic()
            # pymavlink's TCP reconnects print on stdout: keep them out of the table.
            with contextlib.redirect_stdout(sys.stderr):
                results[name][backend] = measure(backend, mission)
            print(f"{name} on {backend}: {time.monotonic() - started:.0f} s", file=sys.stderr)
    print(table(results, args.reference))
    if args.json:
        figures = {m: {b: asdict(x) for b, x in r.items()} for m, r in results.items()}
        print(json.dumps(figures, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
