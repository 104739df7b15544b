"""Flavour logic of the SITL stub with an injected simulated clock (no sockets)."""

from __future__ import annotations

import math

import pytest
from hypothesis import given
from hypothesis import strategies as st

from sitl.autopilot import (
    COM_OF_LOSS_T_S,
    DISARM_DELAY_S,
    GUID_TIMEOUT_S,
    MAV_AUTOPILOT_ARDUPILOTMEGA,
    MAV_AUTOPILOT_PX4,
    MAV_FRAME_BODY_NED,
    MAV_FRAME_LOCAL_NED,
    MAV_FRAME_LOCAL_OFFSET_NED,
    MAV_LANDED_STATE_IN_AIR,
    MAV_LANDED_STATE_ON_GROUND,
    MAV_LANDED_STATE_TAKEOFF,
    MAV_MODE_FLAG_CUSTOM_MODE_ENABLED,
    MAV_MODE_FLAG_SAFETY_ARMED,
    MAV_RESULT_ACCEPTED,
    MAV_RESULT_DENIED,
    MAV_RESULT_FAILED,
    MAV_RESULT_TEMPORARILY_REJECTED,
    MAV_TYPE_QUADROTOR,
    MOT_SPOOL_TIME_S,
    PX4_MODES,
    TYPE_MASK_POSITION_ONLY,
    TYPE_MASK_POSITION_VELOCITY,
    TYPE_MASK_VELOCITY_ONLY,
    Autopilot,
    Setpoint,
    px4_custom_mode,
    px4_mode_name,
)
from sitl.kinematics import Limits, VehicleState, step

GROUND = VehicleState()
AIR = VehicleState(position=(1.0, 2.0, -5.0), on_ground=False)
DT = 0.02


def sp(
    mask: int,
    position=(10.0, 0.0, -5.0),
    velocity=(1.0, 0.0, 0.0),
    frame: int = MAV_FRAME_LOCAL_NED,
) -> Setpoint:
    return Setpoint(frame, mask, position, velocity, 0.0, 0.0)


def ready(flavor: str) -> Autopilot:
    """An autopilot whose EKF is ready at t = 0."""
    return Autopilot(flavor, ekf_delay_s=0.0)  # type: ignore[arg-type]


def guided_in_air() -> Autopilot:
    ap = ready("ardupilot")
    assert ap.request_mode(0.0, "GUIDED", AIR) == MAV_RESULT_ACCEPTED
    assert ap.arm(0.0, True, False, AIR) == MAV_RESULT_ACCEPTED
    return ap


def stream(ap: Autopilot, t0: float, t1: float, state: VehicleState, rate_hz: float = 20.0):
    t = t0
    while t <= t1 + 1e-9:
        ap.setpoint(t, sp(TYPE_MASK_POSITION_ONLY), state)
        t += 1.0 / rate_hz
    return t1


class TestHeartbeat:
    def test_ardupilot_heartbeat_numbers(self) -> None:
        """ArduCopter: quadrotor, autopilot 3, GUIDED is custom mode 4, armed flag when armed."""
        ap = guided_in_air()
        vtype, autopilot, base, custom, _ = ap.heartbeat()
        assert (vtype, autopilot, custom) == (MAV_TYPE_QUADROTOR, MAV_AUTOPILOT_ARDUPILOTMEGA, 4)
        assert base & MAV_MODE_FLAG_CUSTOM_MODE_ENABLED and base & MAV_MODE_FLAG_SAFETY_ARMED

    def test_px4_offboard_custom_mode_packing(self) -> None:
        """PX4: OFFBOARD is main mode 6 in bits 16-23; AUTO.LOITER is main 4, sub 3 in 24-31."""
        assert px4_custom_mode(*PX4_MODES["OFFBOARD"]) == 6 << 16
        assert px4_custom_mode(*PX4_MODES["AUTO.LOITER"]) == (4 << 16) | (3 << 24)
        ap = ready("px4")
        assert ap.heartbeat()[1] == MAV_AUTOPILOT_PX4

    @given(name=st.sampled_from(sorted(PX4_MODES)))
    def test_px4_mode_numbers_round_trip(self, name: str) -> None:
        """Every PX4 mode the stub flies decodes back from its custom_mode to its name."""
        assert px4_mode_name(px4_custom_mode(*PX4_MODES[name])) == name

    def test_disarmed_heartbeat_has_no_armed_flag(self) -> None:
        """A disarmed vehicle does not set MAV_MODE_FLAG_SAFETY_ARMED."""
        assert not ready("px4").heartbeat()[2] & MAV_MODE_FLAG_SAFETY_ARMED


