"""Distance kernels: signed surface distances of points and segments to field elements and
polygons, vectorised over what one block of the grid lists (pure numpy).

Every primitive except a polygon is flattened into capsule elements: a segment A -> A + D with an
inflation radius (a point or a sphere is a segment with D = 0). Long segments are cut into pieces
no longer than one cell so that an element touches few cells. Each element carries the id of the
field primitive it belongs to (its "group": one primitive, or one cluster of cloud points), and
the index of the primitive it came from. A planar (2-D) element has z = 0 and weight w = 0 on z,
so the z difference to a 3-D query vanishes: it spans every altitude. Polygons are solids whose
sign needs all their edges, so they are kept apart, evaluated whole.

Owns the layouts of the packed element table and of the polygon edge table, the polygon
kernels (edges, signed distance, the exact minimum along a segment), the segment-segment closest
distance (Ericson), and `_Table`, the columns of one block on which point and segment queries
run. Knows arrays only: of the geometry package it imports primitives and grid's array helper
`_unique`; it must not import the clustering, the blocks, the prepared parts or the obstacle set.
"""

from __future__ import annotations

import math

import numpy as np

from apf_companion.geometry.grid import _unique
from apf_companion.geometry.primitives import FloatArray

# Columns of the packed element table: one fancy index fetches everything a query needs.
_AX, _AY, _AZ, _DX, _DY, _DZ = 0, 1, 2, 3, 4, 5
_W, _INV3, _INV2, _E3, _E2, _RAD, _GROUP, _SRC = 6, 7, 8, 9, 10, 11, 12, 13
_NCOL = 14
# Columns of the polygon edge table: start, direction, 1/|direction|^2, outward unit normal, end
# (the end is stored, not recomputed from the direction, so the inside test sees exact vertices).
_PX, _PY, _PEX, _PEY, _PINV, _PNX, _PNY, _PX1, _PY1 = 0, 1, 2, 3, 4, 5, 6, 7, 8
_PCOL = 9

# Squared lengths below this are points: their reciprocals would overflow (1e-100 m is nothing).
_TINY_LEN2 = 1e-200


def _polygon_edges(points: FloatArray) -> FloatArray:
    """Edge table (K, _PCOL) of a polygon: starts, directions, 1/|dir|^2, outward unit normals."""
    pts = points[:, :2]
    if pts.shape[0] > 1 and np.array_equal(pts[0], pts[-1]):
        pts = pts[:-1]
    nxt = np.roll(pts, -1, axis=0)
    direction = nxt - pts
    len2 = np.einsum("ij,ij->i", direction, direction)
    keep = len2 > _TINY_LEN2
    if not keep.any():
        keep[0] = True
    pts, direction, len2 = pts[keep], direction[keep], len2[keep]
    # Shoelace sign: counter-clockwise polygons have their outside to the right of each edge.
    area2 = float(np.sum(pts[:, 0] * nxt[keep, 1] - nxt[keep, 0] * pts[:, 1]))
    orient = 1.0 if area2 >= 0 else -1.0
    length = np.sqrt(len2)
    table = np.zeros((pts.shape[0], _PCOL))
    table[:, _PX : _PY + 1] = pts
    table[:, _PX1 : _PY1 + 1] = nxt[keep]
    table[:, _PEX : _PEY + 1] = direction
    table[:, _PINV] = np.divide(1.0, len2, out=np.zeros_like(len2), where=len2 > _TINY_LEN2)
    with np.errstate(invalid="ignore", divide="ignore"):
        table[:, _PNX] = np.where(length > 0, orient * direction[:, 1] / length, 1.0)
        table[:, _PNY] = np.where(length > 0, -orient * direction[:, 0] / length, 0.0)
    return table


