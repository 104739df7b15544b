"""The stub's pilot modes as the real autopilots fly them with no RC: ArduCopter's LOITER
descends and lands (the throttle stick at its minimum), BRAKE holds; PX4's Hold stops at its
braking distance ahead, not back where the mode changed. The autopilot and the airframe are
stepped together (pure, simulated time)."""

from __future__ import annotations

import math

import pytest

from sitl.autopilot import MAV_RESULT_ACCEPTED, Autopilot
from sitl.kinematics import Limits, VehicleState, step

DT = 0.02
ALTITUDE_M = 5.0


def flying(flavor: str, velocity: tuple[float, float, float]) -> tuple[Autopilot, VehicleState]:
    ap = Autopilot(flavor, ekf_delay_s=0.0)  # type: ignore[arg-type]
    state = VehicleState(position=(0.0, 0.0, -ALTITUDE_M), velocity=velocity, on_ground=False)
    assert ap.arm(0.0, True, True, state) == MAV_RESULT_ACCEPTED
    return ap, state


def fly(ap: Autopilot, state: VehicleState, seconds: float, t0: float = 0.0) -> VehicleState:
    limits = Limits(max_speed_m_s=5.0, max_descent_m_s=3.0)
    t = t0
    while t < t0 + seconds:
        t += DT
        state = step(state, ap.update(t, state), limits, DT)
    return state


@pytest.mark.parametrize("mode", ["LOITER", "POSHOLD", "ALT_HOLD"])
def test_arducopter_throttle_modes_without_rc_descend_and_land_where_they_are(mode: str) -> None:
    ap, state = flying("ardupilot", (0.0, 0.0, 0.0))
    assert ap.request_mode(0.0, mode, state) == MAV_RESULT_ACCEPTED
    after_1s = fly(ap, state, 1.0)
    assert -after_1s.position[2] < ALTITUDE_M - 1.0  # coming down at the pilot's rate
    landed = fly(ap, after_1s, 5.0, 1.0)
    assert landed.on_ground and ap.armed and ap.mode == mode
    assert math.hypot(landed.position[0], landed.position[1]) < 0.1
    # ArduCopter's auto-disarm: DISARM_DELAY on the ground
    rested = fly(ap, landed, 11.0, 6.0)
    assert rested.on_ground and not ap.armed


def test_arducopter_brake_holds_its_altitude() -> None:
    ap, state = flying("ardupilot", (2.0, 0.0, 0.0))
    assert ap.request_mode(0.0, "BRAKE", state) == MAV_RESULT_ACCEPTED
    later = fly(ap, state, 8.0)
    assert abs(-later.position[2] - ALTITUDE_M) < 0.05 and not later.on_ground
    assert math.hypot(*later.velocity) < 0.05


def test_px4_hold_stops_at_its_braking_distance_ahead() -> None:
    """At 3 m/s north: MPC_ACC_HOR 3, MPC_JERK_AUTO 4 -> 3 (3 / 6 + 0.6) = 3.3 m ahead; the
    vehicle never comes back toward where the mode changed."""
    ap, state = flying("px4", (3.0, 0.0, 0.0))
    assert ap.request_mode(0.0, "AUTO.LOITER", state) == MAV_RESULT_ACCEPTED
    xs = []
    t = 0.0
    limits = Limits(max_speed_m_s=5.0, max_accel_m_s2=3.0)
    while t < 10.0:
        t += DT
        state = step(state, ap.update(t, state), limits, DT)
        xs.append(state.position[0])
    assert abs(xs[-1] - 3.3) < 0.05, xs[-1]
    assert max(xs) - xs[-1] < 0.05  # no overshoot and go back
    assert abs(-state.position[2] - ALTITUDE_M) < 0.05
