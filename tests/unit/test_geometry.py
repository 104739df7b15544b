"""Obstacle geometry and its grid index, checked against plain-Python brute-force references."""

from __future__ import annotations

import itertools
import math
import subprocess
import sys

import numpy as np
import pytest
from hypothesis import HealthCheck, assume, example, given, settings
from hypothesis import strategies as st

from apf_companion.errors import InputError
from apf_companion.geometry import ObstacleSet, Primitive, cluster_points, distance_to
from apf_companion.geometry.clusters import _cluster_cells, _join_clusters, _neighbours
from apf_companion.geometry.grid import _Grid

# Overflow or invalid-value warnings from numpy mean a wrong number somewhere: fail on them.
pytestmark = pytest.mark.filterwarnings("error")

# ---------------------------------------------------------------------------------------------
# References: one primitive at a time, scalar Python, written independently of the vectorised code.


def _point_segment(p: list[float], a: list[float], b: list[float]) -> float:
    d = [bi - ai for ai, bi in zip(a, b, strict=True)]
    dd = sum(x * x for x in d)
    t = 0.0 if dd == 0 else sum((pi - ai) * di for pi, ai, di in zip(p, a, d, strict=True)) / dd
    t = min(1.0, max(0.0, t))
    return math.dist(p, [ai + t * di for ai, di in zip(a, d, strict=True)])


def _winding_inside(p: list[float], ring: list[list[float]]) -> bool:
    """Inside by the winding angle (a different algorithm from the code's crossing count)."""
    total = 0.0
    for i in range(len(ring)):
        ax, ay = ring[i][0] - p[0], ring[i][1] - p[1]
        bx, by = ring[(i + 1) % len(ring)][0] - p[0], ring[(i + 1) % len(ring)][1] - p[1]
        total += math.atan2(ax * by - ay * bx, ax * bx + ay * by)
    return abs(total) > math.pi


def ref_distance(prim: Primitive, p: list[float]) -> float:
    """Signed surface distance of p to one primitive (horizontal when either side is 2-D)."""
    d = 2 if (prim.dim == 2 or len(p) == 2) else 3
    q = list(p[:d])
    pts = [list(row[:d]) for row in prim.points.tolist()]
    if prim.kind in ("point", "sphere"):
        return math.dist(q, pts[0]) - prim.radius
    if prim.kind == "cloud":
        return min(math.dist(q, x) for x in pts)
    if prim.kind in ("segment", "polyline"):
        return min(_point_segment(q, a, b) for a, b in itertools.pairwise(pts)) - prim.radius
    ring = pts[:-1] if pts[0] == pts[-1] else pts
    edge = min(_point_segment(q, ring[i], ring[(i + 1) % len(ring)]) for i in range(len(ring)))
    return -edge if _winding_inside(q, ring) else edge


def ref_clusters(points: list[list[float]], link: float) -> list[int]:
    """Cluster number of each point by the definition: occupied cells of size ``link``, joined
    when they touch (faces, edges or corners), numbered by their smallest cell."""
    cell_of = [tuple(math.floor(c / link) for c in p) for p in points]
    occupied = set(cell_of)
    offsets = [o for o in itertools.product((-1, 0, 1), repeat=len(points[0])) if any(o)]
    component: dict[tuple[int, ...], int] = {}
    smallest: list[tuple[int, ...]] = []
    for start in sorted(occupied):
        if start in component:
            continue
        component[start] = len(smallest)
        smallest.append(start)  # cells are visited in order: the first is the smallest
        queue = [start]
        while queue:
            cell = queue.pop()
            for o in offsets:
                nb = tuple(c + d for c, d in zip(cell, o, strict=True))
                if nb in occupied and nb not in component:
                    component[nb] = component[start]
                    queue.append(nb)
    return [component[c] for c in cell_of]


def ref_set_distance(prims: list[Primitive], p: list[float]) -> float:
    return min((ref_distance(x, p) for x in prims), default=math.inf)


# ---------------------------------------------------------------------------------------------
# Strategies.

coord = st.floats(-4.0, 4.0, allow_nan=False, allow_infinity=False)
radius = st.floats(0.0, 1.0)


def point_of(dim: int) -> st.SearchStrategy[list[float]]:
    return st.lists(coord, min_size=dim, max_size=dim)


@st.composite
def primitives(
    draw: st.DrawFn,
    kinds: tuple[str, ...] = ("point", "sphere", "segment", "polyline", "polygon", "cloud"),
) -> Primitive:
    kind = draw(st.sampled_from(kinds))
    dim = draw(st.sampled_from((2, 3)))
    if kind == "point":
        return Primitive("point", np.array([draw(point_of(dim))]), draw(radius))
    if kind == "sphere":
        return Primitive("sphere", np.array([draw(point_of(dim))]), draw(st.floats(0.05, 1.5)))
    if kind == "segment":
        return Primitive(
            "segment", np.array(draw(st.lists(point_of(dim), min_size=2, max_size=2))), draw(radius)
        )
    if kind == "polyline":
        pts = draw(st.lists(point_of(dim), min_size=2, max_size=6))
        if draw(st.booleans()) and len(pts) >= 3:
            pts.append(list(pts[0]))
        return Primitive("polyline", np.array(pts), draw(radius))
    if kind == "polygon":
        # A star-shaped polygon (vertices sorted by angle around a centre) is always simple.
        centre = draw(point_of(2))
        n = draw(st.integers(3, 7))
        angles = sorted(
            draw(
                st.lists(
                    st.floats(0, 2 * math.pi, exclude_max=True), min_size=n, max_size=n, unique=True
                )
            )
        )
        assume(
            all(
                b - a > 0.2
                for a, b in zip(angles, [*angles[1:], angles[0] + 2 * math.pi], strict=True)
            )
        )
        rs = draw(st.lists(st.floats(0.3, 2.5), min_size=n, max_size=n))
        pts = [
            [centre[0] + r * math.cos(t), centre[1] + r * math.sin(t)]
            for r, t in zip(rs, angles, strict=True)
        ]
        if draw(st.booleans()):
            pts.reverse()  # clockwise as well as counter-clockwise
        return Primitive("polygon", np.array(pts))
    return Primitive("cloud", np.array(draw(st.lists(point_of(dim), min_size=1, max_size=30))))


