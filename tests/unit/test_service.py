"""Service tick: every state of CONTRACT section 4 and every safety rule of the control loop.

The tick is pure, so these tests drive it with plain ``VehicleInput`` values and real
``ObstacleSet`` snapshots; time is only the ages they carry.
"""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
from hypothesis import HealthCheck, assume, example, given, settings
from hypothesis import strategies as st

from apf_companion.geometry import FloatArray, ObstacleSet, Primitive
from apf_companion.planner import PlannerParams
from apf_companion.service import (
    Decision,
    Geofence,
    ServiceSettings,
    ServiceState,
    VehicleInput,
    bring_up_failed,
    cancel,
    feed_forward_target,
    request_takeoff,
    set_waypoints,
    speed_limit,
    stop_point,
    stoppable_speed,
    tick,
)
from apf_companion.service.navigate import arrived

ALT = -5.0  # z of the flights below: 5 m up
EMPTY = ObstacleSet.empty()


def make_settings(**overrides: object) -> ServiceSettings:
    """The service's defaults with the planner keeping the same keep-out (as the config does)."""
    base = ServiceSettings(planner=PlannerParams())
    chosen = replace(base, **overrides)  # type: ignore[arg-type]
    return replace(chosen, planner=replace(chosen.planner, robot_radius_m=chosen.keep_out_m))


SETTINGS = make_settings()


def vec(*values: float) -> FloatArray:
    return np.array(values, dtype=np.float64)


def vehicle(
    position: tuple[float, ...] | None = (0.0, 0.0, ALT),
    velocity: tuple[float, ...] | None = (0.0, 0.0, 0.0),
    heartbeat_age_s: float = 0.1,
    position_age_s: float = 0.05,
    in_control_mode: bool = True,
    yaw_rad: float | None = 0.0,
) -> VehicleInput:
    return VehicleInput(
        heartbeat_age_s=heartbeat_age_s,
        position=None if position is None else vec(*position),
        velocity=None if velocity is None else vec(*velocity),
        position_age_s=position_age_s if position is not None else math.inf,
        yaw_rad=yaw_rad,
        armed=True,
        in_control_mode=in_control_mode,
    )


def sphere(x: float, y: float, z: float, r: float) -> Primitive:
    return Primitive("sphere", vec(x, y, z)[None, :], r)


def obstacles(*prims: Primitive) -> ObstacleSet:
    return ObstacleSet.build(list(prims), cell_size_m=SETTINGS.planner.g0)


def with_goal(
    *points: tuple[float, ...],
    world: ObstacleSet = EMPTY,
    cfg: ServiceSettings = SETTINGS,
) -> ServiceState:
    state, error = set_waypoints(
        ServiceState(), tuple(vec(*p) for p in points), world, cfg.keep_out_m
    )
    assert error is None
    return state


def run(
    vin: VehicleInput,
    state: ServiceState,
    world: ObstacleSet = EMPTY,
    feeds: str | None = None,
    cfg: ServiceSettings = SETTINGS,
) -> tuple[Decision, ServiceState]:
    return tick(vin, world, feeds, state, cfg)


def assert_hold_at(decision: Decision, point: FloatArray) -> None:
    assert decision.setpoint is not None
    assert decision.velocity is None
    np.testing.assert_allclose(decision.setpoint, point, atol=1e-12)


class TestWaiting:
    def test_no_heartbeat_waits_for_vehicle(self) -> None:
        """Before the first heartbeat the state is waiting_for_vehicle and nothing is streamed."""
        d, s = run(vehicle(heartbeat_age_s=math.inf), with_goal((10.0, 0.0, ALT)))
        assert (d.state, d.setpoint, s.state) == (
            "waiting_for_vehicle",
            None,
            "waiting_for_vehicle",
        )

    def test_no_position_waits_for_position(self) -> None:
        """A heartbeat without any local position is waiting_for_position, nothing streamed."""
        d, _ = run(vehicle(position=None, velocity=None), with_goal((10.0, 0.0, ALT)))
        assert (d.state, d.setpoint) == ("waiting_for_position", None)


class TestFailsafe:
    def test_lost_heartbeat_is_failsafe_with_nothing_streamed(self) -> None:
        """A heartbeat older than link_timeout_s is failsafe even with a fresh position: no
        setpoint, so the autopilot's own failsafe takes over."""
        d, s = run(vehicle(heartbeat_age_s=3.2), with_goal((10.0, 0.0, ALT)))
        assert (d.state, d.setpoint, d.velocity) == ("failsafe", None, None)
        assert s.state == "failsafe" and d.reason is not None and "link lost" in d.reason

    def test_heartbeat_at_the_timeout_is_not_yet_failsafe(self) -> None:
        """A heartbeat exactly link_timeout_s old still counts as a live link."""
        d, _ = run(vehicle(heartbeat_age_s=SETTINGS.link_timeout_s), with_goal((10.0, 0.0, ALT)))
        assert d.state == "navigating"

    def test_resume_latches_a_new_hold_from_the_fresh_position(self) -> None:
        """After failsafe the old hold point is forgotten: the hold after the link returns is the
        stop point of the fresh position, not the one latched before the loss."""
        _, s = run(vehicle(position=(0.0, 0.0, ALT)), cancel(with_goal((10.0, 0.0, ALT))))
        assert s.hold_point is not None
        _, s = run(vehicle(heartbeat_age_s=10.0), s)
        assert s.hold_point is None
        d, _ = run(vehicle(position=(4.0, 1.0, ALT)), s)
        assert d.state == "holding"
        assert_hold_at(d, vec(4.0, 1.0, ALT))

    def test_resume_with_a_stale_position_streams_nothing(self) -> None:
        """When the link returns before a fresh position, nothing is streamed (no stale hold)."""
        _, s = run(vehicle(), cancel(with_goal((10.0, 0.0, ALT))))
        _, s = run(vehicle(heartbeat_age_s=10.0), s)
        d, _ = run(vehicle(position_age_s=4.0), s)
        assert (d.state, d.setpoint) == ("holding", None)

    def test_resume_navigates_from_the_fresh_position(self) -> None:
        """Navigation after failsafe plans from the position now, not from before the loss."""
        s = with_goal((10.0, 0.0, ALT))
        _, s = run(vehicle(position=(0.0, 0.0, ALT)), s)
        _, s = run(vehicle(heartbeat_age_s=10.0), s)
        d, _ = run(vehicle(position=(5.0, 3.0, ALT)), s)
        assert d.state == "navigating" and d.setpoint is not None
        assert float(np.linalg.norm(d.setpoint - vec(5.0, 3.0, ALT))) <= 1.0 + 0.2


