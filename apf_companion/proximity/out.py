"""The fused obstacles as MAVLink OBSTACLE_DISTANCE (CONTRACT section 6). Pure: no I/O.

Owns `obstacle_distance`: the primitives in force (the Zenoh and ROS sources; not the other
vehicles, which the fleet term owns; never what the autopilot sent us) around the vehicle's
position and heading -> the message's 72 distances. MAVLink common.xml, OBSTACLE_DISTANCE: frame
MAV_FRAME_BODY_FRD, ``increment_f`` 5 degrees, ``angle_offset`` 0, so element i is the direction i
x 5 degrees clockwise from the nose; distances in cm, ``max_distance + 1`` where nothing is within
``max_distance``, UINT16_MAX only for "unknown" (PX4's CollisionPrevention treats unknown as
blocked, so it is never sent for free space).

Each element is the distance to the nearest surface within +-2.5 degrees of its direction, in the
horizontal plane through the vehicle, among the obstacles that reach its altitude band (their
vertical extent within ``band_m`` of its altitude; a 2-D primitive spans every altitude). Every
primitive is cut into convex pieces, capsules (a segment swept by a disc: points, spheres,
segments and the edges of polylines and polygons) and cloud points. For a convex piece the
nearest point within a wedge is either its nearest point overall, when that lies in the wedge,
or on one of the wedge's two edge rays (the minimum of a convex function over a convex set meets
the active constraint), so the answer is exact up to the rounding to whole cm: the per-element
minimum over the pieces of those two candidates.

Owns `SectorMap` too: the same message for the daemon's 10 Hz send, from each source's pieces
kept while its report is in force and, from their second message on, a grid over them (cells of
_CELL_M), so a message evaluates only the pieces whose box comes within max_distance of the
vehicle (a polygon whole, for its inside test), and tries each capsule only on the edge rays
within its angular extent (`_edge_minima`) instead of all 73. A piece farther away cannot change
an element (the kernels drop it), a ray outside a capsule's extent misses it, and every kernel
works element by element, with no matrix product whose rounding could depend on the other rows,
so the message is the brute force's to the bit (tests/unit/test_proximity.py, TestSectorMap).

Why it is over 500 lines: `obstacle_distance` and `SectorMap` are one computation, sharing the
pieces, the batches and every kernel; the map's promise is the brute force's message to the bit,
which is easiest to keep, and to read, with both beside the kernels they run.
"""

from __future__ import annotations

import math
from collections.abc import Iterable
from dataclasses import dataclass

import numpy as np

from apf_companion.geometry import FloatArray, Primitive

MAVLINK_SOURCE = "mavlink"  # the fused source of what the autopilot's own sensors report
SECTORS = 72
INCREMENT_DEG = 360.0 / SECTORS
UINT16_MAX = 65535
_CHUNK = 4096  # pieces evaluated at once: bounds the (72, chunk) temporaries
_GRID_MIN_ROWS = 256  # a kept batch this large gets a grid (SectorMap)
_CELL_M = 4.0  # its cell size, m
_KEY_SHIFT = 1 << 32  # a cell (ix, iy) as one int64 key: ix * 2^32 + iy
_GRID_LIMIT_M = 1e9  # |x|, |y| the grid lists and looks up: cell indices well within 2^31, m
_REACH_SLACK_M = 1e-3  # added to max_distance when picking the pieces near the vehicle, m
# added each way to a capsule's angular extent (_edge_minima): far above the rounding of a
# ray's hit test (about 1e-8 rad at a grazing hit), far below an increment
_ARC_SLACK_RAD = 1e-6
# a body-frame coordinate nearer than this is zero (`_body`): its square, 1e-200, and the
# products of three such stay far above the smallest normal double (2.2e-308), m
_TINY_M = 1e-100
# a capsule whose centre line passes nearer the vehicle than this times its coordinates' size
# is tried on every edge ray (`_edge_minima`): the angular rounding, about 2.2e-16 / _CLOSE
# rad, is then within _ARC_SLACK_RAD
_CLOSE = 1e-8


@dataclass(frozen=True)
class ObstacleDistance:
    """One OBSTACLE_DISTANCE's content (frame BODY_FRD, increment 5 degrees, offset 0)."""

    distances_cm: tuple[int, ...]  # SECTORS values, element i at i x 5 degrees clockwise
    min_distance_cm: int
    max_distance_cm: int

    @property
    def free_cm(self) -> int:
        """What an element with no obstacle reads: max_distance + 1 (MAVLink's definition)."""
        return self.max_distance_cm + 1


