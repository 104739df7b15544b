"""`apf-companion demo`: the whole product on loopback, in one process.

The SITL stub flies the scenario's world and publishes what its simulated range sensor sees on an
embedded Zenoh peer; the daemon connects to both, exactly as it would to an autopilot and a
sensor feed in the field: it switches the vehicle to GUIDED/OFFBOARD, arms, takes off and flies
to the scenario's goal around obstacles it only learns from the feed. A progress line shows the
state, the distance to the goal and the nearest obstacle; the summary gives the time, the path
length, the minimum clearance and the collisions (judged by the stub's world, not by the
planner); the flight is written to ``OUT/flight.png``, ``OUT/summary.json``, the stub's
``OUT/sitl.jsonl`` and the daemon's recording ``OUT/flight.mcap`` (open it in Foxglove, or
``apf-companion report OUT/flight.mcap``).

With ``--mission`` the flight is an operator's: a lat/lon mission file (Mission Planner's and
QGroundControl's ``QGC WPL 110``; bundled: ``config/missions/<scenario>.waypoints``) is uploaded
to the stub over MAVLink on a ground station's link of its own, as a ground station uploads it,
and the daemon (``mission.source: autopilot``) downloads and flies it, to the autopilot's LAND
at the end.
"""

from __future__ import annotations

import json
import logging
import math
import socket
import sys
import threading
import time
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any, TextIO

import numpy as np

from apf_companion.config import Config, RecordConfig, parse_config
from apf_companion.daemon import Daemon
from apf_companion.errors import InputError
from apf_companion.scenario import Scenario, load_scenario, resolve_scenario

log = logging.getLogger("apf_companion.demo")

DEFAULT_SCENARIO = "demo-forest"
MISSIONS = Path(__file__).resolve().parent.parent / "config" / "missions"
SENSOR_RANGE_M = 10.0
TAKEOFF_ALTITUDE_M = 3.0
SAMPLE_PERIOD_S = 0.05  # the truth is sampled this often for the path and the clearance


@dataclass(frozen=True)
class DemoResult:
    """What the flight did, judged by the stub's world."""

    scenario: str
    flavor: str
    reached: bool
    final_state: str
    time_s: float
    path_length_m: float
    min_clearance_m: float  # from the vehicle's body (its radius taken off) to any surface
    collisions: int
    setpoints_sent: int
    track: np.ndarray  # (N, 3) truth positions, local NED
    times_s: np.ndarray  # (N,) the stub's simulated time of each, s

    def summary(self) -> dict[str, Any]:
        return {
            "scenario": self.scenario,
            "flavor": self.flavor,
            "reached": self.reached,
            "final_state": self.final_state,
            "time_s": round(self.time_s, 2),
            "path_length_m": round(self.path_length_m, 3),
            "min_clearance_m": round(self.min_clearance_m, 3),
            "collisions": self.collisions,
            "setpoints_sent": self.setpoints_sent,
        }


def _free_port(kind: int) -> int:
    with socket.socket(socket.AF_INET, kind) as sock:
        sock.bind(("127.0.0.1", 0))
        return int(sock.getsockname()[1])


def demo_config(
    scenario: Scenario, mavlink_port: int, zenoh_endpoint: str, mission: bool = False
) -> Config:
    """The daemon's config for the demo: everything on loopback, the sensor feed required;
    with ``mission``, the autopilot's mission instead of the scenario's goal."""
    goals: dict[str, Any] = (
        {"source": "autopilot"} if mission else {"goal": [float(v) for v in scenario.goal]}
    )
    config = parse_config(
        {
            "vehicle": {
                "mavlink_url": f"udpin:127.0.0.1:{mavlink_port}",
                "auto_mode": True,
                "auto_arm": True,
                "radius_m": max(scenario.robot_radius, 0.1),
            },
            "zenoh": {"listen": [], "connect": [zenoh_endpoint]},
            "control": {"rate_hz": 20, "max_speed_m_s": 2.0, "safety_margin_m": 0.5},
            "mission": {**goals, "takeoff_altitude_m": TAKEOFF_ALTITUDE_M},
            "feeds": {"default_ttl_s": 1.0, "sources": {"sitl": {"policy": "required"}}},
        }
    )
    keep_out_m = config.vehicle.radius_m + config.control.safety_margin_m
    return replace(config, planner=replace(scenario.planner, robot_radius_m=keep_out_m))