cell_sizes = st.sampled_from((0.3, 1.0, 2.5))
SETTINGS = settings(max_examples=150, deadline=None, suppress_health_check=[HealthCheck.too_slow])


# ---------------------------------------------------------------------------------------------


class TestDistance:
    @SETTINGS
    @given(prim=primitives(), p=st.one_of(point_of(2), point_of(3)), cell=cell_sizes)
    def test_matches_reference_for_every_kind(
        self, prim: Primitive, p: list[float], cell: float
    ) -> None:
        """distance() equals the brute-force signed distance for every kind, 2-D and 3-D."""
        obstacles = ObstacleSet.build([prim], cell_size_m=cell)
        assert obstacles.distance(np.array(p)) == pytest.approx(ref_distance(prim, p), abs=1e-9)

    @SETTINGS
    @given(
        prims=st.lists(primitives(), min_size=1, max_size=8),
        p=st.one_of(point_of(2), point_of(3)),
        cell=cell_sizes,
        far=st.floats(0.0, 30.0),
    )
    def test_set_distance_is_nearest_anywhere(
        self, prims: list[Primitive], p: list[float], cell: float, far: float
    ) -> None:
        """distance() of a set is the least reference distance, also far outside the map."""
        obstacles = ObstacleSet.build(prims, cell_size_m=cell)
        q = [p[0] + far, *p[1:]]
        assert obstacles.distance(np.array(q)) == pytest.approx(
            ref_set_distance(prims, q), abs=1e-9
        )

    @SETTINGS
    @given(
        prims=st.lists(primitives(), min_size=1, max_size=6),
        p=st.one_of(point_of(2), point_of(3)),
        cell=cell_sizes,
        exponent=st.floats(9.0, 30.0),
        sign=st.sampled_from((-1.0, 1.0)),
        axis=st.sampled_from((0, 1)),
    )
    def test_queries_from_far_beyond_the_grid(
        self,
        prims: list[Primitive],
        p: list[float],
        cell: float,
        exponent: float,
        sign: float,
        axis: int,
    ) -> None:
        """A position past the grid's cell keys (a garbage position, 1e9 to 1e30 m out) is
        answered from every obstacle, exactly, instead of failing: distance, query, segment
        clearance, segment_clear and within."""
        obstacles = ObstacleSet.build(prims, cell_size_m=cell)
        q = list(p)
        q[axis] += sign * 10.0**exponent
        far = np.array(q)
        want = ref_set_distance(prims, q)
        assert obstacles.distance(far) == pytest.approx(want, rel=1e-9)
        assert len(obstacles.query(far, 1.0)) == 0
        assert obstacles.within(far, 1.0) == ()
        near = np.array(p)
        clearance = obstacles.segment_clearance(near, far)
        assert clearance <= obstacles.distance(near) + 1e-9
        assert obstacles.segment_clear(far, far + 1.0, 1.0)

    @SETTINGS
    @given(
        prims=st.lists(primitives(), min_size=0, max_size=6),
        long_lines=st.lists(
            st.tuples(st.lists(point_of(3), min_size=17, max_size=40), radius), max_size=2
        ),
        p=st.one_of(point_of(2), point_of(3)),
        far=st.floats(0.0, 30.0),
    )
    def test_distance_to_without_an_index(
        self,
        prims: list[Primitive],
        long_lines: list[tuple[list[list[float]], float]],
        p: list[float],
        far: float,
    ) -> None:
        """distance_to(primitives, p) answers as the index built of them and as the reference,
        for every kind, 2-D and 3-D, small primitives and long polylines (vectorised) alike."""
        prims = prims + [Primitive("polyline", np.array(pts), r) for pts, r in long_lines]
        q = [p[0] + far, *p[1:]]
        want = ref_set_distance(prims, q)
        got = distance_to(prims, np.array(q))
        if not prims:
            assert got == math.inf
            return
        assert got == pytest.approx(want, abs=1e-9)
        assert got == pytest.approx(ObstacleSet.build(prims).distance(np.array(q)), abs=1e-9)

    def test_polygon_inside_is_negative(self) -> None:
        """A point inside a polygon has minus its distance to the boundary."""
        square = Primitive("polygon", np.array([[0, 0], [4, 0], [4, 4], [0, 4]]))
        obstacles = ObstacleSet.build([square], cell_size_m=0.5)
        assert obstacles.distance(np.array([1.0, 2.0])) == pytest.approx(-1.0)
        assert obstacles.distance(np.array([2.0, 2.0, -30.0])) == pytest.approx(-2.0)

    def test_closed_polyline_is_a_wall_not_a_solid(self) -> None:
        """Inside a ring wall the distance is positive: it is a wall one can be inside of."""
        ring = Primitive("polyline", np.array([[0, 0], [4, 0], [4, 4], [0, 4], [0, 0]]))
        obstacles = ObstacleSet.build([ring])
        assert obstacles.distance(np.array([2.0, 2.0])) == pytest.approx(2.0)

    def test_2d_sphere_is_a_vertical_cylinder(self) -> None:
        """A sphere given in 2-D acts at every altitude, a 3-D one only near its centre."""
        disc = ObstacleSet.build([Primitive("sphere", np.array([[0.0, 0.0]]), 1.0)])
        ball = ObstacleSet.build([Primitive("sphere", np.array([[0.0, 0.0, 0.0]]), 1.0)])
        assert disc.distance(np.array([0.0, 2.0, -50.0])) == pytest.approx(1.0)
        assert ball.distance(np.array([0.0, 2.0, -50.0])) == pytest.approx(math.hypot(2, 50) - 1)


