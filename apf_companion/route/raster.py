"""The known map as a grid of blocked and free cells at one altitude band (pure numpy, no I/O).

Owns `Raster` and `rasterise`: every primitive (CONTRACT section 3) is turned into surface
samples no farther apart than half a cell, and each sample blocks the cells whose centre lies
within its inflation radius plus the threshold (a polygon's footprint is also filled). A sample is
at most a quarter cell from any point of the surface it stands for, so the samples' reach is the
threshold plus a quarter cell: a cell whose centre comes closer than the threshold to a surface is
always blocked; a free cell's centre keeps the threshold (conservative, never optimistic).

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
# Samples stamped at once: bounds the (samples x offsets) arrays to a few megabytes.
_CHUNK = 4096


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


def rasterise(
    primitives: tuple[Primitive, ...] | list[Primitive],
    origin: FloatArray,
    shape: tuple[int, int],
    cell_m: float,
    threshold_m: float,
    band: tuple[float, float] | None = None,
) -> Raster:
    """The cells within ``threshold_m`` of a surface blocked (see the module docstring).

    ``band`` is the flight's altitude band (z_lo, z_hi) in the primitives' frame; None for a
    2-D flight, where a 3-D primitive counts by its horizontal projection (as geometry does for
    a 2-D query)."""
    blocked = np.zeros(shape, dtype=bool)
    spacing = 0.5 * cell_m
    reach_extra = threshold_m + 0.25 * cell_m
    xy_parts: list[FloatArray] = []
    reach_parts: list[FloatArray] = []
    for primitive in primitives:
        samples = _samples(primitive, spacing)
        full = primitive.radius + reach_extra
        if primitive.dim == 3 and band is not None:
            z = samples[:, 2]
            dz = np.maximum(np.maximum(band[0] - z, z - band[1]), 0.0)
            keep = dz < full
            reach = np.sqrt(full * full - dz[keep] ** 2)
            xy = samples[keep, :2]
        else:
            xy = samples[:, :2]
            reach = np.full(xy.shape[0], full)
        if xy.shape[0]:
            xy_parts.append(xy)
            reach_parts.append(reach)
        if primitive.kind == "polygon":
            _fill_polygon(blocked, origin, cell_m, primitive.points)
    if xy_parts:
        _stamp(blocked, origin, cell_m, np.vstack(xy_parts), np.concatenate(reach_parts))
    return Raster(np.asarray(origin, dtype=np.float64), float(cell_m), blocked)
