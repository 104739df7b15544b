"""The planner: forces against the potentials, the step rule's safety, stalls and the escape."""

from __future__ import annotations

import itertools
import subprocess
import sys
from dataclasses import replace

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from apf_companion.geometry import ObstacleSet, Primitive
from apf_companion.planner import (
    PAPER_STALL_WINDOW_STEPS,
    PlannerKind,
    PlannerParams,
    PlannerState,
    StepResult,
    attraction,
    evaluate_field,
    field_at,
    plan_step,
)

coordinate = st.floats(-5.0, 5.0, allow_nan=False)


def point_field(
    position: np.ndarray, goal: np.ndarray, points: np.ndarray, params: PlannerParams
) -> tuple[np.ndarray, float]:
    """Total force and potential with point obstacles, nearest data computed here."""
    offsets = position - points
    distances = np.linalg.norm(offsets, axis=1)
    normals = offsets / distances[:, None]
    fld = evaluate_field(position, goal, distances, normals, params)
    return fld.force, fld.u_att + fld.u_rep


def walk(
    start: np.ndarray,
    goal: np.ndarray,
    world: ObstacleSet,
    params: PlannerParams,
    max_steps: int = 2000,
) -> tuple[list[np.ndarray], list[StepResult]]:
    """Positions visited and step results, until the goal, a stall or a block."""
    position, state = start, PlannerState.initial()
    positions, results = [start], []
    for _ in range(max_steps):
        result = plan_step(position, goal, world, params, state)
        results.append(result)
        if result.status in ("stalled", "blocked"):
            break
        if result.status == "reached" and np.array_equal(result.setpoint, position):
            break
        position, state = result.setpoint, result.state
        positions.append(position)
    return positions, results


class TestForces:
    @given(
        x=st.tuples(coordinate, coordinate, coordinate),
        goal=st.tuples(coordinate, coordinate, coordinate),
        k_s=st.floats(0.1, 10.0),
    )
    def test_attraction_points_to_goal_with_k_s_rho_g(
        self, x: tuple[float, ...], goal: tuple[float, ...], k_s: float
    ) -> None:
        """F_att = k_s rho_g e_RG: towards the goal, magnitude k_s times the distance."""
        position, target = np.array(x), np.array(goal)
        force, energy = attraction(position, target, k_s)
        rho_g = float(np.linalg.norm(target - position))
        assert np.linalg.norm(force) == pytest.approx(k_s * rho_g, rel=1e-9, abs=1e-12)
        assert float(force @ (target - position)) >= 0.0
        assert energy == pytest.approx(0.5 * k_s * rho_g**2, rel=1e-9, abs=1e-12)

    @given(
        kind=st.sampled_from(["apf", "modified"]),
        beyond=st.floats(1.0, 10.0),
        angle=st.floats(0.0, 2 * np.pi),
    )
    def test_repulsion_is_zero_at_and_beyond_g0(
        self, kind: PlannerKind, beyond: float, angle: float
    ) -> None:
        """An obstacle at g0 or farther exerts no force and stores no energy."""
        params = PlannerParams(kind=kind, g0=0.5)
        position, goal = np.zeros(2), np.array([3.0, 1.0])
        normals = np.array([[np.cos(angle), np.sin(angle)]])
        fld = evaluate_field(position, goal, np.array([beyond * params.g0]), normals, params)
        assert not fld.f_rep.any()
        assert fld.u_rep == 0.0

    @given(fraction=st.floats(0.01, 0.99), angle=st.floats(0.0, 2 * np.pi))
    def test_classic_repulsion_points_away_from_the_obstacle(
        self, fraction: float, angle: float
    ) -> None:
        """Classic: F_rep is along e_OR (obstacle -> robot) with a positive magnitude."""
        params = PlannerParams(kind="apf", g0=1.0)
        normal = np.array([np.cos(angle), np.sin(angle)])
        fld = evaluate_field(
            np.zeros(2), np.array([4.0, 4.0]), np.array([fraction]), normal[None, :], params
        )
        magnitude = float(fld.f_rep @ normal)
        assert magnitude > 0.0
        assert np.allclose(fld.f_rep, magnitude * normal)

    @given(fraction=st.floats(0.01, 0.99), angle=st.floats(-np.pi / 2, np.pi / 2))
    def test_modified_repulsion_pushes_away_when_the_goal_is_not_behind_the_obstacle(
        self, fraction: float, angle: float
    ) -> None:
        """Modified: with the goal on the robot's side (e_RG . e_OR >= 0), F_rep . e_OR > 0."""
        params = PlannerParams(kind="modified", g0=1.0)
        normal = np.array([1.0, 0.0])
        goal = 3.0 * np.array([np.cos(angle), np.sin(angle)])
        fld = evaluate_field(np.zeros(2), goal, np.array([fraction]), normal[None, :], params)
        assert float(fld.f_rep @ normal) > 0.0

    @given(x=st.tuples(coordinate, coordinate), fraction=st.floats(0.05, 0.95))
    def test_modified_with_m_zero_is_the_classic_field(
        self, x: tuple[float, float], fraction: float
    ) -> None:
        """m = 0 removes the regulative factor: the modified field equals the classic one."""
        position = np.array(x)
        goal = position + np.array([2.0, -1.0])
        normal = np.array([[0.6, 0.8]])
        distances = np.array([fraction])
        classic = evaluate_field(position, goal, distances, normal, PlannerParams(kind="apf", m=0))
        modified = evaluate_field(
            position, goal, distances, normal, PlannerParams(kind="modified", m=0)
        )
        assert np.allclose(classic.f_rep, modified.f_rep)
        assert classic.u_rep == pytest.approx(modified.u_rep)

    def test_planner_imports_neither_pymavlink_nor_zenoh(self) -> None:
        """The pure modules load without the I/O libraries."""
        code = (
            "import sys, apf_companion.planner, apf_companion.scenario, apf_companion.simulate\n"
            "bad = [m for m in sys.modules if m.split('.')[0] in ('pymavlink', 'zenoh')]\n"
            "assert not bad, bad\n"
        )
        subprocess.run([sys.executable, "-c", code], check=True)