def _polygon_signed(q: FloatArray, edges: FloatArray) -> tuple[FloatArray, FloatArray, FloatArray]:
    """Signed distance (M,), nearest boundary point (M, 2) and outward unit normal (M, 2) of M
    query points q (M, 2) against one polygon's edge table (even-odd rule for inside)."""
    P0 = edges[:, _PX : _PY + 1]
    E = edges[:, _PEX : _PEY + 1]
    rel = q[:, None, :] - P0[None, :, :]  # (M, K, 2)
    t = np.clip(np.einsum("mkj,kj->mk", rel, E) * edges[:, _PINV], 0.0, 1.0)
    diff = rel - t[:, :, None] * E
    dist = np.sqrt(np.einsum("mkj,mkj->mk", diff, diff))
    j = np.argmin(dist, axis=1)
    rows = np.arange(q.shape[0])
    x0 = P0[:, 0]
    y0 = P0[:, 1]
    y1 = edges[:, _PY1]
    straddle = (y0[None, :] > q[:, 1:2]) != (y1[None, :] > q[:, 1:2])
    # a horizontal edge divides by zero and straddles nothing; far-out coordinates (a report's
    # bound taken before validation) may overflow to inf, which compares as it should
    with np.errstate(invalid="ignore", divide="ignore", over="ignore"):
        x_cross = x0 + (q[:, 1:2] - y0) * (edges[:, _PX1] - x0) / (y1 - y0)
    inside = (np.count_nonzero(straddle & (q[:, 0:1] < x_cross), axis=1) % 2) == 1
    d = dist[rows, j]
    dvec = diff[rows, j]
    normal = np.where(
        (d > 0)[:, None],
        dvec / np.where(d > 0, d, 1.0)[:, None],
        edges[j][:, _PNX : _PNY + 1],
    )
    normal = np.where(inside[:, None], -normal, normal)
    # On the boundary the offset is zero or rounding noise (a projection's t = 0.7625000000000001
    # leaves 2.2e-16 along the edge), its direction meaningless: the outward edge normal is the
    # sensible e_OR (the scale as the point kernels' in ObstacleSet.query).
    scale = 1.0 + np.abs(q).sum(axis=1) + np.abs(P0[j]).sum(axis=1)
    on_edge = d <= 1e-9 * scale
    normal[on_edge] = edges[j[on_edge]][:, _PNX : _PNY + 1]
    nearest = q - dvec
    return np.where(inside, -d, d), nearest, normal


def _segment_segment_2d(a: FloatArray, d1: FloatArray, P0: FloatArray, E: FloatArray) -> FloatArray:
    """Distances (K,) between one segment a -> a + d1 and K segments P0 -> P0 + E (2-D)."""
    R = a - P0
    aa = float(d1 @ d1)
    e = np.einsum("ij,ij->i", E, E)
    bb = E @ d1
    c = R @ d1
    f = np.einsum("ij,ij->i", E, R)
    return _closest_distance(R, d1, E, aa, bb, c, e, f, None)


def _closest_distance(
    R: FloatArray,
    d1: FloatArray,
    D: FloatArray,
    aa: FloatArray | float,
    bb: FloatArray,
    c: FloatArray,
    e: FloatArray,
    f: FloatArray,
    w: FloatArray | None,
) -> FloatArray:
    """Closest distance between segments (Ericson, Real-Time Collision Detection 5.1.9),
    vectorised: s on the query segment, t on the element; t clamped, s re-solved for it."""
    denom = aa * e - bb * bb
    s = np.zeros_like(bb)
    np.divide(bb * f - c * e, denom, out=s, where=denom > _TINY_LEN2)
    np.clip(s, 0.0, 1.0, out=s)
    t = np.zeros_like(bb)
    np.divide(bb * s + f, e, out=t, where=e > _TINY_LEN2)
    np.clip(t, 0.0, 1.0, out=t)
    s = np.zeros_like(bb)
    np.divide(bb * t - c, aa, out=s, where=np.asarray(aa) > _TINY_LEN2)
    np.clip(s, 0.0, 1.0, out=s)
    V = R - t[:, None] * D
    V[:, :2] += s[:, None] * d1[:2]
    if w is not None:
        V[:, 2] += s * (d1[2] * w)
    return np.sqrt(np.einsum("ij,ij->i", V, V))


