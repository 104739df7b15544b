"""The route keeps inside the configured geofence (issue 23): the raster blocks the cells
outside it, every leg stays inside its polygon, a goal only reachable from outside it is
enclosed, and the service's tick flies the fenced route rather than holding at the fence."""

from __future__ import annotations

import itertools
from dataclasses import replace

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from apf_companion import service
from apf_companion.geometry import FloatArray, ObstacleSet
from apf_companion.route import plan_route, rasterise
from apf_companion.route.raster import fence_clear, inside_fence
from apf_companion.service import Geofence, ServiceState
from tests.unit.test_route import ALT, KEEP_OUT_M, SETTINGS, _at, wall

# An L: 0..12 along x for y in 0..4, and 0..4 along x for y up to 12; its inner corner (4, 4).
L_FENCE = np.array([[0.0, 0.0], [12.0, 0.0], [12.0, 4.0], [4.0, 4.0], [4.0, 12.0], [0.0, 12.0]])
EMPTY = ObstacleSet.build([], cell_size_m=1.0)


def _inside_all(points: FloatArray, fence: FloatArray) -> bool:
    return all(fence_clear(a, b, fence) for a, b in itertools.pairwise(points))


class TestRaster:
    def test_every_cell_outside_the_fence_is_blocked(self) -> None:
        """No obstacle: the blocked cells are those whose centre is outside the fence (or
        within the margin of its edges), and no cell whose centre is well inside."""
        origin = np.array([-2.0, -2.0])
        raster = rasterise([], origin, (80, 80), 0.2, 0.5, None, L_FENCE, 0.2)
        ii, jj = np.meshgrid(np.arange(80), np.arange(80), indexing="ij")
        centres = origin + (np.stack([ii.ravel(), jj.ravel()], axis=1) + 0.5) * 0.2
        outside = ~inside_fence(centres, L_FENCE)
        assert bool(raster.blocked.ravel()[outside].all())
        assert np.count_nonzero(raster.blocked.ravel()[~outside]) < np.count_nonzero(~outside)
        assert not rasterise([], origin, (80, 80), 0.2, 0.5).blocked.any()


class TestPlan:
    def test_the_route_goes_round_the_fences_inner_corner(self) -> None:
        """From one arm of the L to the other: the straight line leaves the fence, so the
        route bends at the inner corner and every leg stays inside; without the fence, the
        line."""
        start, goal = np.array([10.0, 2.0]), np.array([2.0, 10.0])
        fenced = plan_route(start, goal, EMPTY, KEEP_OUT_M, 0.2, fence=L_FENCE)
        assert fenced.route is not None and fenced.route.points.shape[0] >= 3
        assert _inside_all(fenced.route.points, L_FENCE)
        assert fenced.route.length_m > float(np.linalg.norm(goal - start)) + 1.0
        free = plan_route(start, goal, EMPTY, KEEP_OUT_M, 0.2)
        assert free.route is not None and free.route.points.shape[0] == 2

    def test_a_goal_reached_only_from_outside_the_fence_is_enclosed(self) -> None:
        """A wall across the L's corner arm, from the outer edge to beyond the inner corner:
        the way round it lies outside the fence, so the goal is enclosed (and not without the
        fence); a goal outside the fence has no route."""
        world = ObstacleSet.build([wall((6.0, -3.0), (6.0, 4.5))], cell_size_m=1.0)
        start, goal = np.array([10.0, 2.0]), np.array([2.0, 10.0])
        fenced = plan_route(start, goal, world, KEEP_OUT_M, 0.2, fence=L_FENCE)
        assert fenced.route is None and fenced.enclosed, fenced.reason
        assert "geofence" in str(fenced.reason)
        assert plan_route(start, goal, world, KEEP_OUT_M, 0.2).route is not None
        outside = plan_route(start, np.array([10.0, 10.0]), EMPTY, KEEP_OUT_M, 0.2, fence=L_FENCE)
        assert outside.route is None and not outside.enclosed
        assert outside.reason == "the goal lies outside the geofence"

    @settings(max_examples=25, deadline=None)
    @given(
        st.lists(
            st.tuples(st.floats(0.0, 12.0), st.floats(0.0, 12.0), st.floats(0.0, 12.0),
                      st.floats(0.0, 12.0)),
            max_size=3,
        ),
        st.tuples(st.floats(0.5, 11.5), st.floats(0.5, 3.5)),
        st.tuples(st.floats(0.5, 3.5), st.floats(0.5, 11.5)),
    )  # fmt: skip
    def test_no_leg_of_any_route_leaves_the_fence(
        self,
        walls: list[tuple[float, float, float, float]],
        start_xy: tuple[float, float],
        goal_xy: tuple[float, float],
    ) -> None:
        """Any walls in the L, any start in one arm and goal in the other: a route found keeps
        every leg inside the fence and the keep-out from every wall."""
        world = ObstacleSet.build([wall(w[:2], w[2:]) for w in walls], cell_size_m=1.0)
        start, goal = np.array(start_xy), np.array(goal_xy)
        if world.distance(start) < KEEP_OUT_M + 0.3 or world.distance(goal) < KEEP_OUT_M + 0.3:
            return
        planned = plan_route(start, goal, world, KEEP_OUT_M, 0.2, 1.5, L_FENCE)
        if planned.route is None:
            return
        pts = planned.route.points
        assert _inside_all(pts, L_FENCE)
        assert all(world.segment_clear(a, b, KEEP_OUT_M) for a, b in itertools.pairwise(pts))


class TestService:
    def test_the_tick_flies_round_the_fences_corner_instead_of_holding_at_it(self) -> None:
        """The service with the L as its geofence: the route bends at the inner corner and
        the vehicle navigates, every route leg inside (the APF alone would head across the
        corner outside the fence and hold there)."""
        fenced = replace(SETTINGS, geofence=Geofence(L_FENCE))
        start = np.array([10.0, 2.0, ALT])
        goal = np.array([2.0, 10.0, ALT])
        state, error = service.set_waypoints(ServiceState(), (goal,), EMPTY, SETTINGS.keep_out_m)
        assert error is None
        for k in range(3):
            decision, state = service.tick(_at(start), EMPTY, None, state, fenced, 0.05 * k)
            assert decision.state == "navigating", decision.reason
        assert state.route is not None and state.route.route is not None
        assert _inside_all(state.route.route.points, L_FENCE)
        assert decision.setpoint is not None and fenced.geofence is not None
        assert fenced.geofence.violation(decision.setpoint) is None