@dataclass
class _Pieces:
    """Capsules in the body frame (x forward, y right), relative to the vehicle."""

    a: list[FloatArray]
    b: list[FloatArray]
    r: list[FloatArray]
    inside: bool = False  # the vehicle is inside a solid polygon


class _Batch:
    """Primitives cut into capsules in local NED, one row each: ends ``a``, ``b`` (x, y), radius
    ``r``, the vertical extent ``z_low``-``z_high`` of the row's centre line (-inf, inf: every
    altitude: a 2-D primitive or a polygon) and its box with the radius (``lo``, ``hi``, x, y);
    polygons as row ranges with their boxes. What `obstacle_distance` cuts for each message, and
    what `SectorMap` keeps between messages, with a grid over it once it is used twice."""

    def __init__(self, primitives: Iterable[Primitive]) -> None:
        a: list[FloatArray] = []
        b: list[FloatArray] = []
        r: list[FloatArray] = []
        z_low: list[FloatArray] = []
        z_high: list[FloatArray] = []
        self.polygons: list[tuple[int, int]] = []  # rows [start, stop) of each polygon's edges
        self.polygon_boxes: list[tuple[float, float, float, float]] = []  # x0, y0, x1, y1
        rows = 0
        for p in primitives:
            pts = p.points
            n = pts.shape[0]
            if p.kind in ("point", "sphere", "cloud"):
                a.append(pts[:, :2])
                b.append(pts[:, :2])
                if pts.shape[1] == 3:
                    z_low.append(pts[:, 2])
                    z_high.append(pts[:, 2])
            elif p.kind == "polygon":
                self.polygons.append((rows, rows + n))
                lo_xy, hi_xy = pts[:, :2].min(axis=0), pts[:, :2].max(axis=0)
                self.polygon_boxes.append((lo_xy[0], lo_xy[1], hi_xy[0], hi_xy[1]))
                a.append(pts[:, :2])
                b.append(np.roll(pts[:, :2], -1, axis=0))
            else:  # segment, polyline: one capsule per edge
                n -= 1
                a.append(pts[:-1, :2])
                b.append(pts[1:, :2])
                if pts.shape[1] == 3:
                    z_low.append(np.minimum(pts[:-1, 2], pts[1:, 2]))
                    z_high.append(np.maximum(pts[:-1, 2], pts[1:, 2]))
            if len(z_low) < len(a):  # 2-D or a polygon: every altitude
                z_low.append(np.full(n, -math.inf))
                z_high.append(np.full(n, math.inf))
            r.append(np.full(n, p.radius))
            rows += n
        self.count = rows
        self.a = np.concatenate(a) if a else np.zeros((0, 2))
        self.b = np.concatenate(b) if b else np.zeros((0, 2))
        self.r = np.concatenate(r) if r else np.zeros(0)
        self.z_low = np.concatenate(z_low) if z_low else np.zeros(0)
        self.z_high = np.concatenate(z_high) if z_high else np.zeros(0)
        self._boxes: tuple[FloatArray, FloatArray] | None = None  # lo, hi: see boxes
        self.uses = 0
        self.grid: _Cells | None = None

    def boxes(self) -> tuple[FloatArray, FloatArray]:
        """Each row's box with its radius: lower and upper corners (x, y), computed once."""
        if self._boxes is None:
            self._boxes = (
                np.minimum(self.a, self.b) - self.r[:, None],
                np.maximum(self.a, self.b) + self.r[:, None],
            )
        return self._boxes

    def rows_near(self, xy: FloatArray, reach_m: float) -> np.ndarray:
        """The rows (ascending) whose boxes come within ``reach_m`` of ``xy`` in x and in y: a
        superset of those whose surface does. From the grid once the batch was used before."""
        self.uses += 1
        lo, hi = self.boxes()
        if self.grid is None and self.uses >= 2 and self.count >= _GRID_MIN_ROWS:
            self.grid = _Cells(lo, hi)
        x, y = float(xy[0]), float(xy[1])
        rows = None if self.grid is None else self.grid.near(x, y, reach_m)
        if rows is not None:
            lo, hi = lo[rows], hi[rows]
        near = (lo[:, 0] <= x + reach_m) & (hi[:, 0] >= x - reach_m)
        near &= (lo[:, 1] <= y + reach_m) & (hi[:, 1] >= y - reach_m)
        found = np.flatnonzero(near) if rows is None else rows[near]
        # A polygon counts whole whenever its box is near: the vehicle may be inside it with
        # every edge far away, and the inside test needs all of them.
        whole = [
            np.arange(i, j)
            for (i, j), (x0, y0, x1, y1) in zip(self.polygons, self.polygon_boxes, strict=True)
            if x0 <= x + reach_m and x1 >= x - reach_m and y0 <= y + reach_m and y1 >= y - reach_m
        ]
        if whole:
            return np.union1d(found, np.concatenate(whole))
        return found if rows is None else np.sort(found)

    def add(
        self,
        pieces: _Pieces,
        rows: np.ndarray | None,
        origin: FloatArray,
        cos_sin: tuple[float, float],
        altitude: float | None,
        band_m: float,
    ) -> None:
        """The ``rows`` (None: all) that reach the altitude band (see the module doc), in the
        body frame; the inside test of each polygon whose every edge is among them."""
        a, b, r = self.a, self.b, self.r
        z_low, z_high = self.z_low, self.z_high
        if rows is not None:
            a, b, r, z_low, z_high = a[rows], b[rows], r[rows], z_low[rows], z_high[rows]
        if altitude is not None:
            keep = (z_low - r - band_m <= altitude) & (altitude <= z_high + r + band_m)
            if not keep.all():
                a, b, r = a[keep], b[keep], r[keep]
                rows = np.flatnonzero(keep) if rows is None else rows[keep]
        if a.shape[0] == 0:
            return
        a = _body(a, origin, cos_sin)
        pieces.a.append(a)
        pieces.b.append(_body(b, origin, cos_sin))
        pieces.r.append(r)
        for i, j in self.polygons:
            if rows is None:
                lo, hi = i, j
            else:
                lo, hi = (int(k) for k in np.searchsorted(rows, (i, j)))
            if hi - lo == j - i and _inside_polygon(a[lo:hi]):
                pieces.inside = True


