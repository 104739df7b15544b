"""The route suite (issue 23): structured worlds flown with the global route and without.

The worlds are the bundled `config/scenarios/route-*.yaml` (the issue's office, a larger office,
two grids of rooms with doors, nested U pockets, a spiral, a comb of pockets, a G-shaped trap, a
corridor with blind branches). Each is measured against the shortest path of an independent grid
search with the same keep-out (`benchmarks/grid_reference.py`, 16-connected A* on 0.1 m cells,
written apart from the product's route), and beside it the visibility graph of
`benchmarks/reference.py`.

- offline (`simulate.run`, the whole map known): the scenario file as it is, route on and off;
  collisions judged with the file's robot radius along every step. Targets with the route:
  every goal reached, no collision, median path within 1.2x the shortest, worst within 1.4x.
- ``--stub``: the SITL stub with the world and its 8 m sensor on Zenoh, and the daemon, which
  knows the map only from the feed (the end-to-end rig of `tests/e2e/rig.py`); the vehicle of
  radius 0.3 m with a 0.3 m margin; reached, collisions and the path from the stub's log, the
  shortest with the keep-out of radius + margin. Targets: every goal reached, no collision, path
  within 1.6x. Real time: a minute or two a world.

Exit status 1 when a target is missed.

    .venv/bin/python benchmarks/route_campaign.py [--stub] [--worlds NAME ...] [--no-off]
    .venv/bin/python benchmarks/route_campaign.py --cpu route-office-large
"""

from __future__ import annotations

import argparse
import math
import os
import sys
import tempfile
import time
from collections.abc import Sequence
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from apf_companion.geometry import FloatArray
from apf_companion.scenario import SCENARIO_DIR, Scenario, load_scenario
from apf_companion.simulate import run
from benchmarks.grid_reference import grid_shortest_m
from benchmarks.reference import shortest_path

WORLDS = tuple(sorted(p.stem for p in SCENARIO_DIR.glob("route-*.yaml")))
# Worlds whose doors a vehicle of radius 0.3 m with a 0.3 m margin passes (2.6 m or more): the
# issue's own office has 2 m doors, and is flown offline only.
STUB_WORLDS = tuple(w for w in WORLDS if w != "route-office")
BODY_RADIUS_M = 0.3
SAFETY_MARGIN_M = 0.3
STUB_KEEP_OUT_M = BODY_RADIUS_M + SAFETY_MARGIN_M
STUB_SENSOR_RANGE_M = 8.0
STUB_SPEED_M_S = 2.0
STUB_G0_M = 1.5
STUB_STEP_M = 0.1
STUB_GOAL_TOLERANCE_M = 0.3
REACHED_SLACK_M = 0.3
OFFLINE_MEDIAN_TARGET = 1.2
OFFLINE_WORST_TARGET = 1.4
STUB_WORST_TARGET = 1.6


@dataclass(frozen=True)
class Flight:
    """One world flown one way."""

    world: str
    how: str  # "route", "no route", "stub"
    reached: bool
    collided: bool
    path_m: float
    shortest_m: float  # the independent grid search's
    visibility_m: float  # the visibility graph's
    detail: str
    track: FloatArray | None = None  # the stub's logged positions (x, y), for a plot
    # The simulated times at which the stub handled the companion's setpoints, from the first
    # that moved the vehicle on (the stub's log), and the routes the daemon's route thread
    # made during the flight (an in-thread daemon only; None otherwise).
    setpoint_t: FloatArray | None = None
    route_plans: int | None = None

    @property
    def ratio(self) -> float:
        return self.path_m / self.shortest_m if self.reached else math.nan


def references(scenario: Scenario, keep_out_m: float) -> tuple[float, float]:
    """(grid search, visibility graph) shortest path lengths with ``keep_out_m``."""
    grid = grid_shortest_m(scenario.start, scenario.goal, scenario.obstacles, keep_out_m)
    vis = shortest_path(scenario.start, scenario.goal, scenario.obstacles, keep_out_m).length_m
    return grid, vis


