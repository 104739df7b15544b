"""MavlinkLink over real UDP on 127.0.0.1, with a small pymavlink peer playing the autopilot."""

from __future__ import annotations

import math
import os
import socket
import threading
import time
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

import pytest

from apf_companion.config import SigningConfig, VehicleConfig
from apf_companion.links.mavlink import (
    MASK_POSITION,
    MASK_POSITION_VELOCITY,
    MavlinkLink,
    SigningKeyError,
    load_signing_key,
    mavlink,
    mavutil,
)
from tests.helpers import free_udp_port

KEY_HEX = "00112233445566778899aabbccddeeff00112233445566778899aabbccddeeff"
OTHER_KEY = bytes(range(32))


class FakeClock:
    """Our clock under the test's control: arrival stamps and command timeouts follow it."""

    def __init__(self, t: float = 1000.0) -> None:
        self.t = t

    def __call__(self) -> float:
        return self.t

    @staticmethod
    def real() -> Callable[[], float]:
        """The real monotonic clock, for runs against the stub's own real-time loop."""
        return time.monotonic


def wait_for(predicate: Callable[[], Any], timeout_s: float = 5.0) -> Any:
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        value = predicate()
        if value:
            return value
        time.sleep(0.01)
    raise AssertionError("condition not met in time")


class Peer:
    """A pymavlink endpoint sending to the link's udpin port, as an autopilot would."""

    def __init__(self, port: int, system: int = 1, component: int = 1) -> None:
        self.conn = mavutil.mavlink_connection(
            f"udpout:127.0.0.1:{port}",
            source_system=system,
            source_component=component,
            dialect="ardupilotmega",
        )

    def heartbeat(
        self,
        autopilot: int = mavlink.MAV_AUTOPILOT_ARDUPILOTMEGA,
        custom_mode: int = 4,
        armed: bool = False,
    ) -> None:
        base = mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
        if armed:
            base |= mavlink.MAV_MODE_FLAG_SAFETY_ARMED
        self.conn.mav.heartbeat_send(
            mavlink.MAV_TYPE_QUADROTOR, autopilot, base, custom_mode, mavlink.MAV_STATE_ACTIVE
        )

    def position(self, x: float, y: float, z: float, boot_ms: int = 5000) -> None:
        self.conn.mav.local_position_ned_send(boot_ms, x, y, z, 0.5, 0.0, -0.1)

    def ack(self, command: int, result: int, target: tuple[int, int] = (1, 191)) -> None:
        self.conn.mav.command_ack_send(command, result, 0, 0, *target)

    def receive(self, kind: str, timeout_s: float = 5.0) -> Any:
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            msg = self.conn.recv_match(type=kind, blocking=True, timeout=0.1)
            if msg is not None:
                return msg
        raise AssertionError(f"no {kind} received")

    def close(self) -> None:
        self.conn.close()


@pytest.fixture
def port() -> int:
    return free_udp_port()


@pytest.fixture
def clock() -> FakeClock:
    return FakeClock()


def make_link(port: int, clock: Callable[[], float], **overrides: Any) -> MavlinkLink:
    cfg = VehicleConfig(mavlink_url=f"udpin:127.0.0.1:{port}", link_timeout_s=3.0, **overrides)
    return MavlinkLink(cfg, clock=clock)


@pytest.fixture
def link(port: int, clock: FakeClock) -> Iterator[MavlinkLink]:
    with make_link(port, clock) as opened:
        yield opened


@pytest.fixture
def peer(port: int, link: MavlinkLink) -> Iterator[Peer]:
    """An autopilot whose heartbeat the link has seen (so the link knows where to send)."""
    autopilot = Peer(port)
    autopilot.heartbeat()
    assert link.wait_heartbeat(5.0)
    yield autopilot
    autopilot.close()