class TestIdle:
    def test_idle_holds_at_the_stop_point(self) -> None:
        """Without a goal the state is idle and the setpoint is p + v|v| / 2a, position only."""
        d, _ = run(vehicle(position=(1.0, 2.0, ALT), velocity=(2.0, 0.0, 0.0)), ServiceState())
        assert d.state == "idle"
        assert_hold_at(d, vec(1.0 + 2.0 * 2.0 / (2.0 * SETTINGS.max_accel_m_s2), 2.0, ALT))

    def test_hold_point_is_latched_not_recomputed(self) -> None:
        """Later ticks of the same hold keep the first stop point, wherever the vehicle drifts."""
        d1, s = run(vehicle(position=(1.0, 2.0, ALT), velocity=(1.0, 1.0, 0.0)), ServiceState())
        d2, _ = run(vehicle(position=(1.5, 2.5, ALT), velocity=(0.5, 0.5, 0.0)), s)
        assert d1.setpoint is not None
        assert_hold_at(d2, d1.setpoint)

    def test_leaving_control_mode_relatches_the_hold(self) -> None:
        """Out of GUIDED/OFFBOARD someone else flies the vehicle: the hold starts where it is."""
        _, s = run(vehicle(position=(1.0, 2.0, ALT)), ServiceState())
        d, _ = run(vehicle(position=(6.0, 2.0, ALT), in_control_mode=False), s)
        assert_hold_at(d, vec(6.0, 2.0, ALT))


class TestStopPoint:
    def test_at_rest_or_unknown_velocity_is_the_position(self) -> None:
        """With no velocity, or zero velocity, the vehicle stops where it is."""
        p = vec(1.0, 2.0, 3.0)
        np.testing.assert_array_equal(stop_point(p, None, 2.0), p)
        np.testing.assert_array_equal(stop_point(p, vec(0.0, 0.0, 0.0), 2.0), p)

    @given(
        st.lists(st.floats(-10, 10), min_size=3, max_size=3),
        st.floats(0.5, 10.0),
    )
    def test_braking_distance_is_v_squared_over_2a(self, v: list[float], accel: float) -> None:
        """The stop point lies along the velocity, |v|^2 / 2a ahead."""
        velocity = vec(*v)
        speed = float(np.linalg.norm(velocity))
        offset = stop_point(vec(0.0, 0.0, 0.0), velocity, accel)
        np.testing.assert_allclose(np.linalg.norm(offset), speed**2 / (2 * accel), atol=1e-9)
        if speed > 1e-6:
            np.testing.assert_allclose(offset @ velocity, np.linalg.norm(offset) * speed, rtol=1e-9)


class TestFeedForwardTarget:
    def _decision(self, setpoint: FloatArray | None, velocity: FloatArray | None) -> Decision:
        return Decision("navigating", None, setpoint, velocity, None, "moving", math.inf, None)

    def test_a_hold_is_sent_as_it_is(self) -> None:
        """No feed-forward: the position is the hold point itself."""
        point = vec(1.0, 2.0, ALT)
        got = feed_forward_target(self._decision(point, None), vec(0.0, 0.0, ALT), 0.05)
        assert got is not None
        np.testing.assert_array_equal(got, point)

    @given(
        carrot=st.lists(st.floats(-5, 5), min_size=3, max_size=3),
        speed=st.floats(0.0, 5.0),
        period=st.floats(0.01, 0.5),
    )
    def test_leads_by_one_period_along_the_velocity_never_past_the_carrot(
        self, carrot: list[float], speed: float, period: float
    ) -> None:
        """The position sent with a feed-forward is one period of that velocity ahead of the
        vehicle (so PX4's P correction adds nearly nothing to the limited speed), or the carrot
        when that is nearer."""
        position = vec(0.5, -0.5, ALT)
        target = vec(*carrot)
        offset = target - position
        distance = float(np.linalg.norm(offset))
        assume(distance > 1e-6)
        velocity = offset / distance * speed
        got = feed_forward_target(self._decision(target, velocity), position, period)
        assert got is not None
        lead = float(np.linalg.norm(got - position))
        assert lead <= distance + 1e-9
        np.testing.assert_allclose(lead, min(speed * period, distance), atol=1e-9)
        if lead > 1e-9:  # along the velocity, towards the carrot
            np.testing.assert_allclose((got - position) @ offset, lead * distance, rtol=1e-9)


