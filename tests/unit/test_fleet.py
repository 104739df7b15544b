"""The fleet's deconfliction (apf_companion.fleet): reciprocal velocity obstacles, pure."""

from __future__ import annotations

import math

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from apf_companion.fleet import (
    FleetParams,
    Neighbour,
    keep_out_m,
    predicted_position,
    resolve,
    rotate,
    share,
)

RADIUS_M, MARGIN_M = 0.4, 0.5
KEEP_OUT_M = 2 * (RADIUS_M + MARGIN_M)


def params(vid: str, max_speed: float = 2.0, **kw: float) -> FleetParams:
    return FleetParams(vid, RADIUS_M, MARGIN_M, max_speed, **kw)  # type: ignore[arg-type]


def neighbour(
    vid: str, position: list[float], velocity: list[float], stamp: float = 0.0
) -> Neighbour:
    return Neighbour(vid, np.array(position), np.array(velocity), stamp, RADIUS_M)


def closest_approach(rel_pos: np.ndarray, rel_vel: np.ndarray, horizon_s: float) -> float:
    """Least distance over [0, horizon] of rel_pos + t rel_vel."""
    speed_sq = float(rel_vel @ rel_vel)
    t = 0.0 if speed_sq < 1e-12 else min(max(-float(rel_pos @ rel_vel) / speed_sq, 0.0), horizon_s)
    return float(np.linalg.norm(rel_pos + t * rel_vel))


def fly(
    starts: list[np.ndarray],
    goals: list[np.ndarray],
    latency_s: float = 0.1,
    dt: float = 0.05,
    accel: float = 2.0,
    vmax: float = 2.0,
) -> tuple[list[float | None], float]:
    """Every vehicle flying to its goal with `resolve` on the others' (latency-old) states,
    velocity changed at `accel` at most: (arrival time of each, closest pair ever)."""
    n = len(starts)
    pos = [s.astype(float).copy() for s in starts]
    vel = [np.zeros(3) for _ in range(n)]
    reached: list[float | None] = [None] * n
    closest, t = math.inf, 0.0
    while t < 90.0 and any(r is None for r in reached):
        states = [(pos[i].copy(), vel[i].copy()) for i in range(n)]
        wanted = []
        for i in range(n):
            to_goal = goals[i] - pos[i]
            dist = float(np.linalg.norm(to_goal))
            if dist < 0.3:
                reached[i] = reached[i] if reached[i] is not None else t
                wanted.append(np.zeros(3))
                continue
            pref = to_goal / dist * min(vmax, math.sqrt(2 * accel * dist))
            others = [
                Neighbour(f"v{j}", states[j][0], states[j][1], t - latency_s, RADIUS_M)
                for j in range(n)
                if j != i
            ]
            wanted.append(
                resolve(
                    pos[i], vel[i], pref, others, t, params(f"v{i}", vmax, period_s=dt)
                ).velocity
            )
        for i in range(n):
            dv = wanted[i] - vel[i]
            m = float(np.linalg.norm(dv))
            if m > accel * dt:
                dv *= accel * dt / m
            vel[i] = vel[i] + dv
            pos[i] = pos[i] + vel[i] * dt
        for i in range(n):
            for j in range(i + 1, n):
                closest = min(closest, float(np.linalg.norm(pos[i][:2] - pos[j][:2])))
        t += dt
    return reached, closest


def circle(
    n: int, start_rad: float, radius_m: float = 10.0
) -> tuple[list[np.ndarray], list[np.ndarray]]:
    starts = [
        np.array(
            [
                radius_m * math.cos(start_rad + 2 * math.pi * i / n),
                radius_m * math.sin(start_rad + 2 * math.pi * i / n),
                -5.0,
            ]
        )
        for i in range(n)
    ]
    goals = [np.array([-s[0], -s[1], -5.0]) for s in starts]
    return starts, goals