class _Cells:
    """A grid over a batch's rows: each row whose box is at most _CELL_M wide listed in the cell
    of its box's centre (sorted keys), the wider ones in ``wide``, looked up always."""

    def __init__(self, lo: FloatArray, hi: FloatArray) -> None:
        centre = (lo + hi) * 0.5
        # too wide, or too far out for a cell key: looked up always
        wide = np.any(hi - lo > _CELL_M, axis=1) | np.any(np.abs(centre) > _GRID_LIMIT_M, axis=1)
        self.wide = np.flatnonzero(wide)
        narrow = np.flatnonzero(~wide)
        cell = np.floor(centre[narrow] / _CELL_M).astype(np.int64)
        keys = cell[:, 0] * _KEY_SHIFT + cell[:, 1]
        order = np.argsort(keys, kind="stable")
        self.keys = keys[order]
        self.rows = narrow[order]

    def near(self, x: float, y: float, reach_m: float) -> np.ndarray | None:
        """The rows whose boxes may come within ``reach_m`` of (x, y) (None: too many cells to
        look up; take every row)."""
        if not (abs(x) <= _GRID_LIMIT_M and abs(y) <= _GRID_LIMIT_M):
            return None  # no cell key so far out: nothing listed is near anyway
        # a listed box reaches at most half a cell from its centre's cell
        half = reach_m + _CELL_M
        ix = np.arange(math.floor((x - half) / _CELL_M), math.floor((x + half) / _CELL_M) + 1)
        iy = np.arange(math.floor((y - half) / _CELL_M), math.floor((y + half) / _CELL_M) + 1)
        if ix.shape[0] * iy.shape[0] > self.keys.shape[0]:
            return None
        wanted = (ix[:, None] * _KEY_SHIFT + iy[None, :]).ravel()
        start = np.searchsorted(self.keys, wanted, side="left")
        lens = np.searchsorted(self.keys, wanted, side="right") - start
        total = int(lens.sum())
        offs = np.repeat(start - (np.cumsum(lens) - lens), lens)
        return np.concatenate((self.rows[offs + np.arange(total)], self.wide))