class TestHeartbeat:
    def test_vehicle_heartbeat_read(self, link: MavlinkLink, port: int) -> None:
        """An ArduPilot heartbeat gives flavor, mode name, armed and status."""
        autopilot = Peer(port)
        autopilot.heartbeat(custom_mode=4, armed=True)
        assert link.wait_heartbeat(5.0)
        state = link.state()
        assert (state.flavor, state.mode, state.armed) == ("ardupilot", "GUIDED", True)
        assert state.system_status == mavlink.MAV_STATE_ACTIVE
        assert state.link_ok
        autopilot.close()

    def test_px4_custom_modes_decoded(self, link: MavlinkLink, port: int) -> None:
        """PX4's custom mode packs main mode << 16 and sub mode << 24: OFFBOARD, then LOITER."""
        autopilot = Peer(port)
        autopilot.heartbeat(autopilot=mavlink.MAV_AUTOPILOT_PX4, custom_mode=6 << 16)
        wait_for(lambda: link.state().mode == "OFFBOARD")
        assert link.state().flavor == "px4"
        autopilot.heartbeat(autopilot=mavlink.MAV_AUTOPILOT_PX4, custom_mode=(4 << 16) | (3 << 24))
        wait_for(lambda: link.state().mode == "LOITER")
        autopilot.close()

    def test_our_heartbeat(self, link: MavlinkLink, peer: Peer) -> None:
        """Our heartbeat is an onboard controller from system 1, component 191, in MAVLink 2."""
        link.send_heartbeat()
        msg = peer.receive("HEARTBEAT")
        assert msg.type == mavlink.MAV_TYPE_ONBOARD_CONTROLLER
        assert msg.autopilot == mavlink.MAV_AUTOPILOT_INVALID
        assert (msg.get_srcSystem(), msg.get_srcComponent()) == (1, 191)
        assert msg.get_msgbuf()[0] == 0xFD  # the MAVLink 2 start marker

    def test_no_heartbeat_times_out(self, link: MavlinkLink) -> None:
        """wait_heartbeat returns False when no vehicle speaks."""
        assert link.wait_heartbeat(0.2) is False
        assert link.link_lost()


class TestBelief:
    def test_only_configured_vehicle_believed(
        self, link: MavlinkLink, peer: Peer, port: int
    ) -> None:
        """Positions from another system id or another component are counted, not believed."""
        intruders = [Peer(port, system=2, component=1), Peer(port, system=1, component=2)]
        for intruder in intruders:
            intruder.position(50.0, 50.0, -50.0)
        wait_for(lambda: link.state().counters.other_source >= 2)
        assert link.state().position_ned is None
        peer.position(1.0, 2.0, -3.0)
        wait_for(lambda: link.state().position_ned == (1.0, 2.0, -3.0))
        for intruder in intruders:
            intruder.close()

    def test_position_stamped_on_arrival(
        self, link: MavlinkLink, peer: Peer, clock: FakeClock
    ) -> None:
        """position_time is our clock at arrival, whatever the autopilot's time_boot_ms says."""
        clock.t = 2000.0
        peer.position(1.0, 2.0, -3.0, boot_ms=123)
        state = wait_for(lambda: (s := link.state()).position_ned and s)
        assert state.position_time == 2000.0
        assert state.velocity_ned == pytest.approx((0.5, 0.0, -0.1))
        clock.t = 2000.7
        assert link.state().position_age_s == pytest.approx(0.7)

    def test_attitude_origin_landed(self, link: MavlinkLink, peer: Peer) -> None:
        """ATTITUDE yaw, GPS_GLOBAL_ORIGIN (over HOME_POSITION) and EXTENDED_SYS_STATE are read."""
        mav = peer.conn.mav
        mav.attitude_send(100, 0.0, 0.0, 1.25, 0.0, 0.0, 0.0)
        q = [1.0, 0.0, 0.0, 0.0]
        mav.home_position_send(-353632610, 1491652300, 600000, 0, 0, 0, q, 0, 0, 0)
        wait_for(lambda: link.state().global_origin is not None)
        mav.gps_global_origin_send(-353632620, 1491652310, 584000)
        wait_for(
            lambda: link.state().global_origin == pytest.approx((-35.363262, 149.165231, 584.0))
        )
        mav.home_position_send(0, 0, 0, 0, 0, 0, q, 0, 0, 0)
        mav.extended_sys_state_send(0, mavlink.MAV_LANDED_STATE_ON_GROUND)
        state = wait_for(lambda: (s := link.state()).landed is not None and s)
        assert state.landed is True
        assert state.yaw_rad == pytest.approx(1.25)
        assert state.global_origin == pytest.approx((-35.363262, 149.165231, 584.0))


