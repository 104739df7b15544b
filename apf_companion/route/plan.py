"""One route over the known map: `plan_route(start, goal, obstacles, keep_out_m) -> Planned`.

Owns the whole of one plan: the straight line when it keeps the keep-out (most goals: no grid at
all), else the raster about the known map, start and goal (`raster`), the distances to the goal
(`search`), the ends joined to the grid, and the cell path smoothed by line of sight on the
obstacles themselves (`ObstacleSet.segment_clear`, exact), so a route is a few corner points.

Every leg of a route keeps ``keep_out_m + cell / 4`` from every known surface (the grid's edges by
the raster's threshold, the ends and shortcuts checked exactly). Unknown space is free: the map is
what has been seen. "No route" comes in two kinds: ``enclosed`` (the goal cannot be reached through
the known map even with every cell kept whose centre is outside the keep-out: the vehicle should
hold and say so) and not (the vehicle or the goal within the keep-out, or a gap only the grid
cannot resolve: the APF's escape is the last resort).

Imports `raster` and `search` of the package; of apf_companion `geometry`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from apf_companion.geometry import FloatArray, ObstacleSet
from apf_companion.route.raster import Raster, fence_clear, rasterise
from apf_companion.route.search import cell_path, distances_to

# The finest cell, m: a 2.6 m door keeps 0.8 m of free cells for a 0.75 m planner keep-out.
MAX_CELL_M = 0.2
# Cells of one raster at the most (a 100 x 100 m map at 0.2 m); a larger map takes larger cells.
MAX_CELLS = 250_000
# Free space kept round the known map and the ends, m, so that a route can go round everything.
BORDER_M = 2.0
_SQRT2 = math.sqrt(2.0)
# A cell with no room beyond the threshold costs 1 + PENALTY times its length (see plan_route).
PENALTY = 2.0


@dataclass(frozen=True, eq=False)
class Route:
    """Corner points from where it was planned to the goal, (K, d) with K >= 2, and its length."""

    points: FloatArray
    length_m: float
    cell_m: float  # the raster's cell (0 for the straight line, which needs none)


@dataclass(frozen=True, eq=False)
class Planned:
    """One plan's outcome: a route, or None with the reason and whether the goal is enclosed."""

    route: Route | None
    reason: str | None = None
    enclosed: bool = False


def default_cell_m(g0_m: float) -> float:
    """The raster's cell for a planner of influence distance ``g0_m``: a quarter of it, 0.2 m at
    the most (the paper's small scenarios are centimetres across)."""
    return min(MAX_CELL_M, 0.25 * g0_m)


def ease_clearance_m(keep_out_m: float, g0_m: float) -> float:
    """The clearance a route's corners are eased out towards: half the APF's influence distance
    beyond its keep-out (where its repulsion has fallen to a ninth of its value at a quarter)."""
    return keep_out_m + 0.5 * g0_m


def _line(points: list[FloatArray], cell_m: float) -> Route:
    arr = np.asarray(points, dtype=np.float64)
    legs = np.linalg.norm(np.diff(arr, axis=0), axis=1)
    return Route(arr, float(legs.sum()), cell_m)


def _join(
    raster: Raster,
    point: FloatArray,
    obstacles: ObstacleSet,
    clearance_m: float,
    reach_cells: int,
    finite: np.ndarray | None = None,
    fence: FloatArray | None = None,
) -> tuple[int, int] | None:
    """The free cell nearest to ``point`` (within ``reach_cells``) whose centre it sees with
    ``clearance_m`` kept (and inside ``fence``), and (with ``finite``) from which the goal is
    reachable."""
    ci, cj = raster.cell_of(point[:2])
    nx, ny = raster.shape
    i0, i1 = max(ci - reach_cells, 0), min(ci + reach_cells + 1, nx)
    j0, j1 = max(cj - reach_cells, 0), min(cj + reach_cells + 1, ny)
    if i0 >= i1 or j0 >= j1:
        return None
    usable = ~raster.blocked[i0:i1, j0:j1]
    if finite is not None:
        usable &= finite[i0:i1, j0:j1]
    ii, jj = np.nonzero(usable)
    if ii.shape[0] == 0:
        return None
    ii = ii + i0
    jj = jj + j0
    centres = raster.origin + (np.stack([ii, jj], axis=1) + 0.5) * raster.cell_m
    order = np.argsort(((centres - point[:2]) ** 2).sum(axis=1), kind="stable")
    for k in order.tolist():
        centre = _lift(centres[k], point)
        if obstacles.segment_clear(point, centre, clearance_m) and fence_clear(
            point, centre, fence
        ):
            return (int(ii[k]), int(jj[k]))
    return None