class TestArming:
    @pytest.mark.parametrize(
        ("flavor", "refusal"),
        [("ardupilot", MAV_RESULT_FAILED), ("px4", MAV_RESULT_TEMPORARILY_REJECTED)],
    )
    def test_no_arming_before_position_estimate(self, flavor: str, refusal: int) -> None:
        """Arming before the EKF delay is refused the way each autopilot answers, then allowed."""
        ap = Autopilot(flavor, ekf_delay_s=3.0)  # type: ignore[arg-type]
        assert not ap.position_ready(2.9)
        assert ap.arm(2.9, True, False, GROUND) == refusal
        assert ap.arm(3.0, True, False, GROUND) == MAV_RESULT_ACCEPTED

    def test_force_arm_skips_checks(self) -> None:
        """param2 = 21196 (force) arms even before the position estimate."""
        ap = Autopilot("ardupilot", ekf_delay_s=3.0)
        assert ap.arm(0.0, True, True, GROUND) == MAV_RESULT_ACCEPTED and ap.armed

    def test_ardupilot_guided_refused_before_ekf(self) -> None:
        """GUIDED needs a position: refused with FAILED before the estimate is ready."""
        ap = Autopilot("ardupilot", ekf_delay_s=3.0)
        assert ap.request_mode(1.0, "GUIDED", GROUND) == MAV_RESULT_FAILED
        assert ap.mode == "STABILIZE"

    def test_disarm_in_air_needs_force(self) -> None:
        """Disarming in flight is refused unless forced."""
        ap = guided_in_air()
        assert ap.arm(1.0, False, False, AIR) == MAV_RESULT_FAILED and ap.armed
        assert ap.arm(1.0, False, True, AIR) == MAV_RESULT_ACCEPTED and not ap.armed

    def test_auto_disarm_on_ground_after_delay(self) -> None:
        """Armed on the ground without a takeoff, it disarms itself after 10 s."""
        ap = ready("ardupilot")
        ap.request_mode(0.0, "GUIDED", GROUND)
        ap.arm(0.0, True, False, GROUND)
        ap.update(9.9, GROUND)
        assert ap.armed
        ap.update(10.0, GROUND)
        assert not ap.armed

    def test_ardupilot_land_mode_not_armable(self) -> None:
        """ArduCopter refuses to arm in LAND."""
        ap = ready("ardupilot")
        ap.request_mode(0.0, "LAND", GROUND)
        assert ap.arm(0.0, True, False, GROUND) == MAV_RESULT_FAILED

    def test_unknown_mode_number(self) -> None:
        """A custom mode the flavour lacks: ArduPilot FAILED, PX4 DENIED."""
        assert ready("ardupilot").request_mode_number(0.0, 1, 99, GROUND) == MAV_RESULT_FAILED
        assert ready("px4").request_mode_number(0.0, 1, 9 << 16, GROUND) == MAV_RESULT_DENIED


