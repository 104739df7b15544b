"""The known map as a grid of blocked and free cells at one altitude band (pure numpy, no I/O).

Owns `Raster` and `rasterise`: a cell is blocked when its centre lies within the threshold of a
surface (inflation radius included; a polygon's footprint is filled too), so a free cell's centre
keeps the threshold. Segments, polylines and polygon edges are cut into pieces of at most 1 m,
each measured exactly (point-segment distance) over a window of cells about it; points, spheres
and cloud points block the cells within their reach (vectorised over the points, one pass per
cell offset).

The geofence's polygon, when one is configured, blocks every cell outside it (and within a
margin of its edges: `rasterise`'s ``fence``), so that a route never leaves it.

3-D primitives are cut at the flight's altitude band [z_lo, z_hi] (ALGORITHM.md has no 3-D rule
for routes; DESIGN.md, "Route"): a sample dz above or below the band reaches
sqrt((r + t)^2 - dz^2) across, so a mast or a balloon blocks the cells it comes within the
threshold of anywhere in the band; a 2-D primitive spans every altitude and blocks as it is.

Bottom of the route package: imports only `geometry`'s `Primitive`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from apf_companion.geometry import FloatArray, Primitive

BoolArray = npt.NDArray[np.bool_]
IntArray = npt.NDArray[np.int64]
# Samples stamped at once: bounds the (samples x offsets) arrays to a few megabytes.
_CHUNK = 4096
# Segments are cut into pieces of at most this, m, each blocking the cells of a small window.
_PIECE_M = 1.0


@dataclass(frozen=True, eq=False)
class Raster:
    """Cells of side ``cell_m``; cell (i, j) has its centre at origin + (i + 1/2, j + 1/2) cell_m
    (i along x, j along y). ``blocked`` is (nx, ny)."""

    origin: FloatArray  # (2,) the corner of cell (0, 0), m
    cell_m: float
    blocked: BoolArray

    @property
    def shape(self) -> tuple[int, int]:
        return (int(self.blocked.shape[0]), int(self.blocked.shape[1]))

    def cell_of(self, xy: FloatArray) -> tuple[int, int]:
        """The cell holding the point ``xy`` (it may lie outside the raster)."""
        return (
            math.floor((float(xy[0]) - float(self.origin[0])) / self.cell_m),
            math.floor((float(xy[1]) - float(self.origin[1])) / self.cell_m),
        )

    def centre(self, i: int, j: int) -> FloatArray:
        return self.origin + (np.array([i, j], dtype=np.float64) + 0.5) * self.cell_m

    def line_cells(self, a: FloatArray, b: FloatArray) -> tuple[IntArray, IntArray] | None:
        """The cells the segment a -> b passes through (its points sampled a quarter cell
        apart, each with the cells beside a step that changes both indices: the supercover of
        the line); None when it leaves the raster."""
        pa = np.asarray(a[:2], dtype=np.float64)
        pb = np.asarray(b[:2], dtype=np.float64)
        count = max(math.ceil(float(np.linalg.norm(pb - pa)) / (0.25 * self.cell_m)), 1)
        t = np.linspace(0.0, 1.0, count + 1)[:, None]
        pts = pa + (pb - pa) * t
        cells = np.floor((pts - self.origin) / self.cell_m).astype(np.int64)
        # A step between two samples may cut a corner: take both cells beside it too.
        i = np.concatenate([cells[:, 0], cells[1:, 0], cells[:-1, 0]])
        j = np.concatenate([cells[:, 1], cells[:-1, 1], cells[1:, 1]])
        nx, ny = self.shape
        if i.min() < 0 or j.min() < 0 or i.max() >= nx or j.max() >= ny:
            return None
        return i, j

    def line_free(self, a: FloatArray, b: FloatArray) -> bool:
        """Whether every cell the segment a -> b passes through is free (outside: blocked)."""
        cells = self.line_cells(a, b)
        return cells is not None and not bool(self.blocked[cells].any())

    def inside(self, i: int, j: int) -> bool:
        nx, ny = self.shape
        return 0 <= i < nx and 0 <= j < ny


def _samples(primitive: Primitive, spacing_m: float) -> FloatArray:
    """Points on the primitive's axis (its vertices and along its segments), ``spacing_m`` apart
    at the most; a polygon's edges, a cloud's points."""
    pts = primitive.points
    if primitive.kind in ("point", "sphere", "cloud") or pts.shape[0] == 1:
        return pts
    if primitive.kind == "polygon":
        pts = np.vstack([pts, pts[:1]])
    a = pts[:-1]
    b = pts[1:]
    lengths = np.linalg.norm(b - a, axis=1)
    counts = np.maximum(np.ceil(lengths / spacing_m).astype(np.int64), 1)
    # Each segment from its start (t = 0) to just before its end, then the last vertex.
    seg = np.repeat(np.arange(a.shape[0]), counts)
    starts = np.cumsum(counts) - counts
    t = (np.arange(int(counts.sum())) - np.repeat(starts, counts)) / np.repeat(counts, counts)
    along = a[seg] + (b[seg] - a[seg]) * t[:, None]
    return np.vstack([along, pts[-1:]])


def _fill_polygon(blocked: BoolArray, origin: FloatArray, cell_m: float, poly: FloatArray) -> None:
    """Block the cells whose centre lies inside the polygon (even-odd rule, vectorised)."""
    nx, ny = blocked.shape
    lo = np.floor((poly.min(axis=0) - origin) / cell_m).astype(np.int64)
    hi = np.ceil((poly.max(axis=0) - origin) / cell_m).astype(np.int64)
    i0, j0 = max(int(lo[0]), 0), max(int(lo[1]), 0)
    i1, j1 = min(int(hi[0]), nx), min(int(hi[1]), ny)
    if i0 >= i1 or j0 >= j1:
        return
    xs = origin[0] + (np.arange(i0, i1) + 0.5) * cell_m
    ys = origin[1] + (np.arange(j0, j1) + 0.5) * cell_m
    gx, gy = np.meshgrid(xs, ys, indexing="ij")
    inside = np.zeros(gx.shape, dtype=bool)
    a = poly
    b = np.roll(poly, -1, axis=0)
    for (ax, ay), (bx, by) in zip(a.tolist(), b.tolist(), strict=True):
        if ay == by:
            continue
        crosses = (ay > gy) != (by > gy)
        x_at = ax + (gy - ay) * (bx - ax) / (by - ay)
        inside ^= crosses & (gx < x_at)
    blocked[i0:i1, j0:j1] |= inside


def _stamp(
    blocked: BoolArray, origin: FloatArray, cell_m: float, xy: FloatArray, reach: FloatArray
) -> None:
    """Block every cell whose centre lies within ``reach[k]`` of ``xy[k]`` (vectorised over the
    samples, one pass per cell offset; samples grouped by how many cells they reach)."""
    nx, ny = blocked.shape
    cells = np.floor((xy - origin) / cell_m).astype(np.int64)
    spans = np.ceil(reach / cell_m).astype(np.int64) + 1
    for span in np.unique(spans).tolist():
        chosen = np.flatnonzero(spans == span)
        offsets = np.arange(-span, span + 1)
        grid_i, grid_j = np.meshgrid(offsets, offsets, indexing="ij")
        di = grid_i.ravel()
        dj = grid_j.ravel()
        for first in range(0, chosen.shape[0], _CHUNK):
            k = chosen[first : first + _CHUNK]
            ci = cells[k, 0][:, None] + di[None, :]
            cj = cells[k, 1][:, None] + dj[None, :]
            dx = origin[0] + (ci + 0.5) * cell_m - xy[k, 0][:, None]
            dy = origin[1] + (cj + 0.5) * cell_m - xy[k, 1][:, None]
            hit = (dx * dx + dy * dy < (reach[k] ** 2)[:, None]) & (
                (ci >= 0) & (ci < nx) & (cj >= 0) & (cj < ny)
            )
            blocked[ci[hit], cj[hit]] = True


def _edges(primitive: Primitive) -> tuple[FloatArray, FloatArray]:
    """The primitive's segments as start and end points (a polygon's edges, closed)."""
    pts = primitive.points
    if primitive.kind == "polygon":
        pts = np.vstack([pts, pts[:1]])
    return pts[:-1], pts[1:]


def _pieces(a: FloatArray, b: FloatArray) -> tuple[FloatArray, FloatArray, IntArray]:
    """Segments a[k] -> b[k] cut into pieces of at most ``_PIECE_M``: their starts, ends and
    the segment each piece belongs to."""
    counts = np.maximum(np.ceil(np.linalg.norm(b - a, axis=1) / _PIECE_M).astype(np.int64), 1)
    seg = np.repeat(np.arange(a.shape[0]), counts)
    starts = np.cumsum(counts) - counts
    k = np.arange(int(counts.sum())) - np.repeat(starts, counts)
    n = counts[seg]
    d = b[seg] - a[seg]
    return a[seg] + d * (k / n)[:, None], a[seg] + d * ((k + 1) / n)[:, None], seg


def _stamp_pieces(
    blocked: BoolArray,
    origin: FloatArray,
    cell_m: float,
    a: FloatArray,
    b: FloatArray,
    reach: FloatArray,
) -> None:
    """Block every cell whose centre lies within ``reach[k]`` of the piece a[k] -> b[k]
    (exact point-segment distances over a window of cells about each piece, vectorised)."""
    nx, ny = blocked.shape
    lo = np.minimum(a, b)
    spans = np.ceil((_PIECE_M + 2.0 * reach) / cell_m).astype(np.int64) + 2
    for span in np.unique(spans).tolist():
        chosen = np.flatnonzero(spans == span)
        offsets = np.arange(span)
        grid_i, grid_j = np.meshgrid(offsets, offsets, indexing="ij")
        di = grid_i.ravel()
        dj = grid_j.ravel()
        for first in range(0, chosen.shape[0], _CHUNK // 4):
            k = chosen[first : first + _CHUNK // 4]
            corner = np.floor((lo[k] - reach[k][:, None] - origin) / cell_m).astype(np.int64)
            ci = corner[:, 0][:, None] + di[None, :]
            cj = corner[:, 1][:, None] + dj[None, :]
            px = origin[0] + (ci + 0.5) * cell_m - a[k, 0][:, None]
            py = origin[1] + (cj + 0.5) * cell_m - a[k, 1][:, None]
            dx = (b[k, 0] - a[k, 0])[:, None]
            dy = (b[k, 1] - a[k, 1])[:, None]
            dd = dx * dx + dy * dy
            t = np.clip((px * dx + py * dy) / np.where(dd > 0.0, dd, 1.0), 0.0, 1.0)
            ex = px - t * dx
            ey = py - t * dy
            hit = (ex * ex + ey * ey < (reach[k] ** 2)[:, None]) & (
                (ci >= 0) & (ci < nx) & (cj >= 0) & (cj < ny)
            )
            blocked[ci[hit], cj[hit]] = True


def inside_fence(xy: FloatArray, fence: FloatArray) -> npt.NDArray[np.bool_]:
    """Whether each point of ``xy`` (N, 2) lies inside the polygon ``fence`` (K, 2), by the
    even-odd rule (as the service's `Geofence`)."""
    inside = np.zeros(xy.shape[0], dtype=bool)
    a = fence
    b = np.roll(fence, -1, axis=0)
    for (ax, ay), (bx, by) in zip(a.tolist(), b.tolist(), strict=True):
        if ay == by:
            continue
        crosses = (ay > xy[:, 1]) != (by > xy[:, 1])
        x_at = ax + (xy[:, 1] - ay) * (bx - ax) / (by - ay)
        inside ^= crosses & (xy[:, 0] < x_at)
    return inside


def fence_clear(a: FloatArray, b: FloatArray, fence: FloatArray | None) -> bool:
    """Whether the segment a -> b (in x/y) lies inside the polygon ``fence`` (None: no fence):
    both ends inside and no edge of the fence met."""
    if fence is None:
        return True
    pa = np.asarray(a[:2], dtype=np.float64)
    pb = np.asarray(b[:2], dtype=np.float64)
    if not bool(inside_fence(np.vstack([pa, pb]), fence).all()):
        return False
    c = fence
    d = np.roll(fence, -1, axis=0)

    def side(p: FloatArray, q: FloatArray, r: FloatArray) -> FloatArray:
        return np.asarray(
            (q[..., 0] - p[..., 0]) * (r[..., 1] - p[..., 1])
            - (q[..., 1] - p[..., 1]) * (r[..., 0] - p[..., 0]),
            dtype=np.float64,
        )

    s1 = side(pa, pb, c)
    s2 = side(pa, pb, d)
    s3 = side(c, d, pa)
    s4 = side(c, d, pb)
    meets = (s1 * s2 <= 0.0) & (s3 * s4 <= 0.0)
    return not bool(meets.any())


def _block_outside(
    blocked: BoolArray, origin: FloatArray, cell_m: float, fence: FloatArray, margin_m: float
) -> None:
    """Block the cells whose centre lies outside ``fence`` or within ``margin_m`` of its edges."""
    nx, ny = blocked.shape
    xs = origin[0] + (np.arange(nx) + 0.5) * cell_m
    ys = origin[1] + (np.arange(ny) + 0.5) * cell_m
    gx, gy = np.meshgrid(xs, ys, indexing="ij")
    centres = np.stack([gx.ravel(), gy.ravel()], axis=1)
    out = ~inside_fence(centres, fence)
    if margin_m > 0.0:
        a = fence
        b = np.roll(fence, -1, axis=0)
        for pa, pb in zip(a, b, strict=True):
            d = pb - pa
            dd = float(d @ d)
            t = np.clip(((centres - pa) @ d) / (dd if dd > 0.0 else 1.0), 0.0, 1.0)
            e = centres - pa - t[:, None] * d
            out |= (e * e).sum(axis=1) < margin_m * margin_m
    blocked |= out.reshape(nx, ny)


def rasterise(
    primitives: tuple[Primitive, ...] | list[Primitive],
    origin: FloatArray,
    shape: tuple[int, int],
    cell_m: float,
    threshold_m: float,
    band: tuple[float, float] | None = None,
    fence: FloatArray | None = None,
    fence_margin_m: float = 0.0,
) -> Raster:
    """The cells within ``threshold_m`` of a surface blocked (see the module docstring).

    ``band`` is the flight's altitude band (z_lo, z_hi) in the primitives' frame; None for a
    2-D flight, where a 3-D primitive counts by its horizontal projection (as geometry does for
    a 2-D query). ``fence``: the geofence's polygon (K, 2) in x/y; the cells whose centre lies
    outside it, or within ``fence_margin_m`` of its edges, are blocked too."""
    blocked = np.zeros(shape, dtype=bool)
    if fence is not None:
        _block_outside(blocked, origin, cell_m, fence, fence_margin_m)
    xy_parts: list[FloatArray] = []
    reach_parts: list[FloatArray] = []
    a_parts: list[FloatArray] = []
    b_parts: list[FloatArray] = []
    piece_reach: list[FloatArray] = []
    for primitive in primitives:
        full = primitive.radius + threshold_m
        pointlike = primitive.kind in ("point", "sphere", "cloud") or primitive.points.shape[0] == 1
        if primitive.dim == 3 and band is not None:
            if pointlike:
                samples = primitive.points
            else:
                # A 3-D piece's distance to the band is no planar one: sampled half a cell apart,
                # each sample standing for a quarter cell of the piece either side.
                samples = _samples(primitive, 0.5 * cell_m)
                full += 0.25 * cell_m
            z = samples[:, 2]
            dz = np.maximum(np.maximum(band[0] - z, z - band[1]), 0.0)
            keep = dz < full
            xy_parts.append(samples[keep, :2])
            reach_parts.append(np.sqrt(full * full - dz[keep] ** 2))
        elif pointlike:
            xy_parts.append(primitive.points[:, :2])
            reach_parts.append(np.full(primitive.points.shape[0], full))
        else:
            a, b = _edges(primitive)
            a_parts.append(a[:, :2])
            b_parts.append(b[:, :2])
            piece_reach.append(np.full(a.shape[0], full))
        if primitive.kind == "polygon":
            _fill_polygon(blocked, origin, cell_m, primitive.points)
    if xy_parts:
        _stamp(blocked, origin, cell_m, np.vstack(xy_parts), np.concatenate(reach_parts))
    if a_parts:
        a, b, seg = _pieces(np.vstack(a_parts), np.vstack(b_parts))
        _stamp_pieces(blocked, origin, cell_m, a, b, np.concatenate(piece_reach)[seg])
    return Raster(np.asarray(origin, dtype=np.float64), float(cell_m), blocked)