class TestNavigating:
    def test_goal_sets_navigating_towards_it(self) -> None:
        """With a goal in open space the setpoint moves towards it, with a feed-forward along it."""
        d, s = run(vehicle(), with_goal((10.0, 0.0, ALT)))
        assert (d.state, s.state) == ("navigating", "navigating")
        assert d.setpoint is not None and d.velocity is not None
        assert d.setpoint[0] > 0.5 and abs(d.setpoint[1]) < 1e-9
        assert d.velocity[0] > 0 and float(np.linalg.norm(d.velocity)) <= SETTINGS.max_speed_m_s

    def test_setpoint_within_the_stopping_distance_in_open_space(self) -> None:
        """At full speed the setpoint is at most vmax^2 / 2a plus one planner step ahead."""
        d, _ = run(vehicle(velocity=(2.0, 0.0, 0.0)), with_goal((20.0, 0.0, ALT)))
        assert d.setpoint is not None
        reach = SETTINGS.max_speed_m_s**2 / (2 * SETTINGS.max_accel_m_s2) + SETTINGS.planner.step
        assert float(np.linalg.norm(d.setpoint - vec(0.0, 0.0, ALT))) <= reach + 1e-9

    def test_speed_limit_shrinks_towards_an_obstacle(self) -> None:
        """Flying at an obstacle the speed towards it shrinks with the distance, never above the
        speed from which it can stop before the keep-out (v^2 <= 2 a (d - keep_out))."""
        closing_speeds = []
        for gap_m in (3.0, 1.8, 1.4):  # obstacle surface this far from the vehicle's centre
            centre = vec(gap_m + 0.5, 0.2, ALT)
            world = obstacles(sphere(gap_m + 0.5, 0.2, ALT, 0.5))
            d, _ = run(vehicle(), with_goal((gap_m + 6.0, 0.0, ALT), world=world), world)
            assert d.state == "navigating" and d.velocity is not None
            towards = centre - vec(0.0, 0.0, ALT)
            closing = float(d.velocity @ towards) / float(np.linalg.norm(towards))
            room = d.nearest_obstacle_m - SETTINGS.keep_out_m
            assert closing <= math.sqrt(2 * SETTINGS.max_accel_m_s2 * room) + 1e-9
            closing_speeds.append(closing)
        assert closing_speeds[0] > closing_speeds[1] > closing_speeds[2]
        assert closing_speeds[2] < SETTINGS.max_speed_m_s

    def test_flying_beside_an_obstacle_is_not_slowed_below_the_stopping_speed(self) -> None:
        """Beside an obstacle the feed-forward is at least sqrt(2 a (d - keep_out)), d measured from
        the vehicle's centre: the limit keeps the keep-out, it does not add the radius again."""
        world = obstacles(sphere(2.3, 0.0, ALT, 0.5))  # surface 1.8 m from the centre
        d, _ = run(vehicle(), with_goal((0.0, 10.0, ALT), world=world), world)
        assert d.state == "navigating" and d.velocity is not None
        stopping = math.sqrt(2 * SETTINGS.max_accel_m_s2 * (1.8 - SETTINGS.keep_out_m))
        assert float(np.linalg.norm(d.velocity)) >= stopping - 1e-9

    def test_speed_limit_is_what_stops_at_the_keep_out(self) -> None:
        """speed_limit(d) is vmax far away, 0 at the keep-out, and sqrt(2 a (d - keep_out))
        between: the vehicle can always stop, and is not slowed more than that."""
        keep = SETTINGS.keep_out_m
        assert speed_limit(keep + 100.0, SETTINGS) == SETTINGS.max_speed_m_s
        assert speed_limit(keep, SETTINGS) == 0.0
        assert speed_limit(keep - 0.2, SETTINGS) == 0.0
        expected = math.sqrt(2 * SETTINGS.max_accel_m_s2 * 0.3)
        assert math.isclose(speed_limit(keep + 0.3, SETTINGS), expected)

    @given(
        st.floats(0.0, 50.0),
        st.floats(0.1, 10.0),
        st.floats(0.0, 3.0),
    )
    @example(room_m=1.0, accel=1.0, reaction_s=1e-212)  # at^2 underflows: was slightly negative
    def test_stoppable_speed_stops_within_the_room(
        self, room_m: float, accel: float, reaction_s: float
    ) -> None:
        """The speed that flies on for the reaction time and then brakes stops exactly within the
        room (v t + v^2 / 2a = d); with no reaction time it is sqrt(2 a d)."""
        v = stoppable_speed(room_m, accel, reaction_s)
        assert v >= 0.0
        assert math.isclose(
            v * reaction_s + v * v / (2 * accel), room_m, rel_tol=1e-9, abs_tol=1e-9
        )
        if reaction_s == 0.0:
            assert v == math.sqrt(2 * accel * room_m)

    def test_a_reaction_time_slows_the_approach(self) -> None:
        """With PX4's reaction time the speed towards an obstacle is lower than without, and
        still one that stops before the keep-out (v t + v^2 / 2a <= d - keep_out)."""
        lagging = make_settings(reaction_time_s=1.0)
        gap_m = 1.8
        world = obstacles(sphere(gap_m + 0.5, 0.0, ALT, 0.5))
        goal = (gap_m + 6.0, 0.0, ALT)
        quick, _ = run(vehicle(), with_goal(goal, world=world), world)
        slow, _ = run(vehicle(), with_goal(goal, world=world, cfg=lagging), world, cfg=lagging)
        assert quick.velocity is not None and slow.velocity is not None
        v_quick = float(quick.velocity[0])
        v_slow = float(slow.velocity[0])
        assert 0.0 < v_slow < v_quick
        room = slow.nearest_obstacle_m - lagging.keep_out_m
        a = lagging.max_accel_m_s2
        assert v_slow * 1.0 + v_slow**2 / (2 * a) <= room + 1e-9

    def test_feed_forward_falls_to_zero_at_the_goal(self) -> None:
        """Approaching the goal the feed-forward decreases as sqrt(2 a (d - tol/2)) towards 0."""
        cfg = make_settings(goal_tolerance_m=0.02)
        speeds = []
        for distance_m in (2.0, 0.5, 0.1, 0.03):
            s = with_goal((distance_m, 0.0, ALT), cfg=cfg)
            d, _ = run(vehicle(), s, cfg=cfg)
            assert d.state == "navigating" and d.velocity is not None
            speed = float(np.linalg.norm(d.velocity))
            bound = math.sqrt(2 * cfg.max_accel_m_s2 * (distance_m - 0.5 * cfg.goal_tolerance_m))
            assert speed <= bound + 1e-9
            speeds.append(speed)
        assert speeds == sorted(speeds, reverse=True) and speeds[-1] < 0.3

    def test_two_d_waypoint_flies_at_the_takeoff_altitude(self) -> None:
        """A 2-D waypoint becomes a 3-D goal at the takeoff altitude, and the vehicle climbs."""
        cfg = make_settings(takeoff_altitude_m=8.0)
        d, _ = run(vehicle(position=(0.0, 0.0, -2.0)), with_goal((10.0, 0.0), cfg=cfg), cfg=cfg)
        assert d.goal is not None and d.setpoint is not None
        np.testing.assert_allclose(d.goal, vec(10.0, 0.0, -8.0))
        assert d.setpoint[2] < -2.0

    def test_two_d_waypoint_without_takeoff_altitude_keeps_altitude(self) -> None:
        """Without a takeoff altitude a 2-D waypoint is flown at the current altitude."""
        d, _ = run(vehicle(position=(0.0, 0.0, -3.0)), with_goal((10.0, 0.0)))
        assert d.goal is not None
        np.testing.assert_allclose(d.goal, vec(10.0, 0.0, -3.0))

    def test_takeoff_point_is_flown_first(self) -> None:
        """After request_takeoff the goal is straight above until the altitude is reached."""
        s = request_takeoff(with_goal((10.0, 0.0, ALT)), vec(0.0, 0.0, 0.0), 5.0)
        d, s = run(vehicle(position=(0.0, 0.0, 0.0)), s)
        assert d.goal is not None and d.setpoint is not None
        np.testing.assert_allclose(d.goal, vec(0.0, 0.0, -5.0))
        assert d.setpoint[2] < 0.0 and abs(d.setpoint[0]) < 1e-9
        d, _ = run(vehicle(position=(0.0, 0.0, -5.0)), s)
        assert d.goal is not None
        np.testing.assert_allclose(d.goal, vec(10.0, 0.0, ALT))

    def test_yaw_travel_faces_the_direction_of_travel(self) -> None:
        """With yaw_mode travel the yaw points along the horizontal motion (east: +pi/2)."""
        cfg = make_settings(yaw_mode="travel")
        d, _ = run(vehicle(), with_goal((0.0, 10.0, ALT)), cfg=cfg)
        assert d.yaw_rad is not None and math.isclose(d.yaw_rad, math.pi / 2, abs_tol=1e-6)