def obstacle_distance(
    primitives: Iterable[Primitive],
    position_ned: FloatArray,
    yaw_rad: float,
    band_m: float,
    min_distance_m: float,
    max_distance_m: float,
) -> ObstacleDistance:
    """The OBSTACLE_DISTANCE distances of ``primitives`` (local NED) seen from ``position_ned``
    with heading ``yaw_rad`` (0 north, clockwise); see the module docstring for the rules. Cuts
    every primitive anew; `SectorMap` gives the same message from what it kept."""
    pos, altitude, cos_sin = _pose(position_ned, yaw_rad)
    batch = _Batch(primitives)
    pieces = _Pieces([], [], [])
    batch.add(pieces, None, pos[:2], cos_sin, altitude, band_m)
    return _message(pieces, min_distance_m, max_distance_m)


class SectorMap:
    """`obstacle_distance` for a picture that changes by groups (one source's report each):
    each group cut once while it is in force (kept by identity) and, from its second
    message on, a grid over it, so a message costs what lies within max_distance of the vehicle
    rather than the size of the map. Same message as `obstacle_distance`, to the bit."""

    def __init__(self) -> None:
        self._batches: dict[int, tuple[tuple[Primitive, ...], _Batch]] = {}
        # the last message with what it was made of (the groups themselves, compared by
        # identity, and the pose and limits as given): the same inputs, the same message
        self._last: tuple[tuple[tuple[Primitive, ...], ...], tuple[object, ...], ObstacleDistance]
        self._last = ((), (), ObstacleDistance((), 0, 0))

    def obstacle_distance(
        self,
        groups: Iterable[tuple[Primitive, ...]],
        position_ned: FloatArray,
        yaw_rad: float,
        band_m: float,
        min_distance_m: float,
        max_distance_m: float,
    ) -> ObstacleDistance:
        """The message of every primitive of ``groups``, as `obstacle_distance` gives it (the
        last one again for the same groups, pose and limits: a vehicle on the ground)."""
        pos, altitude, cos_sin = _pose(position_ned, yaw_rad)
        given = tuple(groups)
        inputs = (pos.tobytes(), yaw_rad, band_m, min_distance_m, max_distance_m)
        last_groups, last_inputs, last_message = self._last
        if (
            inputs == last_inputs
            and len(given) == len(last_groups)
            and all(a is b for a, b in zip(given, last_groups, strict=True))
        ):
            return last_message
        max_cm = round(max_distance_m * 100.0)
        # The kernels drop a piece whose surface lies beyond max_cm: anything nearer has its box
        # within this of the vehicle (the slack covers the rounding of the body frame).
        reach_m = max_cm / 100.0 + _REACH_SLACK_M
        kept: dict[int, tuple[tuple[Primitive, ...], _Batch]] = {}
        pieces = _Pieces([], [], [])
        for group in given:
            if not group:
                continue
            held = self._batches.get(id(group))
            batch = held[1] if held is not None and held[0] is group else _Batch(group)
            kept[id(group)] = (group, batch)  # the group itself: its id is not reused meanwhile
            batch.add(pieces, batch.rows_near(pos, reach_m), pos[:2], cos_sin, altitude, band_m)
        self._batches = kept
        message = _message(pieces, min_distance_m, max_distance_m, prune=True)
        self._last = (given, inputs, message)
        return message


def _pose(
    position_ned: FloatArray, yaw_rad: float
) -> tuple[FloatArray, float | None, tuple[float, float]]:
    """The checked position, its altitude (None in 2-D) and the heading's cos and sin."""
    pos = np.asarray(position_ned, dtype=np.float64).reshape(-1)
    if pos.shape[0] not in (2, 3) or not np.isfinite(pos).all() or not math.isfinite(yaw_rad):
        raise ValueError(f"position and yaw must be finite, got {pos.tolist()} and {yaw_rad}")
    altitude = float(pos[2]) if pos.shape[0] == 3 else None
    return pos, altitude, (math.cos(yaw_rad), math.sin(yaw_rad))