class TestQuery:
    @SETTINGS
    @given(
        prims=st.lists(
            primitives(("point", "sphere", "segment", "polyline", "polygon")), max_size=10
        ),
        p=st.one_of(point_of(2), point_of(3)),
        r=st.floats(0.0, 4.0),
        cell=cell_sizes,
    )
    def test_index_returns_what_a_scan_returns(
        self, prims: list[Primitive], p: list[float], r: float, cell: float
    ) -> None:
        """query() lists exactly the primitives a brute-force scan finds within the radius."""
        ref = sorted(ref_distance(x, p) for x in prims)
        assume(all(abs(d - r) > 1e-7 for d in ref))
        got = ObstacleSet.build(prims, cell_size_m=cell).query(np.array(p), r)
        assert np.sort(got.distances) == pytest.approx([d for d in ref if d <= r], abs=1e-9)

    @SETTINGS
    @given(
        prim=primitives(),
        p=st.one_of(point_of(2), point_of(3)),
        cell=cell_sizes,
        r=st.sampled_from((0.25, 1.0, 100.0)),
    )
    def test_nearest_points_lie_on_the_surface(
        self, prim: Primitive, p: list[float], cell: float, r: float
    ) -> None:
        """Each nearest point is on the primitive's surface, at |distance| from the query.

        (Inside an inflated polyline the depth is that of its deepest segment, a union of
        capsules whose nearest surface point is not sought, so that case is left out.)"""
        got = ObstacleSet.build([prim], cell_size_m=cell).query(np.array(p), r)
        assert len(got) >= (1 if ref_distance(prim, p) < r - 1e-9 else 0)
        for point, dist in zip(got.points, got.distances, strict=True):
            if prim.kind == "polyline" and dist < 0:
                continue
            assert ref_distance(prim, point.tolist()) == pytest.approx(0.0, abs=1e-7)
            assert np.linalg.norm(np.array(p) - point) == pytest.approx(abs(dist), abs=1e-9)

    @SETTINGS
    @given(
        prims=st.lists(primitives(), min_size=1, max_size=5),
        p=st.one_of(point_of(2), point_of(3)),
        cell=cell_sizes,
        r=st.sampled_from((0.25, 1.0, 100.0)),
    )
    # A segment of subnormal length with the query on it: the perpendicular was sqrt(2) long.
    @example(
        prims=[Primitive("segment", np.array([[0.0, 0.0], [5e-324, 5e-324]]), 0.0)],
        p=[0.0, 0.0],
        cell=0.3,
        r=0.25,
    )
    def test_normals_are_unit_and_point_away(
        self, prims: list[Primitive], p: list[float], cell: float, r: float
    ) -> None:
        """e_OR is a unit vector; the query point is the nearest point plus distance times e_OR,
        so it points from the obstacle to the query outside and out of the solid inside."""
        got = ObstacleSet.build(prims, cell_size_m=cell).query(np.array(p), r)
        assert got.points.shape == got.normals.shape == (len(got), len(p))
        assert np.linalg.norm(got.normals, axis=1) == pytest.approx(1.0)
        expected = got.points + got.distances[:, None] * got.normals
        assert expected == pytest.approx(np.tile(p, (len(got), 1)), abs=1e-9)

    def test_on_a_polygon_edge_the_normal_is_the_edges(self) -> None:
        """A query on an edge, off it by rounding only (2.2e-16 along the edge), gets the edge's
        outward normal: moving along e_OR leaves the solid behind."""
        box = Primitive("polygon", np.array([[1.875, 0], [4.375, 0], [4.375, 1], [1.875, 1]]))
        got = ObstacleSet.build([box], cell_size_m=0.5).query(np.array([2.46875, 1.0]), 1.0)
        assert got.normals == pytest.approx(np.array([[0.0, 1.0]]))
        assert got.distances.tolist() == pytest.approx([0.0], abs=1e-12)

    def test_one_entry_per_field_primitive(self) -> None:
        """A polyline contributes one entry (its nearest point), not one per segment."""
        wall = Primitive("polyline", np.array([[0, 0], [1, 0], [2, 0], [3, 0]]))
        got = ObstacleSet.build([wall], cell_size_m=0.5).query(np.array([1.5, 0.5]), 2.0)
        assert got.distances.tolist() == pytest.approx([0.5])
        assert got.points == pytest.approx(np.array([[1.5, 0.0]]))

    def test_results_in_query_dimension(self) -> None:
        """A 2-D query against a 3-D primitive uses its horizontal projection."""
        ball = ObstacleSet.build([Primitive("sphere", np.array([[0.0, 0.0, -10.0]]), 1.0)])
        got = ball.query(np.array([3.0, 0.0]), 5.0)
        assert got.points == pytest.approx(np.array([[1.0, 0.0]]))
        assert got.distances.tolist() == pytest.approx([2.0])