class TestTakeoffLand:
    def test_ardupilot_takeoff_needs_guided_and_armed(self) -> None:
        """NAV_TAKEOFF fails unless GUIDED and armed; then climbs to param7 above home."""
        ap = ready("ardupilot")
        assert ap.takeoff(0.0, 5.0, GROUND) == MAV_RESULT_FAILED
        ap.request_mode(0.0, "GUIDED", GROUND)
        assert ap.takeoff(0.0, 5.0, GROUND) == MAV_RESULT_FAILED
        ap.arm(0.0, True, False, GROUND)
        assert ap.takeoff(0.0, 5.0, GROUND) == MAV_RESULT_ACCEPTED
        state = fly(ap, GROUND, 0.0, 8.0)
        assert abs(state.position[2] + 5.0) < 0.25 and ap.mode == "GUIDED"

    def test_px4_takeoff_altitude_is_amsl_then_loiter(self) -> None:
        """PX4 reads param7 as AMSL: home 488 m, param7 491 -> 3 m; AUTO.LOITER once there."""
        ap = Autopilot("px4", ekf_delay_s=0.0, home_alt_m=488.0)
        ap.arm(0.0, True, False, GROUND)
        assert ap.takeoff(0.0, 491.0, GROUND) == MAV_RESULT_ACCEPTED
        assert ap.mode == "AUTO.TAKEOFF"
        state = fly(ap, GROUND, 0.0, 8.0)
        assert abs(state.position[2] + 3.0) < 0.25 and ap.mode == "AUTO.LOITER"

    def test_land_descends_and_disarms(self) -> None:
        """NAV_LAND: the vehicle descends to the ground and disarms there."""
        ap = guided_in_air()
        assert ap.land(0.0, AIR) == MAV_RESULT_ACCEPTED and ap.mode == "LAND"
        state = fly(ap, AIR, 0.0, 12.0)
        assert state.on_ground and not ap.armed


def fly(ap: Autopilot, state: VehicleState, t0: float, t1: float) -> VehicleState:
    limits = Limits()
    t = t0
    while t < t1:
        t += DT
        state = step(state, ap.update(t, state), limits, DT)
    return state


class TestArduPilotSetpoints:
    def test_ignored_outside_guided(self) -> None:
        """Outside GUIDED a setpoint is ignored and the vehicle keeps holding."""
        ap = ready("ardupilot")
        ap.request_mode(0.0, "LOITER", AIR)
        ap.arm(0.0, True, False, AIR)
        assert ap.setpoint(0.0, sp(TYPE_MASK_POSITION_ONLY), AIR).startswith("ignored")
        assert ap.update(0.1, AIR).position == AIR.position

    @pytest.mark.parametrize(
        ("mask", "position", "velocity"),
        [
            (TYPE_MASK_POSITION_ONLY, True, False),
            (TYPE_MASK_VELOCITY_ONLY, False, True),
            (TYPE_MASK_POSITION_VELOCITY, True, True),
        ],
    )
    def test_type_mask_selects_fields(self, mask: int, position: bool, velocity: bool) -> None:
        """0x0DF8 flies the position, 0x0DC7 the velocity, 0x0DC0 both."""
        ap = guided_in_air()
        assert ap.setpoint(0.0, sp(mask), AIR) == "followed"
        command = ap.update(0.02, AIR)
        assert (command.position is not None) == position
        assert (command.velocity is not None) == velocity

    def test_velocity_times_out_after_guid_timeout(self) -> None:
        """A velocity target is dropped after GUID_TIMEOUT (3 s) without updates: it stops."""
        ap = guided_in_air()
        ap.setpoint(0.0, sp(TYPE_MASK_VELOCITY_ONLY), AIR)
        assert ap.update(GUID_TIMEOUT_S - 0.01, AIR).velocity == (1.0, 0.0, 0.0)
        command = ap.update(GUID_TIMEOUT_S + 0.01, AIR)
        assert command.velocity is None and command.position == AIR.position

    def test_position_target_is_held_past_the_timeout(self) -> None:
        """A position target stays in force long after GUID_TIMEOUT."""
        ap = guided_in_air()
        ap.setpoint(0.0, sp(TYPE_MASK_POSITION_ONLY), AIR)
        assert ap.update(60.0, AIR).position == (10.0, 0.0, -5.0)

    def test_unsupported_frame_stops_the_vehicle(self) -> None:
        """A frame other than LOCAL_NED / *_OFFSET_NED / BODY_* stops it where it is."""
        ap = guided_in_air()
        ap.setpoint(0.0, sp(TYPE_MASK_VELOCITY_ONLY), AIR)
        assert ap.setpoint(0.1, sp(TYPE_MASK_VELOCITY_ONLY, frame=0), AIR).startswith("stopped")
        command = ap.update(0.2, AIR)
        assert command.velocity is None and command.position == AIR.position

    def test_offset_frame_is_relative_to_the_vehicle(self) -> None:
        """LOCAL_OFFSET_NED positions are added to the current position."""
        ap = guided_in_air()
        ap.setpoint(0.0, sp(TYPE_MASK_POSITION_ONLY, frame=MAV_FRAME_LOCAL_OFFSET_NED), AIR)
        assert ap.update(0.02, AIR).position == (11.0, 2.0, -10.0)

    def test_body_frame_velocity_is_rotated_by_heading(self) -> None:
        """BODY_NED velocities are along the heading: facing east, forward is +y."""
        ap = guided_in_air()
        east = VehicleState(position=AIR.position, yaw_rad=math.pi / 2, on_ground=False)
        ap.setpoint(0.0, sp(TYPE_MASK_VELOCITY_ONLY, frame=MAV_FRAME_BODY_NED), east)
        vx, vy, _ = ap.update(0.02, east).velocity or (0, 0, 0)
        assert abs(vx) < 1e-9 and abs(vy - 1.0) < 1e-9

    def test_setpoints_on_ground_wait_for_takeoff(self) -> None:
        """Armed in GUIDED on the ground, a setpoint does not lift the vehicle (needs takeoff)."""
        ap = ready("ardupilot")
        ap.request_mode(0.0, "GUIDED", GROUND)
        ap.arm(0.0, True, False, GROUND)
        ap.setpoint(0.0, sp(TYPE_MASK_POSITION_ONLY), GROUND)
        assert fly(ap, GROUND, 0.0, 2.0).on_ground