class TestSetpoints:
    @pytest.mark.parametrize(
        ("velocity", "yaw", "mask"),
        [
            (None, None, MASK_POSITION),
            ((0.5, -0.5, 0.0), None, MASK_POSITION_VELOCITY),
            (None, 0.3, 0x09F8),
            ((0.5, -0.5, 0.0), 0.3, 0x09C0),
        ],
    )
    def test_setpoint_decoded_by_peer(
        self,
        link: MavlinkLink,
        peer: Peer,
        velocity: tuple[float, float, float] | None,
        yaw: float | None,
        mask: int,
    ) -> None:
        """The peer decodes frame LOCAL_NED, the documented type mask, target 1/1 and values."""
        assert link.send_position_target((1.0, 2.0, -3.0), velocity, yaw) == mask
        msg = peer.receive("SET_POSITION_TARGET_LOCAL_NED")
        assert msg.coordinate_frame == mavlink.MAV_FRAME_LOCAL_NED
        assert msg.type_mask == mask
        assert (msg.target_system, msg.target_component) == (1, 1)
        assert (msg.x, msg.y, msg.z) == (1.0, 2.0, -3.0)
        if velocity is not None:
            assert (msg.vx, msg.vy, msg.vz) == pytest.approx(velocity)
        if yaw is not None:
            assert msg.yaw == pytest.approx(yaw)

    def test_non_finite_setpoint_refused(self, link: MavlinkLink) -> None:
        """A NaN in a setpoint raises before anything is sent."""
        before = link.state().counters.sent
        with pytest.raises(ValueError, match="finite"):
            link.send_position_target((float("nan"), 0.0, -1.0))
        assert link.state().counters.sent == before


class TestCommands:
    def test_ack_fills_the_handle(self, link: MavlinkLink, peer: Peer) -> None:
        """arm() returns at once; its handle holds the MAV_RESULT when the ACK arrives."""
        handle = link.arm(True)
        assert handle.result() is None and not handle.done
        msg = peer.receive("COMMAND_LONG")
        assert msg.command == mavlink.MAV_CMD_COMPONENT_ARM_DISARM and msg.param1 == 1.0
        assert msg.confirmation == 0
        peer.ack(msg.command, mavlink.MAV_RESULT_ACCEPTED)
        assert handle.wait(5.0) == mavlink.MAV_RESULT_ACCEPTED
        assert handle.accepted

    def test_refusal_reported(self, link: MavlinkLink, peer: Peer) -> None:
        """A denied command ends with MAV_RESULT_DENIED and says so."""
        handle = link.takeoff(5.0)
        msg = peer.receive("COMMAND_LONG")
        assert msg.command == mavlink.MAV_CMD_NAV_TAKEOFF and msg.param7 == 5.0
        peer.ack(msg.command, mavlink.MAV_RESULT_DENIED)
        assert handle.wait(5.0) == mavlink.MAV_RESULT_DENIED
        assert "DENIED" in handle.describe()

    def test_retransmits_then_times_out(
        self, link: MavlinkLink, peer: Peer, clock: FakeClock
    ) -> None:
        """Unanswered, a command is sent 3 times with confirmation 0, 1, 2, then times out."""
        handle = link.land()
        confirmations = [peer.receive("COMMAND_LONG").confirmation]
        for _ in range(2):
            clock.t += 1.1
            confirmations.append(peer.receive("COMMAND_LONG").confirmation)
        assert confirmations == [0, 1, 2]
        clock.t += 1.1
        wait_for(lambda: handle.done)
        assert handle.timed_out and handle.result() is None

    def test_set_mode_ardupilot_guided(self, link: MavlinkLink, peer: Peer) -> None:
        """GUIDED on ArduCopter is DO_SET_MODE with custom mode 4."""
        link.set_mode("GUIDED")
        msg = peer.receive("COMMAND_LONG")
        assert msg.command == mavlink.MAV_CMD_DO_SET_MODE
        assert msg.param1 == mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED and msg.param2 == 4.0

    def test_set_mode_px4_offboard(self, link: MavlinkLink, peer: Peer) -> None:
        """OFFBOARD on PX4 is DO_SET_MODE with main mode 6, sub mode 0."""
        peer.heartbeat(autopilot=mavlink.MAV_AUTOPILOT_PX4, custom_mode=3 << 16)
        wait_for(lambda: link.state().flavor == "px4")
        link.set_mode("OFFBOARD")
        msg = peer.receive("COMMAND_LONG")
        assert (msg.param2, msg.param3) == (6.0, 0.0)

    def test_intervals_queue_behind_each_other(self, link: MavlinkLink, peer: Peer) -> None:
        """Two SET_MESSAGE_INTERVAL requests: the second goes out once the first is acked."""
        first, second = link.request_intervals({32: 20.0, 30: 0.0})
        msg = peer.receive("COMMAND_LONG")
        assert (msg.param1, msg.param2) == (32.0, 50000.0)
        assert second.attempts == 0
        peer.ack(mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, mavlink.MAV_RESULT_ACCEPTED)
        msg = peer.receive("COMMAND_LONG")
        assert (msg.param1, msg.param2) == (30.0, -1.0)
        assert first.wait(5.0) == mavlink.MAV_RESULT_ACCEPTED