class TestRules:
    def test_prediction_moves_a_stale_vehicle_on(self) -> None:
        """A vehicle 0.3 s stale at 2 m/s is 0.6 m further on; the age is clamped to max_age_s."""
        other = neighbour("v2", [0.0, 0.0, -5.0], [2.0, 0.0, 0.0], stamp=10.0)
        assert math.isclose(predicted_position(other, 10.3, 1.0)[0], 0.6)
        assert math.isclose(predicted_position(other, 15.0, 1.0)[0], 2.0)
        assert math.isclose(predicted_position(other, 9.0, 1.0)[0], 0.0)  # from the future: as is

    def test_keep_out_is_both_radii_and_both_margins(self) -> None:
        """The keep-out between centres sums our radius and margin and the other's."""
        other = Neighbour("v2", np.zeros(3), np.zeros(3), 0.0, 0.7)
        assert math.isclose(keep_out_m(params("v1"), other), 0.4 + 0.5 + 0.7 + 0.5)

    @given(st.text(min_size=1, max_size=8), st.text(min_size=1, max_size=8))
    def test_shares_sum_to_one(self, a: str, b: str) -> None:
        """What one vehicle of a pair leaves, the other takes: the shares sum to one."""
        assert math.isclose(share(a, b, 0.1) + share(b, a, 0.1), 1.0)

    def test_rotate_positive_is_right_in_ned(self) -> None:
        """Turning north by a quarter turn to the right points east (NED, seen from above)."""
        east = rotate(np.array([1.0, 0.0]), math.pi / 2)
        assert np.allclose(east, [0.0, 1.0])

    def test_no_conflict_keeps_the_preferred_velocity(self) -> None:
        """A vehicle far off, or moving away, changes nothing."""
        pref = np.array([1.5, 0.0, 0.0])
        far = neighbour("v2", [0.0, 30.0, -5.0], [0.0, 0.0, 0.0])
        away = neighbour("v3", [-5.0, 0.0, -5.0], [-2.0, 0.0, 0.0])
        res = resolve(np.array([0.0, 0.0, -5.0]), pref, pref, [far, away], 0.0, params("v1"))
        assert not res.changed and np.array_equal(res.velocity, pref) and res.conflicts == ()

    def test_other_altitude_is_clear(self) -> None:
        """A vehicle head-on but higher than the keep-out imposes nothing."""
        pref = np.array([2.0, 0.0, 0.0])
        above = neighbour("v2", [4.0, 0.0, -5.0 - KEEP_OUT_M - 0.1], [-2.0, 0.0, 0.0])
        res = resolve(np.array([0.0, 0.0, -5.0]), pref, pref, [above], 0.0, params("v1"))
        assert not res.changed
        level = neighbour("v2", [4.0, 0.0, -5.0], [-2.0, 0.0, 0.0])
        assert resolve(np.array([0.0, 0.0, -5.0]), pref, pref, [level], 0.0, params("v1")).changed

    def test_head_on_both_keep_right(self) -> None:
        """Head-on, each turns to its own right (the same rule both sides): they pass."""
        a, b = np.array([0.0, 0.0, -5.0]), np.array([6.0, 0.0, -5.0])
        va, vb = np.array([2.0, 0.0, 0.0]), np.array([-2.0, 0.0, 0.0])
        ra = resolve(a, va, va, [neighbour("v2", list(b), list(vb))], 0.0, params("v1"))
        rb = resolve(b, vb, vb, [neighbour("v1", list(a), list(va))], 0.0, params("v2"))
        assert ra.conflicts == ("v2",) and rb.conflicts == ("v1",)
        assert ra.velocity[1] > 0 and rb.velocity[1] < 0  # B (going south) turns west
        rel = ra.velocity[:2] - rb.velocity[:2]
        assert closest_approach((b - a)[:2], -rel, 3.0) >= KEEP_OUT_M - 1e-6

    def test_stall_is_broken_by_a_side_step(self) -> None:
        """Two vehicles face to face at the keep-out, standing, each wanting through: a stall
        the rule breaks with a side-step to the right rather than a standoff."""
        a, b = np.array([0.0, 0.0, -5.0]), np.array([KEEP_OUT_M + 0.05, 0.0, -5.0])
        zero = np.zeros(3)
        res = resolve(
            a,
            zero,
            np.array([2.0, 0.0, 0.0]),
            [neighbour("v2", list(b), [0, 0, 0])],
            0.0,
            params("v1", horizon_s=10.0, keep_right_rad=0.0),
        )
        assert res.stalled and res.velocity[1] > 0.3
        held = resolve(
            a,
            zero,
            np.array([2.0, 0.0, 0.0]),
            [neighbour("v2", list(b), [0, 0, 0])],
            0.0,
            params("v1", horizon_s=10.0, keep_right_rad=0.0, stall_fraction=0.0),
        )
        assert float(np.hypot(*held.velocity[:2])) < 0.1  # without the rule: the standoff


