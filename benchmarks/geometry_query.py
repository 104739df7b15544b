"""Build time and per-call query / distance / segment_clearance times of `ObstacleSet`.

Obstacle points are spread uniformly over a square map whose side grows with their number (a
constant density of 0.5 points per square metre, so a g0 = 1 m query sees a few of them whatever
the map size), given as one sensor cloud; a second layout gives the same density as short wall
segments. Queries follow a straight route across the map in steps of 0.1 m, as the planner does:
query(x, g0) then segment_clearance(x, x + step).

A second table times the daemon's OBSTACLE_DISTANCE (apf_companion.proximity, sent at 10 Hz) on
the same layouts, 1,000 to 100,000 points, at positions along the same route, with the message's
default range (30 m): cut anew every message (`obstacle_distance`, what the daemon did before),
then through a kept `SectorMap` (what it does now: each source's obstacles cut once while in
force, and gridded from their second message on), its first message (a new report) apart.

    .venv/bin/python benchmarks/geometry_query.py [--quick] [--seed N]
"""

from __future__ import annotations

import argparse
import math
import time
from collections.abc import Callable

import numpy as np

from apf_companion.geometry import ObstacleSet, Primitive
from apf_companion.proximity import SectorMap, obstacle_distance

DENSITY_PER_M2 = 0.5  # obstacle points per square metre of map
G0_M = 1.0  # influence distance = cell size, as the planner uses it
STEP_M = 0.1  # the planner's step length


def _per_call_us(fn: Callable[[int], object], calls: int) -> float:
    """Mean wall time of fn(i) for i < calls, best of three rounds, in microseconds."""
    best = math.inf
    for _ in range(3):
        start = time.perf_counter()
        for i in range(calls):
            fn(i)
        best = min(best, (time.perf_counter() - start) / calls)
    return best * 1e6


def _layout(kind: str, n: int, rng: np.random.Generator) -> tuple[list[Primitive], float]:
    side = math.sqrt(n / DENSITY_PER_M2)
    if kind == "cloud":
        pts = rng.uniform(0.0, side, size=(n, 2))
        return [Primitive("cloud", pts)], side
    # Walls: n / 10 polylines of 10 vertices each, 0.3 m apart, in random directions.
    walls = []
    for _ in range(max(1, n // 10)):
        start = rng.uniform(0.0, side, size=2)
        heading = rng.uniform(0.0, 2 * math.pi)
        offs = np.outer(np.arange(10) * 0.3, [math.cos(heading), math.sin(heading)])
        walls.append(Primitive("polyline", start + offs))
    return walls, side


def _measure(obstacles: ObstacleSet, route: np.ndarray, calls: int) -> tuple[float, ...]:
    """Per-call query, segment_clearance and distance times along the route, and mean hits."""
    ends = route + np.array([STEP_M, STEP_M * 0.7]) / math.hypot(1.0, 0.7)
    hits = sum(len(obstacles.query(x, G0_M)) for x in route) / calls
    q_us = _per_call_us(lambda i: obstacles.query(route[i], G0_M), calls)
    c_us = _per_call_us(lambda i: obstacles.segment_clearance(route[i], ends[i]), calls)
    d_us = _per_call_us(lambda i: obstacles.distance(route[i]), calls)
    return q_us, c_us, d_us, hits


def run(sizes: list[int], calls: int, seed: int) -> None:
    rng = np.random.default_rng(seed)
    header = (
        f"{'layout':8} {'points':>9} {'fields':>9} {'build_s':>8} {'query_us':>9} "
        f"{'clear_us':>9} {'q+c_us':>8} {'dist_us':>8} {'hits':>5}"
    )
    print(header)
    print("-" * len(header))
    for kind in ("cloud", "walls"):
        for n in sizes:
            prims, side = _layout(kind, n, rng)
            t0 = time.perf_counter()
            obstacles = ObstacleSet.build(prims, cell_size_m=G0_M)
            build_s = time.perf_counter() - t0
            route = np.linspace([0.0, 0.0], [side, side * 0.7], calls)
            q_us, c_us, d_us, hits = _measure(obstacles, route, calls)
            print(
                f"{kind:8} {n:9d} {obstacles.field_count:9d} {build_s:8.3f} {q_us:9.1f} "
                f"{c_us:9.1f} {q_us + c_us:8.1f} {d_us:8.1f} {hits:5.1f}"
            )


def _proximity_ms(prims: list[Primitive], route: np.ndarray) -> tuple[float, float, float]:
    """ms per OBSTACLE_DISTANCE along ``route``: cut anew, a kept map's first and later ones."""
    group = tuple(prims)  # one source's report
    args = (0.3, 1.0, 0.2, 30.0)  # yaw, band, min and max distance
    messages = route.shape[0]
    anew = _per_call_us(lambda i: obstacle_distance(prims, route[i], *args), messages)
    sectors = SectorMap()
    t0 = time.perf_counter()
    sectors.obstacle_distance([group], route[0], *args)
    first_ms = (time.perf_counter() - t0) * 1e3
    kept = _per_call_us(lambda i: sectors.obstacle_distance([group], route[i], *args), messages)
    return anew / 1e3, first_ms, kept / 1e3


def run_proximity(sizes: list[int], messages: int, seed: int) -> None:
    """OBSTACLE_DISTANCE per message, ms: cut anew, kept (first and later messages)."""
    rng = np.random.default_rng(seed)
    header = f"{'layout':8} {'points':>9} {'anew_ms':>8} {'first_ms':>9} {'kept_ms':>8}"
    print(f"\nOBSTACLE_DISTANCE (72 sectors, 30 m), per message\n{header}")
    print("-" * len(header))
    for kind in ("cloud", "walls"):
        for n in sizes:
            prims, side = _layout(kind, n, rng)
            route = np.linspace(
                [side * 0.2, side * 0.2, 0.0], [side * 0.8, side * 0.6, 0.0], messages
            )
            anew, first_ms, kept = _proximity_ms(prims, route)
            print(f"{kind:8} {n:9d} {anew:8.2f} {first_ms:9.2f} {kept:8.2f}")


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="fewer sizes and calls")
    parser.add_argument("--seed", type=int, default=1, help="random seed of the layouts")
    args = parser.parse_args(argv)
    if args.quick:
        run([10, 1_000, 100_000], calls=300, seed=args.seed)
        run_proximity([1_000, 10_000, 100_000], messages=5, seed=args.seed)
    else:
        run([10, 100, 1_000, 10_000, 100_000, 1_000_000], calls=2_000, seed=args.seed)
        run_proximity([1_000, 10_000, 100_000], messages=20, seed=args.seed)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