class TestGridLists:
    @SETTINGS
    @given(
        scale=st.sampled_from((3.0, 40.0, 1e8)),
        cell=cell_sizes,
        seed=st.integers(0, 2**32 - 1),
        n=st.integers(1, 60),
        boxes=st.booleans(),
    )
    def test_cells_list_every_item_within_one_cell_ascending(
        self, scale: float, cell: float, seed: int, n: int, boxes: bool
    ) -> None:
        """Each cell lists, in ascending order, exactly the items whose box [lo, hi] lies within
        one cell of it: points (one-cell boxes) and larger boxes, on compact maps and on maps
        too sparse to pack a cell and an item into one integer."""
        rng = np.random.default_rng(seed)
        # A few clumps far apart, so that cells list several items even on a sparse map.
        centres = rng.uniform(-scale, scale, size=(3, 2))
        lo = centres[rng.integers(0, 3, size=n)] + rng.uniform(-2 * cell, 2 * cell, size=(n, 2))
        hi = lo + (rng.uniform(0.0, 3.0 * cell, size=(n, 2)) if boxes else 0.0)
        grid = _Grid(lo, hi, cell)
        want: dict[int, list[int]] = {}
        for i in range(n):
            x0, y0 = (math.floor(v / cell) - 1 for v in lo[i])
            x1, y1 = (math.floor(v / cell) + 1 for v in hi[i])
            for ix in range(x0, x1 + 1):
                for iy in range(y0, y1 + 1):
                    want.setdefault(ix * 2**32 + iy, []).append(i)
        assert grid.keys.tolist() == sorted(want)
        assert grid.count == len(want)
        got = {k: grid.cell(k).tolist() for k in grid.keys.tolist()}
        assert got == want


class TestIndexAtScale:
    def test_many_primitives_and_clouds_match_a_scan(self) -> None:
        """On a map of hundreds of primitives and clustered clouds, with cells much smaller than
        the map, every query returns exactly one entry per field primitive in reach: the
        brute-force distances per primitive and per cluster (clusters from cluster_points)."""
        rng = np.random.default_rng(7)
        prims: list[Primitive] = []
        for _ in range(120):
            kind = rng.choice(["point", "sphere", "segment", "polyline", "polygon"])
            dim = int(rng.choice([2, 3]))
            c = rng.uniform(-20, 20, size=dim)
            if kind in ("point", "sphere"):
                prims.append(Primitive(kind, c[None, :], float(rng.uniform(0.05, 0.8))))
            elif kind == "polygon":
                ang = np.sort(rng.uniform(0, 2 * np.pi, 5))
                ring = c[:2] + np.c_[np.cos(ang), np.sin(ang)] * rng.uniform(0.5, 2.0)
                prims.append(Primitive("polygon", ring))
            else:
                pts = c + np.cumsum(rng.uniform(-1.5, 1.5, size=(3, dim)), axis=0)
                prims.append(
                    Primitive(
                        kind, pts[: 2 if kind == "segment" else 3], float(rng.uniform(0, 0.3))
                    )
                )
        cloud2 = Primitive("cloud", rng.uniform(-20, 20, size=(400, 2)))
        cloud3 = Primitive("cloud", rng.uniform(-20, 20, size=(400, 3)))
        cell, link = 0.7, 0.35
        obstacles = ObstacleSet.build([*prims, cloud2, cloud3], cell_size_m=cell, cloud_link_m=link)
        clusters = [
            [
                cloud.points[cluster_points(cloud.points, link) == k]
                for k in range(int(cluster_points(cloud.points, link).max()) + 1)
            ]
            for cloud in (cloud2, cloud3)
        ]
        assert obstacles.field_count == len(prims) + sum(len(c) for c in clusters)
        for _ in range(60):
            p = rng.uniform(-22, 22, size=int(rng.choice([2, 3])))
            r = float(rng.choice([0.3, cell, 2.5]))
            ref = [ref_distance(x, p.tolist()) for x in prims]
            for group in clusters:
                for members in group:
                    ref.append(ref_distance(Primitive("cloud", members), p.tolist()))
            want = sorted(d for d in ref if d <= r)
            got = obstacles.query(p, r)
            assert np.sort(got.distances) == pytest.approx(want, abs=1e-9)
            assert obstacles.distance(p) == pytest.approx(min(ref), abs=1e-9)


# What each segment test draws: a few primitives, the segment's dimension (its ends come from
# ``data``) and a cell size.
SEGMENT_CASES = {
    "prims": st.lists(primitives(), min_size=1, max_size=6),
    "dim": st.sampled_from((2, 3)),
    "data": st.data(),
    "cell": cell_sizes,
}


