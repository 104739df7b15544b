"""The shortest path by an independent grid search: the route campaign's yardstick (issue 23).

Written apart from the product's route (`apf_companion/route/`) and on purpose unlike it: the
free cells are decided by the exact signed distance of each cell centre
(`ObstacleSet.distance`, one query per cell, no rasterising of samples), the search is A* in plain
Python with a heap over 16 neighbours (the 8 of a king's move and the 8 of a knight's move, so a
path's heading is within 13.3 degrees of any direction and its length at most 2.7 % over the
straight line it stands for), and a move is allowed when its end and the cells it crosses beside
its line are free (a diagonal: one of the two; a knight's move: both).
Nothing is smoothed: the figure is the grid path's own length, from the start to the goal.

The same keep-out as the product: a cell centre is free when its clearance is at least
``keep_out_m``. Unknown space is free, as for the route; only x and y are used.

    from benchmarks.grid_reference import grid_shortest_m
"""

from __future__ import annotations

import heapq
import math
from collections.abc import Sequence

import numpy as np

from apf_companion.geometry import FloatArray, ObstacleSet, Primitive

CELL_M = 0.1
BORDER_M = 2.0
_MOVES = [
    (di, dj)
    for di in range(-2, 3)
    for dj in range(-2, 3)
    if (di, dj) != (0, 0) and math.gcd(abs(di), abs(dj)) == 1
]


def grid_shortest_m(
    start: Sequence[float] | FloatArray,
    goal: Sequence[float] | FloatArray,
    obstacles: Sequence[Primitive],
    keep_out_m: float,
    cell_m: float = CELL_M,
) -> float:
    """Length of the shortest 16-connected grid path from ``start`` to ``goal`` over cells whose
    centre keeps ``keep_out_m`` from every surface (inf when there is none)."""
    s = np.asarray(start, dtype=np.float64)[:2]
    g = np.asarray(goal, dtype=np.float64)[:2]
    index = ObstacleSet.build(list(obstacles), cell_size_m=1.0)
    points = [s, g] + [p.points[:, :2] for p in obstacles]
    every = np.vstack(points)
    lo = every.min(axis=0) - BORDER_M
    hi = every.max(axis=0) + BORDER_M
    nx = math.ceil((hi[0] - lo[0]) / cell_m)
    ny = math.ceil((hi[1] - lo[1]) / cell_m)
    free = np.zeros((nx, ny), dtype=bool)
    for i in range(nx):
        x = lo[0] + (i + 0.5) * cell_m
        for j in range(ny):
            y = lo[1] + (j + 0.5) * cell_m
            free[i, j] = index.distance(np.array([x, y])) >= keep_out_m

    def cell(p: FloatArray) -> tuple[int, int]:
        return int((p[0] - lo[0]) // cell_m), int((p[1] - lo[1]) // cell_m)

    def centre(c: tuple[int, int]) -> FloatArray:
        return lo + (np.array(c, dtype=np.float64) + 0.5) * cell_m

    def nearest_free(p: FloatArray) -> tuple[int, int] | None:
        ci, cj = cell(p)
        best: tuple[float, tuple[int, int]] | None = None
        for i in range(ci - 3, ci + 4):
            for j in range(cj - 3, cj + 4):
                if 0 <= i < nx and 0 <= j < ny and free[i, j]:
                    d = float(np.linalg.norm(centre((i, j)) - p))
                    if best is None or d < best[0]:
                        best = (d, (i, j))
        return None if best is None else best[1]

    a = nearest_free(s)
    b = nearest_free(g)
    if a is None or b is None:
        return math.inf
    free_list = free.tolist()
    goal_i, goal_j = b
    h = cell_m

    def heuristic(i: int, j: int) -> float:
        return h * math.hypot(i - goal_i, j - goal_j)

    best_cost = {a: 0.0}
    heap = [(heuristic(*a), 0.0, a)]
    while heap:
        _, cost, here = heapq.heappop(heap)
        if here == b:
            ends = float(np.linalg.norm(centre(a) - s) + np.linalg.norm(centre(b) - g))
            return cost + ends
        if cost > best_cost.get(here, math.inf):
            continue
        i, j = here
        for di, dj in _MOVES:
            ni, nj = i + di, j + dj
            if not (0 <= ni < nx and 0 <= nj < ny) or not free_list[ni][nj]:
                continue
            if abs(di) == 2 or abs(dj) == 2:
                # A knight's move crosses two cells beside its line: both must be free.
                mi, mj = i + di // 2 if abs(di) == 2 else i, j + dj // 2 if abs(dj) == 2 else j
                oi, oj = (mi + (di if abs(di) == 1 else 0), mj + (dj if abs(dj) == 1 else 0))
                if not (free_list[mi][mj] and free_list[oi][oj]):
                    continue
            elif di and dj and not (free_list[ni][j] or free_list[i][nj]):
                continue
            step = h * math.hypot(di, dj)
            new = cost + step
            if new < best_cost.get((ni, nj), math.inf):
                best_cost[(ni, nj)] = new
                heapq.heappush(heap, (new + heuristic(ni, nj), new, (ni, nj)))
    return math.inf