def _lift(xy: FloatArray, like: FloatArray) -> FloatArray:
    """``xy`` at the altitude of ``like`` (when ``like`` is 3-D)."""
    if like.shape[0] == 2:
        return xy
    return np.array([xy[0], xy[1], like[2]], dtype=np.float64)


def _room(raster: Raster) -> npt.NDArray[np.float64]:
    """Each cell's distance to the nearest blocked cell, m (0 on a blocked one): how much room
    there is beyond the raster's threshold (scipy's exact Euclidean distance transform)."""
    from scipy.ndimage import distance_transform_edt  # as search's scipy: on the first route

    if not raster.blocked.any():
        return np.full(raster.shape, math.inf)
    return np.asarray(distance_transform_edt(~raster.blocked), dtype=np.float64) * raster.cell_m


def _smooth(
    points: list[FloatArray],
    rooms: list[float],
    obstacles: ObstacleSet,
    clearance_m: float,
    raster: Raster,
    room: npt.NDArray[np.float64],
    want_m: float,
    fence: FloatArray | None = None,
) -> list[FloatArray]:
    """Line-of-sight shortcuts: from each kept point the farthest later point it sees, found by
    galloping then halving (a few line checks per kept point, not one per cell).

    A shortcut must cross free cells only (a free centre keeps the raster's threshold, and every
    point of a cell lies within half its diagonal of it, so the line keeps the clearance), and
    must leave no less room than the path it cuts leaves (up to ``want_m`` and a cell): a
    shortcut across a room does not cut a door's corner. ``rooms[k]`` is the room at
    ``points[k]``. The legs to the ends, whose cells may be blocked, are checked exactly."""
    slack = raster.cell_m

    def sees(ia: int, ib: int) -> bool:
        a, b = points[ia], points[ib]
        cells = raster.line_cells(a, b)
        if cells is not None and not bool(raster.blocked[cells].any()):
            least = float(room[cells].min())
            return least >= min(want_m, min(rooms[ia : ib + 1])) - slack
        # Across a blocked cell (the raster is conservative) only the obstacles can tell; with
        # room wanted, only for a leg to an end, whose cell may be blocked.
        return (
            (ib == ia + 1 or want_m == 0.0)
            and obstacles.segment_clear(a, b, clearance_m)
            and fence_clear(a, b, fence)
        )

    out = [points[0]]
    anchor = 0
    last = len(points) - 1
    while anchor < last:
        good = anchor + 1
        bad = None
        step = 2
        while True:
            probe = min(anchor + step, last)
            if probe <= good:
                break
            if sees(anchor, probe):
                good = probe
                if probe == last:
                    break
                step *= 2
            else:
                bad = probe
                break
        if bad is not None:
            while bad - good > 1:
                mid = (good + bad) // 2
                if sees(anchor, mid):
                    good = mid
                else:
                    bad = mid
        out.append(points[good])
        anchor = good
    return out


