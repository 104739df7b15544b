"""Obstacle primitives of CONTRACT section 3 and the distances to them (pure numpy, no I/O).

A primitive is given in 2-D (it spans every altitude: distances are taken in the horizontal plane)
or in 3-D. Every primitive carries an inflation radius ``radius`` (the sphere's own radius for a
sphere; the optional ``r`` of point, segment and polyline; 0 for polygon and cloud).
"""

from __future__ import annotations

import itertools
import math
from dataclasses import dataclass
from typing import Literal

import numpy as np
import numpy.typing as npt

from apf_companion.errors import InputError

FloatArray = npt.NDArray[np.float64]

Kind = Literal["point", "sphere", "segment", "polyline", "polygon", "cloud"]
KINDS: tuple[Kind, ...] = ("point", "sphere", "segment", "polyline", "polygon", "cloud")


@dataclass(frozen=True, eq=False)
class Primitive:
    """One obstacle as reported: kind, vertices (K, d) with d in {2, 3}, inflation radius.

    - point: K = 1; sphere: K = 1 (the centre), ``radius`` > 0 is the sphere's (a disc in 2-D);
    - segment: K = 2; polyline: K >= 2, closed (a ring wall) when the last vertex repeats the first;
    - polygon: K >= 3, a solid footprint, always planar (its vertices' z, if any, are dropped);
    - cloud: K >= 1 sampled surface points, grouped into primitives before the field is evaluated.
    """

    kind: Kind
    points: FloatArray
    radius: float = 0.0

    def __post_init__(self) -> None:
        pts = np.array(self.points, dtype=np.float64, copy=True)
        if pts.ndim != 2 or pts.shape[1] not in (2, 3) or pts.shape[0] < 1:
            raise ValueError(f"points must be (K, 2) or (K, 3), got shape {pts.shape}")
        if self.kind == "polygon":
            pts = pts[:, :2].copy()
        pts.setflags(write=False)
        object.__setattr__(self, "points", pts)
        object.__setattr__(self, "radius", float(self.radius))

    @property
    def dim(self) -> int:
        """2 for a planar primitive (spans every altitude), 3 otherwise."""
        return int(self.points.shape[1])

    @property
    def closed(self) -> bool:
        """True for a polyline whose last vertex repeats its first (a ring wall)."""
        return (
            self.kind == "polyline"
            and self.points.shape[0] >= 3
            and bool(np.array_equal(self.points[0], self.points[-1]))
        )

    def translated(self, offset: FloatArray) -> Primitive:
        """The same primitive moved by ``offset`` (only its first ``dim`` components are used)."""
        shift = np.asarray(offset, dtype=np.float64)[: self.dim]
        return Primitive(self.kind, self.points + shift, self.radius)


# ---------------------------------------------------------------------------------------------
# Field primitives and their index.
#
# Every primitive except a polygon is flattened into capsule elements: a segment A -> A + D with an
# inflation radius (a point or a sphere is a segment with D = 0). Long segments are cut into
# pieces no longer than one cell so that an element touches few cells. Each element carries the id
# of the field primitive it belongs to (its "group": one primitive, or one cluster of cloud
# points), and the index of the primitive it came from. A planar (2-D) element has z = 0 and
# weight w = 0 on z, so the z difference to a 3-D query vanishes: it spans every altitude.
# Polygons are solids whose sign needs all their edges, so they are kept apart, evaluated whole.
#
# The index is a uniform grid over x, y. Each element is listed in every cell within one cell of its
# inflated bounding box ("dilated"), so the list of the one cell holding a point already holds every
# element whose surface is within one cell size of that point: a query of radius <= cell size is a
# single lookup. Larger regions look up cells three apart, whose dilated lists tile the region.

# Columns of the packed element table: one fancy index fetches everything a query needs.
_AX, _AY, _AZ, _DX, _DY, _DZ = 0, 1, 2, 3, 4, 5
_W, _INV3, _INV2, _E3, _E2, _RAD, _GROUP, _SRC = 6, 7, 8, 9, 10, 11, 12, 13
_NCOL = 14
# Columns of the polygon edge table: start, direction, 1/|direction|^2, outward unit normal, end
# (the end is stored, not recomputed from the direction, so the inside test sees exact vertices).
_PX, _PY, _PEX, _PEY, _PINV, _PNX, _PNY, _PX1, _PY1 = 0, 1, 2, 3, 4, 5, 6, 7, 8
_PCOL = 9

# Cell coordinates are packed into one int64 key: ix * 2^32 + iy, unique for |ix|, |iy| < 2^31.
_KEY_SHIFT = 1 << 32
_MAX_CELL_INDEX = 1 << 30
_EMPTY_INDEX = np.zeros(0, dtype=np.intp)


# Squared lengths below this are points: their reciprocals would overflow (1e-100 m is nothing).
_TINY_LEN2 = 1e-200
# Subtracted from a clearance bound carried over from another segment (segment_clear): the
# rounding of the bound, far below anything the planner resolves.
_LIPSCHITZ_SLACK_M = 1e-9
_ZERO_INDEX = np.zeros(1, dtype=np.intp)
# The 3 x 3 cells from a cell's lower-left neighbour: x and y offsets 0, 1, 2, x major.
_SQUARE_X = np.repeat(np.arange(3, dtype=np.int64), 3)
_SQUARE_Y = np.tile(np.arange(3, dtype=np.int64), 3)
# Prepared cells kept at most; a planner run touches a few hundred, a long flight more.
_BLOCK_CACHE_CELLS = 1 << 15
_BLOCK_CACHE_MAX_ELEMENTS = 4096


@dataclass(frozen=True, eq=False)
class Nearest:
    """One entry per field primitive within a query radius: nearest surface point (P, d), signed
    surface distance (P,) (negative inside, inflation subtracted) and unit normal e_OR (P, d) from
    the obstacle to the query point (out of the solid for a point inside it)."""

    points: FloatArray
    distances: FloatArray
    normals: FloatArray

    def __len__(self) -> int:
        return int(self.distances.shape[0])


def _frozen(shape: tuple[int, ...]) -> FloatArray:
    arr = np.zeros(shape)
    arr.setflags(write=False)
    return arr


# The empty answers are shared (read-only): most queries in open space return one of them.
_EMPTY_NEAREST = {
    dim: Nearest(_frozen((0, dim)), _frozen((0,)), _frozen((0, dim))) for dim in (2, 3)
}


def _empty_nearest(dim: int) -> Nearest:
    return _EMPTY_NEAREST[dim]


def _as_query(position: FloatArray | list[float] | tuple[float, ...], what: str) -> FloatArray:
    """A query point as a float64 array of 2 or 3 finite coordinates (else ValueError)."""
    p = np.asarray(position, dtype=np.float64)
    if p.shape != (2,) and p.shape != (3,):
        raise ValueError(f"{what} must be a 2-D or 3-D point, got shape {p.shape}")
    # Python floats: cheaper than a numpy reduction at this size.
    if not all(map(math.isfinite, p.tolist())):
        raise ValueError(f"{what} must be finite, got {p.tolist()}")
    return p


def _outside_keys(ix0: int, iy0: int, ix1: int, iy1: int) -> bool:
    """Whether the cells [ix0, ix1] x [iy0, iy1] reach past what a grid key can hold."""
    return max(-ix0, -iy0, ix1, iy1) >= _MAX_CELL_INDEX


