"""The benchmarks' reference path: known geometries with known shortest paths, and its safety."""

from __future__ import annotations

import itertools
import math

import numpy as np
from hypothesis import assume, given, settings
from hypothesis import strategies as st

from apf_companion.geometry import ObstacleSet, Primitive
from benchmarks.reference import SIDES, grown_obstacles, shortest_path

# The circle through the corners of the polygon that stands for a grown disc, over its radius.
CORNER_FACTOR = 1.0 / math.cos(math.pi / SIDES)
coordinate = st.floats(-20.0, 20.0, allow_nan=False)


def disc(x: float, y: float, r: float) -> Primitive:
    return Primitive("sphere", np.array([[x, y]]), r)


def around_disc_m(d: float, rho: float) -> float:
    """Shortest path between two points at distance ``d`` either side of a disc of radius rho
    centred between them: two tangents and the arc between the tangent points."""
    tangent = math.sqrt(d * d - rho * rho)
    arc = rho * (math.pi - 2.0 * math.acos(rho / d))
    return 2.0 * tangent + arc


class TestKnownPaths:
    @given(coordinate, coordinate, coordinate, coordinate)
    def test_free_space_is_the_straight_line(self, x0: float, y0: float, x1: float, y1: float):
        """With no obstacles the reference is the segment from start to goal."""
        path = shortest_path([x0, y0], [x1, y1], [], radius_m=0.5)
        assert math.isclose(path.length_m, math.hypot(x1 - x0, y1 - y0), abs_tol=1e-12)

    def test_thin_wall_goes_round_its_nearer_end(self) -> None:
        """A zero-width wall across the line is passed at its nearer end, exactly."""
        wall = Primitive("segment", np.array([[5.0, -2.0], [5.0, 3.0]]))
        path = shortest_path([0.0, 0.0], [10.0, 0.0], [wall], radius_m=0.0)
        assert math.isclose(path.length_m, 2.0 * math.hypot(5.0, 2.0), rel_tol=1e-6)
        assert np.all(path.vertices[1:-1, 1] < -1.99)

    def test_square_block_goes_along_its_near_side(self) -> None:
        """A solid rectangle across the line is passed along its side nearer the line, exactly."""
        block = Primitive("polygon", np.array([[4.0, -1.0], [6.0, -1.0], [6.0, 2.0], [4.0, 2.0]]))
        path = shortest_path([0.0, 0.0], [10.0, 0.0], [block], radius_m=0.0)
        assert math.isclose(path.length_m, 2.0 * math.hypot(4.0, 1.0) + 2.0, rel_tol=1e-6)

    def test_disc_is_wrapped_by_tangents_and_an_arc(self) -> None:
        """Round a disc grown by the radius: at least the exact tangent-arc-tangent length, and no
        longer than the way round the circle through the polygon's corners."""
        rho = 1.0 + 0.6
        exact = around_disc_m(5.0, rho)
        path = shortest_path([0.0, 0.0], [10.0, 0.0], [disc(5.0, 0.0, 1.0)], radius_m=0.6)
        assert exact - 1e-9 <= path.length_m
        assert path.length_m <= around_disc_m(5.0, rho * CORNER_FACTOR) + 1e-9

    def test_gap_wider_than_the_robot_is_flown_straight(self) -> None:
        """Two discs with a gap wider than the grown robot leave the straight line free."""
        gap_m = 2 * 0.6 * CORNER_FACTOR + 0.05
        half = 0.5 + gap_m / 2
        discs = [disc(5.0, half, 0.5), disc(5.0, -half, 0.5)]
        assert math.isclose(shortest_path([0, 0], [10, 0], discs, 0.6).length_m, 10.0)

    def test_gap_narrower_than_the_robot_is_not_taken(self) -> None:
        """The same gap a little narrower than twice the radius forces the way round."""
        half = 0.5 + 0.6 - 0.05
        discs = [disc(5.0, half, 0.5), disc(5.0, -half, 0.5)]
        path = shortest_path([0, 0], [10, 0], discs, 0.6)
        assert path.exists
        assert path.length_m > 10.5
        assert np.all(np.abs(path.vertices[1:-1, 1]) > half)