class TestReached:
    def test_reached_holds_at_the_goal(self) -> None:
        """Within the goal tolerance of the last waypoint: reached, a position-only hold on it."""
        goal = (10.0, 0.0, ALT)
        d, s = run(vehicle(position=(9.9, 0.1, ALT), velocity=(0.3, 0.0, 0.0)), with_goal(goal))
        assert d.state == "reached"
        assert_hold_at(d, vec(*goal))
        d, _ = run(vehicle(position=(10.2, 0.0, ALT), velocity=(0.1, 0.0, 0.0)), s)
        assert d.state == "reached"
        assert_hold_at(d, vec(*goal))

    def test_passing_through_the_tolerance_at_speed_is_not_reached(self) -> None:
        """Inside the tolerance but too fast to stop within it (PX4 lagging its setpoints
        overshot so): still navigating, to the goal; reached once it has slowed down."""
        goal = (10.0, 0.0, ALT)
        tol = SETTINGS.goal_tolerance_m
        d, s = run(
            vehicle(position=(10.0 - tol / 2, 0.0, ALT), velocity=(2.0, 0.0, 0.0)), with_goal(goal)
        )
        assert d.state == "navigating" and d.goal is not None
        np.testing.assert_allclose(d.goal, vec(*goal))
        d, _ = run(vehicle(position=(10.0 - tol / 2, 0.0, ALT), velocity=(0.05, 0.0, 0.0)), s)
        assert d.state == "reached"
        assert_hold_at(d, vec(*goal))

    @given(
        st.floats(0.0, 1.0),
        st.floats(0.0, 5.0),
        st.floats(0.0, 0.5),
        st.floats(0.5, 6.0),
    )
    def test_arrived_is_within_the_tolerance_and_stoppable_inside_it(
        self, to_goal_m: float, speed: float, reaction_s: float, accel: float
    ) -> None:
        """`arrived`: within the tolerance, and the stop (v t + v^2 / 2a) ends within it."""
        cfg = make_settings(reaction_time_s=reaction_s, max_accel_m_s2=accel)
        goal = vec(0.0, 0.0, ALT)
        position = vec(to_goal_m, 0.0, ALT)
        velocity = vec(0.0, speed, 0.0)
        stopping = speed * reaction_s + speed**2 / (2.0 * accel)
        assume(abs(to_goal_m + stopping - cfg.goal_tolerance_m) > 1e-9)  # not on the edge
        assume(abs(to_goal_m - cfg.goal_tolerance_m) > 1e-9)
        expected = to_goal_m + stopping <= cfg.goal_tolerance_m
        assert arrived(position, velocity, goal, cfg) == expected
        assert arrived(position, None, goal, cfg) == (to_goal_m <= cfg.goal_tolerance_m)
        assert arrived(position, vec(0.0, 0.0, 0.0), goal, cfg) == (
            to_goal_m <= cfg.goal_tolerance_m
        )

    def test_reached_waypoint_moves_on_to_the_next(self) -> None:
        """Reaching a waypoint that is not the last one navigates to the next in the same tick."""
        s = with_goal((5.0, 0.0, ALT), (5.0, 10.0, ALT))
        d, s = run(vehicle(position=(4.9, 0.0, ALT)), s)
        assert d.state == "navigating" and d.goal is not None and d.setpoint is not None
        np.testing.assert_allclose(d.goal, vec(5.0, 10.0, ALT))
        assert d.setpoint[1] > 0.05 and s.index == 1


