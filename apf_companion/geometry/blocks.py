"""The arrays of an obstacle set and the prepared blocks of the grid cells queries look at
(pure numpy).

A block is what the cells within ``2**level`` cells of one cell list, made ready for queries
(`_Block`: its `_Table` columns by dimension, its polygon ids) on first use and cached by cell:
the snapshot stays immutable, the answers do not change. Owns `_BlockIndex`, the base of
`ObstacleSet` that holds its merged arrays (elements, polygons, their grids, bounds) and finds the
candidates near a point or a rectangle. May import primitives, grid and kernels; must not import
the clustering, the prepared parts, the obstacle set, or anything above geometry.
"""

from __future__ import annotations

import math

import numpy as np

from apf_companion.geometry.grid import (
    _EMPTY_INDEX,
    _KEY_SHIFT,
    _distinct,
    _GridSet,
    _outside_keys,
    _unique,
)
from apf_companion.geometry.kernels import (
    _AX,
    _AY,
    _AZ,
    _DX,
    _DY,
    _DZ,
    _INV2,
    _INV3,
    _NCOL,
    _PCOL,
    _RAD,
    _W,
    _polygon_signed,
    _Table,
)
from apf_companion.geometry.primitives import FloatArray, Primitive

# Prepared cells kept at most; a planner run touches a few hundred, a long flight more.
_BLOCK_CACHE_CELLS = 1 << 15
_BLOCK_CACHE_MAX_ELEMENTS = 4096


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
        some, every = bool(planar.any()), bool(planar.all())
        # one kind only (a cloud's 3-D points, a 2-D map): its table from the rows, no copy
        self.planar = None if not some else _Table(rows if every else rows[planar], 2)
        self.spatial = None if every else _Table(rows if not some else rows[~planar], 3)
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


class _BlockIndex:
    """The merged arrays of an obstacle set (capsule and cloud elements, polygon edge tables,
    their grids, the bounds) and the prepared blocks of its cells, cached on first use."""

    __slots__ = (
        "_all_block",
        "_blocks",
        "_bounds",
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
        # Empty: ObstacleSet.merge fills it.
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
        pids = _unique(self._pgrid.cells(keys)) if has_poly else _EMPTY_INDEX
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
            pids = _unique(pids)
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