class TestPx4Offboard:
    def test_offboard_refused_without_a_stream(self) -> None:
        """OFFBOARD with no setpoints before: TEMPORARILY_REJECTED."""
        ap = ready("px4")
        assert ap.request_mode(0.0, "OFFBOARD", GROUND) == MAV_RESULT_TEMPORARILY_REJECTED

    def test_offboard_accepted_after_one_setpoint(self) -> None:
        """One setpoint, then OFFBOARD at once (MAVSDK's set-then-start): accepted, as
        offboardCheck.cpp asks only for a setpoint younger than COM_OF_LOSS_T."""
        ap = ready("px4")
        ap.setpoint(0.0, sp(TYPE_MASK_POSITION_ONLY), GROUND)
        assert ap.request_mode(0.0, "OFFBOARD", GROUND) == MAV_RESULT_ACCEPTED
        assert ap.mode == "OFFBOARD"

    def test_offboard_refused_with_a_setpoint_older_than_com_of_loss_t(self) -> None:
        """The one setpoint must be recent: COM_OF_LOSS_T after it, OFFBOARD is refused."""
        ap = ready("px4")
        ap.setpoint(0.0, sp(TYPE_MASK_POSITION_ONLY), GROUND)
        assert ap.request_mode(COM_OF_LOSS_T_S - 0.01, "OFFBOARD", GROUND) == MAV_RESULT_ACCEPTED
        ap2 = ready("px4")
        ap2.setpoint(0.0, sp(TYPE_MASK_POSITION_ONLY), GROUND)
        assert (
            ap2.request_mode(COM_OF_LOSS_T_S + 0.01, "OFFBOARD", GROUND)
            == MAV_RESULT_TEMPORARILY_REJECTED
        )

    def test_offboard_refused_without_a_valid_local_position(self) -> None:
        """A recent setpoint but no position estimate yet (local_position_invalid): refused."""
        ap = Autopilot("px4", ekf_delay_s=5.0)
        ap.setpoint(1.0, sp(TYPE_MASK_POSITION_ONLY), GROUND)
        assert ap.request_mode(1.0, "OFFBOARD", GROUND) == MAV_RESULT_TEMPORARILY_REJECTED

    def test_offboard_lost_after_com_of_loss_t(self) -> None:
        """COM_OF_LOSS_T (1 s) after the last setpoint, not before: the COM_OBL_RC_ACT Hold,
        AUTO.LOITER where the vehicle is."""
        ap = ready("px4")
        stream(ap, 0.0, 1.0, AIR)
        ap.request_mode(1.0, "OFFBOARD", AIR)
        ap.arm(1.0, True, False, AIR)
        ap.update(1.0 + COM_OF_LOSS_T_S - 0.01, AIR)
        assert ap.mode == "OFFBOARD"
        command = ap.update(1.0 + COM_OF_LOSS_T_S + 0.01, AIR)
        assert ap.mode == "AUTO.LOITER" and command.position == AIR.position
        assert any(e.kind == "offboard_lost" for e in ap.drain_events())

    def test_unsupported_frame_ignored_and_not_proof_of_life(self) -> None:
        """LOCAL_OFFSET_NED is not a PX4 offboard frame: ignored, it does not feed the stream."""
        ap = ready("px4")
        for i in range(30):
            out = ap.setpoint(i * 0.05, sp(TYPE_MASK_POSITION_ONLY, frame=7), GROUND)
            assert out.startswith("ignored")
        assert ap.request_mode(1.5, "OFFBOARD", GROUND) == MAV_RESULT_TEMPORARILY_REJECTED

    def test_offboard_follows_and_can_take_off(self) -> None:
        """In OFFBOARD an armed vehicle follows a position setpoint off the ground."""
        ap = ready("px4")
        stream(ap, 0.0, 1.0, GROUND)
        ap.request_mode(1.0, "OFFBOARD", GROUND)
        assert ap.arm(1.0, True, False, GROUND) == MAV_RESULT_ACCEPTED
        state, t = GROUND, 1.0
        limits = Limits()
        while t < 10.0:
            ap.setpoint(t, sp(TYPE_MASK_POSITION_ONLY), state)
            state = step(state, ap.update(t, state), limits, DT)
            t += DT
        assert math.dist(state.position, (10.0, 0.0, -5.0)) < 0.3
        assert ap.mode == "OFFBOARD"

    def test_arming_in_offboard_needs_the_stream(self) -> None:
        """Arming in OFFBOARD after the stream stopped: TEMPORARILY_REJECTED."""
        ap = ready("px4")
        stream(ap, 0.0, 1.0, GROUND)
        ap.request_mode(1.0, "OFFBOARD", GROUND)
        assert ap.arm(3.0, True, False, GROUND) == MAV_RESULT_TEMPORARILY_REJECTED


