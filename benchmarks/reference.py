"""The shortest collision-free path in the plane: a visibility graph over inflated obstacles.

The benchmarks' yardstick for path length (the planner's path over this one). Every obstacle is
grown by the robot radius (its Minkowski sum with a disc) into a convex polygon: a point or a
sphere becomes a disc, a segment a capsule, each piece of a polyline its own capsule, a convex
polygon its rounded footprint. The round parts are replaced by regular polygons circumscribed
about them (``sides`` per full turn), so the grown obstacles contain the true ones and every
reference path keeps the radius. The shortest path among polygons runs along straight lines
between polygon vertices (the visibility graph; Lozano-Perez and Wesley 1979, de Berg et al.,
"Computational Geometry", ch. 15), found here by A* with the straight-line heuristic.

Exact where the grown obstacles are polygons (polygons and segments with no inflation). Where they
are round the reference can only be longer than the true shortest path, and no longer than the
way round circles through the polygons' corners, a radius larger by 1 / cos(pi / sides) (0.9 % at
24 sides; the path round a 1.6 m disc 5 m away is 0.06 % long). A polygon that is not convex is
taken as its convex hull (conservative: the reference never cuts a corner).
Only x and y are used: the obstacles span every altitude.

Pure numpy: no files, no clock.
"""

from __future__ import annotations

import heapq
import itertools
import math
from collections.abc import Iterable, Sequence
from dataclasses import dataclass

import numpy as np

from apf_companion.geometry import FloatArray, Primitive

SIDES = 24  # corners of the polygon that stands for a full circle
# Obstacles are shrunk by this much before a segment is tested against them, so a path that runs
# along an edge or through a shared vertex is not blocked by rounding, m.
TOLERANCE_M = 1e-9
# A grown radius is never below this, so a zero-width wall (a segment, no radius) still blocks, m.
MIN_RADIUS_M = 1e-6


@dataclass(frozen=True, eq=False)
class ReferencePath:
    """The shortest path found: its length (inf if none) and its vertices (M, 2), start first."""

    length_m: float
    vertices: FloatArray

    @property
    def exists(self) -> bool:
        return math.isfinite(self.length_m)


def convex_hull(points: FloatArray) -> FloatArray:
    """The convex hull of (N, 2) points, counter-clockwise, no repeated or collinear vertex
    (Andrew's monotone chain)."""
    pts = np.unique(np.asarray(points, dtype=np.float64)[:, :2], axis=0)
    if len(pts) <= 2:
        return pts

    def half(ordered: Iterable[FloatArray]) -> list[FloatArray]:
        chain: list[FloatArray] = []
        for p in ordered:
            while len(chain) >= 2:
                o, a = chain[-2], chain[-1]
                if (a[0] - o[0]) * (p[1] - o[1]) - (a[1] - o[1]) * (p[0] - o[0]) > 0:
                    break
                chain.pop()
            chain.append(p)
        return chain

    lower = half(pts)
    upper = half(pts[::-1])
    return np.array(lower[:-1] + upper[:-1])


def grow(core: FloatArray, radius_m: float, sides: int = SIDES) -> FloatArray:
    """The convex hull of ``core`` (K, 2) grown by a disc of ``radius_m``, each disc replaced by
    the regular ``sides``-gon circumscribed about it: a convex polygon (counter-clockwise)."""
    if radius_m <= MIN_RADIUS_M:
        sides = 4  # a sharp corner: a square of MIN_RADIUS_M adds nothing but nodes
    radius = max(radius_m, MIN_RADIUS_M) / math.cos(math.pi / sides)
    angles = np.arange(sides) * (2.0 * math.pi / sides)
    ring = radius * np.stack([np.cos(angles), np.sin(angles)], axis=1)
    corners = (np.asarray(core, dtype=np.float64)[:, None, :2] + ring[None, :, :]).reshape(-1, 2)
    return convex_hull(corners)


def grown_obstacles(
    primitives: Sequence[Primitive], radius_m: float, sides: int = SIDES
) -> list[FloatArray]:
    """Every primitive grown by ``radius_m`` (plus its own inflation radius) into convex
    polygons: one per point, sphere, segment, polyline piece, polygon and cloud point."""
    polygons: list[FloatArray] = []
    for prim in primitives:
        pts = prim.points[:, :2]
        reach = radius_m + prim.radius
        if prim.kind in ("segment", "polyline"):
            for a, b in itertools.pairwise(pts):
                polygons.append(grow(np.stack([a, b]), reach, sides))
        elif prim.kind == "polygon":
            polygons.append(grow(pts, reach, sides))
        else:  # point, sphere, cloud: a disc around each point
            polygons.extend(grow(p[None, :], reach, sides) for p in pts)
    return polygons