ROBOT_RADII_M = (0.0, 0.3, 1.0, 2.0)


def keep_out_world(kind: str, surface_m: float) -> tuple[ObstacleSet, np.ndarray, np.ndarray]:
    """One obstacle (a point, a sphere or a wall segment) and a position ``surface_m`` from its
    surface, with the outward normal there: e_OR. The goal is set by the caller."""
    if kind == "point":
        prim = Primitive("point", np.array([[1.0, -0.5]]))
        normal = np.array([0.6, 0.8])
        return ObstacleSet.build([prim]), np.array([1.0, -0.5]) + surface_m * normal, normal
    if kind == "sphere":
        prim = Primitive("sphere", np.array([[-2.0, 1.0]]), 0.7)
        normal = np.array([-0.8, 0.6])
        position = np.array([-2.0, 1.0]) + (0.7 + surface_m) * normal
        return ObstacleSet.build([prim]), position, normal
    prim = Primitive("segment", np.array([[0.0, -20.0], [0.0, 20.0]]))
    return ObstacleSet.build([prim]), np.array([surface_m, 0.4]), np.array([1.0, 0.0])


class TestFieldBeyondTheKeepOut:
    """The field acts on the clearance beyond the keep-out, rho = surface distance - robot
    radius (configuration-space obstacles), so g0 means the same for every vehicle size."""

    @settings(max_examples=200, deadline=None)
    @given(
        kind=st.sampled_from(["apf", "modified"]),
        radius=st.sampled_from(ROBOT_RADII_M),
        shape=st.sampled_from(["point", "sphere", "segment"]),
        g0=st.floats(0.2, 3.0),
        fraction=st.floats(0.01, 0.99),
    )
    def test_repulsion_acts_within_g0_of_the_keep_out_at_every_robot_radius(
        self, kind: PlannerKind, radius: float, shape: str, g0: float, fraction: float
    ) -> None:
        """0 < rho < g0 beyond the keep-out: the planner's own step (its query and field) and
        field_at both report a repulsion and a repulsive energy, pushing away from the obstacle
        (the goal lies on the robot's side of it)."""
        world, position, normal = keep_out_world(shape, radius + fraction * g0)
        goal = position + 3.0 * normal + np.array([-normal[1], normal[0]])
        params = PlannerParams(kind=kind, g0=g0, step=0.1, robot_radius_m=radius)
        result = plan_step(position, goal, world, params, PlannerState.initial())
        assert result.u_rep > 0.0
        assert float(result.f_rep @ normal) > 0.0
        fld = field_at(position, goal, world, params)
        assert fld.u_rep == pytest.approx(result.u_rep)
        assert np.allclose(fld.f_rep, result.f_rep)

    @settings(max_examples=200, deadline=None)
    @given(
        kind=st.sampled_from(["apf", "modified"]),
        radius=st.sampled_from(ROBOT_RADII_M),
        shape=st.sampled_from(["point", "sphere", "segment"]),
        g0=st.floats(0.2, 3.0),
        beyond=st.floats(1.0 + 1e-6, 4.0),
    )
    def test_repulsion_is_zero_farther_than_g0_beyond_the_keep_out(
        self, kind: PlannerKind, radius: float, shape: str, g0: float, beyond: float
    ) -> None:
        """rho > g0: no repulsive force and no repulsive energy, whatever the robot radius."""
        world, position, normal = keep_out_world(shape, radius + beyond * g0)
        goal = position + 3.0 * normal + np.array([-normal[1], normal[0]])
        params = PlannerParams(kind=kind, g0=g0, step=0.1, robot_radius_m=radius)
        result = plan_step(position, goal, world, params, PlannerState.initial())
        assert not result.f_rep.any()
        assert result.u_rep == 0.0
        fld = field_at(position, goal, world, params)
        assert not fld.f_rep.any() and fld.u_rep == 0.0
        # The field itself, not only the query radius that keeps such a primitive out of it.
        distance = np.array([radius + beyond * g0])
        fld = evaluate_field(position, goal, distance, normal[None, :], params)
        assert not fld.f_rep.any() and fld.u_rep == 0.0

    @settings(max_examples=150, deadline=None)
    @given(
        kind=st.sampled_from(["apf", "modified"]),
        radius=st.sampled_from(ROBOT_RADII_M),
        m=st.sampled_from([0.5, 1.0, 2.0, 3.0]),
        g0=st.floats(0.2, 3.0),
        x=st.tuples(coordinate, coordinate),
        goal=st.tuples(coordinate, coordinate),
        fractions=st.lists(st.floats(0.1, 0.9), min_size=1, max_size=4),
        angles=st.lists(st.floats(0.0, 2 * np.pi), min_size=4, max_size=4),
    )
    def test_force_is_minus_gradient_of_the_potential_on_the_shifted_rho(
        self,
        kind: PlannerKind,
        radius: float,
        m: float,
        g0: float,
        x: tuple[float, float],
        goal: tuple[float, float],
        fractions: list[float],
        angles: list[float],
    ) -> None:
        """F_att + F_rep from evaluate_field equals minus the central finite-difference gradient
        of U = 1/2 k_s rho_g^2 + sum 1/2 z (1/rho - 1/g0)^2 rho_g^m (m = 0 classic), computed
        here with rho = |x - p| - robot radius for point obstacles p, and minus that of the
        field's own U_att + U_rep: the potential it reports is the one its force descends."""
        position, target = np.array(x), np.array(goal)
        if np.linalg.norm(target - position) < 0.3:
            target = position + np.array([0.3, 0.4])
        points = np.array(
            [
                position - (radius + f * g0) * np.array([np.cos(a), np.sin(a)])
                for f, a in zip(fractions, angles, strict=False)
            ]
        )
        k_s, z = 1.1, 0.7
        exponent = m if kind == "modified" else 0.0

        def potential(p: np.ndarray) -> float:
            rho = np.linalg.norm(p - points, axis=1) - radius
            excess = np.where(rho < g0, 1.0 / rho - 1.0 / g0, 0.0)
            rho_g = float(np.linalg.norm(target - p))
            return 0.5 * k_s * rho_g**2 + 0.5 * z * float(excess @ excess) * rho_g**exponent

        params = PlannerParams(kind=kind, k_s=k_s, z=z, g0=g0, m=m, robot_radius_m=radius)
        force, _ = point_field(position, target, points, params)
        h = 1e-6 * g0
        gradient = np.zeros(2)
        own = np.zeros(2)
        for axis in range(2):
            shift = np.zeros(2)
            shift[axis] = h
            gradient[axis] = (potential(position + shift) - potential(position - shift)) / (2 * h)
            _, u_plus = point_field(position + shift, target, points, params)
            _, u_minus = point_field(position - shift, target, points, params)
            own[axis] = (u_plus - u_minus) / (2 * h)
        scale = max(1.0, float(np.linalg.norm(force)))
        assert np.linalg.norm(force + gradient) <= 1e-5 * scale
        assert np.linalg.norm(force + own) <= 1e-5 * scale