class TestSegmentClearance:
    @SETTINGS
    @given(**SEGMENT_CASES)
    def test_matches_dense_sampling(
        self, prims: list[Primitive], dim: int, data: st.DataObject, cell: float
    ) -> None:
        """The exact clearance lies between the sampled minimum and it minus half the spacing
        (signed distance is 1-Lipschitz), and never exceeds either endpoint's distance."""
        a = data.draw(point_of(dim))
        b = data.draw(point_of(dim))
        obstacles = ObstacleSet.build(prims, cell_size_m=cell)
        got = obstacles.segment_clearance(np.array(a), np.array(b))
        n = 400
        samples = [
            [ai + (bi - ai) * k / n for ai, bi in zip(a, b, strict=True)] for k in range(n + 1)
        ]
        sampled = min(ref_set_distance(prims, s) for s in samples)
        half_spacing = math.dist(a, b) / n / 2
        # Rounding: the closest points of two nearly parallel segments are solved from a
        # denominator near 0 (a 1.1 m wall and a 1 m segment 6e-8 m off parallel, meeting at an
        # end: 7e-10 m instead of 0). A nanometre is far below anything the planner resolves.
        eps = 1e-8
        assert sampled - half_spacing - eps <= got <= sampled + eps
        assert got <= obstacles.distance(np.array(a)) + eps
        assert got <= obstacles.distance(np.array(b)) + eps

    @SETTINGS
    @given(
        **SEGMENT_CASES,
        needed=st.floats(-0.5, 3.0),
    )
    def test_segment_clear_decides_as_the_exact_clearance(
        self,
        prims: list[Primitive],
        dim: int,
        data: st.DataObject,
        cell: float,
        needed: float,
    ) -> None:
        """segment_clear(a, b, c) is segment_clearance(a, b) >= c, though it may stop early."""
        a = np.array(data.draw(point_of(dim)))
        b = np.array(data.draw(point_of(dim)))
        obstacles = ObstacleSet.build(prims, cell_size_m=cell)
        exact = obstacles.segment_clearance(a, b)
        assume(abs(exact - needed) > 1e-9)  # rounding at the boundary may go either way
        assert obstacles.segment_clear(a, b, needed) == (exact >= needed)

    @SETTINGS
    @given(
        **SEGMENT_CASES,
        below=st.floats(0.0, 0.3),
        moves=st.lists(st.lists(st.floats(-0.15, 0.15), min_size=6, max_size=6), max_size=12),
    )
    def test_segment_clear_of_a_moving_segment_decides_as_the_exact_clearance(
        self,
        prims: list[Primitive],
        dim: int,
        data: st.DataObject,
        cell: float,
        below: float,
        moves: list[list[float]],
    ) -> None:
        """A walker checking the line ahead of it, step after step, on one set: each answer is
        the exact clearance's, whether the set searched or carried over the bound of a segment
        it found clear before (segment_clear remembers the last one). The threshold sits just
        below the first segment's clearance, so the moves take later ones across it."""
        a = np.array(data.draw(point_of(dim)))
        b = np.array(data.draw(point_of(dim)))
        obstacles = ObstacleSet.build(prims, cell_size_m=cell)
        needed = obstacles.segment_clearance(a, b) - below  # the exact value: no memo
        for move in [[0.0] * 6, *moves]:  # each end moves on its own
            a, b = a + np.array(move[:dim]), b + np.array(move[3 : 3 + dim])
            exact = obstacles.segment_clearance(a, b)
            if abs(exact - needed) <= 1e-9:
                continue  # rounding at the boundary may go either way
            assert obstacles.segment_clear(a, b, needed) == (exact >= needed)

    @SETTINGS
    @given(
        prims=st.lists(primitives(), min_size=1, max_size=5),
        p=st.one_of(point_of(2), point_of(3)),
        cell=cell_sizes,
    )
    def test_degenerate_segment_is_its_point(
        self, prims: list[Primitive], p: list[float], cell: float
    ) -> None:
        """A segment of zero length has the clearance of its point."""
        obstacles = ObstacleSet.build(prims, cell_size_m=cell)
        a = np.array(p)
        assert obstacles.segment_clearance(a, a) == pytest.approx(obstacles.distance(a), abs=1e-9)

    def test_thin_wall_crossed_gives_no_clearance(self) -> None:
        """A step that jumps a zero-thickness wall has clearance <= 0 though both ends are clear."""
        wall = ObstacleSet.build([Primitive("segment", np.array([[1.0, -5.0], [1.0, 5.0]]))])
        a, b = np.array([0.95, 0.0]), np.array([1.05, 0.0])
        assert wall.distance(a) > 0 and wall.distance(b) > 0
        assert wall.segment_clearance(a, b) <= 0.0

    def test_segment_through_polygon_reports_its_depth(self) -> None:
        """Crossing a solid square through its middle gives minus half its width."""
        square = Primitive("polygon", np.array([[0, 0], [2, 0], [2, 2], [0, 2]]))
        obstacles = ObstacleSet.build([square], cell_size_m=0.5)
        got = obstacles.segment_clearance(np.array([-1.0, 1.0]), np.array([3.0, 1.0]))
        assert got == pytest.approx(-1.0)