def fly_offline(name: str, route: bool, refs: tuple[float, float] | None = None) -> Flight:
    """The scenario file flown by `simulate.run`, with the route on or off."""
    scenario = load_scenario(SCENARIO_DIR / f"{name}.yaml")
    scenario = replace(scenario, planner=replace(scenario.planner, route=route))
    grid, vis = refs if refs is not None else references(scenario, scenario.robot_radius)
    result = run(scenario)
    return Flight(
        name,
        "route" if route else "no route",
        result.reached,
        result.collided,
        result.path_length,
        grid,
        vis,
        result.status,
    )


def _cpu_s(pid: int) -> float:
    """utime + stime of a process, s (/proc/<pid>/stat)."""
    fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")


def fly_stub(
    name: str, tmp: Path, route: bool = True, flavor: str = "ardupilot", cpu: bool = False
) -> Flight:
    """The world flown by the stub and the daemon (the e2e rig), the map learnt from the stub's
    8 m sensor; judged by the stub's log. With ``cpu`` the daemon runs as its own process
    (`apf-companion run`) and the detail gives its CPU from the first navigating status to
    reached (utime + stime over wall time, 100 % = one core) and its dropped ticks."""
    from tests.e2e.rig import rig  # zenoh and pymavlink: only for these flights

    scenario = load_scenario(SCENARIO_DIR / f"{name}.yaml")
    grid, vis = references(scenario, STUB_KEEP_OUT_M)
    goal = [float(scenario.goal[0]), float(scenario.goal[1])]
    # The APF alone walks the walls, up to six times the shortest way.
    timeout_s = 60.0 + (4.0 if route else 12.0) * grid / STUB_SPEED_M_S
    tmp.mkdir(parents=True, exist_ok=True)
    reached = False
    detail = ""
    with rig(
        tmp, SCENARIO_DIR / f"{name}.yaml", flavor=flavor,
        sitl_extra={"sensor_range_m": STUB_SENSOR_RANGE_M},
    ) as r:  # fmt: skip
        start = r.start_daemon_process if cpu else r.start_daemon_thread
        start(
            {
                "vehicle": {"radius_m": BODY_RADIUS_M},
                "planner": {
                    "g0": STUB_G0_M,
                    "step": STUB_STEP_M,
                    "goal_tolerance": STUB_GOAL_TOLERANCE_M,
                    "route": route,
                },
                "control": {"safety_margin_m": SAFETY_MARGIN_M, "max_speed_m_s": STUB_SPEED_M_S},
                "mission": {"goal": goal},
            }
        )
        cpu_note = ""
        try:
            if cpu:
                assert r.process is not None
                r.wait_state("navigating", 60.0)
                cpu0, t0 = _cpu_s(r.process.pid), time.monotonic()
            r.wait_state("reached", timeout_s)
            reached = True
            if cpu:
                used = _cpu_s(r.process.pid) - cpu0
                wall = time.monotonic() - t0
                dropped = (r.status.latest() or {}).get("dropped_ticks")
                cpu_note = (
                    f", daemon CPU {100.0 * used / wall:.1f} % over {wall:.0f} s, "
                    f"dropped ticks {dropped}"
                )
        except AssertionError:
            last = r.status.latest() or {}
            detail = f"{last.get('state')}: {last.get('reason')}"
        truth = r.sitl.truth()
        plans = None if cpu or r.daemon is None else r.daemon.route_thread.plans
    log = r.sitl_log()
    ticks = [line for line in log if "position" in line]
    track = np.array([line["position"][:2] for line in ticks]).reshape(-1, 2)
    path_m = float(np.linalg.norm(np.diff(track, axis=0), axis=1).sum())
    at_goal = float(np.linalg.norm(np.array(truth.position[:2]) - np.array(goal)))
    reached = reached and at_goal <= STUB_GOAL_TOLERANCE_M + REACHED_SLACK_M
    collided = truth.collisions > 0 or any(line.get("collision") for line in ticks)
    return Flight(
        name,
        "stub" if route else "stub, no route",
        reached,
        collided,
        path_m,
        grid,
        vis,
        detail or f"reached, {at_goal:.2f} m from the goal{cpu_note}",
        track,
        _setpoint_times(log),
        plans,
    )


def _setpoint_times(log: list[dict[str, object]]) -> FloatArray:
    """The simulated times of the setpoints the stub handled, from the first the vehicle
    followed (the bring-up and the take-off before it left out)."""
    events = [line for line in log if line.get("event") == "setpoint"]
    first = next((k for k, e in enumerate(events) if e["outcome"] == "followed"), len(events))
    return np.array([float(str(line["t"])) for line in events[first:]], dtype=np.float64)


