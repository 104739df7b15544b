"""The global route (issue 23): `apf_companion.route`, and its use by `simulate` and the service.

The route's properties are checked against the obstacles themselves (`segment_clearance`, exact)
and against the independent grid search of the campaign (`benchmarks/grid_reference.py`).
"""

from __future__ import annotations

import itertools
import json
import math
from dataclasses import replace
from pathlib import Path

import numpy as np
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from apf_companion import service
from apf_companion.config import parse_config
from apf_companion.daemon import settings_from_config
from apf_companion.geometry import FloatArray, ObstacleSet, Primitive
from apf_companion.route import aim, keep, plan_route, rasterise
from apf_companion.route.follow import BLOCKED_CHECK_S
from apf_companion.scenario import SCENARIO_DIR, load_scenario
from apf_companion.service import ServiceState, VehicleInput
from apf_companion.simulate import run
from benchmarks.grid_reference import grid_shortest_m

KEEP_OUT_M = 0.6


def wall(a: tuple[float, float], b: tuple[float, float], r: float = 0.1) -> Primitive:
    return Primitive("segment", np.array([a, b], dtype=np.float64), r)


def box(lo: float, hi: float, r: float = 0.1) -> Primitive:
    ring = [[lo, lo], [hi, lo], [hi, hi], [lo, hi], [lo, lo]]
    return Primitive("polyline", np.array(ring, dtype=np.float64), r)


def legs_clearance(points: FloatArray, world: ObstacleSet) -> float:
    return min(world.segment_clearance(a, b) for a, b in itertools.pairwise(points))


# A world of a few walls and discs in a 14 x 14 m square, start and goal clear of them.
_coord = st.floats(0.0, 14.0, allow_nan=False)
_wall = st.tuples(_coord, _coord, _coord, _coord).map(lambda c: wall(c[:2], c[2:]))
_disc = st.tuples(_coord, _coord, st.floats(0.2, 1.5)).map(
    lambda c: Primitive("sphere", np.array([[c[0], c[1]]]), c[2])
)
_world = st.lists(st.one_of(_wall, _wall, _disc), min_size=1, max_size=7)
_point = st.tuples(_coord, _coord).map(lambda c: np.array(c, dtype=np.float64))


