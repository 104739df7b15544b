"""The stub's own geometry: how far the vehicle is from the world's obstacles, and what a
horizontal 360-degree scanner on it sees. Pure numpy, no I/O.

The stub is the judge of every flight (collisions, clearance, the proximity its autopilot
reports), so it measures with code of its own, never the product's `apf_companion.geometry` or
`apf_companion.proximity`: one distance bug there would otherwise blind the planner and its
judge together. Simple rather than fast; tests/unit/test_sitl_measure.py cross-checks both
against the product's by property tests.

The primitives' meaning is CONTRACT section 3's (`apf_companion.geometry.Primitive`): a 2-D
primitive spans every altitude (its distance is taken in the horizontal plane), a 3-D one is
measured in 3-D (in the horizontal plane from a 2-D position); point, sphere, segment and polyline
are inflated by their radius; a polygon is a solid footprint (negative inside); a cloud is its
sampled points.

- `Measure.clearance(position)`: the signed distance from ``position`` to the nearest surface,
  exactly: every primitive becomes segments with a radius (a point or a sphere is a segment of
  length 0) and polygons, and each is measured in closed form.
- `Measure.track_clearance(track)`: the least clearance along a track, each leg sampled every
  SAMPLE_M (so at most SAMPLE_M / 2 too high: distance is 1-Lipschitz).
- `Scanner.scan_cm(...)`: per 5-degree element (element i centred i x 5 degrees clockwise from
  the nose), the nearest surface within +-2.5 degrees of it in the horizontal plane through the
  vehicle, among the obstacles whose vertical extent (with their radius) reaches its altitude
  (min_distance everywhere inside an obstacle: blocked every way); see `Scanner`.
"""

from __future__ import annotations

import itertools
import math
from collections.abc import Iterable
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from apf_companion.geometry import Primitive

FloatArray = npt.NDArray[np.float64]

ELEMENTS = 72
ELEMENT_DEG = 5.0
SAMPLE_M = 0.01  # a track's legs are sampled this often (`Measure.track_clearance`)


def _capsules(
    primitives: Iterable[Primitive], dim: int
) -> tuple[FloatArray, FloatArray, FloatArray]:
    """The segments a-b (``dim`` columns) and their radii of every primitive of that dimension
    that is not a polygon: a point, sphere or cloud point is a segment of length 0."""
    a: list[FloatArray] = []
    b: list[FloatArray] = []
    r: list[FloatArray] = []
    for p in primitives:
        if p.kind == "polygon" or p.dim != dim:
            continue
        pts = np.asarray(p.points, dtype=np.float64)
        if p.kind in ("point", "sphere", "cloud"):
            a.append(pts)
            b.append(pts)
            r.append(np.full(len(pts), p.radius))
        else:  # segment, polyline: one piece per edge
            a.append(pts[:-1])
            b.append(pts[1:])
            r.append(np.full(len(pts) - 1, p.radius))
    if not a:
        return np.zeros((0, dim)), np.zeros((0, dim)), np.zeros(0)
    return np.concatenate(a), np.concatenate(b), np.concatenate(r)


def _segment_distances(q: FloatArray, a: FloatArray, b: FloatArray) -> FloatArray:
    """The distance from each point ``q`` (S, d) to each segment a-b (M, d): (S, M)."""
    ab = (b - a)[None, :, :]
    length2 = np.sum(ab * ab, axis=2)
    aq = q[:, None, :] - a[None, :, :]
    safe = np.where(length2 > 0.0, length2, 1.0)
    t = np.where(length2 > 0.0, np.clip(np.sum(aq * ab, axis=2) / safe, 0.0, 1.0), 0.0)
    gap = aq - t[:, :, None] * ab
    # hypot, not the root of the sum of squares: no underflow to 0 for a tiny gap
    out = np.hypot(gap[:, :, 0], gap[:, :, 1])
    return np.hypot(out, gap[:, :, 2]) if gap.shape[2] == 3 else out


def _inside(q: FloatArray, ring: FloatArray) -> bool:
    """``q`` (x, y) inside the polygon ``ring`` (K, 2), by counting the edges a ray along +x
    from it crosses (even-odd)."""
    x0, y0 = ring[:, 0], ring[:, 1]
    x1, y1 = np.roll(x0, -1), np.roll(y0, -1)
    straddles = (y0 > q[1]) != (y1 > q[1])
    if not straddles.any():
        return False
    x0, y0, x1, y1 = x0[straddles], y0[straddles], x1[straddles], y1[straddles]
    x_cross = x0 + (q[1] - y0) * (x1 - x0) / (y1 - y0)
    return bool(np.count_nonzero(x_cross > q[0]) % 2)