class _HalfPlanes:
    """The grown polygons as half-planes n . x <= c (padded to one width by repeating an edge),
    shrunk by TOLERANCE_M, for the vectorised clipping of many segments at once."""

    def __init__(self, polygons: Sequence[FloatArray]) -> None:
        width = max((len(p) for p in polygons), default=1)
        self.normals = np.zeros((len(polygons), width, 2))
        self.offsets = np.zeros((len(polygons), width))
        for i, poly in enumerate(polygons):
            edges = np.roll(poly, -1, axis=0) - poly
            normals = np.stack([edges[:, 1], -edges[:, 0]], axis=1)  # outward for CCW
            normals /= np.linalg.norm(normals, axis=1)[:, None]
            offsets = np.einsum("kd,kd->k", normals, poly) - TOLERANCE_M
            pad = width - len(poly)
            self.normals[i] = np.vstack([normals, np.repeat(normals[-1:], pad, axis=0)])
            self.offsets[i] = np.concatenate([offsets, np.repeat(offsets[-1:], pad)])

    def inside(self, points: FloatArray) -> np.ndarray:
        """(N,) True where a point is strictly inside some polygon."""
        if not len(self.offsets):
            return np.zeros(len(points), dtype=bool)
        side = np.einsum("pkd,nd->npk", self.normals, points) - self.offsets[None]
        return np.asarray((side < 0).all(axis=2).any(axis=1))

    def visible(self, origin: FloatArray, targets: FloatArray) -> np.ndarray:
        """(N,) True where the segment origin -> target crosses no polygon's interior
        (Cyrus-Beck clipping of every segment against every polygon)."""
        if not len(self.offsets):
            return np.ones(len(targets), dtype=bool)
        # Along p(t) = origin + t d, t in [0, 1]: inside half-plane k while a_k + t b_k <= 0.
        a = np.einsum("pkd,d->pk", self.normals, origin) - self.offsets  # (P, K)
        b = np.einsum("pkd,nd->npk", self.normals, targets - origin)  # (N, P, K)
        a = np.broadcast_to(a, b.shape)
        with np.errstate(divide="ignore", invalid="ignore"):
            t = -a / b
        entering = b < 0
        leaving = b > 0
        parallel_out = ~entering & ~leaving & (a > 0)
        t_in = np.maximum(np.where(entering, t, -np.inf).max(axis=2), 0.0)
        t_out = np.minimum(np.where(leaving, t, np.inf).min(axis=2), 1.0)
        blocked = (t_out > t_in) & ~parallel_out.any(axis=2)
        return np.asarray(~blocked.any(axis=1))


def shortest_path(
    start: Sequence[float] | FloatArray,
    goal: Sequence[float] | FloatArray,
    primitives: Sequence[Primitive],
    radius_m: float,
    sides: int = SIDES,
) -> ReferencePath:
    """The shortest path from ``start`` to ``goal`` keeping ``radius_m`` from every obstacle
    surface (see the module docstring); length inf when start or goal is inside a grown
    obstacle or no path exists."""
    s = np.asarray(start, dtype=np.float64)[:2]
    g = np.asarray(goal, dtype=np.float64)[:2]
    polygons = grown_obstacles(primitives, radius_m, sides)
    planes = _HalfPlanes(polygons)
    none = ReferencePath(math.inf, np.zeros((0, 2)))
    if planes.inside(np.stack([s, g])).any():
        return none
    corners = np.vstack(polygons) if polygons else np.zeros((0, 2))
    corners = corners[~planes.inside(corners)] if len(corners) else corners
    nodes = np.vstack([s, g, corners])
    to_goal = np.linalg.norm(nodes - g, axis=1)
    cost = np.full(len(nodes), math.inf)
    parent = np.full(len(nodes), -1)
    closed = np.zeros(len(nodes), dtype=bool)
    cost[0] = 0.0
    queue = [(float(to_goal[0]), 0)]
    while queue:
        _, i = heapq.heappop(queue)
        if closed[i]:
            continue
        if i == 1:
            return ReferencePath(float(cost[1]), _trace(nodes, parent))
        closed[i] = True
        open_ = np.flatnonzero(~closed)
        through = cost[i] + np.linalg.norm(nodes[open_] - nodes[i], axis=1)
        better = through < cost[open_]
        candidates, through = open_[better], through[better]
        seen = planes.visible(nodes[i], nodes[candidates])
        for j, c in zip(candidates[seen], through[seen], strict=True):
            cost[j] = c
            parent[j] = i
            heapq.heappush(queue, (float(c + to_goal[j]), int(j)))
    return none


def _trace(nodes: FloatArray, parent: np.ndarray) -> FloatArray:
    chain = [1]
    while chain[-1] != 0:
        chain.append(int(parent[chain[-1]]))
    return nodes[chain[::-1]]