class TestRobustness:
    def test_garbage_survived_and_counted(self, link: MavlinkLink, peer: Peer, port: int) -> None:
        """Random datagrams and a truncated frame are counted; the vehicle is still believed."""
        frame = peer.conn.mav.local_position_ned_encode(1, 9.0, 9.0, 9.0, 0, 0, 0).pack(
            peer.conn.mav
        )
        with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as raw:
            for blob in (os.urandom(200), b"\xfd" + os.urandom(60), frame[:-5], b"\x00" * 30):
                raw.sendto(blob, ("127.0.0.1", port))
        wait_for(lambda: link.state().counters.bad_data >= 1)
        peer.position(1.0, 1.0, -1.0)
        wait_for(lambda: link.state().position_ned == (1.0, 1.0, -1.0))
        assert link.state().counters.reader_errors == 0

    def test_restart_clears_state_and_asks_again(
        self, link: MavlinkLink, peer: Peer, clock: FakeClock
    ) -> None:
        """Heartbeats stop for longer than link_timeout_s: link lost; back: fresh state, the
        telemetry rates asked for again."""
        handle = link.request_intervals({32: 10.0})[0]
        peer.receive("COMMAND_LONG")
        peer.ack(mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, mavlink.MAV_RESULT_ACCEPTED)
        handle.wait(5.0)
        peer.position(1.0, 2.0, -3.0)
        wait_for(lambda: link.state().position_ned is not None)
        clock.t += 3.5
        assert link.link_lost()
        assert link.heartbeat_age_s() == pytest.approx(3.5)
        peer.heartbeat()
        wait_for(lambda: link.state().counters.restarts == 1)
        state = link.state()
        assert state.link_ok and state.position_ned is None
        msg = peer.receive("COMMAND_LONG")
        assert (msg.command, msg.param1) == (mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, 32.0)

    def test_boot_clock_going_back_is_a_restart(self, link: MavlinkLink, peer: Peer) -> None:
        """An autopilot that rebooted within the link timeout is noticed by time_boot_ms."""
        peer.position(1.0, 2.0, -3.0, boot_ms=600_000)
        wait_for(lambda: link.state().position_ned is not None)
        peer.position(0.0, 0.0, 0.0, boot_ms=2_000)
        wait_for(lambda: link.state().counters.restarts == 1)


@pytest.fixture
def key_file(tmp_path: Path) -> Path:
    path = tmp_path / "signing.key"
    path.write_text(KEY_HEX + "\n")
    path.chmod(0o600)
    return path