def disc_or_segment_distance(
    point: np.ndarray, shapes: list[tuple[str, np.ndarray, float]]
) -> float:
    """Surface distance to discs (centre, r) and segments (a, b as rows), computed here."""
    best = np.inf
    for kind, data, radius in shapes:
        if kind == "disc":
            best = min(best, float(np.linalg.norm(point - data)) - radius)
        else:
            a, b = data
            t = float(np.clip((point - a) @ (b - a) / ((b - a) @ (b - a)), 0.0, 1.0))
            best = min(best, float(np.linalg.norm(point - (a + t * (b - a)))))
    return best


class TestStepRule:
    def test_free_space_walks_straight_and_lands_on_the_goal(self) -> None:
        """Without obstacles: ceil(d / L) steps of length L on the line, the last onto the goal."""
        world = ObstacleSet.build([], cell_size_m=1.0)
        start, goal = np.array([0.0, 0.0]), np.array([3.0, 4.0])
        positions, results = walk(start, goal, world, PlannerParams(step=0.3))
        assert np.array_equal(positions[-1], goal)
        assert len(positions) - 1 == int(np.ceil(5.0 / 0.3))
        lengths = np.linalg.norm(np.diff(np.array(positions), axis=0), axis=1)
        assert np.allclose(lengths[:-1], 0.3)
        assert results[-1].status == "reached"

    def test_at_the_goal_it_stays_without_chatter(self) -> None:
        """Once on the goal, every further step keeps the setpoint on the goal, status reached."""
        world = ObstacleSet.build([Primitive("point", np.array([[1.05, 0.0]]))], cell_size_m=1.0)
        goal = np.array([1.0, 0.0])
        state = PlannerState.initial()
        for _ in range(5):
            result = plan_step(goal, goal, world, PlannerParams(), state)
            assert result.status == "reached"
            assert np.array_equal(result.setpoint, goal)
            state = result.state

    def test_same_inputs_give_the_same_step(self) -> None:
        """plan_step is a pure function: repeated calls with equal inputs agree exactly."""
        world = ObstacleSet.build([Primitive("segment", np.array([[2.0, -1.0], [2.0, 1.0]]))])
        x, goal = np.array([1.2, 0.1]), np.array([4.0, 0.0])
        first = plan_step(x, goal, world, PlannerParams(), PlannerState.initial())
        second = plan_step(x, goal, world, PlannerParams(), PlannerState.initial())
        assert np.array_equal(first.setpoint, second.setpoint)
        assert first.state == second.state

    def test_a_step_never_jumps_a_thin_wall(self) -> None:
        """A step longer than the wall's distance ends on the near side, not through it."""
        wall = Primitive("segment", np.array([[0.5, -5.0], [0.5, 5.0]]))
        world = ObstacleSet.build([wall], cell_size_m=0.1)
        params = PlannerParams(g0=0.1, step=1.0, z=1e-9)
        result = plan_step(np.zeros(2), np.array([3.0, 0.0]), world, params, PlannerState.initial())
        assert result.setpoint[0] < 0.5

    @pytest.mark.parametrize("kind", ["apf", "modified"])
    def test_steps_along_the_goal_line_where_it_is_free(self, kind: PlannerKind) -> None:
        """An obstacle beside the line repels, yet the line to the goal is free: the step goes
        straight at the goal (the shortcut) with the escape on, along the force with it off."""
        world = ObstacleSet.build([Primitive("sphere", np.array([[1.5, 1.2]]), 0.3)])
        x, goal = np.zeros(2), np.array([8.0, 0.0])
        on = PlannerParams(kind=kind, g0=2.0, step=0.2, robot_radius_m=0.3)
        result = plan_step(x, goal, world, on, PlannerState.initial())
        assert np.any(result.f_rep)
        assert np.allclose(result.heading, [1.0, 0.0])
        off = replace(on, escape=False)
        plain = plan_step(x, goal, world, off, PlannerState.initial())
        force = plain.f_att + plain.f_rep
        assert np.allclose(plain.heading, force / np.linalg.norm(force))
        assert plain.heading[1] < -1e-3

    @pytest.mark.parametrize("seed", range(12))
    @pytest.mark.parametrize("kind", ["apf", "modified"])
    def test_no_step_comes_closer_than_robot_radius_in_random_fields(
        self, seed: int, kind: PlannerKind
    ) -> None:
        """Seeded random discs and segments: every point of every step keeps robot_radius."""
        rng = np.random.default_rng(seed)
        shapes: list[tuple[str, np.ndarray, float]] = []
        primitives = []
        start, goal = np.array([0.0, 0.0]), np.array([10.0, rng.uniform(-2, 2)])
        while len(shapes) < 14:
            centre = rng.uniform([1.0, -4.0], [9.0, 4.0])
            if rng.random() < 0.5:
                radius = float(rng.uniform(0.1, 0.8))
                shape: tuple[str, np.ndarray, float] = ("disc", centre, radius)
                primitive = Primitive("sphere", centre[None, :], radius)
            else:
                ends = np.array([centre, centre + rng.uniform(-2.0, 2.0, size=2)])
                shape, primitive = ("segment", ends, 0.0), Primitive("segment", ends)
            if min(disc_or_segment_distance(p, [shape]) for p in (start, goal)) > 0.6:
                shapes.append(shape)
                primitives.append(primitive)
        robot_radius = 0.15
        params = PlannerParams(kind=kind, g0=1.0, step=0.2, robot_radius_m=robot_radius)
        world = ObstacleSet.build(primitives, cell_size_m=1.0)
        positions, _ = walk(start, goal, world, params, max_steps=600)
        samples = np.linspace(0.0, 1.0, 41)
        for a, b in itertools.pairwise(positions):
            for t in samples:
                assert disc_or_segment_distance(a + t * (b - a), shapes) > robot_radius - 1e-9


