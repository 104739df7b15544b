"""Point clustering: connected components of the occupied cells of a cloud (pure numpy).

Cloud points closer than the link distance are grouped into one field primitive, so that the
field does not depend on how densely a sensor samples a surface. Owns `cluster_points`, the
clustering of one point set with the cells it found (`_cluster_cells`, `_Clusters`), and the join
of clusterings of disjoint point sets into exactly the clustering of their union
(`_join_clusters`), which `prepared` uses to merge parts. Knows points and integer cells only: it
must not import the grid index, the kernels, the prepared parts or the obstacle set.
"""

from __future__ import annotations

import math

import numpy as np

from apf_companion.errors import InputError
from apf_companion.geometry.primitives import FloatArray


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


# A plain class with slots, not a frozen dataclass: making a dataclass costs some 0.5 ms of
# start-up, and a clustering is never compared, printed or changed after construction.
class _Clusters:
    """The clustering of one set of points: each point's cluster, the occupied cells (absolute
    integer cell coordinates (C, d), in lexicographic order), each cell's cluster, and each
    cluster's smallest cell (K, d) (which orders the clusters)."""

    __slots__ = ("cell_cluster", "cells", "first_cells", "point_cluster")

    def __init__(
        self,
        point_cluster: np.ndarray,
        cells: np.ndarray,
        cell_cluster: np.ndarray,
        first_cells: np.ndarray,
    ) -> None:
        self.point_cluster = point_cluster
        self.cells = cells
        self.cell_cluster = cell_cluster
        self.first_cells = first_cells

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
    # unstable sort groups them as np.unique would (a few times faster than its stable sort),
    # of the keys with each point's index in their low bits when they fit one int64 so (a plain
    # sort: some three times cheaper than an argsort).
    index_bits = (n - 1).bit_length()
    if (math.prod(span.tolist()) - 1).bit_length() + index_bits <= 63:
        packed = flat << index_bits
        packed |= np.arange(n)
        packed.sort()
        ordered = packed >> index_bits
        order = packed & ((1 << index_bits) - 1)
    else:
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