class TestPlanRoute:
    @settings(max_examples=30, deadline=None, suppress_health_check=[HealthCheck.filter_too_much])
    @given(prims=_world, start=_point, goal=_point)
    def test_keeps_the_keep_out_is_no_shorter_than_the_line_and_is_found(
        self, prims: list[Primitive], start: FloatArray, goal: FloatArray
    ) -> None:
        """Any world: the route never passes within the keep-out of a known obstacle, is no
        shorter than the straight line, runs from the start to the goal, and is found whenever
        the independent grid search finds a way with a little more room."""
        world = ObstacleSet.build(prims, cell_size_m=1.0)
        clear_m = KEEP_OUT_M + 0.3
        if world.distance(start) < clear_m or world.distance(goal) < clear_m:
            return
        planned = plan_route(start, goal, world, KEEP_OUT_M)
        if planned.route is not None:
            pts = planned.route.points
            assert np.array_equal(pts[0], start) and np.array_equal(pts[-1], goal)
            assert legs_clearance(pts, world) >= KEEP_OUT_M
            assert planned.route.length_m >= float(np.linalg.norm(goal - start)) - 1e-9
            return
        # With 0.3 m more room, a way the reference finds: the route should have found it.
        reference = grid_shortest_m(start, goal, prims, KEEP_OUT_M + 0.3, cell_m=0.25)
        assert math.isinf(reference), (planned.reason, reference)

    def test_the_straight_line_needs_no_grid(self) -> None:
        """A clear line is the route: two points, no raster (cell 0)."""
        world = ObstacleSet.build([wall((5.0, 3.0), (5.0, 6.0))], cell_size_m=1.0)
        planned = plan_route(np.zeros(2), np.array([10.0, 0.0]), world, KEEP_OUT_M)
        assert planned.route is not None and planned.route.points.shape == (2, 2)
        assert planned.route.cell_m == 0.0

    def test_goes_round_a_wall_on_the_shorter_side(self) -> None:
        """A wall across the line, longer to the north: the route passes its southern end."""
        world = ObstacleSet.build([wall((5.0, -2.0), (5.0, 6.0))], cell_size_m=1.0)
        planned = plan_route(np.zeros(2), np.array([10.0, 0.0]), world, KEEP_OUT_M)
        assert planned.route is not None
        corners = planned.route.points[1:-1]
        assert len(corners) >= 1 and all(c[1] < -2.0 for c in corners)
        # Round the end at the keep-out (its 0.1 m radius and 0.6 m), within a cell or so.
        via_end = 2 * math.hypot(5.0, 2.0 + 0.1 + KEEP_OUT_M)
        assert via_end - 0.3 <= planned.route.length_m <= via_end + 0.3

    def test_an_enclosed_goal_is_said_so(self) -> None:
        """A goal inside a closed ring wall: no route, and the verdict is "enclosed"."""
        world = ObstacleSet.build([box(6.0, 10.0)], cell_size_m=1.0)
        planned = plan_route(np.zeros(2), np.array([8.0, 8.0]), world, KEEP_OUT_M)
        assert planned.route is None and planned.enclosed
        assert "enclosed" in str(planned.reason)

    def test_a_gap_narrower_than_the_vehicle_encloses_a_wider_one_does_not(self) -> None:
        """A ring with a door: 0.8 m between the walls' surfaces passes no 0.6 m keep-out;
        2.6 m does, through the door."""
        for door_m, through in ((0.8, False), (2.6, True)):
            half = door_m / 2 + 0.1
            ring = [[8.0 - half, 6.0], [6.0, 6.0], [6.0, 10.0], [10.0, 10.0], [10.0, 6.0],
                    [8.0 + half, 6.0]]  # fmt: skip
            world = ObstacleSet.build([Primitive("polyline", np.array(ring), 0.1)], cell_size_m=1.0)
            planned = plan_route(np.zeros(2), np.array([8.0, 8.0]), world, KEEP_OUT_M)
            assert (planned.route is not None) is through, (door_m, planned.reason)
            assert planned.enclosed is (not through)

    def test_in_3d_a_balloon_above_the_flight_does_not_block_a_mast_does(self) -> None:
        """At the flight's altitude band: a sphere 3 m above it leaves the straight way open (the
        line is blocked in plan only by the mast), a vertical mast through it is gone round."""
        start = np.array([0.0, 0.0, -5.0])
        goal = np.array([10.0, 0.0, -5.0])
        mast = Primitive("segment", np.array([[5.0, 0.0, 0.0], [5.0, 0.0, -12.0]]), 0.2)
        world = ObstacleSet.build([mast], cell_size_m=1.0)
        planned = plan_route(start, goal, world, KEEP_OUT_M)
        assert planned.route is not None and planned.route.points.shape[1] == 3
        assert planned.route.points.shape[0] >= 3
        assert np.allclose(planned.route.points[:, 2], -5.0)
        balloon = Primitive("sphere", np.array([[5.0, 0.0, -9.0]]), 1.0)
        raster = rasterise(
            [balloon], np.array([0.0, -3.0]), (50, 30), 0.2, KEEP_OUT_M, (-5.0, -5.0)
        )
        assert not raster.blocked.any()
        raster = rasterise(
            [balloon], np.array([0.0, -3.0]), (50, 30), 0.2, KEEP_OUT_M, (-9.0, -5.0)
        )
        assert raster.blocked.any()


