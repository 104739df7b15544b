"""Kinematics of the SITL stub: limits on every sample, convergence, ground contact, yaw."""

from __future__ import annotations

import itertools
import math

from hypothesis import given, settings
from hypothesis import strategies as st

from sitl.kinematics import Command, Limits, VehicleState, attitude, step, wrap_pi

LIMITS = Limits(max_speed_m_s=4.0, max_climb_m_s=2.0, max_descent_m_s=1.0, max_accel_m_s2=3.0)
DT = 0.02
coord = st.floats(-50, 50, allow_nan=False)
vec = st.tuples(coord, coord, st.floats(-30, -0.5))
vel = st.tuples(st.floats(-10, 10), st.floats(-10, 10), st.floats(-5, 5))


def fly(state: VehicleState, command: Command, seconds: float) -> list[VehicleState]:
    out = [state]
    for _ in range(round(seconds / DT)):
        out.append(step(out[-1], command, LIMITS, DT))
    return out


def airborne(position: tuple[float, float, float]) -> VehicleState:
    return VehicleState(position=position, on_ground=False)


class TestLimits:
    @settings(max_examples=40, deadline=None)
    @given(start=vec, target=vec, velocity=st.one_of(st.none(), vel))
    def test_speed_and_accel_limits_hold_on_every_sample(self, start, target, velocity) -> None:
        """Horizontal speed, climb, descent and acceleration stay within limits in the air."""
        samples = fly(airborne(start), Command(position=target, velocity=velocity), 6.0)
        for prev, cur in itertools.pairwise(samples):
            vx, vy, vz = cur.velocity
            assert math.hypot(vx, vy) <= LIMITS.max_speed_m_s + 1e-9
            assert -LIMITS.max_climb_m_s - 1e-9 <= vz <= LIMITS.max_descent_m_s + 1e-9
            if not cur.on_ground and not prev.on_ground:
                dv = [(a - b) / DT for a, b in zip(cur.velocity, prev.velocity, strict=True)]
                assert math.sqrt(sum(d * d for d in dv)) <= LIMITS.max_accel_m_s2 + 1e-6

    @settings(max_examples=30, deadline=None)
    @given(velocity=vel)
    def test_velocity_target_beyond_limits_is_clipped(self, velocity) -> None:
        """A velocity target beyond the limits is flown at the limit, never faster."""
        last = fly(airborne((0.0, 0.0, -50.0)), Command(velocity=velocity), 8.0)[-1]
        h_cmd = math.hypot(velocity[0], velocity[1])
        h = math.hypot(last.velocity[0], last.velocity[1])
        assert math.isclose(h, min(h_cmd, LIMITS.max_speed_m_s), abs_tol=1e-3)


class TestConvergence:
    @settings(max_examples=30, deadline=None)
    @given(start=vec, target=vec)
    def test_position_target_is_reached_and_held(self, start, target) -> None:
        """A position target is reached within 5 cm and the vehicle comes to rest there."""
        distance = math.dist(start, target)
        samples = fly(airborne(start), Command(position=target), 10.0 + distance)
        last = samples[-1]
        assert math.dist(last.position, target) < 0.05
        assert math.hypot(*last.velocity) < 0.05

    def test_no_overshoot_of_a_far_target(self) -> None:
        """Braking starts in time: a 30 m move never passes the target by more than 5 cm."""
        samples = fly(airborne((0.0, 0.0, -5.0)), Command(position=(30.0, 0.0, -5.0)), 20.0)
        assert max(s.position[0] for s in samples) < 30.05

    def test_velocity_feed_forward_adds_to_position_loop(self) -> None:
        """With position and velocity, the velocity is a feed-forward: on target it still moves."""
        state = airborne((0.0, 0.0, -5.0))
        held = fly(state, Command(position=(0.0, 0.0, -5.0)), 1.0)[-1]
        fed = fly(state, Command(position=(0.0, 0.0, -5.0), velocity=(1.0, 0.0, 0.0)), 1.0)[-1]
        assert held.velocity[0] == 0.0
        assert fed.velocity[0] > 0.3 and fed.position[0] > 0.1


class TestGround:
    def test_disarmed_on_ground_does_not_move(self) -> None:
        """Motors off on the ground: the vehicle stays where it is whatever the target."""
        state = VehicleState(position=(1.0, 2.0, 0.0))
        last = fly(state, Command(position=(9.0, 9.0, -5.0), motors=False), 2.0)[-1]
        assert last.position == (1.0, 2.0, 0.0) and last.on_ground

    def test_horizontal_target_on_ground_does_not_slide(self) -> None:
        """On the ground a target at ground level moves nothing (a multicopter does not slide)."""
        last = fly(VehicleState(), Command(position=(5.0, 0.0, 0.0)), 2.0)[-1]
        assert last.position == (0.0, 0.0, 0.0)

    def test_climb_target_lifts_off(self) -> None:
        """A target above the ground lifts the vehicle off."""
        last = fly(VehicleState(), Command(position=(0.0, 0.0, -3.0)), 6.0)[-1]
        assert not last.on_ground and abs(last.position[2] + 3.0) < 0.05

    def test_unpowered_vehicle_falls_to_the_ground(self) -> None:
        """Motors off in the air: it falls and ends on the ground, at rest."""
        samples = fly(airborne((0.0, 0.0, -10.0)), Command(motors=False), 3.0)
        assert samples[-1].on_ground and samples[-1].position[2] == 0.0
        assert samples[-1].velocity == (0.0, 0.0, 0.0)

    def test_descent_never_goes_below_ground(self) -> None:
        """A descent target below the ground stops at z = 0."""
        samples = fly(airborne((0.0, 0.0, -2.0)), Command(velocity=(0.0, 0.0, 1.0)), 5.0)
        assert all(s.position[2] <= 0.0 for s in samples)
        assert samples[-1].on_ground


class TestYaw:
    @settings(max_examples=30, deadline=None)
    @given(target=st.floats(-math.pi, math.pi))
    def test_yaw_target_reached_within_rate_limit(self, target: float) -> None:
        """A yaw target is reached, and the heading never turns faster than the yaw limit."""
        samples = fly(airborne((0.0, 0.0, -5.0)), Command(yaw_rad=target), 6.0)
        for prev, cur in itertools.pairwise(samples):
            turn = abs(wrap_pi(cur.yaw_rad - prev.yaw_rad))
            assert turn <= LIMITS.max_yaw_rate_rad_s * DT + 1e-9
        assert abs(wrap_pi(samples[-1].yaw_rad - target)) < 0.01

    def test_attitude_tilts_towards_acceleration(self) -> None:
        """Accelerating north pitches the nose down; accelerating east rolls right."""
        north = VehicleState(acceleration=(2.0, 0.0, 0.0), on_ground=False)
        east = VehicleState(acceleration=(0.0, 2.0, 0.0), on_ground=False)
        assert attitude(north)[1] < 0 and attitude(east)[0] > 0