class TestStallAndEscape:
    wall = Primitive("segment", np.array([[5.0, -3.0], [5.0, 3.0]]))
    start, goal = np.array([0.0, 0.0]), np.array([10.0, 0.0])

    def test_escape_off_stalls_in_front_of_a_symmetric_wall(self) -> None:
        """A wall across the line traps the plain walker: status stalled, one stuck event."""
        world = ObstacleSet.build([self.wall])
        params = PlannerParams(escape=False, robot_radius_m=0.2)
        positions, results = walk(self.start, self.goal, world, params)
        assert results[-1].status == "stalled"
        assert results[-1].state.stuck_events == 1
        assert positions[-1][0] < 5.0

    def test_stalled_planner_holds_its_position(self) -> None:
        """Once stalled (escape off), further steps hold the position and count no new event."""
        world = ObstacleSet.build([self.wall])
        params = PlannerParams(escape=False, robot_radius_m=0.2)
        positions, results = walk(self.start, self.goal, world, params)
        again = plan_step(positions[-1], self.goal, world, params, results[-1].state)
        assert again.status == "stalled"
        assert np.array_equal(again.setpoint, positions[-1])
        assert again.state.stuck_events == 1

    def test_escape_on_gets_round_the_wall_to_the_goal(self) -> None:
        """The same trap with the escape on: escaping, then reached, never touching the wall."""
        world = ObstacleSet.build([self.wall])
        params = PlannerParams(escape=True, robot_radius_m=0.2)
        positions, results = walk(self.start, self.goal, world, params)
        assert "escaping" in {r.status for r in results}
        assert np.array_equal(positions[-1], self.goal)
        for a, b in itertools.pairwise(positions):
            assert world.segment_clearance(a, b) > 0.2

    def test_escape_goes_round_the_nearer_end_of_a_wall(self) -> None:
        """A wall across the line, with a short end on one side and a long one on the other (the
        field stalls on the line, where the local tangent is a tie): the escape
        follows it round the short end, the side the look-ahead finds shorter."""
        wall = Primitive("segment", np.array([[5.0, 1.2], [5.0, -6.0]]))
        world = ObstacleSet.build([wall], cell_size_m=1.0)
        params = PlannerParams(g0=2.0, step=0.2, robot_radius_m=0.6)
        positions, results = walk(self.start, self.goal, world, params, max_steps=3000)
        assert "escaping" in {r.status for r in results}
        assert np.array_equal(positions[-1], self.goal)
        assert min(p[1] for p in positions) > -1.0  # never down the long side
        for a, b in itertools.pairwise(positions):
            assert world.segment_clearance(a, b) > 0.6

    def test_escape_takes_a_gap_off_the_goal_line_not_the_way_round(self) -> None:
        """A long wall across the line with a 1.9 m gap off it, for a robot of radius 0.75 (the
        daemon's planning radius): rays from the hit cross the gap at a slant and do not see it
        open, the look-ahead of the follower does, and the escape goes through the gap."""
        gap_y, width = 1.5, 1.9
        walls = [
            Primitive("segment", np.array([[5.0, -6.0], [5.0, gap_y - width / 2]])),
            Primitive("segment", np.array([[5.0, gap_y + width / 2], [5.0, 6.0]])),
        ]
        world = ObstacleSet.build(walls, cell_size_m=1.0)
        params = PlannerParams(g0=2.0, step=0.2, robot_radius_m=0.75)
        positions, results = walk(self.start, self.goal, world, params, max_steps=3000)
        assert "escaping" in {r.status for r in results}
        assert np.array_equal(positions[-1], self.goal)
        length = sum(float(np.linalg.norm(b - a)) for a, b in itertools.pairwise(positions))
        assert length < 12.5  # through the gap about 11.2 m; round the wall's end about 20 m
        crossing = next(p for p in positions if p[0] >= 5.0)
        assert abs(crossing[1] - gap_y) < width / 2
        for a, b in itertools.pairwise(positions):
            assert world.segment_clearance(a, b) > 0.75

    def test_goal_inside_a_closed_ring_is_blocked_not_a_crash(self) -> None:
        """A goal walled in by a closed ring: the escape goes round once, then reports blocked."""
        ring = [[2 + np.cos(a), np.sin(a)] for a in np.linspace(0, 2 * np.pi, 25)]
        ring[-1] = ring[0]
        world = ObstacleSet.build([Primitive("polyline", np.array(ring))])
        params = PlannerParams(escape=True, g0=0.5, step=0.1)
        positions, results = walk(np.array([-2.0, 0.0]), np.array([2.0, 0.0]), world, params, 20000)
        assert results[-1].status == "blocked"
        assert np.array_equal(results[-1].setpoint, positions[-1])
        for a, b in itertools.pairwise(positions):
            assert world.segment_clearance(a, b) > 0.0

    # Campaign world l-pocket-1-249 (drone scale): the escape meets the L 0.73 m from its surface
    # and follows it at 1.1 m, so the hit point lies off the followed path; spheres near the goal
    # line kept the leave rule from passing and the old loop check never fired.
    l_pocket = (
        Primitive("polyline", np.array([[-4.123, -1.772], [-5.241, -3.297], [-2.91, -5.006]]), 0.1),
        Primitive("sphere", np.array([[-6.242, -8.812]]), 0.8636),
        Primitive("sphere", np.array([[-6.442, -7.602]]), 0.6654),
        Primitive("sphere", np.array([[-7.961, -4.91]]), 0.7158),
    )
    drone = PlannerParams(g0=2.0, step=0.2, goal_tolerance=0.3, robot_radius_m=0.6)

    def test_a_loop_round_a_boundary_that_misses_the_hit_point_still_ends(self) -> None:
        """Boundary following in the L pocket with the spheres between it and the goal reaches
        the goal after at most one loop (about 20 m), not hundreds of metres of circling, and
        never comes within the robot radius of a surface."""
        world = ObstacleSet.build(list(self.l_pocket))
        goal = np.array([-7.836, -10.686])
        positions, results = walk(np.zeros(2), goal, world, self.drone, 3000)
        assert np.allclose(positions[-1], goal, atol=0.3)
        assert max(r.state.loops for r in results) <= 1
        length = float(np.linalg.norm(np.diff(np.array(positions), axis=0), axis=1).sum())
        assert length < 3.0 * 13.98  # the shortest collision-free path is 13.98 m
        for a, b in itertools.pairwise(positions):
            assert world.segment_clearance(a, b) > 0.6

    def test_an_unbroken_loop_round_the_goal_ends_blocked_after_a_few_loops(self) -> None:
        """A goal walled in by a closed ring at drone scale (followed 1.1 m out, met closer):
        the escape reports blocked after at most three loops at ever closer standoffs."""
        ring = [[6 + 1.5 * np.cos(a), 1.5 * np.sin(a)] for a in np.linspace(0, 2 * np.pi, 33)]
        ring[-1] = ring[0]
        world = ObstacleSet.build([Primitive("polyline", np.array(ring), 0.1)])
        positions, results = walk(np.zeros(2), np.array([6.0, 0.0]), world, self.drone, 3000)
        assert results[-1].status == "blocked"
        assert max(r.state.loops for r in results) <= 3
        length = float(np.linalg.norm(np.diff(np.array(positions), axis=0), axis=1).sum())
        assert length < 4 * 2 * np.pi * (1.5 + 1.1) + 10.0

    def test_escape_on_declares_the_stall_sooner_than_the_paper_walker(self) -> None:
        """The damped walker settles and escapes before the plain one is declared stalled, and
        neither gives up before reaching the wall (4 m of free walking at 0.1 m a step)."""
        world = ObstacleSet.build([self.wall])
        params = PlannerParams(escape=False)
        _, plain = walk(self.start, self.goal, world, params)
        _, damped = walk(self.start, self.goal, world, replace(params, escape=True))
        first_escape = next(i for i, r in enumerate(damped) if r.status == "escaping")
        assert 40 < first_escape < len(plain) - 1
        assert len(plain) - 1 >= 40 + PAPER_STALL_WINDOW_STEPS // 2