class TestKeep:
    def test_a_new_wall_across_the_route_replans_at_once(self) -> None:
        """A map that blocks the rest of the route replans in the same call (once
        BLOCKED_CHECK_S has passed since the route was last looked at: a map of a moving
        sensor every tick is not checked every tick); one that leaves it clear is taken up
        only after the period."""
        first = ObstacleSet.build([wall((5.0, -2.0), (5.0, 6.0))], cell_size_m=1.0)
        start, goal = np.zeros(2), np.array([10.0, 0.0])
        keeper = keep(None, start, goal, first, KEEP_OUT_M, now=0.0)
        assert keeper.plans == 1 and keeper.route is not None
        far = ObstacleSet.build([*first.primitives, wall((0.0, 9.0), (3.0, 9.0))], cell_size_m=1.0)
        soon = keep(keeper, start, goal, far, KEEP_OUT_M, now=0.1)
        assert soon is keeper  # planned moments ago: this map waits, not marked checked
        same = keep(keeper, start, goal, far, KEEP_OUT_M, now=0.3)
        assert same.plans == 1 and same.checked_on is far and same.checked_at == 0.3
        later = keep(same, start, goal, far, KEEP_OUT_M, now=1.5)
        assert later.plans == 1  # the map has not changed since it was found clear
        blocking = ObstacleSet.build(
            [*first.primitives, wall((5.0, -8.0), (5.0, -1.0))], cell_size_m=1.0
        )
        waiting = keep(same, start, goal, blocking, KEEP_OUT_M, now=0.3 + BLOCKED_CHECK_S / 2)
        assert waiting is same  # looked at moments ago
        replanned = keep(same, start, goal, blocking, KEEP_OUT_M, now=0.3 + BLOCKED_CHECK_S)
        assert replanned.plans == 2 and replanned.route is not None
        assert all(c[1] > 6.0 for c in replanned.route.points[1:-1])

    def test_aim_moves_to_the_next_corner_once_in_sight(self) -> None:
        """The sub-goal is the corner until the next one is in sight, then that one; the last
        is the goal itself."""
        world = ObstacleSet.build([wall((5.0, -2.0), (5.0, 6.0))], cell_size_m=1.0)
        goal = np.array([10.0, 0.0])
        keeper = keep(None, np.zeros(2), goal, world, KEEP_OUT_M, now=0.0)
        assert keeper.route is not None
        corner = keeper.route.points[1]
        point, keeper = aim(keeper, np.zeros(2), world, KEEP_OUT_M, 0.2)
        assert np.array_equal(point, corner)
        point, _ = aim(keeper, np.array([6.0, -3.5]), world, KEEP_OUT_M, 0.2)
        assert point is goal or np.array_equal(point, keeper.route.points[2])

    def test_the_sub_goal_slides_ahead_on_a_long_leg_and_renews_the_apf(self) -> None:
        """With ``ahead_m`` the sub-goal is that far beyond the walker's foot on the leg (at most
        the corner); a slide of a metre renews the APF's memory, a stuck walker renews nothing."""
        world = ObstacleSet.build([wall((10.0, -2.0), (10.0, 9.0))], cell_size_m=1.0)
        goal = np.array([20.0, 0.0])
        keeper = keep(None, np.zeros(2), goal, world, KEEP_OUT_M, now=0.0)
        assert keeper.route is not None
        a, b = keeper.route.points[0], keeper.route.points[1]
        unit = (b - a) / np.linalg.norm(b - a)
        point, keeper = aim(keeper, a, world, KEEP_OUT_M, 0.1, ahead_m=2.0)
        assert np.allclose(point, a + 2.0 * unit)
        renewals = keeper.renewals
        _, still = aim(keeper, a + 0.5 * unit, world, KEEP_OUT_M, 0.1, ahead_m=2.0)
        assert still.renewals == renewals
        point, moved = aim(keeper, a + 1.5 * unit, world, KEEP_OUT_M, 0.1, ahead_m=2.0)
        assert moved.renewals == renewals + 1 and np.allclose(point, a + 3.5 * unit)