@dataclass(frozen=True, eq=False)
class Measure:
    """The world's obstacles, taken apart once for `clearance`."""

    a3: FloatArray
    b3: FloatArray
    r3: FloatArray
    a2: FloatArray
    b2: FloatArray
    r2: FloatArray
    polygons: tuple[FloatArray, ...]  # each (K, 2)

    @staticmethod
    def of(primitives: Iterable[Primitive]) -> Measure:
        prims = tuple(primitives)
        a3, b3, r3 = _capsules(prims, 3)
        a2, b2, r2 = _capsules(prims, 2)
        polygons = tuple(
            np.asarray(p.points[:, :2], dtype=np.float64) for p in prims if p.kind == "polygon"
        )
        return Measure(a3, b3, r3, a2, b2, r2, polygons)

    def clearance(self, position: tuple[float, ...] | FloatArray) -> float:
        """The signed distance from ``position`` (2 or 3 coordinates) to the nearest obstacle
        surface: negative inside one, inf with no obstacle."""
        q = np.asarray(position, dtype=np.float64).reshape(1, -1)
        return float(self.clearances(q)[0])

    def clearances(self, positions: FloatArray) -> FloatArray:
        """`clearance` of each row of ``positions`` (S, 2 or 3)."""
        q = np.asarray(positions, dtype=np.float64)
        best = np.full(q.shape[0], math.inf)
        if len(self.r3):
            if q.shape[1] == 3:
                d = _segment_distances(q, self.a3, self.b3)
            else:
                d = _segment_distances(q[:, :2], self.a3[:, :2], self.b3[:, :2])
            best = np.minimum(best, np.min(d - self.r3, axis=1))
        if len(self.r2):
            d = _segment_distances(q[:, :2], self.a2, self.b2)
            best = np.minimum(best, np.min(d - self.r2, axis=1))
        for ring in self.polygons:
            edge = np.min(_segment_distances(q[:, :2], ring, np.roll(ring, -1, axis=0)), axis=1)
            inside = np.array([_inside(row, ring) for row in q[:, :2]], dtype=bool)
            best = np.minimum(best, np.where(inside, -edge, edge))
        return best

    def track_clearance(self, track: FloatArray) -> float:
        """The least `clearance` along ``track`` (K, 2 or 3), each leg sampled every SAMPLE_M;
        inf for an empty track."""
        pts = np.asarray(track, dtype=np.float64)
        if not len(pts):
            return math.inf
        legs = [pts[:1]]
        for start, end in itertools.pairwise(pts):
            n = math.ceil(float(np.linalg.norm(end - start)) / SAMPLE_M)
            if n > 0:
                legs.append(start + np.linspace(0.0, 1.0, n + 1)[1:, None] * (end - start))
        samples = np.concatenate(legs)
        return min(
            float(np.min(self.clearances(samples[i : i + 2048])))
            for i in range(0, len(samples), 2048)
        )


def _ray_circle(u: FloatArray, c: FloatArray, r: FloatArray) -> FloatArray:
    """The first hit of each ray from the origin along unit ``u`` (R, 2) with each circle of
    centre ``c`` (M, 2) and radius ``r`` (M,), the origin outside them all: (R, M), inf where
    it misses."""
    along = u @ c.T  # (R, M): where each ray passes nearest each centre
    disc = along * along - np.sum(c * c, axis=1)[None, :] + (r * r)[None, :]
    with np.errstate(invalid="ignore"):
        s = along - np.sqrt(disc)
    return np.where((disc >= 0.0) & (r[None, :] > 0.0) & (s >= 0.0), s, math.inf)


def _ray_segment(u: FloatArray, p0: FloatArray, p1: FloatArray) -> FloatArray:
    """The hit of each ray from the origin along ``u`` (R, 2) with each segment p0-p1 (M, 2):
    (R, M), inf where it misses (or runs along it)."""
    e = p1 - p0
    denom = u[:, 0:1] * e[None, :, 1] - u[:, 1:2] * e[None, :, 0]  # cross(u, e)
    with np.errstate(divide="ignore", invalid="ignore"):
        s = (p0[None, :, 0] * e[None, :, 1] - p0[None, :, 1] * e[None, :, 0]) / denom
        w = (p0[None, :, 0] * u[:, 1:2] - p0[None, :, 1] * u[:, 0:1]) / denom
    hit = (denom != 0.0) & (s >= 0.0) & (w >= 0.0) & (w <= 1.0)
    return np.where(hit, s, math.inf)