class TestNoPath:
    def test_start_inside_a_grown_obstacle_has_no_path(self) -> None:
        """A start within the radius of an obstacle has no collision-free path."""
        path = shortest_path([0.0, 0.0], [10.0, 0.0], [disc(0.5, 0.0, 0.2)], radius_m=0.5)
        assert not path.exists

    def test_goal_inside_a_closed_ring_has_no_path(self) -> None:
        """A goal walled in by a closed polyline cannot be reached from outside."""
        ring = Primitive(
            "polyline", np.array([[8.0, -2.0], [12.0, -2.0], [12.0, 2.0], [8.0, 2.0], [8.0, -2.0]])
        )
        assert not shortest_path([0.0, 0.0], [10.0, 0.0], [ring], radius_m=0.3).exists

    def test_ring_with_a_door_is_entered_through_it(self) -> None:
        """The same ring with a door wider than the robot is entered through the door."""
        walls = Primitive(
            "polyline", np.array([[8.0, -0.8], [8.0, -2.0], [12.0, -2.0], [12.0, 2.0], [8.0, 2.0]])
        )
        door_top = Primitive("segment", np.array([[8.0, 2.0], [8.0, 0.8]]))
        path = shortest_path([0.0, 0.0], [10.0, 0.0], [walls, door_top], radius_m=0.3)
        assert math.isclose(path.length_m, 10.0)


class TestSafety:
    @settings(max_examples=40, deadline=None)
    @given(
        st.lists(
            st.tuples(st.floats(1.0, 9.0), st.floats(-3.0, 3.0), st.floats(0.1, 1.0)),
            min_size=1,
            max_size=8,
        ),
        st.floats(0.0, 0.6),
    )
    def test_every_leg_keeps_the_radius(
        self, discs: list[tuple[float, float, float]], radius_m: float
    ) -> None:
        """Among bounded discs, with start and goal clear of them, a path exists, every leg keeps
        the radius from every obstacle surface, and it is no shorter than the straight line."""
        ends = np.array([[0.0, 0.0], [10.0, 0.0]])
        for x, y, r in discs:
            # Clear of the circumscribed polygon that stands for the grown disc.
            reach = (r + radius_m) * CORNER_FACTOR + 1e-3
            assume(bool(np.all(np.hypot(ends[:, 0] - x, ends[:, 1] - y) > reach)))
        obstacles = [disc(x, y, r) for x, y, r in discs]
        path = shortest_path(ends[0], ends[1], obstacles, radius_m)
        assert path.exists
        assert path.length_m >= 10.0 - 1e-9
        world = ObstacleSet.build(obstacles, cell_size_m=1.0)
        for a, b in zip(path.vertices[:-1], path.vertices[1:], strict=True):
            assert world.segment_clearance(a, b) >= radius_m - 1e-6

    def test_grown_polygons_are_convex_and_contain_the_obstacle(self) -> None:
        """Each grown obstacle is a counter-clockwise convex polygon at least the radius away
        from the obstacle it stands for."""
        wall = Primitive("polyline", np.array([[0.0, 0.0], [3.0, 0.0], [3.0, 2.0]]), 0.1)
        polygons = grown_obstacles([wall], radius_m=0.5)
        assert len(polygons) == 2
        for poly, (a, b) in zip(polygons, itertools.pairwise(wall.points), strict=True):
            edges = np.roll(poly, -1, axis=0) - poly
            following = np.roll(edges, -1, axis=0)
            turns = edges[:, 0] * following[:, 1] - edges[:, 1] * following[:, 0]
            assert np.all(turns > 0)
            piece = ObstacleSet.build([Primitive("segment", np.stack([a, b]), 0.1)], 1.0)
            for corner in poly:
                assert piece.distance(corner) >= 0.5 - 1e-9
