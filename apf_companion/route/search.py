"""Shortest paths over a raster's free cells: Dijkstra from the goal over the 8-connected grid
(scipy's compiled csgraph), and the cell path from any cell back to the goal.

Why Dijkstra from the goal and not A* from the vehicle: one search gives every free cell's
distance to the goal (a navigation function), so the verdict "no route" (the goal's free region
does not hold the vehicle's cell) is as cheap as a route, and scipy's C loop over a 62,500-cell
grid (50 x 50 m at 0.2 m) takes milliseconds where a Python A* takes a tenth of a second or more
(docs/benchmarks.md, "Route").

An edge joins two free cells side by side (cost one cell) or corner to corner (cost sqrt 2
cells). Every point of an edge lies within half its length of one of its ends, so with free cells
keeping the threshold t at their centres (`raster`), an edge keeps t - cell * sqrt(2) / 2: the
route package raises t by that much above the keep-out it wants kept.

Imports `raster` of the package; scipy only inside `distances_to` (its import costs a tenth of a
second, paid by the first route of a process, not by every command that loads the package).
"""

from __future__ import annotations

import math

import numpy as np
import numpy.typing as npt

from apf_companion.route.raster import Raster

IntArray = npt.NDArray[np.int64]
# The four edge directions each cell owns (the other four are its neighbours' edges).
_STEPS = ((1, 0), (0, 1), (1, 1), (1, -1))


def warm_up() -> None:
    """Import what a route's grid search needs (scipy's csgraph and ndimage), so that the first
    route of a process does not pay for it (0.15 s warm, 0.5 s cold): the daemon calls this before
    it starts its control loop, where that import would make ticks late."""
    import scipy.ndimage
    import scipy.sparse.csgraph  # noqa: F401


def distances_to(
    raster: Raster, goal_cell: tuple[int, int], penalty: npt.NDArray[np.float64] | None = None
) -> tuple[npt.NDArray[np.float64], IntArray]:
    """Every cell's path cost to ``goal_cell`` over free cells (inf where none) and its
    predecessor towards the goal (a flat index, -9999 at the goal and where unreachable).

    An edge costs its length times 1 + the mean ``penalty`` of its two cells (none: its length,
    m), so a penalty that grows near the walls keeps paths off them where there is room."""
    from scipy.sparse import coo_matrix  # see the module docstring
    from scipy.sparse.csgraph import dijkstra

    nx, ny = raster.shape
    free = ~raster.blocked
    index = np.arange(nx * ny, dtype=np.int64).reshape(nx, ny)
    rows: list[IntArray] = []
    cols: list[IntArray] = []
    weights: list[npt.NDArray[np.float64]] = []
    for di, dj in _STEPS:
        a_i = slice(0, nx - di)
        b_i = slice(di, nx)
        a_j = slice(max(-dj, 0), ny - max(dj, 0))
        b_j = slice(max(dj, 0), ny - max(-dj, 0))
        both = free[a_i, a_j] & free[b_i, b_j]
        src = index[a_i, a_j][both]
        dst = index[b_i, b_j][both]
        rows.append(src)
        cols.append(dst)
        length = raster.cell_m * (math.sqrt(2.0) if di and dj else 1.0)
        if penalty is None:
            weights.append(np.full(src.shape[0], length))
        else:
            flat = penalty.ravel()
            weights.append(length * (1.0 + 0.5 * (flat[src] + flat[dst])))
    graph = coo_matrix(
        (np.concatenate(weights), (np.concatenate(rows), np.concatenate(cols))),
        shape=(nx * ny, nx * ny),
    ).tocsr()
    goal = int(index[goal_cell])
    dist, pred = dijkstra(graph, directed=False, indices=goal, return_predecessors=True)
    return (
        np.asarray(dist, dtype=np.float64).reshape(nx, ny),
        np.asarray(pred, dtype=np.int64).reshape(nx, ny),
    )


def cell_path(pred: IntArray, start_cell: tuple[int, int]) -> list[tuple[int, int]]:
    """The cells from ``start_cell`` to the goal, following the predecessors."""
    ny = pred.shape[1]
    path = [start_cell]
    flat = pred.ravel()
    here = start_cell[0] * ny + start_cell[1]
    while True:
        nxt = int(flat[here])
        if nxt < 0:
            return path
        path.append((nxt // ny, nxt % ny))
        here = nxt
