"""The grid index: a uniform grid over x, y whose cells list the items near them (pure numpy).

Each item (a capsule element, a cloud point, a polygon) is listed in every cell within one cell of
its inflated bounding box ("dilated"), so the list of the one cell holding a point already holds
every item whose surface is within one cell size of that point: a query of radius <= cell size is
a single lookup. Larger regions look up cells three apart, whose dilated lists tile the region.

Owns the cell keys, the sorted-keys-to-lists table (`_Grid`), several grids looked up as one
(`_GridSet`, what a merge of prepared parts costs nothing per item for) and the distinct-index
helpers. It knows boxes and indices only, never what an item is: it must not import the other
geometry modules (nor anything above geometry).
"""

from __future__ import annotations

import numpy as np

from apf_companion.errors import InputError
from apf_companion.geometry.primitives import FloatArray

# Cell coordinates are packed into one int64 key: ix * 2^32 + iy, unique for |ix|, |iy| < 2^31.
_KEY_SHIFT = 1 << 32
_MAX_CELL_INDEX = 1 << 30
_EMPTY_INDEX = np.zeros(0, dtype=np.intp)
# The 3 x 3 cells from a cell's lower-left neighbour: x and y offsets 0, 1, 2, x major.
_SQUARE_X = np.repeat(np.arange(3, dtype=np.int64), 3)
_SQUARE_Y = np.tile(np.arange(3, dtype=np.int64), 3)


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


def _unique(values: np.ndarray) -> np.ndarray:
    """The distinct values of a 1-D array, ascending (what np.unique returns), by one sort: the
    first call of np.unique imports numpy.ma, some 10 ms that a short command would pay."""
    ordered = np.sort(values)
    if ordered.shape[0] < 2:
        return ordered
    head = np.empty(ordered.shape[0], dtype=bool)
    head[0] = True
    np.not_equal(ordered[1:], ordered[:-1], out=head[1:])
    return ordered[head]


def _distinct(idx: np.ndarray, n: int) -> np.ndarray:
    """The distinct values of ``idx`` (indices below ``n``), ascending: by a mask over the n
    elements when the list is long enough for that to be cheaper than a sort (a block of many
    cells lists a dense cloud's points several times over), else by a sort (`_unique`)."""
    if idx.shape[0] * 16 < n:
        return _unique(idx)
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
    # are distinct, so any sort gives the one order) and a cell step is one addition; into an
    # int32 when the pairs fit one (a room's cloud does): it sorts in half the time.
    base = rank0 << item_bits
    base |= np.arange(n)
    step = (_SQUARE_X * ny + _SQUARE_Y) << item_bits
    if ((x1 - x0 + 1) * ny - 1).bit_length() + item_bits <= 31:
        base = base.astype(np.int32)
        step = step.astype(np.int32)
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
    rank = (packed >> item_bits).astype(np.int64, copy=False)
    return rank, packed & ((1 << item_bits) - 1), (x0, y0), ny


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