@dataclass(frozen=True, eq=False)
class Scanner:
    """A horizontal 360-degree scanner's view of fixed obstacles: every primitive cut into
    capsules (x, y ends, a radius: a point or sphere has both ends at its centre; a polygon's
    edges have radius 0 and the polygon's inside counts as well), each with the vertical extent
    it reaches (every altitude for a 2-D primitive or a polygon).

    An element's nearest surface within its wedge, for one capsule (convex), is the capsule's
    nearest point when that lies in the wedge, else on one of the wedge's two edge rays (the
    nearest point of a convex set under a convex constraint lies on the constraint's boundary):
    so each element is the least, over the capsules, of those candidates."""

    a: FloatArray  # (M, 2)
    b: FloatArray
    r: FloatArray
    low: FloatArray  # (M,) the lowest z each reaches, with its radius (-inf: every altitude)
    high: FloatArray
    polygons: tuple[FloatArray, ...]

    @staticmethod
    def of(primitives: Iterable[Primitive]) -> Scanner:
        a: list[FloatArray] = []
        b: list[FloatArray] = []
        r: list[float] = []
        low: list[float] = []
        high: list[float] = []
        polygons: list[FloatArray] = []
        for p in primitives:
            pts = np.asarray(p.points, dtype=np.float64)
            if p.kind == "polygon":
                ring = pts[:, :2]
                polygons.append(ring)
                ends = list(zip(ring, np.roll(ring, -1, axis=0), strict=True))
            elif p.kind in ("point", "sphere", "cloud"):
                ends = [(row, row) for row in pts]
            else:
                ends = list(itertools.pairwise(pts))
            for start, end in ends:
                a.append(start[:2])
                b.append(end[:2])
                r.append(p.radius)
                if p.kind != "polygon" and p.dim == 3:
                    low.append(float(min(start[2], end[2])) - p.radius)
                    high.append(float(max(start[2], end[2])) + p.radius)
                else:
                    low.append(-math.inf)
                    high.append(math.inf)
        return Scanner(
            np.array(a).reshape(-1, 2),
            np.array(b).reshape(-1, 2),
            np.array(r),
            np.array(low),
            np.array(high),
            tuple(polygons),
        )

    def scan_cm(
        self,
        position: tuple[float, ...] | FloatArray,
        yaw_rad: float,
        band_m: float,
        min_m: float,
        max_m: float,
    ) -> tuple[int, ...]:
        """The 72 elements (cm) the scanner at ``position`` with heading ``yaw_rad`` (0 north,
        clockwise) reports: per element the nearest surface in its 5 degrees among the pieces
        that reach the altitude band, floored to whole cm and held to [min, max]; ``max + 1``
        where nothing is within max_m; min everywhere when it is inside an obstacle."""
        q = np.asarray(position, dtype=np.float64).reshape(-1)
        min_cm, max_cm = round(min_m * 100.0), round(max_m * 100.0)
        keep = np.ones(len(self.r), dtype=bool)
        if q.shape[0] == 3:
            alt = float(q[2])
            keep = (self.low - band_m <= alt) & (alt <= self.high + band_m)
        # the body frame: x along the nose, y to the right, the scanner at the origin
        c, s = math.cos(yaw_rad), math.sin(yaw_rad)
        turn = np.array([[c, -s], [s, c]])  # row vector @ turn: local NED -> body
        a = (self.a[keep] - q[:2]) @ turn
        b = (self.b[keep] - q[:2]) @ turn
        r = self.r[keep]
        best = np.full(ELEMENTS, math.inf)
        inside = any(_inside(q[:2], ring) for ring in self.polygons)
        if len(r):
            d = b - a
            length2 = np.sum(d * d, axis=1)
            safe = np.where(length2 > 0.0, length2, 1.0)
            t = np.where(length2 > 0.0, np.clip(-np.sum(a * d, axis=1) / safe, 0.0, 1.0), 0.0)
            foot = a + t[:, None] * d  # each centre line's point nearest the scanner
            surface = np.hypot(foot[:, 0], foot[:, 1]) - r
            inside = inside or bool(np.min(surface) <= 0.0)
        # a capsule whose surface is beyond max_cm is beyond it in every element
        near = surface * 100.0 <= max_cm if len(r) else np.zeros(0, dtype=bool)
        if inside:
            best[:] = 0.0
        elif near.any():
            a, b, r, d, foot, surface = (
                a[near],
                b[near],
                r[near],
                d[near],
                foot[near],
                surface[near],
            )
            length2 = length2[near]
            bearing = np.degrees(np.arctan2(foot[:, 1], foot[:, 0])) % 360.0
            element = (
                np.floor((bearing + ELEMENT_DEG / 2.0) / ELEMENT_DEG).astype(np.intp) % ELEMENTS
            )
            np.minimum.at(best, element, surface)
            # the edge rays between elements (ray k at (k - 0.5) x 5 degrees), for every capsule
            # but a bare point (a cloud's; no ray ever hits one: only its bearing counts)
            solid = (r > 0.0) | (length2 > 0.0)
            a, b, r, d, length2 = a[solid], b[solid], r[solid], d[solid], length2[solid]
            angles = np.radians((np.arange(ELEMENTS + 1) - 0.5) * ELEMENT_DEG)
            u = np.stack([np.cos(angles), np.sin(angles)], axis=1)
            hits = np.minimum(_ray_circle(u, a, r), _ray_circle(u, b, r))
            length = np.sqrt(length2)
            moving = length > 0.0
            if moving.any():
                dm = d[moving] / length[moving][:, None]
                normal = np.stack([-dm[:, 1], dm[:, 0]], axis=1) * r[moving][:, None]
                am, bm = a[moving], b[moving]
                sides = np.minimum(
                    _ray_segment(u, am + normal, bm + normal),
                    _ray_segment(u, am - normal, bm - normal),
                )
                hits[:, moving] = np.minimum(hits[:, moving], sides)
            edge = np.min(hits, axis=1, initial=math.inf)  # (73,)
            np.minimum(best, np.minimum(edge[:-1], edge[1:]), out=best)
        return tuple(
            max_cm + 1 if d * 100.0 > max_cm else min(max(math.floor(d * 100.0), min_cm), max_cm)
            for d in best.tolist()
        )
