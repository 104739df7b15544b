"""Prepared parts and their merge: primitives grouped into field primitives and listed on the
grid, and the join of several parts into the arrays one `ObstacleSet` holds (pure numpy).

Owns `PreparedObstacles` (one batch: a source's report), the packing of capsule elements
(`_pack_elements`: long segments cut into pieces of one cell), the sections (elements, their grid
lists, their bounds) and `_merge_parts`, which gives exactly what one build of every part's
primitives gives. May import primitives, grid, clusters and kernels; must not import the
obstacle set (which imports it) or anything above geometry.
"""

from __future__ import annotations

import numpy as np

from apf_companion.geometry.clusters import (
    _cluster_cells,
    _Clusters,
    _column_max,
    _column_min,
    _join_clusters,
)
from apf_companion.geometry.grid import _Grid, _GridSet
from apf_companion.geometry.kernels import (
    _AX,
    _AY,
    _AZ,
    _DX,
    _DY,
    _DZ,
    _E2,
    _E3,
    _GROUP,
    _INV2,
    _INV3,
    _NCOL,
    _PX,
    _PY,
    _RAD,
    _SRC,
    _TINY_LEN2,
    _W,
    _polygon_edges,
)
from apf_companion.geometry.primitives import FloatArray, Primitive


def _segment_rows(prim: Primitive) -> tuple[FloatArray, FloatArray]:
    """Starts (K, 3) and directions (K, 3) of a non-polygon, non-cloud primitive's capsules."""
    pts = np.zeros((prim.points.shape[0], 3))
    pts[:, : prim.dim] = prim.points
    if prim.kind in ("point", "sphere") or pts.shape[0] == 1:
        return pts[:1], np.zeros((1, 3))
    return pts[:-1], pts[1:] - pts[:-1]


# The records below are plain classes with slots, not frozen dataclasses: making a dataclass costs
# some 0.5 ms of start-up, and these are never compared, printed or changed after construction.
class _Section:
    """Packed elements (group and src columns local to their part), their grid lists and the
    horizontal bounds of their surfaces."""

    __slots__ = ("elems", "grid", "hi", "lo")

    def __init__(self, elems: FloatArray, grid: _Grid, lo: FloatArray, hi: FloatArray) -> None:
        self.elems = elems
        self.grid = grid
        self.lo = lo
        self.hi = hi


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


class _CloudPart:
    """A part's cloud points of one dimension: their section and their clustering."""

    __slots__ = ("clusters", "section")

    def __init__(self, section: _Section, clusters: _Clusters) -> None:
        self.section = section
        self.clusters = clusters


class _PolygonPart:
    """A part's polygons: edge tables, where each starts, local group and src ids, grid lists."""

    __slots__ = ("edges", "grid", "group", "hi", "lo", "src", "start")

    def __init__(
        self,
        edges: FloatArray,
        start: np.ndarray,
        group: np.ndarray,
        src: np.ndarray,
        grid: _Grid,
        lo: FloatArray,
        hi: FloatArray,
    ) -> None:
        self.edges = edges
        self.start = start
        self.group = group
        self.src = src
        self.grid = grid
        self.lo = lo
        self.hi = hi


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


class _Merged:
    """What `_merge_parts` joins: the field primitive count, the packed elements and their grid
    (None: no capsule and no cloud point), the polygons (edge table, where each starts, group and
    src ids, their grid; None: no polygon), and the horizontal bounds of every surface."""

    __slots__ = ("bounds", "elems", "field_count", "grid", "polygons")

    def __init__(
        self,
        field_count: int,
        elems: FloatArray | None,
        grid: _GridSet | None,
        polygons: tuple[FloatArray, np.ndarray, np.ndarray, np.ndarray, _GridSet] | None,
        bounds: tuple[FloatArray, FloatArray],
    ) -> None:
        self.field_count = field_count
        self.elems = elems
        self.grid = grid
        self.polygons = polygons
        self.bounds = bounds


def _merge_parts(parts: tuple[PreparedObstacles, ...]) -> _Merged:
    """The join of parts (same cell size and link, at least one primitive among them), in order:
    exactly what one build of their primitives' concatenation holds (same field primitives,
    numbering and lists); clouds of different parts that touch are clustered as one."""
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
    los = [part.lo for part in parts if part.lo is not None]
    his = [part.hi for part in parts if part.hi is not None]
    elems: FloatArray | None = None
    grid: _GridSet | None = None
    if blocks:
        elems = blocks[0] if len(blocks) == 1 else np.concatenate(blocks)
        grid = _GridSet(grids)
    polygons = None
    polys = [(k, part.polygons) for k, part in enumerate(parts) if part.polygons is not None]
    if polys:
        edges = np.concatenate([pp.edges for _, pp in polys])
        sizes = np.concatenate([np.diff(pp.start) for _, pp in polys])
        poly_start = np.concatenate(([0], np.cumsum(sizes))).astype(np.intp)
        poly_group = np.concatenate([pp.group + group_off[k] for k, pp in polys])
        poly_src = np.concatenate([pp.src + prim_off[k] for k, pp in polys])
        pgrids: list[tuple[_Grid, int]] = []
        m = 0
        for _, pp in polys:
            pgrids.append((pp.grid, m))
            m += pp.group.shape[0]
        polygons = (edges, poly_start, poly_group, poly_src, _GridSet(pgrids))
    lo_all = np.min(los, axis=0)
    hi_all = np.max(his, axis=0)
    lo_all.setflags(write=False)
    hi_all.setflags(write=False)
    return _Merged(group, elems, grid, polygons, (lo_all, hi_all))