def _ease(
    points: list[FloatArray],
    obstacles: ObstacleSet,
    clearance_m: float,
    want_m: float,
    fence: FloatArray | None = None,
) -> list[FloatArray]:
    """Each corner moved straight away from its nearest surface, towards ``want_m`` of
    clearance, as far as its two legs stay clear and it gains clearance (halving the move until
    they do, three times at the most). A taut route grazes its corners at the keep-out, where
    the APF's field is strong and its walker slow to arrive; eased, a door's corner moves towards
    the door's middle and a wall end's corner away from it."""
    out = list(points)
    for k in range(1, len(out) - 1):
        corner = out[k]
        here_m = obstacles.distance(corner)
        if not here_m < want_m:
            continue
        near = obstacles.query(corner, here_m + 1e-6)
        if len(near) == 0:
            continue
        normal = np.array(near.normals[int(np.argmin(near.distances))], dtype=np.float64)
        normal[2:] = 0.0  # in the horizontal plane, at the corner's altitude
        size = float(np.linalg.norm(normal))
        if size == 0.0:
            continue
        move = (want_m - here_m) * normal / size
        for _ in range(3):
            moved = corner + move
            if (
                obstacles.distance(moved) > here_m
                and obstacles.segment_clear(out[k - 1], moved, clearance_m)
                and obstacles.segment_clear(moved, out[k + 1], clearance_m)
                and fence_clear(out[k - 1], moved, fence)
                and fence_clear(moved, out[k + 1], fence)
            ):
                out[k] = moved
                break
            move = 0.5 * move
    return out


def _window(
    start: FloatArray, goal: FloatArray, obstacles: ObstacleSet, cell_m: float
) -> tuple[FloatArray, tuple[int, int], float]:
    """The raster's corner, shape and cell: the known map, start and goal, with a free border."""
    ends = np.vstack([start[:2], goal[:2]])
    lo = ends.min(axis=0)
    hi = ends.max(axis=0)
    bounds = obstacles.bounds
    if bounds is not None:
        lo = np.minimum(lo, bounds[0][:2])
        hi = np.maximum(hi, bounds[1][:2])
    lo = lo - BORDER_M
    hi = hi + BORDER_M
    extent = hi - lo
    cell = max(cell_m, math.sqrt(float(extent[0] * extent[1]) / MAX_CELLS))
    shape = (max(math.ceil(extent[0] / cell), 1), max(math.ceil(extent[1] / cell), 1))
    return lo, shape, cell


def plan_route(
    start: FloatArray,
    goal: FloatArray,
    obstacles: ObstacleSet,
    keep_out_m: float,
    cell_m: float = MAX_CELL_M,
    ease_m: float = 0.0,
    fence: FloatArray | None = None,
) -> Planned:
    """The shortest route from ``start`` to ``goal`` that keeps ``keep_out_m`` (and a quarter
    cell) from every surface of ``obstacles``, unknown space free (see the module docstring).

    ``fence``: the geofence's polygon (K, 2) in x/y; the route stays inside it (the raster's
    cells outside it and within half a cell's diagonal and a quarter cell of its edges blocked,
    every leg checked exactly against its edges). A goal outside it has no route.

    ``ease_m``: the clearance the corners are eased out towards (`_ease`), where there is room;
    the APF's influence distance g0 beyond the keep-out is what the service and `simulate` ask.
    In 3-D the route lies in the horizontal plane, over the altitude band between start and
    goal (`raster.rasterise`), its points' altitudes taken along it from start to goal."""
    start = np.asarray(start, dtype=np.float64)
    goal = np.asarray(goal, dtype=np.float64)
    if fence is not None and not fence_clear(goal, goal, fence):
        return Planned(None, "the goal lies outside the geofence")
    if obstacles.segment_clear(start, goal, keep_out_m) and fence_clear(start, goal, fence):
        return Planned(_line([start, goal], 0.0))
    origin, shape, cell = _window(start, goal, obstacles, cell_m)
    clearance = keep_out_m + 0.25 * cell
    band = None
    if start.shape[0] == 3:
        band = (min(float(start[2]), float(goal[2])), max(float(start[2]), float(goal[2])))
    raster = rasterise(
        obstacles.primitives,
        origin,
        shape,
        cell,
        clearance + 0.5 * _SQRT2 * cell,
        band,
        fence,
        (0.5 * _SQRT2 + 0.25) * cell,
    )
    reach = math.ceil((clearance + cell) / cell) + 1
    goal_cell = _join(raster, goal, obstacles, clearance, reach, None, fence)
    if goal_cell is None:
        return Planned(None, "the goal lies within the keep-out of a known obstacle")
    room = _room(raster)
    # Cells with less room than half the way to the eased clearance cost up to three times their
    # length: where there is room, the path keeps off the walls and meets a door square on.
    want_m = max(ease_m - clearance, 0.0)
    penalty = None
    if want_m > 0.0:
        penalty = PENALTY * np.clip((want_m - room) / want_m, 0.0, 1.0)
    dist, pred = distances_to(raster, goal_cell, penalty)
    if _join(raster, start, obstacles, clearance, reach, None, fence) is None:
        if fence is not None and not fence_clear(start, start, fence):
            return Planned(None, "the vehicle lies outside the geofence")
        return Planned(None, "the vehicle lies within the keep-out of a known obstacle")
    start_cell = _join(raster, start, obstacles, clearance, reach, np.isfinite(dist), fence)
    if start_cell is None:
        return _no_way(start, goal, obstacles, keep_out_m, raster, fence)
    cells = cell_path(pred, start_cell)
    points = [start] + [_lift(raster.centre(i, j), start) for i, j in cells] + [goal]
    rooms = [0.0] + [float(room[i, j]) for i, j in cells] + [0.0]
    smooth = _smooth(points, rooms, obstacles, clearance, raster, room, want_m, fence)
    smooth = _ease(smooth, obstacles, clearance, ease_m, fence)
    if start.shape[0] == 3:
        smooth = _altitudes(smooth, float(start[2]), float(goal[2]))
    return Planned(_line(smooth, cell))