def _body(xy: FloatArray, origin: FloatArray, cos_sin: tuple[float, float]) -> FloatArray:
    """Local NED x, y -> body frame relative to ``origin``: rotated by -yaw about the vertical.
    Element by element (no matrix product), so a row's value never depends on the others."""
    c, s = cos_sin
    dx = xy[:, 0] - origin[0]
    dy = xy[:, 1] - origin[1]
    body = np.stack([dx * c + dy * s, dx * -s + dy * c], axis=1)
    # Below _TINY_M a coordinate is the vehicle's own: the kernels' products of two or three
    # coordinates would underflow to zero or lose their bits in subnormals, and decide nonsense.
    body[np.abs(body) < _TINY_M] = 0.0
    return body


def _message(
    pieces: _Pieces, min_distance_m: float, max_distance_m: float, prune: bool = False
) -> ObstacleDistance:
    """Per element the nearest surface of ``pieces``, in cm, as the message has it; ``prune``:
    each capsule tried only on the edge rays within its angular extent (`_edge_minima`)."""
    min_cm = round(min_distance_m * 100.0)
    max_cm = round(max_distance_m * 100.0)
    best = np.full(SECTORS, math.inf)
    if pieces.inside:
        best[:] = 0.0
    elif pieces.a:
        a_all = np.concatenate(pieces.a)
        b_all = np.concatenate(pieces.b)
        r_all = np.concatenate(pieces.r)
        # Bare points (cloud points, radius-0 points): no edge ray ever hits one, so each
        # counts only in the sector of its bearing; O(N), which keeps a large cloud cheap.
        bare = (r_all == 0.0) & np.all(a_all == b_all, axis=1)
        if bare.any():
            np.minimum(best, _point_minima(a_all[bare], max_cm), out=best)
            keep = ~bare
            a_all, b_all, r_all = a_all[keep], b_all[keep], r_all[keep]
        for start in range(0, a_all.shape[0], _CHUNK):
            stop = start + _CHUNK
            np.minimum(
                best,
                _sector_minima(
                    a_all[start:stop], b_all[start:stop], r_all[start:stop], max_cm, prune
                ),
                out=best,
            )
    cm = np.where(
        best * 100.0 > max_cm,
        max_cm + 1,
        np.clip(np.floor(best * 100.0), min_cm, max_cm),
    )
    return ObstacleDistance(tuple(int(v) for v in cm), min_cm, max_cm)


def _inside_polygon(xy: FloatArray) -> bool:
    """The origin inside the polygon ``xy`` (even-odd rule)."""
    x0, y0 = xy[:, 0], xy[:, 1]
    x1, y1 = np.roll(x0, -1), np.roll(y0, -1)
    crosses = (y0 > 0) != (y1 > 0)
    with np.errstate(divide="ignore", invalid="ignore"):
        x_at = x0 + (0.0 - y0) * (x1 - x0) / (y1 - y0)
    return bool(np.count_nonzero(crosses & (x_at > 0)) % 2)


_EDGE_ANGLES = np.radians((np.arange(SECTORS + 1) - 0.5) * INCREMENT_DEG)
_EDGE_RAYS = np.stack([np.cos(_EDGE_ANGLES), np.sin(_EDGE_ANGLES)], axis=1)  # (73, 2)


def _sector_minima(
    a: FloatArray, b: FloatArray, r: FloatArray, max_cm: int, prune: bool = False
) -> FloatArray:
    """Per sector, the nearest surface (m) of the capsules a-b of radius r within it."""
    out = np.full(SECTORS, math.inf)
    d = b - a
    # element by element (no einsum or matrix product), so a piece's value never depends on
    # which others are evaluated with it (SectorMap evaluates only the near ones)
    length2 = d[:, 0] * d[:, 0] + d[:, 1] * d[:, 1]
    with np.errstate(divide="ignore", invalid="ignore"):
        dot = a[:, 0] * d[:, 0] + a[:, 1] * d[:, 1]
        t = np.where(length2 > 0, np.clip(-dot / length2, 0.0, 1.0), 0.0)
    near = a + t[:, None] * d  # nearest point of each centre segment to the vehicle
    centre_dist = np.hypot(near[:, 0], near[:, 1])
    surface = centre_dist - r
    if np.any(surface <= 0.0):
        out[:] = 0.0  # the vehicle is inside a capsule: blocked every way
        return out
    reach = surface * 100.0 <= max_cm
    if not reach.any():
        return out
    a, b, r, d, near, surface = a[reach], b[reach], r[reach], d[reach], near[reach], surface[reach]
    centre_dist = centre_dist[reach]
    # 1. each piece's nearest point, in the sector of its bearing
    bearing = np.degrees(np.arctan2(near[:, 1], near[:, 0])) % 360.0
    sector = np.floor((bearing + INCREMENT_DEG / 2.0) / INCREMENT_DEG).astype(np.intp) % SECTORS
    np.minimum.at(out, sector, surface)
    # 2. the first hit of each edge ray; sector i lies between edges i and i + 1
    edge_min = _edge_minima(a, b, r, d, centre_dist) if prune else _ray_hits(a, b, r, d).min(axis=1)
    np.minimum(out, np.minimum(edge_min[:-1], edge_min[1:]), out=out)
    return out