def office() -> tuple[Path, float]:
    path = SCENARIO_DIR / "route-office.yaml"
    scenario = load_scenario(path)
    shortest = grid_shortest_m(
        scenario.start, scenario.goal, scenario.obstacles, scenario.robot_radius
    )
    return path, shortest


class TestSimulate:
    def test_the_office_reaches_within_1_4_of_the_shortest(self) -> None:
        """The issue's office: with the route, reached with no collision within 1.4x the
        independent grid search's shortest (105 m, 5.7x, without it)."""
        path, shortest = office()
        scenario = load_scenario(path)
        routed = run(scenario)
        assert routed.reached and not routed.collided
        assert routed.path_length <= 1.4 * shortest
        assert routed.route is not None and routed.route_length_m is not None
        assert routed.summary()["route"]["length_m"] == routed.route_length_m
        plain = run(replace(scenario, planner=replace(scenario.planner, route=False)))
        assert plain.route is None and plain.summary()["route"] is None
        assert plain.path_length > 3.0 * shortest

    def test_an_enclosed_goal_takes_no_step(self) -> None:
        """simulate with the goal in a closed room: status "enclosed", no step, not reached."""
        scenario = load_scenario(SCENARIO_DIR / "route-office.yaml")
        closed = replace(scenario, obstacles=(box(15.0, 18.0),), goal=np.array([16.5, 16.5]))
        result = run(closed)
        assert result.status == "enclosed" and result.steps == 0 and not result.reached
        assert "enclosed" in result.summary()["route"]["note"]


# The daemon's settings at the route suite's vehicle: radius 0.3, margin 0.3, at 3 m altitude.
SETTINGS = settings_from_config(
    parse_config(
        {
            "vehicle": {"radius_m": 0.3},
            "control": {"safety_margin_m": 0.3},
            "planner": {"g0": 1.5},
            "mission": {"takeoff_altitude_m": 3.0},
        }
    )
)
ALT = -3.0


def _at(x: FloatArray) -> VehicleInput:
    return VehicleInput(0.1, x, np.zeros(3), 0.05, 0.0, True, True)


class TestService:
    def _mission(self, world: ObstacleSet, goal: FloatArray) -> ServiceState:
        state, error = service.set_waypoints(ServiceState(), (goal,), world, SETTINGS.keep_out_m)
        assert error is None
        return state

    def test_the_carrot_walks_to_the_routes_corner(self) -> None:
        """Behind a wall longer to the north, the setpoint heads south-east to the route's
        corner (the APF alone heads straight at the wall), and the state keeps the route."""
        world = ObstacleSet.build([wall((5.0, -2.0), (5.0, 8.0))], cell_size_m=1.0)
        x = np.array([0.0, 0.0, ALT])
        goal = np.array([10.0, 0.0, ALT])
        decision, state = service.tick(
            _at(x), world, None, self._mission(world, goal), SETTINGS, 7.0
        )
        assert decision.state == "navigating" and decision.velocity is not None
        assert state.route is not None and state.route.planned_at == 7.0
        assert decision.velocity[1] < -0.2 * float(np.linalg.norm(decision.velocity))
        off = replace(SETTINGS, planner=replace(SETTINGS.planner, route=False))
        decision, state = service.tick(_at(x), world, None, self._mission(world, goal), off, 7.0)
        assert state.route is None
        assert decision.velocity is not None and abs(decision.velocity[1]) < 0.2 * float(
            np.linalg.norm(decision.velocity)
        )

    def test_an_enclosed_goal_holds_and_says_so(self) -> None:
        """A goal in a closed room: the first tick holds (no motion), the reason says the goal
        is unreachable; the vehicle never circles."""
        world = ObstacleSet.build([box(6.0, 10.0)], cell_size_m=1.0)
        x = np.array([0.0, 0.0, ALT])
        goal = np.array([8.0, 8.0, ALT])
        state = self._mission(world, goal)
        for t in range(20):
            decision, state = service.tick(_at(x), world, None, state, SETTINGS, 0.05 * t)
            assert decision.state == "holding" and decision.velocity is None
            assert "goal unreachable" in str(decision.reason)
            assert "enclosed" in str(decision.reason)