class TestHolds:
    def test_cancel_holds_at_the_stop_point(self) -> None:
        """A cancel holds where the vehicle can stop, not at the goal and not a step forward."""
        s = cancel(with_goal((10.0, 0.0, ALT)))
        d, _ = run(vehicle(velocity=(1.0, 0.0, 0.0)), s)
        assert d.state == "holding" and d.reason == "cancelled by the operator"
        assert_hold_at(d, vec(0.25, 0.0, ALT))

    def test_new_goal_after_cancel_navigates(self) -> None:
        """A goal accepted after a cancel lifts the hold."""
        s = cancel(with_goal((10.0, 0.0, ALT)))
        _, s = run(vehicle(), s)
        s, error = set_waypoints(s, (vec(0.0, 10.0, ALT),), EMPTY, SETTINGS.keep_out_m)
        d, _ = run(vehicle(), s)
        assert error is None and d.state == "navigating"

    def test_stale_position_while_navigating_streams_nothing(self) -> None:
        """A position older than position_timeout_s while navigating is a hold with no setpoint:
        no hold point is ever latched from stale data."""
        _, s = run(vehicle(), with_goal((10.0, 0.0, ALT)))
        d, s = run(vehicle(position=(1.0, 0.0, ALT), position_age_s=0.6), s)
        assert (d.state, d.setpoint, d.velocity) == ("holding", None, None)
        assert d.reason is not None and "stale position" in d.reason and s.hold_point is None

    def test_stale_position_keeps_the_hold_latched_from_fresh_data(self) -> None:
        """A stale position during a hold keeps the stop point latched earlier, unchanged."""
        d1, s = run(vehicle(velocity=(1.0, 0.0, 0.0)), cancel(with_goal((10.0, 0.0, ALT))))
        d2, _ = run(vehicle(position=(3.0, 3.0, ALT), velocity=(2, 0, 0), position_age_s=2.0), s)
        assert d1.setpoint is not None and d2.state == "holding"
        assert_hold_at(d2, d1.setpoint)

    def test_dead_required_feed_holds(self) -> None:
        """A required feed's hold reason holds at the stop point, with that reason."""
        reason = "required feed lidar silent for 2.0 s"
        d, _ = run(vehicle(velocity=(0.0, 2.0, 0.0)), with_goal((10.0, 0.0, ALT)), feeds=reason)
        assert (d.state, d.reason) == ("holding", reason)
        assert_hold_at(d, vec(0.0, 1.0, ALT))

    def test_feed_back_resumes_navigation(self) -> None:
        """Once the fusion stops holding, the same goal is navigated again."""
        s = with_goal((10.0, 0.0, ALT))
        _, s = run(vehicle(), s, feeds="required feed lidar dead")
        d, _ = run(vehicle(), s)
        assert d.state == "navigating" and d.velocity is not None

    def test_planner_blocked_holds(self) -> None:
        """Boxed in with no safe step (every step would cross the keep-out): every re-planning
        way fails at once, so it holds, no motion, saying so."""
        half = SETTINGS.keep_out_m + 0.01
        box = [[-half, -half], [half, -half], [half, half], [-half, half], [-half, -half]]
        world = obstacles(Primitive("polyline", np.array(box, dtype=np.float64)))
        d, _ = run(vehicle(velocity=None), with_goal((10.0, 0.0, ALT)), world)
        ways = "a fresh plan, a back-off, the other side"
        assert (d.state, d.reason) == ("holding", f"no safe step: every way tried ({ways})")
        assert_hold_at(d, vec(0.0, 0.0, ALT))

    def test_geofence_polygon_holds(self) -> None:
        """A setpoint that would leave the geofence polygon is a hold, the reason names it."""
        square = np.array([[-5.0, -5.0], [5.0, -5.0], [5.0, 5.0], [-5.0, 5.0]])
        cfg = make_settings(geofence=Geofence(polygon=square))
        d, _ = run(vehicle(position=(4.8, 0.0, ALT)), with_goal((20.0, 0.0, ALT)), cfg=cfg)
        assert d.state == "holding" and d.reason is not None and "geofence polygon" in d.reason
        assert_hold_at(d, vec(4.8, 0.0, ALT))
        inside, _ = run(vehicle(position=(0.0, 0.0, ALT)), with_goal((20.0, 0.0, ALT)), cfg=cfg)
        assert inside.state == "navigating"

    def test_geofence_maximum_altitude_holds(self) -> None:
        """A climb above the geofence's maximum altitude is a hold."""
        cfg = make_settings(geofence=Geofence(max_altitude_m=5.2))
        d, _ = run(vehicle(position=(0.0, 0.0, ALT)), with_goal((0.0, 0.0, -20.0)), cfg=cfg)
        assert d.state == "holding" and d.reason is not None and "above" in d.reason

    def test_geofence_minimum_altitude_holds(self) -> None:
        """A descent below the geofence's minimum altitude is a hold."""
        cfg = make_settings(geofence=Geofence(min_altitude_m=4.8))
        d, _ = run(vehicle(position=(0.0, 0.0, ALT)), with_goal((0.0, 0.0, -1.0)), cfg=cfg)
        assert d.state == "holding" and d.reason is not None and "below" in d.reason


