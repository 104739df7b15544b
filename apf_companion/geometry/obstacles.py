"""The obstacle set: an immutable, indexed snapshot and every query the planner, the service
and the stub ask of it (pure numpy, no I/O).

Owns `ObstacleSet`: construction (`build`, `prepare`, `merge`, which leave the grouping and the
join to `prepared`), point queries (`query`, `distance`, `within`) and segment queries
(`segment_clearance`, `segment_clear` with its Lipschitz cache of the last clear segment); the
arrays it holds and the block cache are its base's, `blocks._BlockIndex`. It is the top of the
geometry package: it may import every other module of it, and must not import anything above
geometry (planner, fusion, service, links) nor any I/O library.
"""

from __future__ import annotations

import math

import numpy as np

from apf_companion.errors import InputError
from apf_companion.geometry.blocks import _BlockIndex
from apf_companion.geometry.grid import _MAX_CELL_INDEX
from apf_companion.geometry.kernels import (
    _AX,
    _SRC,
    _axis_normals_of,
    _nearest_per_group,
    _polygon_along,
    _to_segment,
)
from apf_companion.geometry.prepared import PreparedObstacles, _merge_parts
from apf_companion.geometry.primitives import (
    FloatArray,
    Nearest,
    Primitive,
    _as_query,
    _empty_nearest,
)

# Subtracted from a clearance bound carried over from another segment (segment_clear): the
# rounding of the bound, far below anything the planner resolves.
_LIPSCHITZ_SLACK_M = 1e-9
_ZERO_INDEX = np.zeros(1, dtype=np.intp)


class ObstacleSet(_BlockIndex):
    """An immutable, indexed obstacle snapshot: the primitives as given, their field primitives
    (one per primitive, one per cluster of cloud points) and a uniform grid over x, y.

    Queries cost what is near them, not the size of the map: a query of radius up to the cell size
    (normally g0) is one cell lookup and a handful of vectorised operations on what it lists.
    """

    __slots__ = ("_clear_segment",)

    def __init__(self) -> None:
        # Use ObstacleSet.build or ObstacleSet.empty; the constructor makes an empty set.
        super().__init__()
        # The last segment segment_clear found clear, as lists of floats, and a lower bound on
        # its clearance (a cache: see segment_clear).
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
        merged = _merge_parts(parts)
        self._field_count = merged.field_count
        if merged.elems is not None and merged.grid is not None:
            self._elems = merged.elems
            self._grid = merged.grid
        if merged.polygons is not None:
            (
                self._poly_edges,
                self._poly_start,
                self._poly_group,
                self._poly_src,
                self._pgrid,
            ) = merged.polygons
        self._bounds = merged.bounds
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

    # -- queries ------------------------------------------------------------------------------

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
