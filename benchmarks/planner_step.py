"""Time per planner step against the number of obstacle points, both planners, beside a
straightforward pure-Python loop over every point (the reference), and the snapshot build time.

Obstacle points are spread uniformly over a square map whose side grows with their number (a
constant 0.5 points per square metre, so the route meets a few of them within g0 whatever the map
size: the figure shows that the cost follows what is near, not the size of the map). They are
given as one sensor cloud, which `ObstacleSet.build` groups into field primitives. The route
crosses the middle of the map (30 m, g0 = 1 m, step 0.1 m, robot radius 0.05 m, escape on);
a planner step is one `plan_step` call, with its local query and whole-segment safety check.
The reference step computes the classic force with a Python loop over all N points (no safety
check at all, so the ratio flatters the reference).

    .venv/bin/python benchmarks/planner_step.py [--quick] [--seed N]
"""

from __future__ import annotations

import argparse
import math
import time

import numpy as np

from apf_companion.geometry import FloatArray, ObstacleSet, Primitive
from apf_companion.planner import PlannerKind, PlannerParams, PlannerState, plan_step

DENSITY_PER_M2 = 0.5  # obstacle points per square metre of map
ROUTE_M = 30.0  # length of the route across the middle of the map
PARAMS = PlannerParams(g0=1.0, step=0.1, robot_radius_m=0.05, escape=True)
SIZES = (10, 100, 1_000, 10_000, 100_000, 1_000_000)  # obstacle points, the maps in turn


def draw_map(rng: np.random.Generator, n: int) -> tuple[FloatArray, FloatArray, FloatArray]:
    """The map of ``n`` points drawn from ``rng``: the points (those near the start or the goal
    removed), the start and the goal."""
    side = max(math.sqrt(n / DENSITY_PER_M2), ROUTE_M + 4.0)
    centre = side / 2.0
    start = np.array([centre - ROUTE_M / 2, centre])
    goal = np.array([centre + ROUTE_M / 2, centre])
    points = rng.uniform(0.0, side, size=(n, 2))
    # Keep the start and the goal free, so every walk begins and ends where it can.
    free = (np.linalg.norm(points - start, axis=1) > 1.0) & (
        np.linalg.norm(points - goal, axis=1) > 1.0
    )
    return points[free], start, goal


def planner_step_us(
    world: ObstacleSet, start: FloatArray, goal: FloatArray, kind: PlannerKind, steps: int
) -> tuple[float, int]:
    """Mean wall time of one plan_step along the walk (best of three walks) and its length."""
    params = PlannerParams(**{**PARAMS.__dict__, "kind": kind})
    best = math.inf
    taken = 0
    for _ in range(3):
        position, state = start, PlannerState.initial()
        taken = 0
        began = time.perf_counter()
        for _ in range(steps):
            result = plan_step(position, goal, world, params, state)
            taken += 1
            if result.status in ("reached", "stalled", "blocked"):
                break
            position, state = result.setpoint, result.state
        best = min(best, (time.perf_counter() - began) / taken)
    return best * 1e6, taken


def python_loop_step_us(points: list[tuple[float, float]], start: FloatArray, calls: int) -> float:
    """Mean wall time of the reference: the classic force by a Python loop over every point."""
    g0, z, k_s = PARAMS.g0, PARAMS.z_effective, PARAMS.k_s
    goal_x, goal_y = float(start[0]) + ROUTE_M, float(start[1])
    began = time.perf_counter()
    for i in range(calls):
        x, y = float(start[0]) + 0.1 * i, float(start[1])
        fx, fy = k_s * (goal_x - x), k_s * (goal_y - y)
        for px, py in points:
            dx, dy = x - px, y - py
            d = math.sqrt(dx * dx + dy * dy)
            if 0.0 < d < g0:
                magnitude = z * (1.0 / d - 1.0 / g0) / (d * d * d)
                fx += magnitude * dx
                fy += magnitude * dy
        norm = math.hypot(fx, fy)
        _heading = (fx / norm, fy / norm) if norm > 0 else (0.0, 0.0)
    return (time.perf_counter() - began) / calls * 1e6


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--quick", action="store_true", help="fewer sizes and steps")
    parser.add_argument("--seed", type=int, default=7)
    args = parser.parse_args()
    sizes = [10, 1_000, 100_000] if args.quick else list(SIZES)
    steps = 150 if args.quick else 300
    rng = np.random.default_rng(args.seed)
    print(
        f"{'points':>9} {'fields':>8} {'build_s':>8} {'apf_us':>8} {'mod_us':>8} "
        f"{'steps':>6} {'python_us':>11} {'ratio':>7}"
    )
    for n in sizes:
        points, start, goal = draw_map(rng, n)
        began = time.perf_counter()
        world = ObstacleSet.build([Primitive("cloud", points)], cell_size_m=PARAMS.g0)
        build_s = time.perf_counter() - began
        apf_us, taken = planner_step_us(world, start, goal, "apf", steps)
        mod_us, _ = planner_step_us(world, start, goal, "modified", steps)
        reference = [(float(p[0]), float(p[1])) for p in points]
        calls = max(1, min(200, 2_000_000 // max(1, len(points))))
        python_us = python_loop_step_us(reference, start, calls)
        ratio = python_us / max(apf_us, mod_us)
        print(
            f"{len(points):>9} {world.field_count:>8} {build_s:>8.3f} {apf_us:>8.1f} "
            f"{mod_us:>8.1f} {taken:>6} {python_us:>11.1f} {ratio:>7.1f}",
            flush=True,
        )


if __name__ == "__main__":
    main()