def table(flights: Sequence[Flight]) -> str:
    lines = [
        f"{'world':22} {'how':14} {'outcome':9} {'path_m':>8} {'grid_m':>8} {'ratio':>6} "
        f"{'visib_m':>8} {'ratio':>6}  detail"
    ]
    for f in flights:
        outcome = ("reached" if f.reached else "MISSED") + (" HIT" if f.collided else "")
        vis_ratio = f.path_m / f.visibility_m if f.reached else math.nan
        lines.append(
            f"{f.world:22} {f.how:14} {outcome:9} {f.path_m:8.2f} {f.shortest_m:8.2f} "
            f"{f.ratio:6.3f} {f.visibility_m:8.2f} {vis_ratio:6.3f}  {f.detail}"
        )
    return "\n".join(lines)


def verdicts(
    flights: Sequence[Flight], median_target: float | None, worst_target: float
) -> list[str]:
    """The targets missed by ``flights`` (all of one kind)."""
    missed = []
    if not all(f.reached for f in flights):
        missed.append(
            "not every goal reached: " + ", ".join(f.world for f in flights if not f.reached)
        )
    if any(f.collided for f in flights):
        missed.append("a collision: " + ", ".join(f.world for f in flights if f.collided))
    ratios = [f.ratio for f in flights if f.reached]
    if ratios:
        median = float(np.median(ratios))
        worst = max(ratios)
        if median_target is not None and median > median_target:
            missed.append(f"median ratio {median:.3f} > {median_target}")
        if worst > worst_target:
            missed.append(f"worst ratio {worst:.3f} > {worst_target}")
    return missed


def _ratios(flights: Sequence[Flight]) -> str:
    ratios = [f.ratio for f in flights if f.reached]
    if not ratios:
        return "no goal reached"
    return f"median {float(np.median(ratios)):.3f}, worst {max(ratios):.3f} over {len(ratios)}"


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--stub", action="store_true", help="also fly the stub (real time)")
    parser.add_argument("--worlds", nargs="*", default=None, help="route-* scenario names")
    parser.add_argument("--no-off", action="store_true", help="skip the offline runs without")
    parser.add_argument(
        "--cpu",
        metavar="WORLD",
        help="fly WORLD on the stub with the route and without, the daemon as a process, and "
        "print its CPU (nothing else is run)",
    )
    args = parser.parse_args(argv)
    if args.cpu:
        with tempfile.TemporaryDirectory() as tmp:
            pair = [
                fly_stub(args.cpu, Path(tmp) / f"r{on}", route=on, cpu=True) for on in (True, False)
            ]
        print(table(pair))
        return 0
    names = tuple(args.worlds) if args.worlds else WORLDS
    routed: list[Flight] = []
    plain: list[Flight] = []
    for name in names:
        scenario = load_scenario(SCENARIO_DIR / f"{name}.yaml")
        refs = references(scenario, scenario.robot_radius)
        routed.append(fly_offline(name, True, refs))
        if not args.no_off:
            plain.append(fly_offline(name, False, refs))
    print("Offline, the whole map known (simulate):")
    print(table(routed + plain))
    print(f"  route on:  {_ratios(routed)}")
    if plain:
        print(f"  route off: {_ratios(plain)}")
    missed = verdicts(routed, OFFLINE_MEDIAN_TARGET, OFFLINE_WORST_TARGET)
    if args.stub:
        flown: list[Flight] = []
        with tempfile.TemporaryDirectory() as tmp:
            for name in names:
                if name in STUB_WORLDS:
                    flown.append(fly_stub(name, Path(tmp) / name))
                    print(table(flown[-1:]).splitlines()[-1], flush=True)
        print("\nOn the stub, the map learnt from its 8 m sensor (radius 0.3 m, margin 0.3 m):")
        print(table(flown))
        print(f"  {_ratios(flown)}")
        missed += verdicts(flown, None, STUB_WORST_TARGET)
    for line in missed:
        print(f"TARGET MISSED: {line}")
    return 1 if missed else 0


if __name__ == "__main__":
    raise SystemExit(main())
