"""PX4's margin: missions flown by the daemon on the PX4-flavour stub and on the real PX4 SITL with
the config file's planner (g0 1 m, step 0.1 m: the path closest to the obstacles, where PX4's lag
is felt most) and a range-limited feed (the world within 10 m of the reported position), with the
figures of the fidelity table, each judged by what the vehicle reports (the stub's truth, PX4's
LOCAL_POSITION_NED on its GCS link). ``--reaction-time`` overrides the daemon's PX4 reaction time
(0 is the daemon before issue 12's fix): docs/stub-fidelity.md's reaction-time table comes from
this script; benchmarks/fidelity.py is the fidelity table of every backend.

    APF_PX4_SITL=../shared/peers/px4 .venv/bin/python experiments/px4_margin.py --missions wall
    .venv/bin/python experiments/px4_margin.py --backend stub --reaction-time 0
"""

from __future__ import annotations

import argparse
import json
import logging
import math
import sys
import tempfile
import threading
import time
from dataclasses import asdict
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

import zenoh  # noqa: E402

from apf_companion.config import parse_config  # noqa: E402
from apf_companion.daemon import Daemon  # noqa: E402
from apf_companion.daemon import inputs as daemon_inputs  # noqa: E402
from sitl.runner import Sitl, SitlOptions  # noqa: E402
from tests.e2e.rig import deep_merge  # noqa: E402
from tests.helpers import free_tcp_port, free_udp_port, zenoh_config  # noqa: E402
from tests.sitl_real.flight import (  # noqa: E402
    CLOSE_PASS,
    SENSOR_RANGE_M,
    FlightMetrics,
    WorldFeed,
    daemon_config,
    flight_metrics,
    real_flight,
    resolve_world,
    stub_samples,
)

MISSIONS = ("demo-forest", "wall", "u-pocket")
ALTITUDE_M = 3.0
TIMEOUT_S = 120.0


def fly_stub(world_name: str, tmp: Path) -> FlightMetrics:
    """One mission on the PX4-flavour stub (PX4's cascade, sitl.px4_control), real time."""
    world_path, goal = resolve_world(world_name)
    port = free_udp_port()
    router_endpoint = f"tcp/127.0.0.1:{free_tcp_port()}"
    router = zenoh.open(zenoh_config(listen=[router_endpoint], mode="router"))
    log_path = tmp / f"stub-{world_name}.jsonl"
    options = SitlOptions(
        mavlink_url=f"udpout:127.0.0.1:{port}",
        flavor="px4",
        world=world_path,
        log_path=log_path,
        ekf_delay_s=1.0,
        max_speed_m_s=12.0,  # MPC_XY_VEL_MAX
    )
    sitl = Sitl(options).start()
    feed = WorldFeed(sitl.world, router_endpoint, SENSOR_RANGE_M, lambda: sitl.truth().position)
    config = deep_merge(daemon_config(port, router_endpoint, goal, ALTITUDE_M), CLOSE_PASS)
    daemon = Daemon(parse_config(config))
    thread = threading.Thread(target=daemon.run, name="daemon", daemon=True)
    thread.start()
    try:
        deadline = time.monotonic() + TIMEOUT_S
        while time.monotonic() < deadline:
            truth = sitl.truth()
            if (
                math.dist(truth.position[:2], goal) <= 0.5
                and abs(-truth.position[2] - ALTITUDE_M) < 0.5
            ):
                break
            time.sleep(0.1)
        time.sleep(1.0)
    finally:
        daemon.stop_event.set()
        thread.join(15.0)
        feed.close()
        sitl.stop()
        router.close()
    radius = config["vehicle"]["radius_m"]
    keep_out = radius + config["control"]["safety_margin_m"]
    return flight_metrics(stub_samples(log_path), sitl.world, goal, ALTITUDE_M, radius, keep_out)


def fly_px4(world_name: str, tmp: Path) -> FlightMetrics:
    """One mission on the real PX4 SITL (APF_PX4_SITL), PX4_SIM_SPEED_FACTOR 1."""
    with real_flight(
        tmp / f"px4-{world_name}",
        "px4",
        world_name,
        ALTITUDE_M,
        feed_range_m=SENSOR_RANGE_M,
        config_extra=CLOSE_PASS,
    ) as flight:
        start = time.monotonic()
        flight.start_daemon_thread()
        try:
            flight.wait_airborne(60.0)
            flight.wait_goal(TIMEOUT_S)
            time.sleep(1.0)
        except AssertionError as exc:
            print(f"{world_name}: {exc}; {flight.diagnostics()}", file=sys.stderr)
        return flight.metrics(start)


def row(backend: str, mission: str, s: FlightMetrics) -> str:
    time_s = f"{s.time_to_goal_s:.1f}" if s.reached else "not reached"
    return (
        f"| {mission} | {backend} | {time_s} | {s.path_length_m:.1f} | {s.min_clearance_m:.2f} "
        f"| {s.peak_speed_m_s:.2f} | {s.max_intrusion_m:.2f} |"
    )


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--backend", choices=("stub", "px4", "both"), default="both")
    parser.add_argument("--missions", nargs="+", default=list(MISSIONS))
    parser.add_argument("--reaction-time", type=float, default=None, metavar="S")
    parser.add_argument("--json", type=Path, default=None, help="also write the figures here")
    args = parser.parse_args(argv)
    logging.basicConfig(level=logging.ERROR)
    if args.reaction_time is not None:
        daemon_inputs.PX4_REACTION_TIME_S = args.reaction_time
    backends = ("stub", "px4") if args.backend == "both" else (args.backend,)
    print(
        "| mission | vehicle | time to goal (s) | path (m) | min clearance (m) "
        "| peak speed (m/s) | largest intrusion (m) |"
    )
    print("| --- | --- | --- | --- | --- | --- | --- |")
    results = []
    with tempfile.TemporaryDirectory(prefix="px4-margin-") as tmp:
        for mission in args.missions:
            for backend in backends:
                fly = fly_stub if backend == "stub" else fly_px4
                summary = fly(mission, Path(tmp))
                label = "PX4 stub" if backend == "stub" else "real PX4 SITL"
                print(row(label, mission, summary), flush=True)
                results.append({"mission": mission, "backend": backend, **asdict(summary)})
    if args.json is not None:
        args.json.write_text(json.dumps(results, indent=1), encoding="utf-8")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