def run_demo(
    scenario_name: str = DEFAULT_SCENARIO,
    out_dir: Path = Path("demo-out"),
    flavor: str = "ardupilot",
    timeout_s: float = 240.0,
    stream: TextIO = sys.stdout,
    mission: Path | None = None,
) -> DemoResult:
    """Fly the scenario with the stub, its sensor feed and the daemon; write the outputs. With
    ``mission`` (a mission file), upload it as a ground station and fly it instead."""
    from sitl.runner import Sitl, SitlOptions

    path = resolve_scenario(scenario_name)
    scenario = load_scenario(path)
    out_dir.mkdir(parents=True, exist_ok=True)
    mavlink_port = _free_port(socket.SOCK_DGRAM)
    endpoint = f"tcp/127.0.0.1:{_free_port(socket.SOCK_STREAM)}"
    options = SitlOptions(
        mavlink_url=f"udpout:127.0.0.1:{mavlink_port}",
        flavor="px4" if flavor == "px4" else "ardupilot",
        world=path,
        sensor_range_m=SENSOR_RANGE_M,
        zenoh_listen=(endpoint,),
        log_path=out_dir / "sitl.jsonl",
        ekf_delay_s=1.0,
    )
    gcs_port = _free_port(socket.SOCK_DGRAM)
    if mission is not None:
        options = replace(options, extra_mavlink_urls=(f"udpin:127.0.0.1:{gcs_port}",))
    config = demo_config(scenario, mavlink_port, endpoint, mission is not None)
    # the daemon's flight recorder on, into OUT/flight.mcap (record_name below)
    config = replace(config, record=RecordConfig(dir=out_dir))
    goal = np.array(
        [scenario.goal[0], scenario.goal[1], -TAKEOFF_ALTITUDE_M]
        if scenario.goal.shape[0] == 2
        else scenario.goal,
        dtype=np.float64,
    )
    interactive = stream.isatty()
    stream.write(
        f"demo: {scenario.name} ({len(scenario.obstacles)} obstacles, {options.flavor} stub), "
        f"goal {_fmt(goal)}; outputs in {out_dir}/\n"
    )
    with Sitl(options) as sitl:
        landing: np.ndarray | None = None
        if mission is not None:
            landing = _upload(mission, options.flavor, gcs_port, stream)
            goal = landing
        daemon = Daemon(config, record_name="flight")
        errors: list[BaseException] = []

        def run_daemon() -> None:
            try:
                daemon.run()
            except BaseException as exc:  # reported below: the demo must not hang on it
                errors.append(exc)
                daemon.stop_event.set()

        thread = threading.Thread(target=run_daemon, name="apf-daemon", daemon=True)
        thread.start()
        track: list[tuple[float, float, float]] = []
        times: list[float] = []  # the stub's simulated seconds of each sample
        clearances: list[float] = []
        started = time.monotonic()
        last_print = -math.inf
        final_state = "waiting_for_vehicle"
        try:
            while time.monotonic() - started < timeout_s and not daemon.stop_event.is_set():
                time.sleep(SAMPLE_PERIOD_S)
                truth = sitl.truth()
                track.append(truth.position)
                times.append(truth.t)
                clearances.append(truth.clearance_m - scenario.robot_radius)
                decision = daemon.last_decision
                if decision is None:
                    continue
                final_state = decision.state
                now = time.monotonic()
                if now - last_print >= (0.2 if interactive else 2.0):
                    last_print = now
                    line = _progress(now - started, decision.state, truth, goal)
                    stream.write(("\r" + line + "   ") if interactive else line + "\n")
                    stream.flush()
                if landing is None and decision.state == "reached" and truth.armed:
                    break
                if landing is not None and not truth.armed and truth.mode in _LAND_MODES:
                    final_state = "landed"
                    break
        finally:
            daemon.stop_event.set()
            thread.join(timeout=10.0)
        if interactive:
            stream.write("\n")
        if errors:
            raise errors[0]
        truth = sitl.truth()
        elapsed = time.monotonic() - started
    positions = np.asarray(track, dtype=np.float64).reshape(-1, 3)
    steps = np.diff(positions, axis=0)
    result = DemoResult(
        scenario=scenario.name,
        flavor=options.flavor,
        reached=final_state == "reached"
        or (final_state == "landed" and math.dist(truth.position[:2], goal[:2]) < 1.5),
        final_state=final_state,
        time_s=elapsed,
        path_length_m=float(np.linalg.norm(steps, axis=1).sum()) if len(steps) else 0.0,
        min_clearance_m=min(clearances) if clearances else math.inf,
        collisions=truth.collisions,
        setpoints_sent=daemon.counters.setpoints_sent,
        track=positions,
        times_s=np.asarray(times, dtype=np.float64),
    )
    (out_dir / "summary.json").write_text(json.dumps(result.summary(), indent=2) + "\n")
    _write_plot(scenario, result, out_dir / "flight.png", stream)
    stream.write(f"recording: {out_dir / 'flight.mcap'} (apf-companion report, or Foxglove)\n")
    stream.write(
        f"summary: {'reached the goal' if result.reached else 'did NOT reach the goal'} "
        f"({result.final_state}) in {result.time_s:.1f} s, path {result.path_length_m:.1f} m, "
        f"min clearance {result.min_clearance_m:.2f} m, collisions {result.collisions}, "
        f"setpoints sent {result.setpoints_sent}\n"
    )
    return result


