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


def _offboard_flight() -> tuple[Autopilot, VehicleState]:
    from sitl.autopilot import TYPE_MASK_POSITION_ONLY, Setpoint

    ap, state = flying("px4", (0.0, 0.0, 0.0))
    here = Setpoint(1, TYPE_MASK_POSITION_ONLY, state.position, (0.0, 0.0, 0.0), 0.0, 0.0)
    assert ap.setpoint(0.0, here, state) == "ignored: not in OFFBOARD"
    assert ap.request_mode(0.0, "OFFBOARD", state) == MAV_RESULT_ACCEPTED
    return ap, state


def _stream(ap: Autopilot, state: VehicleState, t0: float, t1: float) -> None:
    from sitl.autopilot import TYPE_MASK_POSITION_ONLY, Setpoint

    here = Setpoint(1, TYPE_MASK_POSITION_ONLY, state.position, (0.0, 0.0, 0.0), 0.0, 0.0)
    t = t0
    while t < t1:
        ap.setpoint(t, here, state)
        ap.update(t, state)
        t += 0.05


def test_px4_returns_to_offboard_when_the_stream_comes_back_after_its_fallback() -> None:
    """COM_OF_LOSS_T without setpoints: Hold (the fallback); setpoints again: OFFBOARD, by
    itself (the user's intended mode was never changed)."""
    ap, state = _offboard_flight()
    ap.update(1.5, state)
    assert ap.mode == "AUTO.LOITER"
    _stream(ap, state, 2.0, 2.2)
    assert ap.mode == "OFFBOARD"
    regained = [
        e for e in ap.drain_events() if e.kind == "mode" and e.details["mode"] == "OFFBOARD"
    ]
    assert regained[-1].details["reason"] == "offboard regained"


def test_px4_stays_in_a_hold_the_user_chose_while_setpoints_stream() -> None:
    """A Hold from a ground station is the user's new intended mode: the companion's stream
    going on (or coming back) does not take the vehicle back to OFFBOARD."""
    ap, state = _offboard_flight()
    ap.update(1.5, state)  # the fallback first, then the user's own Hold on top of it
    assert ap.request_mode(1.6, "AUTO.LOITER", state) == MAV_RESULT_ACCEPTED
    _stream(ap, state, 2.0, 12.0)
    assert ap.mode == "AUTO.LOITER"
    ap2, state2 = _offboard_flight()
    assert ap2.request_mode(0.5, "AUTO.LOITER", state2) == MAV_RESULT_ACCEPTED
    _stream(ap2, state2, 0.5, 10.0)
    assert ap2.mode == "AUTO.LOITER"
