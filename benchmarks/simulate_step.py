"""Time per step of `simulate.run` beside the bare `plan_step` walk it makes, on the map of
`benchmarks/planner_step.py`, the same draw as its row of that size (uniform points at 0.5 per
square metre, one cloud, a 30 m route across the middle, g0 = 1 m, step 0.1 m, robot radius
0.05 m, escape on).

`simulate.run` does per step what `plan_step` does plus its bookkeeping: the trace columns
(force magnitudes, energies, status), the path length, and its own clearance check of every
step's segment on the obstacles (independent of what the planner reported). Both walk the same
positions on the same `ObstacleSet`; each figure is the best of ``--repeats`` walks (CPU time of
this process, so that other work on a shared machine does not count) divided by the plan_step
calls made. Target (issue 11): simulate per step <= 1.5 x plan_step.

    .venv/bin/python benchmarks/simulate_step.py [--points N] [--repeats R] [--seed S]
"""

from __future__ import annotations

import argparse
import math
import sys
import time
from dataclasses import replace
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from apf_companion.geometry import FloatArray, ObstacleSet, Primitive
from apf_companion.planner import PlannerKind, PlannerParams, PlannerState, plan_step
from apf_companion.scenario import Scenario
from apf_companion.simulate import run
from benchmarks.planner_step import PARAMS, SIZES, draw_map

TARGET_RATIO = 1.5


def the_map(n: int, seed: int) -> tuple[ObstacleSet, FloatArray, FloatArray]:
    """planner_step.py's map of ``n`` points, the same draw: its maps drawn in turn from one
    generator seeded with ``seed`` up to this size."""
    if n not in SIZES:
        raise SystemExit(f"--points must be one of planner_step.py's sizes {SIZES}")
    rng = np.random.default_rng(seed)
    for size in SIZES[: SIZES.index(n) + 1]:
        points, start, goal = draw_map(rng, size)
    return ObstacleSet.build([Primitive("cloud", points)], cell_size_m=PARAMS.g0), start, goal


def bare_walk_s(
    world: ObstacleSet, start: FloatArray, goal: FloatArray, params: PlannerParams
) -> tuple[float, int]:
    """CPU time and number of the plan_step calls along the walk simulate.run makes."""
    position, state = start, PlannerState.initial()
    calls = 0
    began = time.process_time()
    while True:
        result = plan_step(position, goal, world, params, state)
        calls += 1
        moved = result.setpoint - position
        at_goal = result.status == "reached" and float(np.sqrt(moved @ moved)) == 0.0
        if at_goal or result.status in ("stalled", "blocked") or calls > params.max_steps:
            break
        position, state = result.setpoint, result.state
    return time.process_time() - began, calls


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--points", type=int, default=1_000, help="obstacle points (1,000)")
    parser.add_argument("--repeats", type=int, default=7, help="walks of each, best kept (7)")
    parser.add_argument("--seed", type=int, default=7)
    args = parser.parse_args()
    world, start, goal = the_map(args.points, args.seed)
    print(f"{'planner':8} {'steps':>6} {'plan_step_us':>13} {'simulate_us':>12} {'ratio':>6}")
    kinds: tuple[PlannerKind, ...] = ("apf", "modified")
    for kind in kinds:
        params = replace(PARAMS, kind=kind)
        scenario = Scenario("simulate-step", start, goal, PARAMS.robot_radius_m, params, ())
        best_bare = best_sim = math.inf
        steps = calls = 0
        for _ in range(args.repeats):
            took, calls = bare_walk_s(world, start, goal, params)
            best_bare = min(best_bare, took)
            began = time.process_time()
            result = run(scenario, obstacles=world)
            best_sim = min(best_sim, time.process_time() - began)
            steps = result.steps
        # Per plan_step call: simulate calls it once per step and once more where it stops.
        bare_us = best_bare / calls * 1e6
        sim_us = best_sim / calls * 1e6
        print(
            f"{kind:8} {steps:>6} {bare_us:>13.1f} {sim_us:>12.1f} {sim_us / bare_us:>6.2f}",
            flush=True,
        )
    print(f"{args.points} points; best of {args.repeats}; target ratio <= {TARGET_RATIO}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