def _point_minima(xy: FloatArray, max_cm: int) -> FloatArray:
    """Per sector, the nearest of bare points (m); 0 everywhere if one is at the vehicle."""
    out = np.full(SECTORS, math.inf)
    dist = np.hypot(xy[:, 0], xy[:, 1])
    if np.any(dist <= 0.0):
        out[:] = 0.0
        return out
    near = dist * 100.0 <= max_cm
    xy, dist = xy[near], dist[near]
    bearing = np.degrees(np.arctan2(xy[:, 1], xy[:, 0])) % 360.0
    sector = np.floor((bearing + INCREMENT_DEG / 2.0) / INCREMENT_DEG).astype(np.intp) % SECTORS
    np.minimum.at(out, sector, dist)
    return out


def _edge_minima(
    a: FloatArray, b: FloatArray, r: FloatArray, d: FloatArray, centre_dist: FloatArray
) -> FloatArray:
    """Per edge ray, its first hit (m) among the capsules a-b of radius r, each tried only on
    the rays within its angular extent: the bearings of its centre segment (an arc under 180
    degrees, the vehicle being off it) widened by asin(r / centre_dist), since every point of
    the capsule lies within r of a point of the segment at least centre_dist away. A ray
    outside that misses the capsule, so the minima are those of `_ray_hits` over all rays:
    each (ray, capsule) pair is computed by the same element-wise expressions."""
    start = np.arctan2(a[:, 1], a[:, 0])
    sweep = np.arctan2(a[:, 0] * b[:, 1] - a[:, 1] * b[:, 0], a[:, 0] * b[:, 0] + a[:, 1] * b[:, 1])
    half = np.arcsin(np.minimum(r / centre_dist, 1.0)) + _ARC_SLACK_RAD
    inc = math.radians(INCREMENT_DEG)
    # edge ray k points at (k - 0.5) increments: the rays of the arc are k0..k1 (mod SECTORS)
    k0 = np.ceil((np.minimum(start, start + sweep) - half) / inc + 0.5).astype(np.intp)
    k1 = np.floor((np.maximum(start, start + sweep) + half) / inc + 0.5).astype(np.intp)
    # Within rounding of the vehicle (nearer than _CLOSE of its coordinates) the bearings, and
    # the hit tests' crossings, are noise far above the slack: such a piece tries every ray.
    close = centre_dist <= _CLOSE * (np.abs(a).max(axis=1) + np.abs(b).max(axis=1))
    if close.any():
        k0 = np.where(close, 0, k0)
        k1 = np.where(close, SECTORS - 1, k1)
    count = np.clip(k1 - k0 + 1, 0, SECTORS)
    piece = np.repeat(np.arange(a.shape[0]), count)
    ray = (np.repeat(k0 - (np.cumsum(count) - count), count) + np.arange(piece.shape[0])) % SECTORS
    # rays 0 and SECTORS point the same way (rounded apart): the one is tried with the other
    again = ray == 0
    piece = np.concatenate((piece, piece[again]))
    ray = np.concatenate((ray, np.full(int(np.count_nonzero(again)), SECTORS)))
    out = np.full(SECTORS + 1, math.inf)
    if piece.shape[0]:
        hits = _pair_hits(_EDGE_RAYS[ray], a[piece], b[piece], r[piece], d[piece])
        np.minimum.at(out, ray, hits)
    return out