class TestBackAway:
    def test_obstacle_inside_the_margin_backs_away(self) -> None:
        """An obstacle inside radius + margin: the setpoint moves straight away from it, to
        outside the keep-out, with a feed-forward pointing away."""
        world = obstacles(sphere(1.2, 0.0, ALT, 0.5))  # surface 0.7 m from the centre
        d, _ = run(vehicle(), with_goal((0.0, 10.0, ALT)), world)
        assert d.planner_status == "backing_away" and d.setpoint is not None
        assert d.velocity is not None and d.velocity[0] < 0
        assert world.distance(d.setpoint) > SETTINGS.keep_out_m
        assert d.setpoint[0] < 0 and abs(d.setpoint[1]) < 1e-9

    def test_back_away_comes_before_reaching_the_goal(self) -> None:
        """At the goal with an obstacle moved inside the margin, backing away wins over reached."""
        s = with_goal((0.1, 0.0, ALT))
        world = obstacles(sphere(1.2, 0.0, ALT, 0.5))
        d, _ = run(vehicle(), s, world)
        assert d.planner_status == "backing_away"

    def test_back_away_while_idle(self) -> None:
        """Without a goal an obstacle moving inside the margin is still backed away from."""
        world = obstacles(sphere(0.0, -1.2, ALT, 0.5))
        d, _ = run(vehicle(), ServiceState(), world)
        assert (d.state, d.planner_status) == ("holding", "backing_away")
        assert d.setpoint is not None and d.velocity is not None
        assert world.distance(d.setpoint) > SETTINGS.keep_out_m

    def test_back_away_while_cancelled(self) -> None:
        """An operator hold does not keep the vehicle inside the margin of an obstacle."""
        world = obstacles(sphere(0.0, -1.2, ALT, 0.5))
        d, _ = run(vehicle(), cancel(with_goal((10.0, 0.0, ALT))), world)
        assert (d.state, d.planner_status) == ("holding", "backing_away")
        assert d.setpoint is not None
        assert world.distance(d.setpoint) > SETTINGS.keep_out_m


class TestSetWaypoints:
    def test_goal_inside_an_obstacle_is_refused(self) -> None:
        """A goal inside an obstacle is refused with a reason naming it; the state is unchanged."""
        world = obstacles(sphere(10.0, 0.0, ALT, 1.0))
        before = with_goal((0.0, 10.0, ALT), world=world)
        after, error = set_waypoints(
            before, (vec(0.0, 5.0, ALT), vec(10.0, 0.2, ALT)), world, SETTINGS.keep_out_m
        )
        assert after is before
        assert error is not None and "waypoint 1 [10.00, 0.20, -5.00]" in error
        assert "refused" in error

    def test_goal_inside_the_keep_out_is_refused(self) -> None:
        """A goal outside the solid but closer than radius + margin to it is refused too."""
        world = obstacles(sphere(10.0, 0.0, ALT, 1.0))
        _, error = set_waypoints(ServiceState(), (vec(8.5, 0.0, ALT),), world, SETTINGS.keep_out_m)
        assert error is not None and "0.50 m from an obstacle surface" in error

    def test_no_waypoints_is_refused(self) -> None:
        """An empty waypoint list is refused."""
        state = ServiceState()
        after, error = set_waypoints(state, (), EMPTY, SETTINGS.keep_out_m)
        assert after is state and error == "no waypoints given"

    def test_new_goal_replaces_the_old_one(self) -> None:
        """An accepted goal replaces the waypoints, restarts at the first and clears a cancel."""
        s = cancel(with_goal((10.0, 0.0, ALT), (10.0, 10.0, ALT)))
        s = replace(s, index=1)
        s, error = set_waypoints(s, (vec(-3.0, 0.0, ALT),), EMPTY, SETTINGS.keep_out_m)
        assert error is None and s.index == 0 and not s.cancelled and len(s.waypoints) == 1
        d, _ = run(vehicle(), s)
        assert d.goal is not None
        np.testing.assert_allclose(d.goal, vec(-3.0, 0.0, ALT))


# --- properties over random vehicles and obstacle fields ---------------------------------------

coords = st.floats(-6.0, 6.0, allow_nan=False)
altitudes = st.floats(-8.0, -2.0, allow_nan=False)
speeds = st.floats(-3.0, 3.0, allow_nan=False)
ages = st.one_of(st.floats(0.0, 10.0), st.just(math.inf))