def _polygon_along(a: FloatArray, b: FloatArray, edges: FloatArray) -> float:
    """Exact minimum signed distance to one polygon along the segment a -> b (2-D).

    Outside the solid it is the smallest segment-edge distance. When the segment enters it, the
    minimum is minus the largest boundary distance over the segment; the boundary distance is the
    lower envelope of convex functions of the segment parameter, so its maximum lies at an end or
    where two boundary features (edge lines, vertices) are equidistant: solve every pair, evaluate
    the polygon's signed distance at those candidates, take the least."""
    d = b - a
    P0 = edges[:, _PX : _PY + 1]
    E = edges[:, _PEX : _PEY + 1]
    unsigned = float(_segment_segment_2d(a, d, P0, E).min())
    ends, _, _ = _polygon_signed(np.stack((a, b)), edges)
    scale = 1.0 + float(np.abs(P0).max()) + float(np.abs(a).max())
    if ends.min() > 0 and unsigned > 1e-12 * scale:
        return unsigned
    dd = float(d @ d)
    if dd <= _TINY_LEN2:
        return float(ends.min())
    length = np.sqrt(np.einsum("ij,ij->i", E, E))
    safe = np.where(length > 0, length, 1.0)
    nrm = np.stack((-E[:, 1] / safe, E[:, 0] / safe), axis=1)
    alpha = np.einsum("ij,ij->i", a - P0, nrm)
    beta = nrm @ d
    u = a - P0
    g = u @ d
    h = np.einsum("ij,ij->i", u, u)
    cands = [np.array([0.0, 1.0])]
    with np.errstate(invalid="ignore", divide="ignore"):
        # Edge line vs edge line: |alpha_i + beta_i s| = |alpha_j + beta_j s|.
        cands.append(((alpha[None, :] - alpha[:, None]) / (beta[:, None] - beta[None, :])).ravel())
        cands.append((-(alpha[:, None] + alpha[None, :]) / (beta[:, None] + beta[None, :])).ravel())
        # Vertex vs vertex: equal squared distances, the quadratic terms cancel.
        cands.append(((h[None, :] - h[:, None]) / (2.0 * (g[:, None] - g[None, :]))).ravel())
        # Edge line i vs vertex j: (alpha_i + beta_i s)^2 = dd s^2 + 2 g_j s + h_j.
        qa = (beta * beta - dd)[:, None] * np.ones_like(g)[None, :]
        qb = 2.0 * (alpha * beta)[:, None] - 2.0 * g[None, :]
        qc = (alpha * alpha)[:, None] - h[None, :]
        disc = np.sqrt(np.maximum(qb * qb - 4.0 * qa * qc, 0.0))
        lin = np.abs(qa) < 1e-12 * dd
        cands.append(np.where(lin, -qc / qb, (-qb + disc) / (2.0 * qa)).ravel())
        cands.append(np.where(lin, -qc / qb, (-qb - disc) / (2.0 * qa)).ravel())
    s_all = np.concatenate(cands)
    s_all = s_all[np.isfinite(s_all) & (s_all >= 0.0) & (s_all <= 1.0)]
    best = min(unsigned, float(ends.min()))
    # Bounded chunks keep the (candidates x edges) work array small for many-sided polygons.
    chunk = max(1, 200_000 // max(1, edges.shape[0]))
    for start in range(0, s_all.shape[0], chunk):
        s = s_all[start : start + chunk]
        sd, _, _ = _polygon_signed(a + s[:, None] * d, edges)
        best = min(best, float(sd.min()))
    return best


class _Table:
    """The elements of one cell's dilated list in one dimension, as contiguous columns
    (structure of arrays): per-call numpy overhead, not arithmetic, dominates at these sizes, so
    every derived quantity a query needs is computed once here and reused by later queries."""

    __slots__ = (
        "A",
        "AD",
        "D",
        "_unique_groups",
        "e",
        "group",
        "has_rad",
        "inv",
        "n",
        "points_only",
        "rad",
    )

    def __init__(self, rows: FloatArray, dim: int) -> None:
        self.n = int(rows.shape[0])
        self.A: FloatArray = np.ascontiguousarray(rows[:, _AX : _AX + dim])
        self.D: FloatArray = np.ascontiguousarray(rows[:, _DX : _DX + dim])
        self.points_only = not bool(self.D.any())
        if self.points_only:  # a cloud's points: the segment terms are never read
            self.e = self.inv = self.AD = np.zeros(self.n)
        else:
            self.e = np.einsum("ij,ij->i", self.D, self.D)
            self.inv = np.divide(1.0, self.e, out=np.zeros_like(self.e), where=self.e > _TINY_LEN2)
            self.AD = np.einsum("ij,ij->i", self.A, self.D)
        self.rad: FloatArray = np.ascontiguousarray(rows[:, _RAD])
        self.group: FloatArray = np.ascontiguousarray(rows[:, _GROUP])
        self.has_rad = bool(self.rad.any())
        self._unique_groups: bool | None = None

    @property
    def unique_groups(self) -> bool:
        """Whether every element is a field primitive of its own (computed on first use: a
        sort of the groups, which a block used only for distances never needs)."""
        if self._unique_groups is None:
            self._unique_groups = int(_unique(self.group).shape[0]) == self.n
        return self._unique_groups

    def at_point(self, q: FloatArray) -> tuple[FloatArray, FloatArray, FloatArray]:
        """Offset from each element's axis to q, its length, and the signed surface distance."""
        if self.points_only:
            diff = q - self.A
        else:
            t = self.D @ q
            t -= self.AD
            t *= self.inv
            np.maximum(t, 0.0, out=t)
            np.minimum(t, 1.0, out=t)
            diff = q - self.A
            diff -= t[:, None] * self.D
        norm = np.sqrt(np.einsum("ij,ij->i", diff, diff))
        return diff, norm, (norm - self.rad if self.has_rad else norm)

    def along(self, a: FloatArray, d1: FloatArray, aa: float, ad: float) -> FloatArray:
        """Signed surface distance of each element to the segment a -> a + d1, given
        aa = d1 . d1 and ad = a . d1 (computed once by the caller in Python floats)."""
        inv_aa = 1.0 / aa if aa > _TINY_LEN2 else 0.0
        if self.points_only:
            s = self.A @ d1
            s -= ad
            s *= inv_aa
            np.maximum(s, 0.0, out=s)
            np.minimum(s, 1.0, out=s)
            V = self.A - a
            V -= s[:, None] * d1
        else:
            # Ericson's closest points of two segments; the clamped t re-solves s, which also
            # settles the parallel case (denominator 0) whatever s it started from.
            R = a - self.A
            bb = self.D @ d1
            c = R @ d1
            f = self.D @ a
            f -= self.AD
            e = self.e
            denom = aa * e - bb * bb
            np.maximum(denom, _TINY_LEN2, out=denom)
            s = (bb * f - c * e) / denom
            np.maximum(s, 0.0, out=s)
            np.minimum(s, 1.0, out=s)
            t = bb * s
            t += f
            t *= self.inv
            np.maximum(t, 0.0, out=t)
            np.minimum(t, 1.0, out=t)
            s = bb * t
            s -= c
            s *= inv_aa
            np.maximum(s, 0.0, out=s)
            np.minimum(s, 1.0, out=s)
            V = R + s[:, None] * d1
            V -= t[:, None] * self.D
        norm = np.sqrt(np.einsum("ij,ij->i", V, V))
        return norm - self.rad if self.has_rad else norm


def _to_segment(p: list[float], a: list[float], b: list[float]) -> float:
    """Euclidean distance from the point p to the segment a -> b (2-D or 3-D), in Python floats:
    cheaper than numpy for one point."""
    dx, dy = b[0] - a[0], b[1] - a[1]
    wx, wy = p[0] - a[0], p[1] - a[1]
    dz = wz = 0.0
    if len(p) == 3:
        dz, wz = b[2] - a[2], p[2] - a[2]
    dd = dx * dx + dy * dy + dz * dz
    t = 0.0
    if dd > _TINY_LEN2:
        t = min(max((wx * dx + wy * dy + wz * dz) / dd, 0.0), 1.0)
    ex, ey, ez = wx - t * dx, wy - t * dy, wz - t * dz
    return math.sqrt(ex * ex + ey * ey + ez * ez)


def _axis_normals_of(D: FloatArray) -> FloatArray:
    """A unit normal for a query point on an element's axis (direction D per row): horizontal
    and perpendicular to it (x for a point or a vertical element), so it reaches the surface."""
    # Scaled by its largest component first: a subnormal direction (a segment 1e-320 m long) has
    # too few bits for hypot, whose rounded length would leave the quotient far from unit.
    scale = np.maximum(np.abs(D[:, 0]), np.abs(D[:, 1]))
    flat = scale > 0
    dx = D[flat, 0] / scale[flat]
    dy = D[flat, 1] / scale[flat]
    length = np.hypot(dx, dy)
    normal = np.zeros(D.shape)
    normal[flat, 0] = -dy / length
    normal[flat, 1] = dx / length
    normal[~flat, 0] = 1.0
    return normal


def _nearest_per_group(sel: np.ndarray, dist: FloatArray, group: FloatArray) -> np.ndarray:
    """Of the selected elements, the nearest one of each group (field primitive)."""
    grp = group[sel]
    order = np.lexsort((dist[sel], grp))
    g_sorted = grp[order]
    first = np.empty(order.shape[0], dtype=bool)
    first[0] = True
    np.not_equal(g_sorted[1:], g_sorted[:-1], out=first[1:])
    return np.asarray(sel[order[first]])