def _altitudes(points: list[FloatArray], z_start: float, z_goal: float) -> list[FloatArray]:
    """The route's altitude taken evenly along its horizontal length, from start to goal."""
    xy = np.asarray([p[:2] for p in points])
    along = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(xy, axis=0), axis=1))])
    total = float(along[-1])
    out = []
    for p, s in zip(xy, along.tolist(), strict=True):
        z = z_goal if total == 0.0 else z_start + (z_goal - z_start) * s / total
        out.append(np.array([p[0], p[1], z], dtype=np.float64))
    return out


def _no_way(
    start: FloatArray,
    goal: FloatArray,
    obstacles: ObstacleSet,
    keep_out_m: float,
    raster: Raster,
    fence: FloatArray | None = None,
) -> Planned:
    """No route on the conservative raster: enclosed if none either with only the cells whose
    centre lies within the keep-out (or outside the geofence) blocked (a gap narrower than that
    passes nothing)."""
    cell = raster.cell_m
    band = None
    if start.shape[0] == 3:
        band = (min(float(start[2]), float(goal[2])), max(float(start[2]), float(goal[2])))
    # rasterise adds a quarter cell to the threshold (its samples' spacing): take it off, so
    # that only centres truly within the keep-out are blocked.
    loose = rasterise(
        obstacles.primitives,
        raster.origin,
        raster.shape,
        cell,
        keep_out_m - 0.25 * cell,
        band,
        fence,
    )
    gi, gj = loose.cell_of(goal[:2])
    si, sj = loose.cell_of(start[:2])
    if not (loose.inside(gi, gj) and loose.inside(si, sj)):
        return Planned(None, "no route at the route's resolution")
    if loose.blocked[gi, gj] or loose.blocked[si, sj]:
        return Planned(None, "no route at the route's resolution")
    dist, _ = distances_to(loose, (gi, gj))
    if math.isfinite(float(dist[si, sj])):
        return Planned(None, f"no route with {cell:.2f} m cells (a gap the grid cannot resolve)")
    where = "the known map" if fence is None else "the known map within the geofence"
    return Planned(None, f"the goal is enclosed: no way to it through {where}", True)