class _Grid:
    """Sorted cell keys -> slices of one index array (CSR): the dilated lists of one item kind."""

    def __init__(self, lo_xy: FloatArray, hi_xy: FloatArray, cell_size_m: float) -> None:
        """The dilated lists of items whose boxes are [lo_xy, hi_xy] (one row per item)."""
        # Each cell lists its items in ascending order, so that grids of several parts' items
        # (offset past each other) look up exactly as one grid of all of them (_GridSet).
        rank, items, origin, ny = _cell_pairs(lo_xy, hi_xy, cell_size_m)
        self.items: np.ndarray = items.astype(np.intp, copy=False)
        if rank.shape[0]:
            head = np.flatnonzero(np.concatenate(([True], rank[1:] != rank[:-1])))
        else:
            head = np.zeros(0, dtype=np.intp)
        cells = rank[head]
        self.keys: np.ndarray = (cells // ny + origin[0]) * _KEY_SHIFT + (cells % ny + origin[1])
        self.starts: np.ndarray = np.append(head, rank.shape[0]).astype(np.intp)
        self.count = int(self.keys.shape[0])

    def cell(self, key: int) -> np.ndarray:
        """The dilated list of one cell (a view), empty if the cell holds nothing."""
        i = int(self.keys.searchsorted(key))
        if i < self.count and int(self.keys[i]) == key:
            return self.items[self.starts[i] : self.starts[i + 1]]
        return _EMPTY_INDEX

    def cells(self, keys: np.ndarray) -> np.ndarray:
        """The concatenated dilated lists of many cells (items may repeat)."""
        i = self.keys.searchsorted(keys)
        found = i < self.count
        found[found] = self.keys[i[found]] == keys[found]
        hit = i[found]
        if hit.shape[0] == 0:
            return _EMPTY_INDEX
        lo = self.starts[hit]
        lens = self.starts[hit + 1] - lo
        total = int(lens.sum())
        offs = np.repeat(lo - (np.cumsum(lens) - lens), lens)
        return self.items[offs + np.arange(total)]


class _GridSet:
    """Several grids looked up as one: each grid's items moved by its offset, the offsets putting
    each grid's items past the previous grid's, so a cell's list is ascending as in one grid of
    all of them. Merging prepared parts then costs nothing per listed item."""

    __slots__ = ("count", "grids")

    def __init__(self, grids: list[tuple[_Grid, int]]) -> None:
        self.grids = [(g, off) for g, off in grids if g.count]
        self.count = _distinct_cells([g for g, _ in self.grids])  # cells listing anything

    def cell(self, key: int) -> np.ndarray:
        """The dilated list of one cell, empty if the cell holds nothing."""
        if len(self.grids) == 1:
            grid, off = self.grids[0]
            found = grid.cell(key)
            return found + off if off and found.shape[0] else found
        parts = [f + off for g, off in self.grids if (f := g.cell(key)).shape[0]]
        if not parts:
            return _EMPTY_INDEX
        return parts[0] if len(parts) == 1 else np.concatenate(parts)

    def cells(self, keys: np.ndarray) -> np.ndarray:
        """The concatenated dilated lists of many cells (items may repeat, in no set order)."""
        parts = [f + off for g, off in self.grids if (f := g.cells(keys)).shape[0]]
        if not parts:
            return _EMPTY_INDEX
        return parts[0] if len(parts) == 1 else np.concatenate(parts)


def _distinct(idx: np.ndarray, n: int) -> np.ndarray:
    """The distinct values of ``idx`` (indices below ``n``), ascending: by a mask over the n
    elements when the list is long enough for that to be cheaper than a sort (a block of many
    cells lists a dense cloud's points several times over), else by np.unique."""
    if idx.shape[0] * 16 < n:
        return np.unique(idx)
    mask = np.zeros(n, dtype=bool)
    mask[idx] = True
    return np.flatnonzero(mask)


def _distinct_cells(grids: list[_Grid]) -> int:
    """How many cells the grids list together (a cell several list counts once)."""
    if not grids:
        return 0
    if len(grids) == 1:
        return grids[0].count
    big = max(grids, key=lambda g: g.count)
    rest = np.unique(np.concatenate([g.keys for g in grids if g is not big]))
    i = big.keys.searchsorted(rest)
    i[i == big.count] = 0
    return big.count + int(np.count_nonzero(big.keys[i] != rest))


def _cell_pairs(
    lo_xy: FloatArray, hi_xy: FloatArray, cell_size_m: float
) -> tuple[np.ndarray, np.ndarray, tuple[int, int], int]:
    """(cell rank, item) for every cell within one cell of each item's box [lo, hi], sorted by
    rank, then item; the origin cell (x0, y0) and the row length ny of the ranks. A cell's rank
    is (ix - x0) * ny + (iy - y0), which orders cells as their keys do (ix, then iy)."""
    n = int(lo_xy.shape[0])
    if n == 0:
        return np.zeros(0, dtype=np.int64), np.zeros(0, dtype=np.intp), (0, 0), 1
    i0 = np.floor(lo_xy / cell_size_m).astype(np.int64) - 1
    i1 = np.floor(hi_xy / cell_size_m).astype(np.int64) + 1
    x0, y0 = int(i0[:, 0].min()), int(i0[:, 1].min())
    x1, y1 = int(i1[:, 0].max()), int(i1[:, 1].max())
    if _outside_keys(x0, y0, x1, y1):
        raise InputError("cell_size_m", "obstacles lie too far from the origin for this cell size")
    ny = y1 - y0 + 1
    rank0 = (i0[:, 0] - x0) * ny + (i0[:, 1] - y0)  # each box's first cell
    nx_box = i1[:, 0] - i0[:, 0] + 1
    ny_box = i1[:, 1] - i0[:, 1] + 1
    item_bits = (n - 1).bit_length()
    if ((x1 - x0 + 1) * ny - 1).bit_length() + item_bits > 63:
        # Too sparse a map to pack a pair in an int64: sort by the two keys.
        item, dx, dy = _box_cells(np.arange(n), nx_box, ny_box)
        rank = rank0[item] + dx * ny + dy
        order = np.lexsort((item, rank))
        return rank[order], item[order], (x0, y0), ny
    # Pack (rank, item) into one int64 from the start, so that one plain sort of the packed
    # values orders the pairs (a few times cheaper than sorting indices by two keys; the pairs
    # are distinct, so any sort gives the one order) and a cell step is one addition.
    base = rank0 << item_bits
    base |= np.arange(n)
    step = (_SQUARE_X * ny + _SQUARE_Y) << item_bits
    small = (nx_box == 3) & (ny_box == 3)
    if small.all():
        # Every box in one cell (cloud points, short pieces: nearly all of a large map): the
        # 3 x 3 cells around it, one broadcast.
        packed = (base[None, :] + step[:, None]).ravel()
    else:
        item, dx, dy = _box_cells(np.flatnonzero(~small), nx_box, ny_box)
        packed = np.concatenate(
            (
                (base[small][None, :] + step[:, None]).ravel(),
                base[item] + ((dx * ny + dy) << item_bits),
            )
        )
    packed.sort()
    return packed >> item_bits, packed & ((1 << item_bits) - 1), (x0, y0), ny


def _box_cells(
    sel: np.ndarray, nx_box: np.ndarray, ny_box: np.ndarray
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(item, x offset, y offset) of every cell of the selected items' boxes of nx_box x ny_box
    cells, offsets from each box's first cell."""
    cnt = (nx_box * ny_box)[sel]
    item = np.repeat(sel, cnt)
    local = np.arange(int(cnt.sum())) - np.repeat(np.cumsum(cnt) - cnt, cnt)
    row = ny_box[item]
    return item, local // row, local % row


def _components(edges_u: np.ndarray, edges_v: np.ndarray, n: int) -> np.ndarray:
    """Connected-component label (the smallest member) of each of n nodes: min-label hooking with
    pointer jumping, a few vectorised rounds even for long chains."""
    labels = np.arange(n)
    if edges_u.shape[0] == 0:
        return labels
    while True:
        lu = labels[edges_u]
        lv = labels[edges_v]
        low = np.minimum(lu, lv)
        new = labels.copy()
        np.minimum.at(new, lu, low)
        np.minimum.at(new, lv, low)
        while True:
            jumped = new[new]
            if np.array_equal(jumped, new):
                break
            new = jumped
        if np.array_equal(new, labels):
            return labels
        labels = new


def cluster_points(points: FloatArray, link_m: float) -> np.ndarray:
    """Cluster id (0..C-1) of each point: connected components of the occupied cells of size
    ``link_m`` under (3^d - 1)-neighbour adjacency. Points closer than ``link_m`` always share a
    cluster; points in non-adjacent cells (farther apart than ``link_m``) are linked only through
    a chain of occupied cells. Grid-based, so it costs O(N log N) whatever the density. Clusters
    are numbered in the lexicographic order of their smallest cell."""
    if points.shape[0] == 0:
        return np.zeros(0, dtype=np.intp)
    return _cluster_cells(points, link_m).point_cluster


@dataclass(frozen=True, eq=False)
class _Clusters:
    """The clustering of one set of points: each point's cluster, the occupied cells (absolute
    integer cell coordinates (C, d), in lexicographic order), each cell's cluster, and each
    cluster's smallest cell (K, d) (which orders the clusters)."""

    point_cluster: np.ndarray
    cells: np.ndarray
    cell_cluster: np.ndarray
    first_cells: np.ndarray

    @property
    def count(self) -> int:
        return int(self.first_cells.shape[0])


# Cells are mixed into one int64 key while the product of their spans stays below this.
_KEY_LIMIT = 1 << 62


def _cell_offsets(cells: np.ndarray) -> np.ndarray:
    """``cells`` (C, d) integer cell coordinates as offsets from their lowest cell on each axis,
    ready to be mixed into one int64 key each; when the spans multiply past `_KEY_LIMIT` (a 3-D
    cloud some 1,000 km across at a 0.3 m link, where the keys would wrap round silently), every
    gap of more than one cell along an axis is closed to two. The cells' order and which of
    them are neighbours are unchanged, and each axis then spans at most 2C cells."""
    if not cells.shape[0]:
        return cells
    lowest = _column_min(cells)
    span = (_column_max(cells) - lowest + 3).tolist()  # Python ints: no wrap
    if math.prod(span) < _KEY_LIMIT:
        return cells - lowest
    out = np.empty_like(cells)
    for k in range(cells.shape[1]):
        values, inverse = np.unique(cells[:, k], return_inverse=True)
        steps = np.minimum(np.diff(values), 2)
        out[:, k] = np.concatenate(([0], np.cumsum(steps)))[inverse]
    span = (_column_max(out) + 3).tolist()
    if math.prod(span) >= _KEY_LIMIT:
        raise InputError("points", f"too many cells to index: spans {span}")
    return out


def _cell_weights(span: np.ndarray) -> np.ndarray:
    """The mixed-radix weights (d,) that turn integer cell offsets within ``span`` into one int64
    key in lexicographic order (and a neighbour offset into a key shift)."""
    return np.array([int(np.prod(span[k + 1 :])) for k in range(span.shape[0])], dtype=np.int64)


def _flat_cells(cells: np.ndarray, lo: np.ndarray, span: np.ndarray) -> np.ndarray:
    """Integer cells (C, d) -> one int64 key each, in the cells' lexicographic order."""
    return np.asarray((cells - lo) @ _cell_weights(span), dtype=np.int64)


def _neighbour_offsets(dim: int) -> np.ndarray:
    """The 3^d integer offsets (-1, 0, 1 on every axis), (3^d, d)."""
    offsets = np.stack(np.meshgrid(*([np.array([-1, 0, 1])] * dim), indexing="ij"), -1)
    return offsets.reshape(-1, dim).astype(np.int64)


# A box of cells (the cloud's bounding box in link cells) this size or smaller is looked up in an
# occupancy table, one byte a cell, above it by binary search in the sorted occupied cells. The
# table is cleared by the OS on first touch and read once per neighbour offset and occupied cell,
# where a binary search costs about 16 ns: it pays until the box holds a few hundred cells per
# occupied one; 2^24 cells are 16 MB.
_TABLE_CELLS_MAX = 1 << 24
_TABLE_CELLS_PER_OCCUPIED = 256


def _neighbours(
    cells: np.ndarray, shifts: list[int], table_size: int | None
) -> tuple[list[np.ndarray], list[np.ndarray]]:
    """For each key shift, the cells (indices into the sorted keys ``cells``) whose neighbour at
    that shift is listed too, and that neighbour's index (its first entry if a key repeats).

    With ``table_size`` (every key below it), an occupancy table finds which neighbours exist,
    so that only those (a few per cell in a surface, none in open space) are searched for their
    index; None: a binary search for every one."""
    occupied = None
    if table_size is not None:
        occupied = np.zeros(table_size, dtype=bool)
        occupied[cells] = True
    us: list[np.ndarray] = []
    vs: list[np.ndarray] = []
    for s in shifts:
        target = cells + s
        if occupied is not None:
            u = np.flatnonzero(occupied[target])
            us.append(u)
            vs.append(np.searchsorted(cells, target[u]))
        else:
            j = np.searchsorted(cells, target)
            j[j == cells.shape[0]] = 0
            ok = cells[j] == target
            us.append(np.flatnonzero(ok))
            vs.append(j[ok])
    return us, vs


def _column_min(a: np.ndarray) -> np.ndarray:
    """``a.min(axis=0)`` of a tall (N, d) array, a column at a time: numpy reduces the few
    columns of a C-ordered array along axis 0 about ten times slower."""
    return np.array([a[:, k].min() for k in range(a.shape[1])], dtype=a.dtype)


def _column_max(a: np.ndarray) -> np.ndarray:
    """``a.max(axis=0)`` of a tall (N, d) array, a column at a time (see `_column_min`)."""
    return np.array([a[:, k].max() for k in range(a.shape[1])], dtype=a.dtype)


def _cluster_cells(points: FloatArray, link_m: float) -> _Clusters:
    """`cluster_points` with the cells it found, so that clusterings of disjoint point sets can
    be joined later (`_join_clusters`) into exactly the clustering of their union."""
    n, dim = points.shape
    absolute = np.floor(points / link_m).astype(np.int64)
    idx = _cell_offsets(absolute)
    span = _column_max(idx) + 3
    weights = _cell_weights(span)
    # Shift by one so that neighbour offsets of -1 stay non-negative, then mix into one key.
    flat = (idx + 1) @ weights
    # The distinct cells, sorted, and each point's: keys are equal exactly within a cell, so an
    # unstable sort groups them as np.unique would (a few times faster than its stable sort).
    order = np.argsort(flat)
    ordered = flat[order]
    head = np.empty(n, dtype=bool)
    head[0] = True
    np.not_equal(ordered[1:], ordered[:-1], out=head[1:])
    cells = ordered[head]
    cell_of_point = np.empty(n, dtype=np.intp)
    cell_of_point[order] = np.cumsum(head) - 1
    # Half of the neighbourhood suffices: each undirected adjacency is found from one side.
    shift = _neighbour_offsets(dim) @ weights
    shifts = shift[shift > 0].tolist()
    size = math.prod(span.tolist())  # Python ints: the table test must not wrap around
    table = size <= min(_TABLE_CELLS_MAX, _TABLE_CELLS_PER_OCCUPIED * cells.shape[0] + 65536)
    us, vs = _neighbours(cells, shifts, size if table else None)
    labels = _components(np.concatenate(us), np.concatenate(vs), cells.shape[0])
    # A component's label is its smallest cell's index, so the roots are the cells labelled
    # with themselves, and counting them in cell order numbers the clusters by smallest cell.
    is_root = labels == np.arange(cells.shape[0])
    cell_cluster = (np.cumsum(is_root) - 1)[labels]
    cell_coords = absolute[order[head]]
    return _Clusters(
        cell_cluster[cell_of_point],
        cell_coords,
        cell_cluster,
        cell_coords[is_root],
    )


def _join_clusters(parts: list[_Clusters]) -> tuple[list[np.ndarray], int]:
    """Clusterings of disjoint point sets (same link) -> for each, the id of each of its clusters
    in the clustering of the union, and the union's cluster count.

    Two parts' clusters join where a cell of one is occupied by, or next to a cell of, the other;
    the joined clusters are numbered by their smallest cell, as `cluster_points` numbers them."""
    if len(parts) == 1:
        return [np.arange(parts[0].count)], parts[0].count
    counts = [c.count for c in parts]
    offs = np.concatenate(([0], np.cumsum(counts))).astype(np.intp)
    total = int(offs[-1])
    dim = parts[0].cells.shape[1]
    # Every part's occupied cells in one sorted list (a cell several parts occupy appears once
    # per part), each with its cluster's id in the union's numbering before the join. A cell
    # joins the first entry of itself (offset 0: the parts that share it) and of each of its
    # neighbours found from one side: one pass whatever the number of parts.
    cells = _cell_offsets(np.concatenate([c.cells for c in parts]))
    cluster = np.concatenate([c.cell_cluster + offs[k] for k, c in enumerate(parts)])
    lo = cells.min(axis=0) - 1
    span = cells.max(axis=0) - lo + 2
    flat = _flat_cells(cells, lo, span)
    order = np.argsort(flat, kind="stable")
    flat, cluster = flat[order], cluster[order]
    shifts = _neighbour_offsets(dim) @ _cell_weights(span)
    us, vs = _neighbours(flat, shifts[shifts >= 0].tolist(), None)
    labels = _components(
        np.concatenate([cluster[u] for u in us]), np.concatenate([cluster[v] for v in vs]), total
    )
    first = _cell_offsets(np.concatenate([c.first_cells for c in parts]))
    lo = first.min(axis=0)
    key = _flat_cells(first, lo, first.max(axis=0) - lo + 1)
    smallest = np.full(total, np.iinfo(np.int64).max, dtype=np.int64)
    np.minimum.at(smallest, labels, key)
    roots = np.unique(labels)
    rank = np.empty(total, dtype=np.intp)
    rank[roots[np.argsort(smallest[roots])]] = np.arange(roots.shape[0])
    ids = rank[labels]
    return [ids[offs[i] : offs[i + 1]] for i in range(len(parts))], int(roots.shape[0])


def _segment_rows(prim: Primitive) -> tuple[FloatArray, FloatArray]:
    """Starts (K, 3) and directions (K, 3) of a non-polygon, non-cloud primitive's capsules."""
    pts = np.zeros((prim.points.shape[0], 3))
    pts[:, : prim.dim] = prim.points
    if prim.kind in ("point", "sphere") or pts.shape[0] == 1:
        return pts[:1], np.zeros((1, 3))
    return pts[:-1], pts[1:] - pts[:-1]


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
    with np.errstate(invalid="ignore", divide="ignore"):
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
    # Exactly on the boundary the offset is zero; the outward edge normal is the sensible e_OR.
    on_edge = d == 0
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
            self._unique_groups = int(np.unique(self.group).shape[0]) == self.n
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


class _Block:
    """What one cell's dilated list holds, ready for queries: a 2-D table of every element (for
    2-D queries: planar ones and the horizontal projection of 3-D ones), the planar and the 3-D
    elements apart (for 3-D queries), and the polygon ids."""

    __slots__ = ("_flat", "_rows", "hi_x", "hi_y", "lo_x", "lo_y", "pids", "planar", "spatial")

    def __init__(
        self, rows: FloatArray, pids: np.ndarray, lo_x: float, lo_y: float, hi_x: float, hi_y: float
    ) -> None:
        # The square [lo, hi] (x, y) whose every obstacle surface point is listed here.
        self.lo_x, self.lo_y, self.hi_x, self.hi_y = lo_x, lo_y, hi_x, hi_y
        planar = rows[:, _W] == 0
        self.planar = _Table(rows[planar], 2) if planar.any() else None
        self.spatial = _Table(rows[~planar], 3) if not planar.all() else None
        self.pids = pids
        # The 2-D table of every element, made on the first 2-D query (the daemon's are 3-D).
        self._rows = rows
        self._flat: _Table | None = None

    def margin(self, lo_x: float, lo_y: float, hi_x: float, hi_y: float) -> float:
        """How far beyond the box [lo, hi] this block is complete (negative if it sticks out)."""
        return min(lo_x - self.lo_x, self.hi_x - hi_x, lo_y - self.lo_y, self.hi_y - hi_y)

    def tables(self, dim: int) -> tuple[_Table, ...]:
        """The tables a query of dimension ``dim`` evaluates."""
        if dim == 2:
            if not self._rows.shape[0]:
                return ()
            if self._flat is None:  # all planar: the planar table is the 2-D one
                planar = self.planar if self.spatial is None else None
                self._flat = planar if planar is not None else _Table(self._rows, 2)
            return (self._flat,)
        return tuple(t for t in (self.planar, self.spatial) if t is not None)


@dataclass(frozen=True, eq=False)
class _Section:
    """Packed elements (group and src columns local to their part), their grid lists and the
    horizontal bounds of their surfaces."""

    elems: FloatArray
    grid: _Grid
    lo: FloatArray
    hi: FloatArray


def _section(starts: FloatArray, dirs: FloatArray, meta: FloatArray, cs: float) -> _Section:
    elems = _pack_elements(starts, dirs, meta, cs)
    rad = elems[:, _RAD : _RAD + 1]
    ends = elems[:, _AX : _AY + 1] + elems[:, _DX : _DY + 1]
    lo = np.minimum(elems[:, _AX : _AY + 1], ends) - rad
    hi = np.maximum(elems[:, _AX : _AY + 1], ends) + rad
    return _Section(elems, _Grid(lo, hi, cs), _column_min(lo), _column_max(hi))


def _point_section(points: FloatArray, group: np.ndarray, src: np.ndarray, cs: float) -> _Section:
    """`_section` of cloud points (K, d): elements of no length and no radius, so that every
    derived column is zero and each element's box is its point; none of it is computed."""
    n, dim = points.shape
    elems = np.zeros((n, _NCOL))
    elems[:, _AX : _AX + dim] = points
    if dim == 3:
        elems[:, _W] = 1.0
    elems[:, _GROUP] = group
    elems[:, _SRC] = src
    xy = elems[:, _AX : _AY + 1]
    return _Section(elems, _Grid(xy, xy, cs), _column_min(xy), _column_max(xy))


@dataclass(frozen=True, eq=False)
class _CloudPart:
    """A part's cloud points of one dimension: their section and their clustering."""

    section: _Section
    clusters: _Clusters


@dataclass(frozen=True, eq=False)
class _PolygonPart:
    """A part's polygons: edge tables, where each starts, local group and src ids, grid lists."""

    edges: FloatArray
    start: np.ndarray
    group: np.ndarray
    src: np.ndarray
    grid: _Grid
    lo: FloatArray
    hi: FloatArray


class PreparedObstacles:
    """One batch of primitives (a source's report) grouped into field primitives and listed on
    the grid: what `ObstacleSet.merge` joins, so a change of one source costs that source's
    grouping and a merge, not the clustering of every cloud held. Immutable; make it with
    `ObstacleSet.prepare`."""

    __slots__ = (
        "cell_size_m",
        "cloud_link_m",
        "clouds",
        "hi",
        "lo",
        "polygons",
        "primitives",
        "solid",
        "solid_groups",
    )

    def __init__(self, primitives: tuple[Primitive, ...], cell_size_m: float, link_m: float):
        self.primitives = primitives
        self.cell_size_m = cell_size_m
        self.cloud_link_m = link_m
        cs = cell_size_m
        starts: list[FloatArray] = []
        dirs: list[FloatArray] = []
        meta: list[FloatArray] = []  # rows of (w, radius, group, src)
        poly_tables: list[FloatArray] = []
        poly_group: list[int] = []
        poly_src: list[int] = []
        group = 0
        members: dict[int, list[int]] = {2: [], 3: []}
        for i, prim in enumerate(primitives):
            if prim.kind == "cloud":
                members[prim.dim].append(i)
            elif prim.kind == "polygon":
                poly_tables.append(_polygon_edges(prim.points))
                poly_group.append(group)
                poly_src.append(i)
                group += 1
            else:
                a, d = _segment_rows(prim)
                starts.append(a)
                dirs.append(d)
                row = (1.0 if prim.dim == 3 else 0.0, prim.radius, float(group), float(i))
                meta.append(np.tile(row, (a.shape[0], 1)))
                group += 1
        # Capsules and polygons take one field primitive each, numbered in order; cloud
        # clusters are numbered after every part's (at the merge).
        self.solid_groups = group
        self.solid: _Section | None = None
        if starts:
            self.solid = _section(
                np.concatenate(starts), np.concatenate(dirs), np.concatenate(meta), cs
            )
        self.clouds: dict[int, _CloudPart] = {}
        for dim, ids in members.items():
            if not ids:
                continue
            pts = np.concatenate([primitives[i].points for i in ids])
            src = np.repeat(ids, [primitives[i].points.shape[0] for i in ids])
            clusters = _cluster_cells(pts, link_m)
            section = _point_section(pts, clusters.point_cluster, src, cs)
            self.clouds[dim] = _CloudPart(section, clusters)
        self.polygons: _PolygonPart | None = None
        if poly_tables:
            sizes = [t.shape[0] for t in poly_tables]
            plo = np.array([t[:, _PX : _PY + 1].min(axis=0) for t in poly_tables])
            phi = np.array([t[:, _PX : _PY + 1].max(axis=0) for t in poly_tables])
            self.polygons = _PolygonPart(
                np.concatenate(poly_tables),
                np.concatenate(([0], np.cumsum(sizes))).astype(np.intp),
                np.asarray(poly_group, dtype=np.intp),
                np.asarray(poly_src, dtype=np.intp),
                _Grid(plo, phi, cs),
                plo.min(axis=0),
                phi.max(axis=0),
            )
        sections = [
            x
            for x in (self.solid, *(c.section for c in self.clouds.values()), self.polygons)
            if x is not None
        ]
        self.lo: FloatArray | None = None
        self.hi: FloatArray | None = None
        if sections:
            self.lo = np.min([x.lo for x in sections], axis=0)
            self.hi = np.max([x.hi for x in sections], axis=0)

    def __len__(self) -> int:
        return len(self.primitives)


class ObstacleSet:
    """An immutable, indexed obstacle snapshot: the primitives as given, their field primitives
    (one per primitive, one per cluster of cloud points) and a uniform grid over x, y.

    Queries cost what is near them, not the size of the map: a query of radius up to the cell size
    (normally g0) is one cell lookup and a handful of vectorised operations on what it lists.
    """

    __slots__ = (
        "_all_block",
        "_blocks",
        "_bounds",
        "_clear_segment",
        "_cs",
        "_elems",
        "_field_count",
        "_grid",
        "_pgrid",
        "_poly_edges",
        "_poly_group",
        "_poly_src",
        "_poly_start",
        "_primitives",
    )

    def __init__(self) -> None:
        # Use ObstacleSet.build or ObstacleSet.empty; the constructor makes an empty set.
        self._primitives: tuple[Primitive, ...] = ()
        self._cs = 1.0
        self._elems: FloatArray = np.zeros((0, _NCOL))
        self._grid = _GridSet([])
        self._poly_edges: FloatArray = np.zeros((0, _PCOL))
        self._poly_start: np.ndarray = np.zeros(1, dtype=np.intp)
        self._poly_group: np.ndarray = np.zeros(0, dtype=np.intp)
        self._poly_src: np.ndarray = np.zeros(0, dtype=np.intp)
        self._pgrid = _GridSet([])
        self._field_count = 0
        self._bounds: tuple[FloatArray, FloatArray] | None = None
        # Cell key -> its prepared _Block, filled on first use (a cache: the set stays immutable).
        self._blocks: dict[tuple[int, int, int], _Block] = {}
        self._all_block: _Block | None = None
        # The last segment segment_clear found clear, as lists of floats, and a lower bound on
        # its clearance (a cache too: see segment_clear).
        self._clear_segment: tuple[list[float], list[float], float] | None = None

    # -- construction -------------------------------------------------------------------------

    @staticmethod
    def max_coordinate_m(cell_size_m: float) -> float:
        """How far from the origin (x and y, each way) an obstacle surface may lie on a grid of
        ``cell_size_m``: the cell indices must fit the grid's keys. Farther, `build` and
        `prepare` raise InputError; at g0 = 1 m that is about a million km."""
        return (_MAX_CELL_INDEX - 3) * float(cell_size_m)

    @classmethod
    def empty(cls) -> ObstacleSet:
        """The set with no obstacles: every distance is inf, every query empty."""
        return cls()

    @classmethod
    def build(
        cls,
        primitives: tuple[Primitive, ...] | list[Primitive],
        cell_size_m: float = 1.0,
        cloud_link_m: float | None = None,
    ) -> ObstacleSet:
        """Index ``primitives`` on a grid of ``cell_size_m`` (normally g0). Cloud points closer than
        ``cloud_link_m`` (default half a cell) are grouped into one field primitive each."""
        return cls.merge([cls.prepare(primitives, cell_size_m, cloud_link_m)])

    @staticmethod
    def prepare(
        primitives: tuple[Primitive, ...] | list[Primitive],
        cell_size_m: float = 1.0,
        cloud_link_m: float | None = None,
    ) -> PreparedObstacles:
        """The costly part of `build` for one batch of primitives (one source's report): the
        field primitives (cloud clustering) and their grid lists, kept for `merge`."""
        cs = float(cell_size_m)
        if not np.isfinite(cs) or cs <= 0:
            raise InputError("cell_size_m", f"must be a finite number > 0, got {cell_size_m!r}")
        link = cs / 2.0 if cloud_link_m is None else float(cloud_link_m)
        if not np.isfinite(link) or link <= 0:
            raise InputError("cloud_link_m", f"must be a finite number > 0, got {cloud_link_m!r}")
        prims = tuple(primitives)
        for i, prim in enumerate(prims):
            if not isinstance(prim, Primitive):
                raise InputError(f"primitives[{i}]", f"a {type(prim).__name__}, not a Primitive")
        return PreparedObstacles(prims, cs, link)

    @classmethod
    def merge(cls, parts: tuple[PreparedObstacles, ...] | list[PreparedObstacles]) -> ObstacleSet:
        """The set of all the parts' primitives, in order: exactly what `build` gives for their
        concatenation (same field primitives, numbering and lists), at the cost of copying and
        merging what the parts hold; clouds of different parts that touch are clustered as one.
        """
        parts = tuple(parts)
        if not parts:
            raise InputError("parts", "at least one prepared part is needed")
        cs, link = parts[0].cell_size_m, parts[0].cloud_link_m
        for part in parts[1:]:
            if part.cell_size_m != cs or part.cloud_link_m != link:
                raise InputError("parts", "prepared with different cell sizes or cloud links")
        self = cls()
        self._cs = cs
        self._primitives = tuple(p for part in parts for p in part.primitives)
        if not self._primitives:
            return self
        prim_off = np.concatenate(([0], np.cumsum([len(p.primitives) for p in parts])))
        group_off = np.concatenate(([0], np.cumsum([p.solid_groups for p in parts])))
        group = int(group_off[-1])
        # Element order: every part's capsules, then every part's 2-D cloud points, then 3-D.
        blocks: list[FloatArray] = []
        grids: list[tuple[_Grid, int]] = []
        n = 0
        for k, part in enumerate(parts):
            if part.solid is not None:
                e = part.solid.elems.copy()
                e[:, _GROUP] += group_off[k]
                e[:, _SRC] += prim_off[k]
                blocks.append(e)
                grids.append((part.solid.grid, n))
                n += e.shape[0]
        for dim in (2, 3):
            members = [(k, part.clouds[dim]) for k, part in enumerate(parts) if dim in part.clouds]
            if not members:
                continue
            ids, count = _join_clusters([c.clusters for _, c in members])
            for (k, cloud), gid in zip(members, ids, strict=True):
                e = cloud.section.elems.copy()
                e[:, _GROUP] = group + gid[cloud.clusters.point_cluster]
                e[:, _SRC] += prim_off[k]
                blocks.append(e)
                grids.append((cloud.section.grid, n))
                n += e.shape[0]
            group += count
        self._field_count = group
        los = [part.lo for part in parts if part.lo is not None]
        his = [part.hi for part in parts if part.hi is not None]
        if blocks:
            self._elems = blocks[0] if len(blocks) == 1 else np.concatenate(blocks)
            self._grid = _GridSet(grids)
        polys = [(k, part.polygons) for k, part in enumerate(parts) if part.polygons is not None]
        if polys:
            self._poly_edges = np.concatenate([pp.edges for _, pp in polys])
            sizes = np.concatenate([np.diff(pp.start) for _, pp in polys])
            self._poly_start = np.concatenate(([0], np.cumsum(sizes))).astype(np.intp)
            self._poly_group = np.concatenate([pp.group + group_off[k] for k, pp in polys])
            self._poly_src = np.concatenate([pp.src + prim_off[k] for k, pp in polys])
            pgrids: list[tuple[_Grid, int]] = []
            m = 0
            for _, pp in polys:
                pgrids.append((pp.grid, m))
                m += pp.group.shape[0]
            self._pgrid = _GridSet(pgrids)
        lo_all = np.min(los, axis=0)
        hi_all = np.max(his, axis=0)
        lo_all.setflags(write=False)
        hi_all.setflags(write=False)
        self._bounds = (lo_all, hi_all)
        return self

    # -- what it holds --------------------------------------------------------------------------

    @property
    def primitives(self) -> tuple[Primitive, ...]:
        """The primitives as given to `build`."""
        return self._primitives

    @property
    def field_count(self) -> int:
        """Field primitives after grouping: one per primitive, one per cluster of cloud points."""
        return self._field_count

    @property
    def cell_size_m(self) -> float:
        """The edge of one grid cell."""
        return self._cs

    @property
    def bounds(self) -> tuple[FloatArray, FloatArray] | None:
        """Horizontal (x, y) min and max corners of every obstacle surface, None when empty."""
        return self._bounds

    def __len__(self) -> int:
        return len(self._primitives)

    # -- candidates ---------------------------------------------------------------------------

    def _gather(
        self, lo_x: float, lo_y: float, hi_x: float, hi_y: float
    ) -> tuple[np.ndarray, np.ndarray, bool]:
        """Element indices and polygon ids (may repeat) listed for the rectangle [lo, hi], and
        whether the rectangle covers every obstacle (then the lists are complete)."""
        bounds = self._bounds
        assert bounds is not None
        covers = (
            lo_x <= bounds[0][0]
            and lo_y <= bounds[0][1]
            and hi_x >= bounds[1][0]
            and hi_y >= bounds[1][1]
        )
        cs = self._cs
        ix0 = math.floor(lo_x / cs)
        iy0 = math.floor(lo_y / cs)
        ix1 = math.floor(hi_x / cs)
        iy1 = math.floor(hi_y / cs)
        has_poly = self._pgrid.count > 0
        beyond = _outside_keys(ix0, iy0, ix1, iy1)  # a rectangle far out: see _block
        if ix1 - ix0 <= 2 and iy1 - iy0 <= 2 and not beyond:
            # One dilated list covers the 3 x 3 cells around its own cell.
            key = (ix0 + 1) * _KEY_SHIFT + (iy0 + 1)
            pids = self._pgrid.cell(key) if has_poly else _EMPTY_INDEX
            return self._grid.cell(key), pids, covers
        n_keys = ((ix1 - ix0) // 3 + 1) * ((iy1 - iy0) // 3 + 1)
        if covers or beyond or n_keys > 4 * (self._grid.count + self._pgrid.count) + 64:
            return (
                np.arange(self._elems.shape[0]),
                np.arange(self._poly_group.shape[0]),
                True,
            )
        cx = np.arange(ix0 + 1, ix1 + 2, 3, dtype=np.int64)
        cy = np.arange(iy0 + 1, iy1 + 2, 3, dtype=np.int64)
        keys = (cx[:, None] * _KEY_SHIFT + cy[None, :]).ravel()
        pids = np.unique(self._pgrid.cells(keys)) if has_poly else _EMPTY_INDEX
        return self._grid.cells(keys), pids, False

    def _poly_rows(self, pid: int) -> FloatArray:
        return self._poly_edges[self._poly_start[pid] : self._poly_start[pid + 1]]

    def _capsules_at(
        self, p: FloatArray, idx: np.ndarray
    ) -> tuple[FloatArray, FloatArray, FloatArray, FloatArray]:
        """For each listed element: the table rows, offset from its axis to p, its length, and the
        signed surface distance."""
        blk = self._elems[idx]
        if p.shape[0] == 3:
            rel = p - blk[:, _AX : _AZ + 1]
            D = blk[:, _DX : _DZ + 1]
            t = np.einsum("ij,ij->i", rel, D) * blk[:, _INV3]
        else:
            rel = p - blk[:, _AX : _AY + 1]
            D = blk[:, _DX : _DY + 1]
            t = np.einsum("ij,ij->i", rel, D) * blk[:, _INV2]
        np.clip(t, 0.0, 1.0, out=t)
        rel -= t[:, None] * D
        if p.shape[0] == 3:
            rel[:, 2] *= blk[:, _W]
        norm = np.sqrt(np.einsum("ij,ij->i", rel, rel))
        return blk, rel, norm, norm - blk[:, _RAD]

    def _polygons_at(
        self, p: FloatArray, pids: np.ndarray
    ) -> tuple[FloatArray, FloatArray, FloatArray]:
        """Signed distance, nearest point and normal (in p's dimension) of each listed polygon."""
        q = p[None, :2]
        n = pids.shape[0]
        sd = np.empty(n)
        near = np.empty((n, p.shape[0]))
        nrm = np.zeros((n, p.shape[0]))
        for k, pid in enumerate(pids.tolist()):
            d, pt, nv = _polygon_signed(q, self._poly_rows(pid))
            sd[k] = d[0]
            near[k, :2] = pt[0]
            nrm[k, :2] = nv[0]
        if p.shape[0] == 3:
            near[:, 2] = p[2]
        return sd, near, nrm

    # -- queries ------------------------------------------------------------------------------

    def _block(self, ix: int, iy: int, level: int) -> _Block:
        """The prepared list of every element and polygon within ``2**level`` cells of cell
        (ix, iy), i.e. everything whose surface comes within the block's square."""
        cache_key = (ix, iy, level)
        block = self._blocks.get(cache_key)
        if block is not None:
            return block
        if _outside_keys(ix, iy, ix, iy):
            # Beyond the grid's keys (a query from a position far out, e.g. a garbage one):
            # every obstacle lies inside them, so all of them is the complete, exact answer.
            return self._every_block()
        cs = self._cs
        halo = 1 << level
        bounds = self._bounds
        assert bounds is not None
        lo_x, lo_y = (ix - halo) * cs, (iy - halo) * cs
        hi_x, hi_y = (ix + halo + 1) * cs, (iy + halo + 1) * cs
        covers = (
            lo_x <= bounds[0][0]
            and lo_y <= bounds[0][1]
            and hi_x >= bounds[1][0]
            and hi_y >= bounds[1][1]
        )
        if covers or (2 * halo + 1) ** 2 > 9 * (self._grid.count + self._pgrid.count) + 81:
            # A square this large is cheaper (and complete) as every element.
            return self._every_block()
        if level == 0:
            key = ix * _KEY_SHIFT + iy
            idx = self._grid.cell(key)
            pids = self._pgrid.cell(key) if self._pgrid.count else _EMPTY_INDEX
        else:
            idx, pids = self._gather_cells(
                ix - halo + 1, iy - halo + 1, ix + halo - 1, iy + halo - 1
            )
            idx = _distinct(idx, self._elems.shape[0])
            pids = np.unique(pids)
        block = _Block(self._elems[idx], pids, lo_x, lo_y, hi_x, hi_y)
        if idx.shape[0] <= _BLOCK_CACHE_MAX_ELEMENTS:
            # Big blocks (far from everything in a dense map) are rare and not worth the memory.
            if len(self._blocks) >= _BLOCK_CACHE_CELLS:
                self._blocks = {}
            self._blocks[cache_key] = block
        return block

    def _every_block(self) -> _Block:
        """The block of every element and polygon, complete everywhere; one shared copy."""
        if self._all_block is None:
            self._all_block = _Block(
                self._elems,
                np.arange(self._poly_group.shape[0]),
                -math.inf,
                -math.inf,
                math.inf,
                math.inf,
            )
        return self._all_block

    def _gather_cells(
        self, ix0: int, iy0: int, ix1: int, iy1: int
    ) -> tuple[np.ndarray, np.ndarray]:
        """Element indices and polygon ids (may repeat) listed in cells [ix0, ix1] x [iy0, iy1],
        and in the cells next to them: dilated lists of cells three apart tile the range."""
        cx = np.arange(ix0, ix1 + 1, 3, dtype=np.int64)
        cy = np.arange(iy0, iy1 + 1, 3, dtype=np.int64)
        if cx[-1] < ix1:
            cx = np.append(cx, ix1)
        if cy[-1] < iy1:
            cy = np.append(cy, iy1)
        keys = (cx[:, None] * _KEY_SHIFT + cy[None, :]).ravel()
        pids = self._pgrid.cells(keys) if self._pgrid.count else _EMPTY_INDEX
        return self._grid.cells(keys), pids

    def _point_block(self, x: float, y: float, reach: float) -> _Block:
        """The smallest block around the cell of (x, y) whose square reaches ``reach`` beyond."""
        cs = self._cs
        ix = math.floor(x / cs)
        iy = math.floor(y / cs)
        level = 0
        while True:
            block = self._block(ix, iy, level)
            if block.margin(x, y, x, y) >= reach:
                return block
            level += 1

    def query(self, position: FloatArray, radius_m: float) -> Nearest:
        """Nearest(points, distances, normals): one entry per field primitive whose surface is
        within ``radius_m`` of ``position`` (signed: inside counts), in the position's dimension."""
        p = _as_query(position, "position")
        dim = p.shape[0]
        if self._bounds is None:
            return _empty_nearest(dim)
        radius = float(radius_m)
        x, y = p.tolist()[:2]
        block = self._point_block(x, y, radius)
        parts_pt: list[FloatArray] = []
        parts_d: list[FloatArray] = []
        parts_n: list[FloatArray] = []
        tiny = 1e-9 * (1.0 + abs(x) + abs(y))
        for table in block.tables(dim):
            q = p if table.A.shape[1] == dim else p[:2]
            diff, norm, dist = table.at_point(q)
            if table.n == 1:
                if dist[0] > radius:
                    continue
                sel = _ZERO_INDEX
            else:
                sel = (dist <= radius).nonzero()[0]
                if not sel.shape[0]:
                    continue
                if not table.unique_groups and sel.shape[0] > 1:
                    sel = _nearest_per_group(sel, dist, table.group)
            length = norm[sel]
            offset = diff[sel]
            if length.min() > tiny:
                normal = offset / length[:, None]
                # The nearest surface point: the axis point, pushed out by the inflation radius.
                nearest = q - offset
                if table.has_rad:
                    nearest += table.rad[sel][:, None] * normal
            else:
                # Within rounding of the axis the offset's direction is noise: a perpendicular.
                normal = _axis_normals_of(table.D[sel])
                ok = length > tiny
                normal[ok] = offset[ok] / length[ok, None]
                nearest = q - dist[sel][:, None] * normal
            if q.shape[0] != dim:
                # A planar element seen from a 3-D query: the nearest point is at its altitude.
                normal = np.concatenate((normal, np.zeros((normal.shape[0], 1))), axis=1)
                nearest = np.concatenate((nearest, np.full((nearest.shape[0], 1), p[2])), axis=1)
            d = dist[sel]
            parts_pt.append(nearest)
            parts_d.append(d)
            parts_n.append(normal)
        if block.pids.shape[0]:
            sd, near, nrm = self._polygons_at(p, block.pids)
            keep = sd <= radius
            parts_pt.append(near[keep])
            parts_d.append(sd[keep])
            parts_n.append(nrm[keep])
        if not parts_d:
            return _empty_nearest(dim)
        if len(parts_d) == 1:
            return Nearest(parts_pt[0], parts_d[0], parts_n[0])
        return Nearest(np.concatenate(parts_pt), np.concatenate(parts_d), np.concatenate(parts_n))

    def distance(self, position: FloatArray) -> float:
        """Signed surface distance from ``position`` to the nearest obstacle (inf if none).

        Blocks of doubling size around the position's cell are tried until the nearest
        candidate lies within the block's guaranteed reach (its square's margin around p)."""
        p = _as_query(position, "position")
        if self._bounds is None:
            return math.inf
        return self._search(p, p, along=False)

    def segment_clearance(self, a: FloatArray, b: FloatArray) -> float:
        """The exact smallest signed surface distance anywhere on the segment a -> b (inf if no
        obstacles): segment-capsule distances, and segment-polygon including crossing and inside.
        Only the elements listed around the segment are evaluated (blocks of doubling size)."""
        pa, pb = self._segment_ends(a, b)
        if self._bounds is None:
            return math.inf
        return self._search(pa, pb, along=True)

    def segment_clear(self, a: FloatArray, b: FloatArray, clearance_m: float) -> bool:
        """Whether every point of the segment a -> b is at least ``clearance_m`` from every
        surface: `segment_clearance` >= ``clearance_m``, decided as soon as the nearest elements
        settle it (often from a smaller block than the exact value needs).

        The last segment found clear is remembered with a lower bound c on its clearance. The
        signed distance is 1-Lipschitz, so a segment whose points all lie within h of that one
        keeps at least c - h; h is the larger of its ends' distances to the remembered segment
        (the distance to a segment is convex along a segment). A walker checking the line ahead
        of it each step moves that line by a step: while c - h still suffices, no search."""
        needed = float(clearance_m)
        pa, pb = self._segment_ends(a, b)
        if self._bounds is None:
            return math.inf >= needed
        al, bl = pa.tolist(), pb.tolist()
        known = self._clear_segment
        if known is not None and len(known[0]) == len(al):
            ka, kb, bound = known
            h = max(_to_segment(al, ka, kb), _to_segment(bl, ka, kb))
            if bound - h - _LIPSCHITZ_SLACK_M >= needed:
                return True
        found = self._search(pa, pb, along=True, enough=needed)
        if found >= needed:
            self._clear_segment = (al, bl, found)
        return found >= needed

    @staticmethod
    def _segment_ends(a: FloatArray, b: FloatArray) -> tuple[FloatArray, FloatArray]:
        pa = _as_query(a, "a")
        pb = _as_query(b, "b")
        if pa.shape != pb.shape:
            raise ValueError(f"a and b must have the same dimension, got {pa.shape} and {pb.shape}")
        return pa, pb

    def _search(
        self, pa: FloatArray, pb: FloatArray, along: bool, enough: float = math.inf
    ) -> float:
        """Least signed distance to the point pa (along=False) or the segment pa -> pb; with
        ``enough``, a value >= ``enough`` (not the least) once the least is known to be."""
        cs = self._cs
        al = pa.tolist()
        bl = pb.tolist()
        lo_x, hi_x = (al[0], bl[0]) if al[0] <= bl[0] else (bl[0], al[0])
        lo_y, hi_y = (al[1], bl[1]) if al[1] <= bl[1] else (bl[1], al[1])
        ix = math.floor((lo_x + hi_x) / (2.0 * cs))
        iy = math.floor((lo_y + hi_y) / (2.0 * cs))
        dim = len(al)
        d1 = pb - pa
        dl = d1.tolist()
        # d1 . d1 and a . d1, horizontal (for planar tables) and full.
        aa2 = dl[0] * dl[0] + dl[1] * dl[1]
        ad2 = al[0] * dl[0] + al[1] * dl[1]
        aa3 = aa2 + (dl[2] * dl[2] if dim == 3 else 0.0)
        ad3 = ad2 + (al[2] * dl[2] if dim == 3 else 0.0)
        level = 0
        while True:
            block = self._block(ix, iy, level)
            level += 1
            margin = block.margin(lo_x, lo_y, hi_x, hi_y)
            if margin <= 0:
                continue  # the segment leaves this block's square: a larger one
            best = math.inf
            for table in block.tables(dim):
                flat = table.A.shape[1] != dim
                if along:
                    if flat:
                        dist = table.along(pa[:2], d1[:2], aa2, ad2)
                    else:
                        dist = table.along(pa, d1, aa3, ad3)
                else:
                    dist = table.at_point(pa[:2] if flat else pa)[2]
                best = min(best, float(dist.min()))
            if block.pids.shape[0]:
                if along:
                    for pid in block.pids.tolist():
                        best = min(best, _polygon_along(pa[:2], pb[:2], self._poly_rows(pid)))
                else:
                    best = min(best, float(self._polygons_at(pa, block.pids)[0].min()))
            if best <= margin or margin >= enough:
                # Everything outside this block's square is farther than the margin.
                return min(best, margin)
            if best < enough < math.inf:
                return best  # already below: a larger block only finds less

    def within(self, position: FloatArray, radius_m: float) -> tuple[Primitive, ...]:
        """The primitives as given whose surface lies within ``radius_m`` of ``position``, in
        their original order; a cloud comes back reduced to its points within the radius (what a
        range sensor would see)."""
        p = _as_query(position, "position")
        if self._bounds is None:
            return ()
        radius = float(radius_m)
        reach = max(radius, 0.0)
        idx, pids, _ = self._gather(p[0] - reach, p[1] - reach, p[0] + reach, p[1] + reach)
        hits: dict[int, Primitive] = {}
        if idx.shape[0]:
            idx = np.unique(idx)
            blk, _, _, dist = self._capsules_at(p, idx)
            near = blk[dist <= radius]
            srcs = near[:, _SRC].astype(np.intp)
            for s in np.unique(srcs).tolist():
                prim = self._primitives[s]
                if prim.kind == "cloud":
                    pts = near[srcs == s][:, _AX : _AX + prim.dim]
                    hits[s] = Primitive("cloud", pts, 0.0)
                else:
                    hits[s] = prim
        if pids.shape[0]:
            pids = np.unique(pids)
            sd = self._polygons_at(p, pids)[0]
            for pid in pids[sd <= radius].tolist():
                s = int(self._poly_src[pid])
                hits[s] = self._primitives[s]
        return tuple(hits[s] for s in sorted(hits))


def distance_to(primitives: tuple[Primitive, ...] | list[Primitive], position: FloatArray) -> float:
    """Signed surface distance from ``position`` to the nearest of ``primitives`` (inf if none):
    what ``ObstacleSet.build(primitives).distance(position)`` answers, without building an index.

    For a few primitives looked at once (one report, to tell whether it brings an obstacle
    closer): every element is evaluated, so the cost grows with the report, not with the map, and
    nothing is grouped or listed. Primitives of a few vertices are computed in Python floats
    (numpy's per-call overhead would be most of their cost), larger ones vectorised."""
    p = _as_query(position, "position")
    q = p.tolist()
    best = math.inf
    for prim in primitives:
        if prim.kind == "polygon":
            d = float(_polygon_signed(p[np.newaxis, :2], _polygon_edges(prim.points))[0][0])
        else:
            # A planar primitive spans every altitude; a 2-D query sees the projection.
            use = min(len(q), prim.dim)
            if prim.kind == "cloud":
                diff = prim.points[:, :use] - p[:use]
                d = math.sqrt(float(np.einsum("ij,ij->i", diff, diff).min()))
            elif prim.points.shape[0] <= _SMALL_PRIMITIVE_VERTICES:
                d = _capsules_distance(prim.points.tolist(), prim.kind, q[:use]) - prim.radius
            else:
                a, dirs = _segment_rows(prim)
                d = _capsule_rows_distance(a[:, :use], dirs[:, :use], p[:use]) - prim.radius
        if d < best:
            best = d
    return best


_SMALL_PRIMITIVE_VERTICES = 16  # up to this many vertices distance_to loops in Python floats


def _capsules_distance(points: list[list[float]], kind: str, q: list[float]) -> float:
    """Distance from q to a point's or sphere's centre, or to the nearest of a segment's or a
    polyline's segments (no inflation), in q's dimension."""
    n = len(q)
    if kind in ("point", "sphere") or len(points) == 1:
        return math.dist(q, points[0][:n])
    best = math.inf
    for a, b in itertools.pairwise(points):
        dd = 0.0
        rd = 0.0
        for i in range(n):
            di = b[i] - a[i]
            dd += di * di
            rd += (q[i] - a[i]) * di
        t = 0.0 if dd <= _TINY_LEN2 else min(1.0, max(0.0, rd / dd))
        d2 = 0.0
        for i in range(n):
            e = q[i] - a[i] - t * (b[i] - a[i])
            d2 += e * e
        if d2 < best:
            best = d2
    return math.sqrt(best)


def _capsule_rows_distance(starts: FloatArray, dirs: FloatArray, q: FloatArray) -> float:
    """Distance from q to the nearest of the segments starts -> starts + dirs (vectorised)."""
    len2 = np.einsum("ij,ij->i", dirs, dirs)
    rel = q - starts
    t = np.divide(
        np.einsum("ij,ij->i", rel, dirs), len2, out=np.zeros_like(len2), where=len2 > _TINY_LEN2
    )
    np.clip(t, 0.0, 1.0, out=t)
    rel -= t[:, np.newaxis] * dirs
    return math.sqrt(float(np.einsum("ij,ij->i", rel, rel).min()))


def _pack_elements(starts: FloatArray, dirs: FloatArray, meta: FloatArray, cs: float) -> FloatArray:
    """The packed element table, long segments cut into pieces of at most one cell (x, y)."""
    len_xy = np.sqrt(dirs[:, 0] ** 2 + dirs[:, 1] ** 2)
    pieces = np.maximum(1, np.ceil(len_xy / cs)).astype(np.int64)
    if int(pieces.max()) > 1:
        row = np.repeat(np.arange(starts.shape[0]), pieces)
        k = np.arange(row.shape[0]) - np.repeat(np.cumsum(pieces) - pieces, pieces)
        frac = (k / pieces[row])[:, None]
        step = dirs[row] / pieces[row][:, None]
        a = starts[row] + frac * dirs[row]
        meta = meta[row]
    else:
        step, a = dirs, starts
    elems = np.empty((a.shape[0], _NCOL))
    elems[:, _AX : _AZ + 1] = a
    elems[:, _DX : _DZ + 1] = step
    elems[:, _W] = meta[:, 0]
    elems[:, _RAD] = meta[:, 1]
    elems[:, _GROUP] = meta[:, 2]
    elems[:, _SRC] = meta[:, 3]
    e3 = np.einsum("ij,ij->i", step, step)
    e2 = step[:, 0] ** 2 + step[:, 1] ** 2
    elems[:, _E3] = e3
    elems[:, _E2] = e2
    elems[:, _INV3] = np.divide(1.0, e3, out=np.zeros_like(e3), where=e3 > _TINY_LEN2)
    elems[:, _INV2] = np.divide(1.0, e2, out=np.zeros_like(e2), where=e2 > _TINY_LEN2)
    return elems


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
    length = np.hypot(D[:, 0], D[:, 1])
    normal = np.zeros(D.shape)
    flat = length > 0
    normal[flat, 0] = -D[flat, 1] / length[flat]
    normal[flat, 1] = D[flat, 0] / length[flat]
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
