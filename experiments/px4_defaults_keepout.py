"""PX4's keep-out at the shipped defaults, over several runs (issue 22, item 7).

The daemon flown with config/companion.yaml's planner and control sections as shipped (radius
0.5 m, margin 0.5 m: keep-out 1.0 m; g0 1 m, step 0.1 m, 2 m/s, 2 m/s^2) on the real PX4 SITL
(APF_PX4_SITL) round tests/sitl_real/worlds/wall-post.yaml (a wall at x = 7 from y -3 to 3, a
post at (11, -1) r 0.6) to (15, 0.5) at 5 m, with the range-limited world feed. Prints, per
run, the min clearance (vehicle centre to surface, by PX4's own LOCAL_POSITION_NED) and the
largest intrusion into the keep-out; then the spread.

    APF_PX4_SITL=../shared/peers/px4 .venv/bin/python experiments/px4_defaults_keepout.py --runs 3
        [--reaction-time S]
"""

from __future__ import annotations

import argparse
import logging
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

import yaml

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

from apf_companion.daemon import inputs as daemon_inputs  # noqa: E402
from tests.sitl_real.flight import SENSOR_RANGE_M, real_flight  # noqa: E402

WORLD = REPO / "tests" / "sitl_real" / "worlds" / "wall-post.yaml"
ALTITUDE_M = 5.0
TIMEOUT_S = 150.0


def shipped() -> dict[str, Any]:
    """config/companion.yaml's planner and control sections, as shipped."""
    doc = yaml.safe_load((REPO / "config" / "companion.yaml").read_text(encoding="utf-8"))
    return {"planner": doc["planner"], "control": doc["control"]}


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--runs", type=int, default=3)
    parser.add_argument("--reaction-time", type=float, default=None, metavar="S")
    parser.add_argument("--turn-allowance", type=float, default=None, metavar="M")
    parser.add_argument("--no-route", action="store_true", help="planner.route off")
    args = parser.parse_args(argv)
    if args.reaction_time is not None:
        daemon_inputs.PX4_REACTION_TIME_S = args.reaction_time
    if args.turn_allowance is not None:
        daemon_inputs.PX4_TURN_ALLOWANCE_M = args.turn_allowance
    logging.basicConfig(level=logging.ERROR)
    extra = shipped()
    if args.no_route:
        extra["planner"] = {**extra["planner"], "route": False}
    print(f"config: {extra}")
    clearances = []
    with tempfile.TemporaryDirectory(prefix="px4-keepout-") as tmp:
        for run in range(args.runs):
            with real_flight(
                Path(tmp) / f"run{run}",
                "px4",
                WORLD,
                ALTITUDE_M,
                feed_range_m=SENSOR_RANGE_M,
                config_extra=extra,
            ) as flight:
                start = time.monotonic()
                flight.start_daemon_thread()
                try:
                    flight.wait_airborne(60.0)
                    flight.wait_goal(TIMEOUT_S)
                    time.sleep(1.0)
                except AssertionError as exc:
                    print(f"run {run}: {exc}; {flight.diagnostics()}", file=sys.stderr)
                m = flight.metrics(start)
                keep_out = flight.keep_out_m
                samples = flight.observer.since(start)
                nearest = min(samples, key=lambda x: flight.world.clearance(x.position))
            clearances.append(m.min_clearance_m)
            print(
                f"run {run}: reached {m.reached}, min clearance {m.min_clearance_m:.2f} m "
                f"(keep-out {keep_out:.2f}), largest intrusion {m.max_intrusion_m:.2f} m, "
                f"time to goal {m.time_to_goal_s:.1f} s; nearest at "
                f"({nearest.position[0]:.2f}, {nearest.position[1]:.2f}) moving "
                f"({nearest.velocity[0]:.2f}, {nearest.velocity[1]:.2f}) m/s",
                flush=True,
            )
    print(
        f"min clearance over {len(clearances)} runs: {min(clearances):.2f}-{max(clearances):.2f} m"
    )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