class TestClouds:
    @pytest.mark.parametrize("per_metre", [10, 100, 1000])
    def test_sampled_wall_acts_like_its_polyline(self, per_metre: int) -> None:
        """A wall sampled at 10-1000 points per metre is one field primitive whose nearest
        distance matches the polyline's within the sampling spacing."""
        xs = np.linspace(0.0, 5.0, 5 * per_metre + 1)
        cloud = Primitive("cloud", np.c_[xs, np.zeros_like(xs)])
        line = Primitive("polyline", np.array([[0.0, 0.0], [5.0, 0.0]]))
        sampled = ObstacleSet.build([cloud], cell_size_m=1.0)
        exact = ObstacleSet.build([line], cell_size_m=1.0)
        assert sampled.field_count == 1
        for p in ([2.53, 0.4], [-0.3, 0.2], [4.97, -0.8]):
            got = sampled.query(np.array(p), 1.0)
            want = exact.query(np.array(p), 1.0)
            assert len(got) == len(want) == 1
            assert got.distances[0] == pytest.approx(want.distances[0], abs=1.0 / per_metre)

    def test_two_scans_of_one_wall_are_one_field_primitive(self) -> None:
        """Clouds from two sources sampling the same 3-D wall group into one field primitive
        that acts like the wall's polyline."""
        xs = np.linspace(0.0, 4.0, 81)
        scan_a = Primitive("cloud", np.c_[xs, np.zeros_like(xs), np.full_like(xs, -2.0)])
        scan_b = Primitive("cloud", np.c_[xs + 0.025, np.zeros_like(xs), np.full_like(xs, -2.0)])
        line = Primitive("polyline", np.array([[0.0, 0.0, -2.0], [4.025, 0.0, -2.0]]))
        sampled = ObstacleSet.build([scan_a, scan_b])
        assert sampled.field_count == 1
        p = np.array([1.01, 0.6, -2.3])
        got = sampled.query(p, 1.0)
        want = ObstacleSet.build([line]).query(p, 1.0)
        assert len(got) == 1
        assert got.distances[0] == pytest.approx(want.distances[0], abs=0.025)

    def test_separate_blobs_are_separate_clusters(self) -> None:
        """Points farther apart than the link distance in non-adjacent cells stay apart."""
        pts = np.array([[0.0, 0.0], [0.1, 0.0], [3.0, 0.0], [3.1, 0.1], [0.0, 3.0]])
        labels = cluster_points(pts, 0.5)
        assert labels[0] == labels[1] and labels[2] == labels[3]
        assert len({labels[0], labels[2], labels[4]}) == 3

    @SETTINGS
    @given(pts=st.lists(point_of(3), min_size=1, max_size=40), link=st.floats(0.2, 2.0))
    def test_close_points_share_a_cluster(self, pts: list[list[float]], link: float) -> None:
        """Any two points closer than the link distance are in the same cluster."""
        arr = np.array(pts)
        labels = cluster_points(arr, link)
        for i in range(len(pts)):
            for j in range(i + 1, len(pts)):
                if math.dist(pts[i], pts[j]) < link:
                    assert labels[i] == labels[j]

    @SETTINGS
    @given(
        dim=st.sampled_from((2, 3)),
        scale=st.sampled_from((0.5, 3.0, 40.0)),
        link=st.sampled_from((0.25, 0.5, 1.3)),
        seed=st.integers(0, 2**32 - 1),
        n=st.integers(1, 300),
    )
    def test_partition_and_numbering_match_the_definition(
        self, dim: int, scale: float, link: float, seed: int, n: int
    ) -> None:
        """cluster_points gives exactly the definition's clusters and numbers: components of
        the occupied link cells under (3^d - 1)-neighbour adjacency, numbered in the order of
        their smallest cell (a breadth-first search over a dict of cells, in plain Python)."""
        rng = np.random.default_rng(seed)
        pts = rng.uniform(-scale, scale, size=(n, dim))
        # Repeated points and points on cell borders, where floor decides.
        pts[: n // 4] = pts[n // 4 : 2 * (n // 4)]
        pts[-1] = np.round(pts[-1] / link) * link
        assert cluster_points(pts, link).tolist() == ref_clusters(pts.tolist(), link)

    @SETTINGS
    @given(
        dim=st.sampled_from((2, 3)),
        seed=st.integers(0, 2**32 - 1),
        blobs=st.integers(1, 6),
        half_width_m=st.sampled_from((1e5, 1e6, 1e8)),
    )
    def test_clouds_thousands_of_km_across_cluster_as_the_definition(
        self, dim: int, seed: int, blobs: int, half_width_m: float
    ) -> None:
        """Blobs of points spread over a region so wide (at a 0.3 m link) that one int64 key per
        cell would wrap round: the clusters are still exactly the definition's."""
        rng = np.random.default_rng(seed)
        centres = rng.uniform(-half_width_m, half_width_m, size=(blobs, dim))
        pts = np.concatenate([c + rng.uniform(0.0, 0.8, size=(5, dim)) for c in centres])
        assert cluster_points(pts, 0.3).tolist() == ref_clusters(pts.tolist(), 0.3)

    @SETTINGS
    @given(
        cells=st.lists(st.integers(0, 2000), min_size=1, max_size=200, unique=True),
        shifts=st.lists(st.integers(1, 60), min_size=1, max_size=13, unique=True),
    )
    def test_neighbour_table_finds_what_the_search_finds(
        self, cells: list[int], shifts: list[int]
    ) -> None:
        """The occupancy-table neighbour lookup (for compact clouds) and the binary search (for
        sparse ones) find the same neighbours, in the same order."""
        keys = np.array(sorted(cells), dtype=np.int64)
        by_table = _neighbours(keys, shifts, 2061)
        by_search = _neighbours(keys, shifts, None)
        for got, want in zip(by_table, by_search, strict=True):
            assert [x.tolist() for x in got] == [x.tolist() for x in want]


class TestWithin:
    @SETTINGS
    @given(
        prims=st.lists(
            primitives(("point", "sphere", "segment", "polyline", "polygon")), max_size=8
        ),
        p=point_of(2),
        r=st.floats(0.0, 3.0),
        cell=cell_sizes,
    )
    def test_is_what_a_scan_finds(
        self, prims: list[Primitive], p: list[float], r: float, cell: float
    ) -> None:
        """within() returns, in order, the given primitives a brute-force scan finds in range."""
        ref = [ref_distance(x, p) for x in prims]
        assume(all(abs(d - r) > 1e-7 for d in ref))
        got = ObstacleSet.build(prims, cell_size_m=cell).within(np.array(p), r)
        assert [id(x) for x in got] == [id(x) for x, d in zip(prims, ref, strict=True) if d <= r]

    def test_returns_primitives_as_given_and_cloud_points_in_range(self) -> None:
        """within() returns the given primitives in range, and only the cloud points in range."""
        near = Primitive("segment", np.array([[0.0, 1.0], [2.0, 1.0]]))
        far = Primitive("sphere", np.array([[10.0, 0.0]]), 0.5)
        cloud = Primitive("cloud", np.array([[0.5, 0.0], [5.0, 0.0]]))
        got = ObstacleSet.build([near, far, cloud]).within(np.array([0.0, 0.0]), 1.5)
        assert got[0] is near
        assert len(got) == 2
        assert got[1].kind == "cloud"
        assert got[1].points.tolist() == [[0.5, 0.0]]


class TestEmptyAndInput:
    def test_empty_set(self) -> None:
        """An empty set: no entries, infinite distance and clearance, no bounds."""
        for obstacles in (ObstacleSet.empty(), ObstacleSet.build([])):
            assert len(obstacles) == 0 and obstacles.field_count == 0
            assert len(obstacles.query(np.array([0.0, 0.0, 0.0]), 5.0)) == 0
            assert obstacles.query(np.array([0.0, 0.0, 0.0]), 5.0).points.shape == (0, 3)
            assert obstacles.distance(np.array([1.0, 2.0])) == math.inf
            assert obstacles.segment_clearance(np.zeros(2), np.ones(2)) == math.inf
            assert obstacles.within(np.zeros(2), 10.0) == ()
            assert obstacles.bounds is None

    @pytest.mark.parametrize("cell", [0.0, -1.0, math.nan, math.inf])
    def test_bad_cell_size_is_rejected(self, cell: float) -> None:
        """A cell size that is not a finite positive number is an InputError naming it."""
        with pytest.raises(InputError, match="cell_size_m"):
            ObstacleSet.build([], cell_size_m=cell)

    @pytest.mark.parametrize(
        "position",
        [[0.0], [1.0, 2.0, 3.0, 4.0], [[1.0, 2.0]], [math.nan, 0.0], [0.0, math.inf, 0.0]],
    )
    def test_bad_position_is_rejected(self, position: list[float]) -> None:
        """A position that is not 2 or 3 finite numbers is a ValueError, not a wrong answer."""
        obstacles = ObstacleSet.build([Primitive("point", np.array([[0.0, 0.0]]))])
        with pytest.raises(ValueError, match="position"):
            obstacles.query(np.array(position), 1.0)
        with pytest.raises(ValueError, match="position"):
            obstacles.distance(np.array(position))

    def test_segment_ends_of_different_dimension_are_rejected(self) -> None:
        """segment_clearance needs both ends in the same dimension."""
        obstacles = ObstacleSet.build([Primitive("point", np.array([[0.0, 0.0]]))])
        with pytest.raises(ValueError, match="same dimension"):
            obstacles.segment_clearance(np.zeros(2), np.zeros(3))

    def test_geometry_imports_no_io_library(self) -> None:
        """The geometry module is pure: importing it pulls in neither pymavlink nor zenoh."""
        code = (
            "import sys, apf_companion.geometry; "
            "bad = [m for m in sys.modules if m.startswith(('pymavlink', 'zenoh'))]; "
            "sys.exit(1 if bad else 0)"
        )
        assert subprocess.run([sys.executable, "-c", code], check=False).returncode == 0

    def test_non_primitive_is_rejected(self) -> None:
        """Something that is not a Primitive is an InputError naming its index."""
        with pytest.raises(InputError, match=r"primitives\[0\]"):
            ObstacleSet.build([{"type": "point"}])  # type: ignore[list-item]


def assert_same_answers(got: ObstacleSet, want: ObstacleSet, probes: list[list[float]]) -> None:
    """Every query of ``got`` answers exactly (same floats, same order) what ``want`` answers."""
    assert got.field_count == want.field_count
    assert [(p.kind, p.points.tolist(), p.radius) for p in got.primitives] == [
        (p.kind, p.points.tolist(), p.radius) for p in want.primitives
    ]
    if want.bounds is None:
        assert got.bounds is None
    else:
        assert got.bounds is not None
        assert np.array_equal(got.bounds[0], want.bounds[0])
        assert np.array_equal(got.bounds[1], want.bounds[1])
    for p, q in itertools.pairwise(probes):
        if len(p) != len(q):
            continue
        pa, pb = np.array(p), np.array(q)
        assert got.distance(pa) == want.distance(pa)
        assert got.segment_clearance(pa, pb) == want.segment_clearance(pa, pb)
        for r in (0.5, 1.0, 2.0):
            g, w = got.query(pa, r), want.query(pa, r)
            assert np.array_equal(g.distances, w.distances)
            assert np.array_equal(g.points, w.points)
            assert np.array_equal(g.normals, w.normals)
            g_within, w_within = got.within(pa, r), want.within(pa, r)
            assert [x.kind for x in g_within] == [x.kind for x in w_within]
            for a, b in zip(g_within, w_within, strict=True):
                assert np.array_equal(a.points, b.points)


class TestMerge:
    @SETTINGS
    @given(
        parts=st.lists(st.lists(primitives(), max_size=4), min_size=1, max_size=4),
        probes=st.lists(st.one_of(point_of(2), point_of(3)), min_size=2, max_size=8),
        cell=cell_sizes,
    )
    # Two points listed in one cell from opposite neighbours, in the two parts' reverse order.
    @example(
        parts=[
            [
                Primitive("point", np.array([[-0.05, -0.05]])),
                Primitive("point", np.array([[9.5, 9.5]])),
            ],
            [Primitive("point", np.array([[1.05, 1.05]]))],
        ],
        probes=[[0.5, 0.5], [0.6, 0.5]],
        cell=1.0,
    )
    def test_merge_of_parts_is_one_build(
        self, parts: list[list[Primitive]], probes: list[list[float]], cell: float
    ) -> None:
        """Merging the parts prepared one by one answers every query exactly as one build of
        all their primitives (distances, nearest points, normals, clearances, within)."""
        prepared = [ObstacleSet.prepare(part, cell_size_m=cell) for part in parts]
        merged = ObstacleSet.merge(prepared)
        whole = ObstacleSet.build([p for part in parts for p in part], cell_size_m=cell)
        assert_same_answers(merged, whole, probes)

    def test_touching_clouds_of_two_parts_are_one_field_primitive(self) -> None:
        """Two parts' clouds whose points lie within the link distance of each other merge
        into one field primitive, as in one build; apart, they stay two."""
        xs = np.linspace(0.0, 2.0, 21)
        left = Primitive("cloud", np.c_[xs, np.zeros_like(xs)])
        touching = Primitive("cloud", np.c_[xs + 2.05, np.zeros_like(xs)])
        apart = Primitive("cloud", np.c_[xs + 5.0, np.zeros_like(xs)])
        one = ObstacleSet.merge([ObstacleSet.prepare([left]), ObstacleSet.prepare([touching])])
        two = ObstacleSet.merge([ObstacleSet.prepare([left]), ObstacleSet.prepare([apart])])
        assert one.field_count == 1
        assert two.field_count == 2
        assert len(one.query(np.array([2.02, 0.3]), 1.0)) == 1

    @SETTINGS
    @given(
        seed=st.integers(0, 2**32 - 1),
        parts=st.integers(2, 5),
        half_width_m=st.sampled_from((10.0, 1e6, 1e8)),
    )
    def test_joined_clusters_of_parts_far_apart_are_the_definitions(
        self, seed: int, parts: int, half_width_m: float
    ) -> None:
        """Parts clustered alone and joined (as the merge does) number every point's cluster
        exactly as the definition numbers the union's, also when the parts lie so far apart
        (at a 0.3 m link) that one int64 key per cell of the union would wrap round; some
        parts' blobs touch, so clusters of different parts join."""
        rng = np.random.default_rng(seed)
        centres = rng.uniform(-half_width_m, half_width_m, size=(parts, 3))
        clouds = [c + rng.uniform(0.0, 0.8, size=(6, 3)) for c in centres]
        clouds.append(clouds[0] + 0.5)  # touches the first part's blob
        clustered = [_cluster_cells(c, 0.3) for c in clouds]
        ids, count = _join_clusters(clustered)
        got = np.concatenate([i[c.point_cluster] for i, c in zip(ids, clustered, strict=True)])
        want = ref_clusters(np.concatenate(clouds).tolist(), 0.3)
        assert got.tolist() == want
        assert count == len(set(want))

    def test_parts_of_different_cell_sizes_refused(self) -> None:
        """Parts prepared for different grids cannot be merged (InputError naming parts)."""
        a = ObstacleSet.prepare([Primitive("point", np.array([[0.0, 0.0]]))], cell_size_m=1.0)
        b = ObstacleSet.prepare([Primitive("point", np.array([[1.0, 0.0]]))], cell_size_m=0.5)
        with pytest.raises(InputError, match="parts"):
            ObstacleSet.merge([a, b])
        with pytest.raises(InputError, match="parts"):
            ObstacleSet.merge([])
