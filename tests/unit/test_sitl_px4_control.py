"""PX4's position-controller cascade in the stub (sitl/px4_control.py): it lags as the real PX4
SITL does (docs/stub-fidelity.md, section PX4, has the measurements these figures come from)."""

from __future__ import annotations

import math

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from sitl.kinematics import Command, Limits, VehicleState
from sitl.kinematics import step as kinematic_step
from sitl.px4_control import Px4ControlState, Px4Gains, _constrain_xy, step

DT = 0.02
LIMITS = Limits(max_speed_m_s=12.0, max_climb_m_s=3.0, max_descent_m_s=1.5, max_accel_m_s2=3.0)
HOVER = VehicleState(position=(0.0, 0.0, -5.0), on_ground=False)


def trapezoid(t: float) -> tuple[float, float]:
    """(distance, speed) along x of the real-SITL experiment: 2 m/s^2 up to 2 m/s, cruise, brake
    at 2 m/s^2 to a stop 8 m on (what the service commands on its way to a keep-out)."""
    acc, vmax, dist = 2.0, 2.0, 8.0
    ta = vmax / acc
    da = 0.5 * acc * ta * ta
    tc = (dist - 2 * da) / vmax
    total = 2 * ta + tc
    if t < ta:
        return 0.5 * acc * t * t, acc * t
    if t < ta + tc:
        return da + vmax * (t - ta), vmax
    if t < total:
        r = total - t
        return dist - 0.5 * acc * r * r, acc * r
    return dist, 0.0


def fly_trapezoid(px4: bool) -> tuple[float, float]:
    """(furthest x reached beyond the stop point, peak speed) of the trapezoid, pos+vel
    setpoints at 20 Hz (as the daemon streams them)."""
    state, control = HOVER, Px4ControlState()
    command = Command()
    furthest, peak, t = -math.inf, 0.0, 0.0
    while t < 10.0:
        if round(t / DT) % 3 == 0:  # a new setpoint every 0.06 s, about 20 Hz
            s, v = trapezoid(t)
            command = Command(position=(s, 0.0, -5.0), velocity=(v, 0.0, 0.0))
        if px4:
            state, control = step(state, control, command, LIMITS, Px4Gains(), DT)
        else:
            state = kinematic_step(state, command, LIMITS, DT)
        furthest = max(furthest, state.position[0] - 8.0)
        peak = max(peak, math.hypot(state.velocity[0], state.velocity[1]))
        t += DT
    return furthest, peak


class TestPx4Lag:
    def test_a_commanded_stop_overshoots_as_real_px4_does(self) -> None:
        """Braking at 2 m/s^2 from 2 m/s to a stop point: real PX4 SITL went 0.57 m past it and
        peaked at 2.45 m/s; the cascade goes 0.3 to 0.8 m past (the velocity integrator that
        held SIH's drag pushes on: without it, 0.03 m), the kinematic model < 0.1 m."""
        overshoot, peak = fly_trapezoid(px4=True)
        assert 0.3 <= overshoot <= 0.8, overshoot
        assert 2.0 <= peak <= 2.6, peak
        kinematic_overshoot, _ = fly_trapezoid(px4=False)
        assert kinematic_overshoot < 0.1

    def test_a_setpoint_takes_effect_after_the_delay(self) -> None:
        """The fitted 0.3 s from setpoint to response: 0.26 s after a new setpoint the vehicle
        has not moved; a second later it is on its way."""
        state, control = HOVER, Px4ControlState()
        command = Command(position=(5.0, 0.0, -5.0))
        for _ in range(13):  # 0.26 s
            state, control = step(state, control, command, LIMITS, Px4Gains(), DT)
        assert abs(state.position[0]) < 1e-6
        for _ in range(50):
            state, control = step(state, control, command, LIMITS, Px4Gains(), DT)
        assert state.position[0] > 0.3

    def test_a_position_step_settles_on_the_setpoint(self) -> None:
        """A 5 m step: PX4 peaked near 2.7 m/s and settled within 0.1 m; so does the cascade."""
        state, control = HOVER, Px4ControlState()
        command = Command(position=(5.0, 0.0, -5.0))
        peak = 0.0
        for _ in range(round(10.0 / DT)):
            state, control = step(state, control, command, LIMITS, Px4Gains(), DT)
            peak = max(peak, state.velocity[0])
        assert 2.0 <= peak <= 3.2, peak
        assert math.dist(state.position, (5.0, 0.0, -5.0)) < 0.1

    def test_on_the_ground_without_a_climb_it_stays(self) -> None:
        """A landed vehicle told to go sideways stays: no sliding on the ground."""
        ground = VehicleState(position=(0.0, 0.0, 0.0), on_ground=True)
        state, control = ground, Px4ControlState()
        for _ in range(100):
            state, control = step(
                state, control, Command(position=(3.0, 0.0, 0.0)), LIMITS, Px4Gains(), DT
            )
        assert state.on_ground and state.position == (0.0, 0.0, 0.0)

    def test_a_climb_setpoint_lifts_off_after_the_delay(self) -> None:
        """OFFBOARD take-off: a setpoint 3 m up lifts a landed vehicle and it climbs to it."""
        state, control = VehicleState(), Px4ControlState()
        for _ in range(round(8.0 / DT)):
            state, control = step(
                state, control, Command(position=(0.0, 0.0, -3.0)), LIMITS, Px4Gains(), DT
            )
        assert not state.on_ground and abs(state.position[2] + 3.0) < 0.2

    def test_motors_off_in_the_air_falls(self) -> None:
        state, control = HOVER, Px4ControlState()
        state, control = step(state, control, Command(motors=False), LIMITS, Px4Gains(), DT)
        assert state.velocity[2] > 0


class TestConstrainXy:
    @settings(max_examples=200, deadline=None)
    @given(
        st.tuples(st.floats(-20, 20), st.floats(-20, 20)),
        st.tuples(st.floats(-20, 20), st.floats(-20, 20)),
        st.floats(0.1, 15.0),
    )
    def test_within_the_limit_and_the_position_part_first(
        self, v0: tuple[float, float], v1: tuple[float, float], limit: float
    ) -> None:
        """ControlMath::constrainXY: never above the limit; the sum itself when it fits; the
        position part whole when it fits alone."""
        out = _constrain_xy(v0, v1, limit)
        assert math.hypot(*out) <= limit + 1e-6
        total = (v0[0] + v1[0], v0[1] + v1[1])
        if math.hypot(*total) <= limit:
            assert out == pytest.approx(total)
        elif math.hypot(*v0) < limit:
            # v0 + s v1 with s in [0, 1]: the position part is kept whole
            assert math.hypot(*out) == pytest.approx(limit, abs=1e-6)


def test_gains_must_be_finite_and_not_negative() -> None:
    with pytest.raises(ValueError, match="delay_s"):
        Px4Gains(delay_s=-1.0)