class TestStatus:
    def test_the_status_carries_the_route_while_it_is_on(self) -> None:
        """`route: {"length_m", "waypoints", "age_s"}` in the status while a route to the
        decision's goal is in force (age on the clock the tick was given); null with it off."""
        from apf_companion.codec.messages import encode_status
        from apf_companion.daemon import Daemon
        from apf_companion.links.systemd import SystemdNotifier
        from tests.unit.test_daemon_pure import FakeClock, config, flying

        world = ObstacleSet.build([wall((5.0, -2.0), (5.0, 8.0))], cell_size_m=1.0)
        x = np.array([1.0, 2.0, -5.0])
        goal = np.array([10.0, 0.0, -5.0])
        clock = FakeClock(monotonic=100.0)
        daemon = Daemon(config(), clock=clock, notifier=SystemdNotifier(environ={}))
        state, error = service.set_waypoints(ServiceState(), (goal,), world, SETTINGS.keep_out_m)
        assert error is None
        decision, daemon.state = service.tick(_at(x), world, None, state, SETTINGS, 97.5)
        snapshot = daemon.fusion.snapshot(1_765_500_000.0)
        status = daemon.status(flying(), decision, snapshot, 1_765_500_000.0)
        route = status["route"]
        assert daemon.state.route is not None and daemon.state.route.route is not None
        assert route["length_m"] == daemon.state.route.route.length_m
        assert route["waypoints"] == daemon.state.route.route.points.tolist()
        assert route["waypoints"][0] == x.tolist() and route["waypoints"][-1] == goal.tolist()
        assert math.isclose(route["age_s"], 2.5)
        assert json.loads(encode_status(status))["route"]["age_s"] == route["age_s"]
        off = replace(SETTINGS, planner=replace(SETTINGS.planner, route=False))
        decision, daemon.state = service.tick(_at(x), world, None, state, off, 97.5)
        assert daemon.status(flying(), decision, snapshot, 1_765_500_000.0)["route"] is None


class TestPlot:
    def test_the_path_view_draws_the_route_beside_the_flown_path(self) -> None:
        """`simulate --plot`: the path view has the route's corners as a line of its own."""
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt

        from apf_companion.plots import _draw_path

        scenario = load_scenario(SCENARIO_DIR / "route-office.yaml")
        result = run(scenario)
        assert result.route is not None
        fig, ax = plt.subplots()
        try:
            _draw_path(ax, scenario, result)
            lines = {line.get_label(): line for line in ax.get_lines()}
            route = next(line for label, line in lines.items() if label.startswith("route"))
            assert np.allclose(np.asarray(route.get_xydata()), result.route[:, :2])
            assert "path" in lines
        finally:
            plt.close(fig)


class TestKey:
    def test_planner_route_is_a_key_of_the_config_and_of_scenario_files(self) -> None:
        """``planner.route`` (default true) in the daemon's config and scenario files; a value
        that is not a bool is refused with its key path."""
        import pytest

        from apf_companion.config import ConfigErrors
        from apf_companion.errors import ScenarioError
        from apf_companion.scenario import parse_scenario

        assert parse_config({"vehicle": {}}).planner.route is True
        assert parse_config({"planner": {"route": False}}).planner.route is False
        with pytest.raises(ConfigErrors, match=r"planner\.route"):
            parse_config({"planner": {"route": "yes"}})
        doc = {"start": [0, 0], "goal": [1, 0], "planner": {"route": False}}
        assert parse_scenario(doc, Path(".")).planner.route is False
        with pytest.raises(ScenarioError, match=r"planner\.route"):
            parse_scenario({**doc, "planner": {"route": 1}}, Path("."))
