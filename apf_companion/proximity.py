"""The fused obstacles as MAVLink OBSTACLE_DISTANCE (CONTRACT section 6). Pure: no I/O.

Owns `obstacle_distance`: the primitives in force (the Zenoh and ROS sources and the other vehicles,
never what the autopilot sent us) around the vehicle's position and heading -> the message's
72 distances. MAVLink common.xml, OBSTACLE_DISTANCE: frame MAV_FRAME_BODY_FRD, ``increment_f`` 5
degrees, ``angle_offset`` 0, so element i is the direction i x 5 degrees clockwise from the nose;
distances in cm, ``max_distance + 1`` where nothing is within ``max_distance``, UINT16_MAX only for
"unknown" (PX4's CollisionPrevention treats unknown as blocked, so it is never sent for free
space).

Each element is the distance to the nearest surface within +-2.5 degrees of its direction, in the
horizontal plane through the vehicle, among the obstacles that reach its altitude band (their
vertical extent within ``band_m`` of its altitude; a 2-D primitive spans every altitude). Every
primitive is cut into convex pieces, capsules (a segment swept by a disc: points, spheres,
segments and the edges of polylines and polygons) and cloud points. For a convex piece the
nearest point within a wedge is either its nearest point overall, when that lies in the wedge,
or on one of the wedge's two edge rays (the minimum of a convex function over a convex set meets
the active constraint), so the answer is exact up to the rounding to whole cm: the per-element
minimum over the pieces of those two candidates.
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


def obstacle_distance(
    primitives: Iterable[Primitive],
    position_ned: FloatArray,
    yaw_rad: float,
    band_m: float,
    min_distance_m: float,
    max_distance_m: float,
) -> ObstacleDistance:
    """The OBSTACLE_DISTANCE distances of ``primitives`` (local NED) seen from ``position_ned``
    with heading ``yaw_rad`` (0 north, clockwise); see the module docstring for the rules."""
    pos = np.asarray(position_ned, dtype=np.float64).reshape(-1)
    if pos.shape[0] not in (2, 3) or not np.isfinite(pos).all() or not math.isfinite(yaw_rad):
        raise ValueError(f"position and yaw must be finite, got {pos.tolist()} and {yaw_rad}")
    altitude = float(pos[2]) if pos.shape[0] == 3 else None
    c, s = math.cos(yaw_rad), math.sin(yaw_rad)
    # local NED -> body: rotate by -yaw about the vertical
    rot = np.array([[c, s], [-s, c]])
    pieces = _Pieces([], [], [])
    for p in primitives:
        _add(pieces, p, pos[:2], rot, altitude, band_m)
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
                _sector_minima(a_all[start:stop], b_all[start:stop], r_all[start:stop], max_cm),
                out=best,
            )
    cm = np.where(
        best * 100.0 > max_cm,
        max_cm + 1,
        np.clip(np.floor(best * 100.0), min_cm, max_cm),
    )
    return ObstacleDistance(tuple(int(v) for v in cm), min_cm, max_cm)


def _add(
    pieces: _Pieces,
    p: Primitive,
    origin: FloatArray,
    rot: FloatArray,
    altitude: float | None,
    band_m: float,
) -> None:
    """Cut ``p`` into body-frame capsules that reach the altitude band (see the module doc)."""
    pts = p.points
    radius = p.radius

    def body(xy: FloatArray) -> FloatArray:
        return np.asarray((xy[:, :2] - origin) @ rot.T, dtype=np.float64)

    def reaches(z_low: FloatArray, z_high: FloatArray, r: float) -> FloatArray:
        if altitude is None or pts.shape[1] == 2:
            return np.ones(z_low.shape[0], dtype=bool)
        return np.asarray((z_low - r - band_m <= altitude) & (altitude <= z_high + r + band_m))

    if p.kind in ("point", "sphere", "cloud"):
        z = pts[:, 2] if pts.shape[1] == 3 else np.zeros(pts.shape[0])
        keep = reaches(z, z, radius)
        if keep.any():
            xy = body(pts[keep])
            pieces.a.append(xy)
            pieces.b.append(xy)
            pieces.r.append(np.full(xy.shape[0], radius))
        return
    if p.kind == "polygon":
        ring = np.vstack([pts, pts[:1]])
        xy = body(ring)
        if _inside_polygon(xy[:-1]):
            pieces.inside = True
        pieces.a.append(xy[:-1])
        pieces.b.append(xy[1:])
        pieces.r.append(np.zeros(xy.shape[0] - 1))
        return
    # segment, polyline: one capsule per edge
    a, b = pts[:-1], pts[1:]
    if pts.shape[1] == 3:
        keep = reaches(np.minimum(a[:, 2], b[:, 2]), np.maximum(a[:, 2], b[:, 2]), radius)
        a, b = a[keep], b[keep]
    if a.shape[0]:
        pieces.a.append(body(a))
        pieces.b.append(body(b))
        pieces.r.append(np.full(a.shape[0], radius))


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


def _sector_minima(a: FloatArray, b: FloatArray, r: FloatArray, max_cm: int) -> FloatArray:
    """Per sector, the nearest surface (m) of the capsules a-b of radius r within it."""
    out = np.full(SECTORS, math.inf)
    d = b - a
    length2 = np.einsum("ij,ij->i", d, d)
    with np.errstate(divide="ignore", invalid="ignore"):
        t = np.where(length2 > 0, np.clip(-np.einsum("ij,ij->i", a, d) / length2, 0.0, 1.0), 0.0)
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
    # 1. each piece's nearest point, in the sector of its bearing
    bearing = np.degrees(np.arctan2(near[:, 1], near[:, 0])) % 360.0
    sector = np.floor((bearing + INCREMENT_DEG / 2.0) / INCREMENT_DEG).astype(np.intp) % SECTORS
    np.minimum.at(out, sector, surface)
    # 2. the first hit of each edge ray; sector i lies between edges i and i + 1
    hits = _ray_hits(a, b, r, d)  # (73, N)
    edge_min = hits.min(axis=1)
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
    proj = u @ centre.T  # (E, N)
    c2 = np.einsum("ij,ij->i", centre, centre)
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