class TestReciprocity:
    @settings(max_examples=200, deadline=None)
    @given(
        st.floats(0.0, 2 * math.pi),
        st.floats(KEEP_OUT_M + 0.05, 12.0),
        st.tuples(st.floats(-2, 2), st.floats(-2, 2)),
        st.tuples(st.floats(-2, 2), st.floats(-2, 2)),
        st.tuples(st.floats(-2, 2), st.floats(-2, 2)),
        st.tuples(st.floats(-2, 2), st.floats(-2, 2)),
    )
    def test_both_halves_clear_the_pair(
        self,
        bearing: float,
        distance: float,
        va: tuple[float, float],
        vb: tuple[float, float],
        pa: tuple[float, float],
        pb: tuple[float, float],
    ) -> None:
        """Two vehicles outside the keep-out, each resolving against the other with its own
        share: the velocities they choose keep them apart for the whole horizon (ORCA's
        reciprocal guarantee; speed unbounded so that the program is feasible)."""
        a = np.array([0.0, 0.0, -5.0])
        b = np.array([distance * math.cos(bearing), distance * math.sin(bearing), -5.0])
        vel_a, vel_b = np.array([*va, 0.0]), np.array([*vb, 0.0])
        pref_a, pref_b = np.array([*pa, 0.0]), np.array([*pb, 0.0])
        pa_ = params("v1", max_speed=1000.0)
        pb_ = params("v2", max_speed=1000.0)
        ra = resolve(a, vel_a, pref_a, [neighbour("v2", list(b), list(vel_b))], 0.0, pa_)
        rb = resolve(b, vel_b, pref_b, [neighbour("v1", list(a), list(vel_a))], 0.0, pb_)
        rel = rb.velocity[:2] - ra.velocity[:2]
        assert closest_approach((b - a)[:2], rel, pa_.horizon_s) >= KEEP_OUT_M - 1e-6

    @settings(max_examples=200, deadline=None)
    @given(
        st.lists(
            st.tuples(st.floats(-10, 10), st.floats(-10, 10), st.floats(-2, 2), st.floats(-2, 2)),
            min_size=1,
            max_size=6,
        ),
        st.tuples(st.floats(-2, 2), st.floats(-2, 2)),
    )
    def test_speed_limit_and_vertical_kept(
        self, others: list[tuple[float, float, float, float]], pref: tuple[float, float]
    ) -> None:
        """Whatever the traffic (keep-outs entered included), the velocity chosen is finite,
        within the speed limit (and the preferred one's vertical speed is kept)."""
        nb = [
            neighbour(f"v{i + 2}", [x, y, -5.0], [vx, vy, 0.0])
            for i, (x, y, vx, vy) in enumerate(others)
        ]
        p = np.array([*pref, 0.7])
        p[:2] *= min(1.0, 2.0 / max(float(np.hypot(*pref)), 1e-9))  # the service's are within it
        res = resolve(np.array([0.0, 0.0, -5.0]), np.zeros(3), p, nb, 0.0, params("v1"))
        assert np.isfinite(res.velocity).all()
        assert float(np.hypot(*res.velocity[:2])) <= 2.0 + 1e-9
        assert res.velocity[2] == 0.7


class TestCrossings:
    @settings(max_examples=12, deadline=None)
    @given(st.integers(3, 6), st.floats(0.0, 2 * math.pi))
    def test_circle_crossing_reaches_and_keeps_apart(self, n: int, start_rad: float) -> None:
        """N vehicles on a 10 m circle, each to the opposite point, velocities changed at 2 m/s^2
        and states 0.1 s old: every one arrives within twice its time alone, no pair ever
        closer than both radii."""
        starts, goals = circle(n, start_rad)
        alone, _ = fly(starts[:1], goals[:1])
        reached, closest = fly(starts, goals)
        assert alone[0] is not None
        assert all(r is not None and r <= 2.0 * alone[0] for r in reached), reached
        assert closest >= 2 * RADIUS_M, closest

    def test_exactly_symmetric_pair_does_not_stall(self) -> None:
        """Two vehicles exactly head-on (the standoff of two frozen fields) pass and arrive."""
        starts = [np.array([-10.0, 0.0, -5.0]), np.array([10.0, 0.0, -5.0])]
        reached, closest = fly(starts, [starts[1].copy(), starts[0].copy()])
        assert all(r is not None for r in reached) and closest >= 2 * RADIUS_M


class TestAge:
    def test_a_stale_state_is_where_its_velocity_took_it(self) -> None:
        """`resolve` places a 0.5 s old state 1 m on at 2 m/s: the same answer as a fresh
        state there, another answer than the stale position taken as now."""
        here, pref = np.array([0.0, 0.0, -5.0]), np.array([2.0, 0.0, 0.0])
        stale = neighbour("v2", [4.0, 0.0, -5.0], [-2.0, 0.0, 0.0], stamp=9.5)
        fresh = neighbour("v2", [3.0, 0.0, -5.0], [-2.0, 0.0, 0.0], stamp=10.0)
        as_now = neighbour("v2", [4.0, 0.0, -5.0], [-2.0, 0.0, 0.0], stamp=10.0)
        got = resolve(here, pref, pref, [stale], 10.0, params("v1")).velocity
        assert np.allclose(got, resolve(here, pref, pref, [fresh], 10.0, params("v1")).velocity)
        assert not np.allclose(
            got, resolve(here, pref, pref, [as_now], 10.0, params("v1")).velocity
        )