def _pair_hits(
    u: FloatArray, a: FloatArray, b: FloatArray, r: FloatArray, d: FloatArray
) -> FloatArray:
    """`_ray_hits` of one ray per capsule (row i: ray u[i] against capsule i), by the same
    element-wise expressions as `_ray_hits`, `_disc_hits` and `_segment_hits`."""
    ux, uy = u[:, 0], u[:, 1]

    def disc(centre: FloatArray) -> FloatArray:
        proj = ux * centre[:, 0] + uy * centre[:, 1]
        c2 = centre[:, 0] * centre[:, 0] + centre[:, 1] * centre[:, 1]
        h2 = (r * r) - (c2 - proj * proj)
        ok = (h2 >= 0.0) & (r > 0.0)
        entry = proj - np.sqrt(np.where(ok, h2, 0.0))
        return np.where(ok & (entry >= 0.0), entry, math.inf)

    hits = np.minimum(disc(a), disc(b))
    length = np.hypot(d[:, 0], d[:, 1])
    has_side = length > 0
    if has_side.any():
        with np.errstate(divide="ignore", invalid="ignore"):
            n = np.stack([-d[:, 1], d[:, 0]], axis=1) / length[:, None]
        n = np.where(has_side[:, None], n, 0.0)
        denom = ux * d[:, 1] - uy * d[:, 0]
        for sign in (1.0, -1.0):
            p = a + sign * r[:, None] * n
            cross_pd = p[:, 0] * d[:, 1] - p[:, 1] * d[:, 0]
            cross_pu = p[:, 0] * uy - p[:, 1] * ux
            with np.errstate(divide="ignore", invalid="ignore"):
                t = cross_pd / denom
                s = cross_pu / denom
            ok = (denom != 0.0) & (t >= 0.0) & (s >= 0.0) & (s <= 1.0)
            hits = np.minimum(hits, np.where(has_side & ok, t, math.inf))
    return hits


def _ray_hits(a: FloatArray, b: FloatArray, r: FloatArray, d: FloatArray) -> FloatArray:
    """(edges, pieces): distance along each edge ray from the vehicle to each capsule (inf if
    it misses), for a vehicle outside every capsule."""
    u = _EDGE_RAYS
    hits = np.minimum(_disc_hits(u, a, r), _disc_hits(u, b, r))
    length = np.hypot(d[:, 0], d[:, 1])
    has_side = length > 0
    if has_side.any():
        with np.errstate(divide="ignore", invalid="ignore"):
            n = np.stack([-d[:, 1], d[:, 0]], axis=1) / length[:, None]
        n = np.where(has_side[:, None], n, 0.0)
        for sign in (1.0, -1.0):
            off = sign * r[:, None] * n
            side = _segment_hits(u, a + off, d)
            hits = np.minimum(hits, np.where(has_side[None, :], side, math.inf))
    return hits


def _disc_hits(u: FloatArray, centre: FloatArray, r: FloatArray) -> FloatArray:
    """Ray (from the origin along each u) against discs: the entry distance, inf if missed."""
    proj = u[:, 0:1] * centre[None, :, 0] + u[:, 1:2] * centre[None, :, 1]  # (E, N)
    c2 = centre[:, 0] * centre[:, 0] + centre[:, 1] * centre[:, 1]
    h2 = (r * r)[None, :] - (c2[None, :] - proj * proj)
    ok = (h2 >= 0.0) & (r[None, :] > 0.0)
    entry = proj - np.sqrt(np.where(ok, h2, 0.0))
    return np.where(ok & (entry >= 0.0), entry, math.inf)


def _segment_hits(u: FloatArray, p: FloatArray, d: FloatArray) -> FloatArray:
    """Ray (from the origin along each u) against segments p -> p + d: distance, inf if missed."""
    # t u = p + s d  ->  t = cross(p, d) / cross(u, d), s = cross(p, u) / cross(u, d)
    denom = u[:, 0:1] * d[None, :, 1] - u[:, 1:2] * d[None, :, 0]
    cross_pd = p[:, 0] * d[:, 1] - p[:, 1] * d[:, 0]
    cross_pu = p[None, :, 0] * u[:, 1:2] - p[None, :, 1] * u[:, 0:1]
    with np.errstate(divide="ignore", invalid="ignore"):
        t = cross_pd[None, :] / denom
        s = cross_pu / denom
    ok = (denom != 0.0) & (t >= 0.0) & (s >= 0.0) & (s <= 1.0)
    return np.where(ok, t, math.inf)
