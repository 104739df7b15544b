"""What one replan of the global route costs (issue 23), against map size and obstacle count.

Worlds drawn here: a square of side L filled with 7 m rooms (2.8 m doors, seeded), from the
corner room to the opposite one, its walls given as segments (what a map server sends) or as a
cloud of points 0.1 m apart (what a lidar's fused returns look like); and L x L with N seeded
random 3 m walls. Each replan is `apf_companion.route.plan_route` from scratch (raster, Dijkstra,
smoothing, easing), with the daemon's keep-out (0.75 m) and default g0 (1.0 m), on an
`ObstacleSet` built once, as the daemon's snapshot is; the time is the median
and the worst of ``--repeat`` runs, on this machine's clock. The daemon's tick is 50 ms at 20 Hz:
a replan there happens at most once a second (`route.REPLAN_PERIOD_S`) or when the route is
blocked.

    .venv/bin/python benchmarks/route_replan.py [--repeat N]
"""

from __future__ import annotations

import argparse
import statistics
import time

import numpy as np

from apf_companion.geometry import ObstacleSet, Primitive
from apf_companion.route import default_cell_m, ease_clearance_m, plan_route

KEEP_OUT_M = 0.75  # the daemon's planner radius for a 0.3 m vehicle with a 0.3 m margin
G0_M = 1.0  # the daemon's default influence distance: the cell and the corners' easing follow it
CELL_M = default_cell_m(G0_M)
EASE_M = ease_clearance_m(KEEP_OUT_M, G0_M)
ROOM_M = 7.0
DOOR_M = 2.8
WALL_R_M = 0.1


def rooms(side_m: float, seed: int) -> list[tuple[tuple[float, float], tuple[float, float]]]:
    """Walls of a grid of rooms: every inner wall between two rooms has one door, placed at
    random along it; the outer box is whole."""
    rng = np.random.default_rng(seed)
    n = max(int(side_m // ROOM_M), 1)
    size = n * ROOM_M
    walls: list[tuple[tuple[float, float], tuple[float, float]]] = [
        ((0.0, 0.0), (size, 0.0)),
        ((size, 0.0), (size, size)),
        ((size, size), (0.0, size)),
        ((0.0, size), (0.0, 0.0)),
    ]
    for k in range(1, n):
        line = k * ROOM_M
        for cell in range(n):
            lo = cell * ROOM_M
            door = lo + float(rng.uniform(0.6, ROOM_M - DOOR_M - 0.6))
            for a, b in ((lo, door), (door + DOOR_M, lo + ROOM_M)):
                walls.append(((line, a), (line, b)))
                walls.append(((a, line), (b, line)))
    return walls


def as_segments(walls: list[tuple[tuple[float, float], tuple[float, float]]]) -> list[Primitive]:
    return [Primitive("segment", np.array([a, b]), WALL_R_M) for a, b in walls]


def as_cloud(walls: list[tuple[tuple[float, float], tuple[float, float]]]) -> list[Primitive]:
    points = []
    for a, b in walls:
        pa, pb = np.array(a), np.array(b)
        count = max(int(np.linalg.norm(pb - pa) / 0.1), 1)
        t = np.linspace(0.0, 1.0, count + 1)[:, None]
        points.append(pa + (pb - pa) * t)
    return [Primitive("cloud", np.vstack(points))]


def random_walls(side_m: float, count: int, seed: int) -> list[Primitive]:
    """``count`` walls of 3 m at seeded places and headings, none within 3 m of the ends
    (1, side / 2) and (side - 1, side / 2)."""
    rng = np.random.default_rng(seed)
    ends = np.array([[1.0, side_m / 2], [side_m - 1.0, side_m / 2]])
    prims: list[Primitive] = []
    while len(prims) < count:
        a = rng.uniform(2.0, side_m - 2.0, size=2)
        angle = rng.uniform(0.0, np.pi)
        b = a + 3.0 * np.array([np.cos(angle), np.sin(angle)])
        wall = Primitive("segment", np.array([a, b]), WALL_R_M)
        if (
            ObstacleSet.build([wall]).distance(ends[0]) > 3.0
            and ObstacleSet.build([wall]).distance(ends[1]) > 3.0
        ):
            prims.append(wall)
    return prims


def timed(
    prims: list[Primitive], start: np.ndarray, goal: np.ndarray, repeat: int
) -> tuple[float, float, str]:
    world = ObstacleSet.build(prims, cell_size_m=1.0)
    plan_route(start, goal, world, KEEP_OUT_M, CELL_M, EASE_M)  # scipy's import, the caches
    times = []
    outcome = ""
    for _ in range(repeat):
        began = time.perf_counter()
        planned = plan_route(start, goal, world, KEEP_OUT_M, CELL_M, EASE_M)
        times.append(time.perf_counter() - began)
        route = planned.route
        outcome = (
            f"{route.length_m:.1f} m, {route.points.shape[0]} points, cell {route.cell_m:.2f}"
            if route is not None
            else str(planned.reason)
        )
    return statistics.median(times) * 1e3, max(times) * 1e3, outcome


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--repeat", type=int, default=5)
    args = parser.parse_args()
    print(f"{'world':34} {'primitives':>10} {'median_ms':>10} {'worst_ms':>9}  route")
    for side in (14.0, 28.0, 49.0, 70.0):
        walls = rooms(side, seed=1)
        n = int(side // ROOM_M)
        start = np.array([ROOM_M / 2, ROOM_M / 2])
        goal = np.array([n * ROOM_M - ROOM_M / 2] * 2)
        for label, prims in (("segments", as_segments(walls)), ("cloud", as_cloud(walls))):
            count = sum(p.points.shape[0] if p.kind == "cloud" else 1 for p in prims)
            med, worst, outcome = timed(prims, start, goal, args.repeat)
            name = f"rooms {n * ROOM_M:.0f} x {n * ROOM_M:.0f} m, {label}"
            print(f"{name:34} {count:>10} {med:>10.1f} {worst:>9.1f}  {outcome}", flush=True)
    for count in (10, 50, 200, 800):
        prims = random_walls(50.0, count, seed=2)
        # A wall across the line, so that the grid is searched (a clear line takes no grid).
        prims.append(Primitive("segment", np.array([[25.0, 10.0], [25.0, 40.0]]), WALL_R_M))
        start, goal = np.array([1.0, 25.0]), np.array([49.0, 25.0])
        med, worst, outcome = timed(prims, start, goal, args.repeat)
        name = f"50 x 50 m, {count} random walls"
        print(f"{name:34} {count + 1:>10} {med:>10.1f} {worst:>9.1f}  {outcome}", flush=True)


if __name__ == "__main__":
    main()