@st.composite
def primitives(draw: st.DrawFn) -> Primitive:
    kind = draw(st.sampled_from(["sphere", "disc", "point", "segment", "polygon", "wall"]))
    x, y, z = draw(coords), draw(coords), draw(altitudes)
    if kind == "sphere":
        return sphere(x, y, z, draw(st.floats(0.1, 1.5)))
    if kind == "disc":
        return Primitive("sphere", vec(x, y)[None, :], draw(st.floats(0.1, 1.5)))
    if kind == "point":
        return Primitive("point", vec(x, y, z)[None, :], draw(st.floats(0.0, 0.5)))
    if kind == "segment":
        dx, dy = draw(st.floats(-3, 3)), draw(st.floats(-3, 3))
        return Primitive("segment", np.array([[x, y], [x + dx, y + dy]]), draw(st.floats(0, 0.3)))
    if kind == "polygon":
        w, h = draw(st.floats(0.2, 2.5)), draw(st.floats(0.2, 2.5))
        return Primitive("polygon", np.array([[x, y], [x + w, y], [x + w, y + h], [x, y + h]]))
    dx, dy = draw(st.floats(-3, 3)), draw(st.floats(-3, 3))
    return Primitive("polyline", np.array([[x, y], [x + dx, y], [x + dx, y + dy]]))


worlds = st.lists(primitives(), min_size=0, max_size=6).map(
    lambda prims: obstacles(*prims) if prims else EMPTY
)
positions = st.tuples(coords, coords, altitudes)
velocities = st.tuples(speeds, speeds, st.floats(-1.0, 1.0))
PROPERTY_SETTINGS = settings(
    max_examples=150, deadline=None, suppress_health_check=[HealthCheck.too_slow]
)
# Of PROPERTY_SETTINGS' 150 examples, at least this many must reach the branch under test.
NAVIGATED_FLOOR = 100


def _prepared(
    world: ObstacleSet, goal: tuple[float, float, float], position: tuple[float, float, float]
) -> ServiceState:
    """A navigating state from one fresh tick at ``position`` (so holds may be latched)."""
    state, error = set_waypoints(ServiceState(), (vec(*goal),), world, SETTINGS.keep_out_m)
    assume(error is None)
    _, state = run(vehicle(position=position), state, world)
    return state


class TestProperties:
    @PROPERTY_SETTINGS
    @given(
        world=worlds,
        goal=positions,
        first=positions,
        now=positions,
        velocity=velocities,
        heartbeat_age=ages,
        position_age=ages,
        cancelled=st.booleans(),
        feed_dead=st.booleans(),
    )
    def test_no_motion_setpoint_from_stale_data(
        self,
        world: ObstacleSet,
        goal: tuple[float, float, float],
        first: tuple[float, float, float],
        now: tuple[float, float, float],
        velocity: tuple[float, float, float],
        heartbeat_age: float,
        position_age: float,
        cancelled: bool,
        feed_dead: bool,
    ) -> None:
        """A position older than position_timeout_s or a heartbeat older than link_timeout_s
        never gives a velocity feed-forward, and any setpoint is the hold latched before."""
        assume(
            heartbeat_age > SETTINGS.link_timeout_s or position_age > SETTINGS.position_timeout_s
        )
        state = _prepared(world, goal, first)
        if cancelled:
            state = cancel(state)
        vin = vehicle(
            position=now,
            velocity=velocity,
            heartbeat_age_s=heartbeat_age,
            position_age_s=position_age,
        )
        d, after = run(vin, state, world, feeds="required feed dead" if feed_dead else None)
        assert d.velocity is None
        if d.setpoint is not None:
            assert state.hold_point is not None
            np.testing.assert_array_equal(d.setpoint, state.hold_point)
        if heartbeat_age > SETTINGS.link_timeout_s:
            assert d.setpoint is None
            if not math.isinf(heartbeat_age):
                assert after.hold_point is None

    def test_navigating_setpoint_is_safe_and_near(self) -> None:
        """From fresh data, a navigating setpoint's straight segment from the position keeps the
        robot radius from every surface and lies within the stopping distance from full speed
        plus one planner step; its feed-forward closes on no obstacle faster than it can stop
        before the keep-out; a back-away setpoint gains clearance and loses none elsewhere.
        Most examples navigate (a service that always holds would prove nothing here)."""
        outcomes: list[str] = []

        @PROPERTY_SETTINGS
        @given(world=worlds, goal=positions, position=positions, velocity=velocities)
        # On a polygon's edge, 2.2e-16 m off by rounding: e_OR ran along the edge, and so did the
        # back-away, to a setpoint at distance 0.
        @example(
            world=obstacles(
                *[sphere(0.0, 0.0, -2.0, 1.0)] * 5,
                Primitive("polygon", np.array([[1.875, 0], [4.375, 0], [4.375, 1], [1.875, 1]])),
            ),
            goal=(0.0, 0.0, -4.0),
            position=(2.46875, 1.0, -2.0),
            velocity=(0.0, 0.0, 0.0),
        )
        def navigating_setpoint(
            world: ObstacleSet,
            goal: tuple[float, float, float],
            position: tuple[float, float, float],
            velocity: tuple[float, float, float],
        ) -> None:
            state, error = set_waypoints(ServiceState(), (vec(*goal),), world, SETTINGS.keep_out_m)
            assume(error is None)
            p = vec(*position)
            d, _ = run(vehicle(position=position, velocity=velocity), state, world)
            nearest = world.distance(p)
            if d.planner_status == "backing_away":
                assert d.setpoint is not None and world.distance(d.setpoint) > nearest
                assert world.segment_clearance(p, d.setpoint) >= nearest - 1e-9
                outcomes.append("backing_away")
                return
            assume(d.state == "navigating")
            outcomes.append("navigating")
            assert d.setpoint is not None and d.velocity is not None
            assert world.segment_clearance(p, d.setpoint) >= SETTINGS.robot_radius_m
            accel = SETTINGS.max_accel_m_s2
            stopping = SETTINGS.max_speed_m_s**2 / (2 * accel)
            ahead = float(np.linalg.norm(d.setpoint - p))
            assert ahead <= max(stopping, SETTINGS.planner.step) + SETTINGS.planner.step + 1e-9
            assert float(np.linalg.norm(d.velocity)) <= SETTINGS.max_speed_m_s + 1e-9
            near = world.query(p, SETTINGS.keep_out_m + stopping)
            closing = -(near.normals @ d.velocity)
            room = np.maximum(near.distances - SETTINGS.keep_out_m, 0.0)
            assert np.all(closing <= np.sqrt(2 * accel * room) + 1e-9)

        navigating_setpoint()
        # assume() lets Hypothesis give up on a property that filters almost everything; the
        # floor makes a mostly-holding service fail too.
        assert outcomes.count("navigating") >= NAVIGATED_FLOOR, outcomes

    def test_setpoint_stays_near_a_vehicle_that_lags_or_jumps(self) -> None:
        """A tick after navigating, with the vehicle somewhere else (it lagged, or the estimate
        jumped), the setpoint is again within the stopping distance plus one step of where the
        vehicle is now, on a straight segment that keeps the robot radius. Most examples
        navigate on both ticks."""
        navigated: list[bool] = []

        @PROPERTY_SETTINGS
        @given(
            world=worlds,
            goal=positions,
            position=positions,
            jump=st.tuples(*[st.floats(-1.5, 1.5)] * 3),
        )
        def lag_or_jump(
            world: ObstacleSet,
            goal: tuple[float, float, float],
            position: tuple[float, float, float],
            jump: tuple[float, float, float],
        ) -> None:
            state, error = set_waypoints(ServiceState(), (vec(*goal),), world, SETTINGS.keep_out_m)
            assume(error is None)
            first, state = run(vehicle(position=position), state, world)
            assume(first.state == "navigating")
            now = vec(*position) + vec(*jump)
            d, _ = run(vehicle(position=tuple(now.tolist())), state, world)
            assume(d.state == "navigating" and d.planner_status != "backing_away")
            navigated.append(True)
            assert d.setpoint is not None
            stopping = SETTINGS.max_speed_m_s**2 / (2 * SETTINGS.max_accel_m_s2)
            ahead = float(np.linalg.norm(d.setpoint - now))
            assert ahead <= max(stopping, SETTINGS.planner.step) + SETTINGS.planner.step + 1e-9
            assert world.segment_clearance(now, d.setpoint) >= SETTINGS.robot_radius_m

        lag_or_jump()
        assert len(navigated) >= NAVIGATED_FLOOR, len(navigated)