class TestSigning:
    def test_key_file_loads(self, key_file: Path) -> None:
        """64 hex digits in a 0600 file give the 32-byte key."""
        assert load_signing_key(key_file) == bytes.fromhex(KEY_HEX)

    @pytest.mark.parametrize("mode", [0o644, 0o640, 0o604, 0o620])
    def test_key_open_to_others_refused(self, key_file: Path, mode: int) -> None:
        """A key file readable or writable by group or others is refused, naming the fix."""
        key_file.chmod(mode)
        with pytest.raises(SigningKeyError, match="chmod 600"):
            load_signing_key(key_file)

    @pytest.mark.parametrize("text", ["abc", KEY_HEX[:-1] + "g", KEY_HEX + "00", ""])
    def test_malformed_key_refused(self, key_file: Path, text: str) -> None:
        """Not exactly 64 hex digits: refused."""
        key_file.write_text(text)
        with pytest.raises(SigningKeyError, match="64 hex digits"):
            load_signing_key(key_file)

    def test_link_refuses_open_key(self, key_file: Path, port: int, clock: FakeClock) -> None:
        """Building a link with a world-readable key fails with the key path in the error."""
        key_file.chmod(0o644)
        with pytest.raises(SigningKeyError, match=r"vehicle\.signing\.key_file"):
            make_link(port, clock, signing=SigningConfig(key_file=str(key_file)))

    def test_signed_link(self, key_file: Path, port: int, clock: FakeClock) -> None:
        """With signing on: signed packets believed, unsigned and wrongly signed ones dropped and
        counted, and what we send is signed with our link id."""
        signing = SigningConfig(key_file=str(key_file), link_id=7)
        with make_link(port, clock, signing=signing) as link:
            good, unsigned, forger = Peer(port), Peer(port), Peer(port)
            good.conn.setup_signing(bytes.fromhex(KEY_HEX), sign_outgoing=True, link_id=1)
            forger.conn.setup_signing(OTHER_KEY, sign_outgoing=True, link_id=2)
            unsigned.position(66.0, 0.0, 0.0)
            forger.position(77.0, 0.0, 0.0)
            wait_for(lambda: link.state().counters.unsigned_dropped >= 1)
            wait_for(lambda: link.state().counters.bad_signature >= 1)
            good.heartbeat()
            good.position(1.0, 2.0, -3.0)
            wait_for(lambda: link.state().position_ned == (1.0, 2.0, -3.0))
            unsigned.heartbeat(custom_mode=9)  # a forged LAND mode: ignored
            forger.position(88.0, 0.0, 0.0)
            wait_for(lambda: link.state().counters.unsigned_dropped >= 2)
            wait_for(lambda: link.state().counters.bad_signature >= 2)
            state = link.state()
            assert state.position_ned == (1.0, 2.0, -3.0) and state.mode == "GUIDED"
            link.send_heartbeat()
            msg = good.receive("HEARTBEAT")
            assert msg.get_signed() and msg.get_link_id() == 7
            for peer in (good, unsigned, forger):
                peer.close()


# ---- against the real SITL stub ------------------------------------------------------------


def fly_to(
    link: MavlinkLink, sitl: Any, target: tuple[float, float, float], timeout_s: float
) -> Any:
    """Stream position targets at 20 Hz until the stub's true position is within 0.3 m."""
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        link.send_position_target(target)
        truth = sitl.truth()
        if math.dist(truth.position, target) < 0.3:
            return truth
        time.sleep(0.05)
    raise AssertionError(f"never reached {target}: at {sitl.truth().position}")


def accepted(handle: Any) -> None:
    assert handle.wait(5.0) == mavlink.MAV_RESULT_ACCEPTED, handle.describe()


@pytest.fixture
def stub_options(port: int) -> Any:
    from sitl.runner import SitlOptions

    return SitlOptions(mavlink_url=f"udpout:127.0.0.1:{port}", ekf_delay_s=0.3, speedup=1.0)