class TestDensityIndependence:
    @pytest.mark.parametrize("per_metre", [10, 100, 1000])
    @pytest.mark.parametrize("kind", ["apf", "modified"])
    @pytest.mark.parametrize(
        ("a", "b"), [((4.0, -1.0), (6.0, 2.0)), ((4.0, -2.5), (6.0, 1.0)), ((3.0, 0.6), (7.0, 0.6))]
    )
    def test_wall_as_cloud_gives_the_segment_path(
        self, per_metre: int, kind: PlannerKind, a: tuple[float, float], b: tuple[float, float]
    ) -> None:
        """A wall as one segment and as clouds of 10/100/1000 points per metre: the field's paths
        (escape off, so that only the field steers) stay within 0.1 g0 of each other."""
        ends = np.array([a, b])
        params = PlannerParams(kind=kind, g0=1.0, step=0.1, robot_radius_m=0.2, escape=False)
        start, goal = np.array([0.0, 0.0]), np.array([10.0, 0.0])
        reference, _ = walk(start, goal, ObstacleSet.build([Primitive("segment", ends)]), params)
        count = round(np.linalg.norm(ends[1] - ends[0]) * per_metre) + 1
        cloud = ends[0] + np.linspace(0.0, 1.0, count)[:, None] * (ends[1] - ends[0])
        sampled, _ = walk(start, goal, ObstacleSet.build([Primitive("cloud", cloud)]), params)
        assert np.array_equal(reference[-1], goal) and np.array_equal(sampled[-1], goal)
        ref, got = np.array(reference), np.array(sampled)
        # Symmetric Hausdorff distance between the two paths.
        gaps = np.linalg.norm(ref[:, None, :] - got[None, :, :], axis=2)
        assert max(gaps.min(axis=1).max(), gaps.min(axis=0).max()) < 0.1 * params.g0

    @pytest.mark.parametrize("per_metre", [10, 100, 1000])
    def test_escape_on_a_cloud_wall_costs_about_the_segment_steps(self, per_metre: int) -> None:
        """Escape on (with its damping), a sampled wall takes within 25% of the segment's steps:
        no heading left stale past the wall's end to damp every later step."""
        ends = np.array([[4.0, -1.0], [6.0, 2.0]])
        params = PlannerParams(kind="apf", g0=1.0, step=0.1, robot_radius_m=0.2, escape=True)
        start, goal = np.array([0.0, 0.0]), np.array([10.0, 0.0])
        reference, _ = walk(start, goal, ObstacleSet.build([Primitive("segment", ends)]), params)
        count = round(float(np.linalg.norm(ends[1] - ends[0])) * per_metre) + 1
        cloud = ends[0] + np.linspace(0.0, 1.0, count)[:, None] * (ends[1] - ends[0])
        sampled, _ = walk(start, goal, ObstacleSet.build([Primitive("cloud", cloud)]), params)
        assert np.array_equal(sampled[-1], goal)
        assert len(sampled) <= 1.25 * len(reference)