class TestAutopilotTakeoff:
    """ArduCopter flies MAV_CMD_NAV_TAKEOFF itself, and any position target ends it
    (GCS_MAVLINK_Copter::handle_message_set_position_target_local_ned): nothing is streamed
    until the climb is over."""

    def climbing(self, z: float, done: bool = False, armed: bool = True) -> VehicleInput:
        return replace(
            vehicle(position=(0.0, 0.0, z)), autopilot_climbs=True, climb_done=done, armed=armed
        )

    def test_nothing_sent_during_the_climb(self) -> None:
        """Below the take-off altitude, armed or not yet: navigating, no setpoint, a reason."""
        s = request_takeoff(with_goal((10.0, 0.0, ALT)), vec(0.0, 0.0, 0.0), 5.0)
        for z, armed in ((0.0, False), (0.0, True), (-2.0, True), (-4.6, True)):
            d, s = run(self.climbing(z, armed=armed), s)
            assert d.state == "navigating" and d.setpoint is None and d.velocity is None
            assert d.reason is not None and d.reason.startswith("taking off")

    def test_mission_after_the_altitude_is_reached(self) -> None:
        """Within the goal tolerance of the take-off altitude the mission's setpoints begin."""
        s = request_takeoff(with_goal((10.0, 0.0, ALT)), vec(0.0, 0.0, 0.0), 5.0)
        d, s = run(self.climbing(-4.8), s)
        assert d.setpoint is not None and d.goal is not None
        np.testing.assert_allclose(d.goal, vec(10.0, 0.0, ALT))

    def test_mission_when_the_autopilot_reports_the_climb_done(self) -> None:
        """ArduCopter's IN_AIR after TAKEOFF ends the wait even short of the altitude."""
        s = request_takeoff(with_goal((10.0, 0.0, ALT)), vec(0.0, 0.0, 0.0), 5.0)
        d, _ = run(self.climbing(-4.0, done=True), s)
        assert d.state == "navigating" and d.setpoint is not None

    def test_bring_up_failed_holds_with_the_reason(self) -> None:
        """A failed bring-up holds, saying why, until a new goal clears it."""
        s = bring_up_failed(with_goal((10.0, 0.0, ALT)), "autopilot refused arm")
        d, s = run(vehicle(), s)
        assert d.state == "holding" and d.reason == "bring-up failed: autopilot refused arm"
        assert d.velocity is None
        s, error = set_waypoints(s, (vec(10.0, 0.0, ALT),), EMPTY, SETTINGS.keep_out_m)
        assert error is None
        d, _ = run(vehicle(), s)
        assert d.state == "navigating"