class TestAgainstSitl:
    def test_ardupilot_guided_arm_takeoff_fly(
        self, port: int, stub_options: Any, tmp_path: Path
    ) -> None:
        """Against apf-sitl as ArduCopter: GUIDED, arm, take off, fly a position target: along
        the straight line, past a post 0.5 m beside it that the stub's world holds (a target
        in another frame, or a wrong axis, would take it into the post or elsewhere)."""
        from dataclasses import replace as with_

        from sitl.runner import Sitl

        world = tmp_path / "beside.yaml"
        world.write_text(
            "name: beside\nstart: [0.0, 0.0]\ngoal: [2.0, 0.0]\nrobot_radius: 0.3\n"
            "obstacles:\n  - {type: sphere, c: [1.0, 0.8, -2.0], r: 0.3}\n",
            encoding="utf-8",
        )
        options = with_(stub_options, world=world)
        with Sitl(options) as sitl, make_link(port, FakeClock.real()) as link:
            assert link.wait_heartbeat(5.0)
            assert link.state().flavor == "ardupilot"
            accepted(link.request_intervals({32: 20.0})[0])
            wait_for(lambda: link.state().position_ned is not None)
            accepted(link.set_mode("GUIDED"))
            accepted(link.arm(True))
            accepted(link.takeoff(2.0))
            wait_for(lambda: (link.state().position_ned or (0, 0, 0))[2] < -1.7, timeout_s=10.0)
            truth = fly_to(link, sitl, (2.0, 0.0, -2.0), timeout_s=15.0)
            assert truth.collisions == 0 and math.isfinite(truth.clearance_m)
            wait_for(
                lambda: math.dist(link.state().position_ned or (9, 9, 9), truth.position) < 0.5
            )
            assert link.state().mode == "GUIDED" and link.state().armed

    def test_px4_offboard_after_stream(self, port: int, stub_options: Any) -> None:
        """Against apf-sitl as PX4: setpoints stream first, then OFFBOARD and arm are accepted."""
        from dataclasses import replace as with_

        from sitl.runner import Sitl

        with (
            Sitl(with_(stub_options, flavor="px4")) as sitl,
            make_link(port, FakeClock.real()) as link,
        ):
            assert link.wait_heartbeat(5.0)
            assert link.state().flavor == "px4"
            wait_for(lambda: link.state().position_ned is not None)
            stop = threading.Event()

            def stream() -> None:  # PX4 wants a live setpoint stream before and in OFFBOARD
                while not stop.wait(0.05):
                    link.send_position_target((0.0, 0.0, -2.0))

            streamer = threading.Thread(target=stream, daemon=True)
            streamer.start()
            try:
                time.sleep(1.5)
                accepted(link.set_mode("OFFBOARD"))
                accepted(link.arm(True))
                wait_for(lambda: math.dist(sitl.truth().position, (0, 0, -2)) < 0.3, 15.0)
            finally:
                stop.set()
                streamer.join()
            assert link.state().mode == "OFFBOARD"

    def test_signed_stub(self, port: int, stub_options: Any, key_file: Path) -> None:
        """With the same key on both sides the stub is believed and answers our commands."""
        from dataclasses import replace as with_

        from sitl.runner import Sitl

        signing = SigningConfig(key_file=str(key_file), link_id=1)
        with (
            Sitl(with_(stub_options, signing_key_file=key_file)),
            make_link(port, FakeClock.real(), signing=signing) as link,
        ):
            assert link.wait_heartbeat(5.0)
            accepted(link.request_intervals({32: 10.0})[0])
            counters = link.state().counters
            assert counters.believed > 0 and counters.bad_signature == 0


def test_forged_future_timestamp_does_not_lock_out_the_vehicle(
    key_file: Path, port: int, clock: FakeClock
) -> None:
    """A wrongly signed packet that copies the vehicle's ids and link id with a far-future
    timestamp is dropped without moving the replay window: the vehicle is still believed."""
    signing = SigningConfig(key_file=str(key_file), link_id=7)
    with make_link(port, clock, signing=signing) as link:
        good, forger = Peer(port), Peer(port)
        good.conn.setup_signing(bytes.fromhex(KEY_HEX), sign_outgoing=True, link_id=1)
        good.heartbeat()  # a udpin link believes the address of the vehicle's heartbeat
        good.position(1.0, 1.0, -1.0)
        wait_for(lambda: link.state().position_ned == (1.0, 1.0, -1.0))
        future = good.conn.mav.signing.timestamp + 10**12
        forger.conn.setup_signing(
            OTHER_KEY, sign_outgoing=True, link_id=1, initial_timestamp=future
        )
        forger.position(99.0, 0.0, 0.0)
        wait_for(lambda: link.state().counters.bad_signature >= 1)
        good.position(2.0, 2.0, -2.0)
        wait_for(lambda: link.state().position_ned == (2.0, 2.0, -2.0))
        good.close()
        forger.close()