_LAND_MODES = ("LAND", "AUTO.LAND")


def _upload(path: Path, flavor: str, port: int, stream: TextIO) -> np.ndarray:
    """Upload the mission file to the stub as a ground station; the local NED point of its last
    NAV_LAND (where the flight should end)."""
    from apf_companion.geo import global_to_ned
    from sitl.groundstation import GroundStation, load_waypoints
    from sitl.runner import SitlOptions

    items = load_waypoints(str(path), home_item=flavor == "ardupilot")
    lands = [i for i in items if i.command == 21]
    if not lands:
        raise InputError(str(path), "the mission has no NAV_LAND to end it")
    gcs = GroundStation(f"udpout:127.0.0.1:{port}")
    try:
        gcs.wait_heartbeat()
        gcs.upload(items)
    finally:
        gcs.close()
    stream.write(f"mission: {len(items)} items from {path} uploaded over MAVLink\n")
    home = SitlOptions().home
    last = lands[-1]
    north, east, _ = global_to_ned(home, (last.x / 1e7, last.y / 1e7, home[2]))
    return np.array([north, east, 0.0])


def _write_plot(scenario: Scenario, result: DemoResult, path: Path, stream: TextIO) -> None:
    from apf_companion import plots

    try:
        plots.require_matplotlib()
    except InputError as exc:
        stream.write(f"no plot: {exc}\n")
        return
    plots.plot_flight(
        scenario,
        result.track,
        path,
        title=f"{scenario.name} ({result.flavor})",
        times_s=result.times_s,
    )
    stream.write(f"plot: {path}\n")


def _progress(elapsed_s: float, state: str, truth: Any, goal: np.ndarray) -> str:
    position = np.asarray(truth.position, dtype=np.float64)
    to_goal = float(np.linalg.norm(goal - position))
    nearest = truth.clearance_m
    nearest_text = "none" if math.isinf(nearest) else f"{nearest:5.2f} m"
    return (
        f"[{elapsed_s:6.1f} s] {state:<20} {truth.mode:<9} alt {-position[2]:5.2f} m  "
        f"to goal {to_goal:6.2f} m  nearest obstacle {nearest_text}"
    )


def _fmt(point: np.ndarray) -> str:
    return "[" + ", ".join(f"{float(v):.1f}" for v in point) + "]"
