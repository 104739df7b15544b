"""The planner: forces against the potentials, the step rule's safety, stalls and the escape."""

from __future__ import annotations

import subprocess
import sys
from dataclasses import replace

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from apf_companion.geometry import ObstacleSet, Primitive
from apf_companion.planner import (
    STALL_WINDOW_STEPS,
    PlannerParams,
    PlannerState,
    StepResult,
    attraction,
    evaluate_field,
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
    @settings(max_examples=150, deadline=None)
    @given(
        kind=st.sampled_from(["apf", "modified"]),
        m=st.sampled_from([0.5, 1.0, 2.0, 3.0]),
        g0=st.floats(0.2, 3.0),
        x=st.tuples(coordinate, coordinate),
        goal=st.tuples(coordinate, coordinate),
        fractions=st.lists(st.floats(0.1, 0.9), min_size=1, max_size=4),
        angles=st.lists(st.floats(0.0, 2 * np.pi), min_size=4, max_size=4),
    )
    def test_force_is_minus_gradient_of_potential(
        self,
        kind: str,
        m: float,
        g0: float,
        x: tuple[float, float],
        goal: tuple[float, float],
        fractions: list[float],
        angles: list[float],
    ) -> None:
        """F_att + F_rep equals minus the central finite-difference gradient of U_att + U_rep."""
        position, target = np.array(x), np.array(goal)
        if np.linalg.norm(target - position) < 0.3:
            target = position + np.array([0.3, 0.4])
        points = np.array(
            [
                position - f * g0 * np.array([np.cos(a), np.sin(a)])
                for f, a in zip(fractions, angles, strict=False)
            ]
        )
        params = PlannerParams(kind=kind, g0=g0, m=m, z=0.7)  # type: ignore[arg-type]
        force, _ = point_field(position, target, points, params)
        h = 1e-6 * g0
        gradient = np.zeros(2)
        for axis in range(2):
            shift = np.zeros(2)
            shift[axis] = h
            _, u_plus = point_field(position + shift, target, points, params)
            _, u_minus = point_field(position - shift, target, points, params)
            gradient[axis] = (u_plus - u_minus) / (2 * h)
        scale = max(1.0, float(np.linalg.norm(force)))
        assert np.linalg.norm(force + gradient) <= 1e-5 * scale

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
    def test_repulsion_is_zero_at_and_beyond_g0(self, kind: str, beyond: float, angle: float) -> None:
        """An obstacle at g0 or farther exerts no force and stores no energy."""
        params = PlannerParams(kind=kind, g0=0.5)  # type: ignore[arg-type]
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