def armed_guided_on_ground() -> Autopilot:
    ap = ready("ardupilot")
    assert ap.request_mode(0.0, "GUIDED", GROUND) == MAV_RESULT_ACCEPTED
    assert ap.arm(0.0, True, False, GROUND) == MAV_RESULT_ACCEPTED
    return ap


class TestArduCopterTakeoffRules:
    """ArduCopter's GUIDED take-off as ArduCopter/GCS_MAVLink_Copter.cpp, mode_guided.cpp,
    takeoff.cpp and motors.cpp define it (sitl/autopilot/rules.py docstring)."""

    def test_position_target_on_the_ground_ends_the_takeoff(self) -> None:
        """A position target right after NAV_TAKEOFF ends the TakeOff sub-mode: the copter stays
        on the ground (ModeGuided::pos_control_run on a landed copter), its EXTENDED_SYS_STATE
        never says TAKEOFF, and it disarms DISARM_DELAY after arming."""
        ap = armed_guided_on_ground()
        assert ap.takeoff(1.0, 3.0, GROUND) == MAV_RESULT_ACCEPTED
        assert ap.setpoint(1.0, sp(TYPE_MASK_POSITION_ONLY, position=(0.0, 0.0, -3.0)), GROUND)
        state, t = GROUND, 1.0
        while t < DISARM_DELAY_S - DT:
            t += DT
            ap.setpoint(t, sp(TYPE_MASK_POSITION_ONLY, position=(0.0, 0.0, -3.0)), state)
            state = step(state, ap.update(t, state), Limits(), DT)
            assert state.on_ground and ap.landed_state(state) == MAV_LANDED_STATE_ON_GROUND
        assert ap.armed
        ap.update(DISARM_DELAY_S, state)
        assert not ap.armed

    @pytest.mark.parametrize("mask", [TYPE_MASK_VELOCITY_ONLY, TYPE_MASK_POSITION_VELOCITY])
    def test_velocity_targets_end_it_too(self, mask: int) -> None:
        """Velocity and position+velocity targets (set_vel_accel / set_pos_vel_accel) end the
        take-off the same way: no climb."""
        ap = armed_guided_on_ground()
        ap.takeoff(0.0, 3.0, GROUND)
        ap.setpoint(0.0, sp(mask, velocity=(0.0, 0.0, -1.0)), GROUND)
        assert fly(ap, GROUND, 0.0, 3.0).on_ground

    def test_unusable_frame_ends_the_takeoff(self) -> None:
        """A target in a frame GUIDED cannot use (ModeGuided::init(true)) ends it as well."""
        ap = armed_guided_on_ground()
        ap.takeoff(0.0, 3.0, GROUND)
        assert ap.setpoint(0.0, sp(TYPE_MASK_POSITION_ONLY, frame=6), GROUND).startswith("stopped")
        assert fly(ap, GROUND, 0.0, 3.0).on_ground

    def test_takeoff_left_alone_climbs_and_reports_takeoff_then_in_air(self) -> None:
        """Without targets the take-off climbs to param7, saying TAKEOFF on the way and IN_AIR
        once it is complete (GCS_MAVLINK_Copter::landed_state); a target then flies."""
        ap = armed_guided_on_ground()
        ap.takeoff(0.0, 3.0, GROUND)
        state, t, seen = GROUND, 0.0, set()
        while t < 10.0:
            t += DT
            state = step(state, ap.update(t, state), Limits(), DT)
            seen.add(ap.landed_state(state))
        assert abs(state.position[2] + 3.0) < 0.25
        assert MAV_LANDED_STATE_TAKEOFF in seen
        assert ap.landed_state(state) == MAV_LANDED_STATE_IN_AIR
        ap.setpoint(t, sp(TYPE_MASK_POSITION_ONLY, position=(4.0, 0.0, -3.0)), state)
        assert fly(ap, state, t, t + 8.0).position[0] > 3.5

    def test_target_after_lift_off_flies_from_the_air(self) -> None:
        """Once the copter has left the ground a target ends the climb but is flown (the copter
        is no longer landed)."""
        ap = armed_guided_on_ground()
        ap.takeoff(0.0, 3.0, GROUND)
        state = fly(ap, GROUND, 0.0, 1.0)
        assert not state.on_ground
        ap.setpoint(1.0, sp(TYPE_MASK_POSITION_ONLY, position=(0.0, 0.0, -1.5)), state)
        assert ap.landed_state(state) == MAV_LANDED_STATE_IN_AIR
        assert abs(fly(ap, state, 1.0, 6.0).position[2] + 1.5) < 0.1

    def test_landed_while_the_motors_spool_up(self) -> None:
        """After NAV_TAKEOFF the copter stays landed for MOT_SPOOL_TIME (0.5 s), then climbs."""
        ap = armed_guided_on_ground()
        ap.takeoff(1.0, 3.0, GROUND)
        spooling = fly(ap, GROUND, 1.0, 1.0 + MOT_SPOOL_TIME_S - 2 * DT)
        assert spooling.on_ground and ap.landed_state(spooling) == MAV_LANDED_STATE_ON_GROUND
        assert not fly(ap, spooling, 1.0 + MOT_SPOOL_TIME_S - 2 * DT, 2.0).on_ground

    def test_auto_disarm_counts_from_touch_down(self) -> None:
        """Landed again in GUIDED (a target on the ground), the copter disarms DISARM_DELAY after
        touching down, not at once although it armed long before (auto_disarm_begin restarts
        while not landed)."""
        ap = armed_guided_on_ground()
        ap.takeoff(0.0, 2.0, GROUND)
        state = fly(ap, GROUND, 0.0, 20.0)
        assert not state.on_ground and ap.armed
        ap.setpoint(20.0, sp(TYPE_MASK_POSITION_ONLY, position=(0.0, 0.0, 0.5)), state)
        t = 20.0
        while not state.on_ground:
            t += DT
            state = step(state, ap.update(t, state), Limits(), DT)
        touch_down = t
        fly(ap, state, t, touch_down + DISARM_DELAY_S - 0.1)
        assert ap.armed
        fly(ap, state, touch_down + DISARM_DELAY_S - 0.1, touch_down + DISARM_DELAY_S + 0.1)
        assert not ap.armed
