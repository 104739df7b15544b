"""The SITL stub over real UDP on 127.0.0.1, with pymavlink as the ground station / companion.

The stub runs in-process on a free ``udpin`` port at ``--speedup`` 4; the client talks first (a
heartbeat), as a companion or MAVProxy does, and the stub answers it and streams to it.
"""

from __future__ import annotations

import json
import os
import time
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

import pytest

os.environ["MAVLINK20"] = "1"
from pymavlink import mavutil

from sitl.autopilot import (
    MAV_MODE_FLAG_CUSTOM_MODE_ENABLED,
    MAV_MODE_FLAG_SAFETY_ARMED,
    MAV_RESULT_ACCEPTED,
    MAV_RESULT_DENIED,
    MAV_RESULT_FAILED,
    MAV_RESULT_TEMPORARILY_REJECTED,
    MAV_RESULT_UNSUPPORTED,
    TYPE_MASK_POSITION_ONLY,
    TYPE_MASK_VELOCITY_ONLY,
)
from sitl.runner import Sitl, SitlOptions
from tests.helpers import free_udp_port

SPEEDUP = 4.0
CMD_DO_SET_MODE = 176
CMD_ARM = 400
CMD_TAKEOFF = 22
CMD_SET_MESSAGE_INTERVAL = 511
MSG_LOCAL_POSITION_NED = 32
PX4_OFFBOARD = 6 << 16
PX4_AUTO_LOITER = (4 << 16) | (3 << 24)
PX4_POSCTL = 3 << 16


class Client:
    """A pymavlink peer on 127.0.0.1 talking to the stub's port (system 255, component 190)."""

    def __init__(self, port: int, key: bytes | None = None) -> None:
        self.conn: Any = mavutil.mavlink_connection(
            f"udpout:127.0.0.1:{port}", source_system=255, source_component=190
        )
        if key is not None:
            self.conn.setup_signing(key, sign_outgoing=True)
        self.hello()

    def hello(self) -> None:
        # MAV_TYPE_GCS, MAV_AUTOPILOT_INVALID: the stub learns where to answer.
        self.conn.mav.heartbeat_send(6, 8, 0, 0, 0)

    def close(self) -> None:
        self.conn.close()

    def recv(self, kind: str, timeout_s: float = 5.0, cond: Callable[[Any], bool] | None = None):
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            msg = self.conn.recv_match(type=kind, blocking=True, timeout=0.1)
            if msg is not None and (cond is None or cond(msg)):
                return msg
        return None

    def drain(self) -> None:
        while self.conn.recv_match(blocking=False) is not None:
            pass

    def command(self, command: int, *params: float, timeout_s: float = 5.0) -> int | None:
        """Send COMMAND_LONG, return the result of its ACK (None if none came)."""
        p = [*params, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0][:7]
        self.drain()
        self.conn.mav.command_long_send(1, 1, command, 0, *p)
        ack = self.recv("COMMAND_ACK", timeout_s, lambda m: m.command == command)
        return None if ack is None else int(ack.result)

    def setpoint(self, mask: int, position=(0.0, 0.0, 0.0), velocity=(0.0, 0.0, 0.0), frame=1):
        self.conn.mav.set_position_target_local_ned_send(
            0, 1, 1, frame, mask, *position, *velocity, 0, 0, 0, 0, 0
        )

    def position(self, timeout_s: float = 5.0) -> tuple[float, float, float] | None:
        self.drain()
        msg = self.recv("LOCAL_POSITION_NED", timeout_s)
        return None if msg is None else (msg.x, msg.y, msg.z)

    def wait_position(
        self,
        cond: Callable[[tuple[float, float, float]], bool],
        timeout_s: float,
        keep_alive: Callable[[], None] | None = None,
    ) -> tuple[float, float, float] | None:
        deadline = time.monotonic() + timeout_s
        last = None
        while time.monotonic() < deadline:
            if keep_alive is not None:
                keep_alive()
            msg = self.recv("LOCAL_POSITION_NED", 0.2)
            if msg is not None:
                last = (msg.x, msg.y, msg.z)
                if cond(last):
                    return last
        raise AssertionError(f"position condition not met in {timeout_s} s; last {last}")


def start_stub(
    flavor: str = "ardupilot", client_key: bytes | None = None, **overrides: Any
) -> tuple[Sitl, Client]:
    """An in-process stub on a free udpin port and a client talking to it."""
    port = free_udp_port()
    opts: dict[str, Any] = dict(
        mavlink_url=f"udpin:127.0.0.1:{port}", flavor=flavor, speedup=SPEEDUP, ekf_delay_s=0.5
    )
    opts.update(overrides)
    sitl = Sitl(SitlOptions(**opts)).start()
    return sitl, Client(port, client_key)


@pytest.fixture
def ardupilot() -> Iterator[tuple[Sitl, Client]]:
    sitl, client = start_stub("ardupilot")
    yield sitl, client
    client.close()
    sitl.stop()


@pytest.fixture
def px4() -> Iterator[tuple[Sitl, Client]]:
    # Real time: at SPEEDUP, COM_OF_LOSS_T (1 s) would be a quarter second of this machine's
    # time, and a test process that is not scheduled for that long would lose OFFBOARD.
    sitl, client = start_stub("px4", speedup=1.0)
    yield sitl, client
    client.close()
    sitl.stop()


def stream_for_simulated_s(sitl: Sitl, send: Callable[[], None], seconds: float) -> None:
    """``send`` every 20 ms of wall time until the stub's clock has advanced ``seconds``: PX4's
    "setpoints streamed for a while" judged by the simulated clock, not by this machine's."""
    start = sitl.truth().t
    while sitl.truth().t < start + seconds:
        send()
        time.sleep(0.02)


def ready(client: Client) -> None:
    """Wait for the stub's position estimate (its first LOCAL_POSITION_NED)."""
    assert client.position(timeout_s=5.0) is not None


def airborne_guided(client: Client, altitude_m: float = 3.0) -> None:
    ready(client)
    assert client.command(CMD_DO_SET_MODE, 1, 4) == MAV_RESULT_ACCEPTED
    assert client.command(CMD_ARM, 1) == MAV_RESULT_ACCEPTED
    assert client.command(CMD_TAKEOFF, 0, 0, 0, 0, 0, 0, altitude_m) == MAV_RESULT_ACCEPTED
    client.wait_position(lambda p: abs(p[2] + altitude_m) < 0.2, 8.0)


class TestArduPilot:
    def test_heartbeat_identifies_arducopter(self, ardupilot) -> None:
        """HEARTBEAT: quadrotor, MAV_AUTOPILOT_ARDUPILOTMEGA, STABILIZE (0), disarmed."""
        _, client = ardupilot
        hb = client.recv("HEARTBEAT")
        assert hb is not None
        assert (hb.type, hb.autopilot, hb.custom_mode) == (2, 3, 0)
        assert hb.base_mode & MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
        assert not hb.base_mode & MAV_MODE_FLAG_SAFETY_ARMED

    def test_mode_change_and_arming_acknowledged(self, ardupilot) -> None:
        """DO_SET_MODE GUIDED and arming are ACCEPTED and show in the heartbeat."""
        _, client = ardupilot
        ready(client)
        assert client.command(CMD_DO_SET_MODE, 1, 4) == MAV_RESULT_ACCEPTED
        assert client.command(CMD_ARM, 1) == MAV_RESULT_ACCEPTED
        hb = client.recv("HEARTBEAT", cond=lambda m: m.base_mode & MAV_MODE_FLAG_SAFETY_ARMED)
        assert hb is not None and hb.custom_mode == 4

    def test_set_mode_message_acked_with_its_message_id(self, ardupilot) -> None:
        """SET_MODE is answered with a COMMAND_ACK whose command is 11, as ArduPilot does."""
        _, client = ardupilot
        ready(client)
        client.conn.mav.set_mode_send(1, MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, 5)
        ack = client.recv("COMMAND_ACK", cond=lambda m: m.command == 11)
        assert ack is not None and ack.result == MAV_RESULT_ACCEPTED
        assert client.recv("HEARTBEAT", cond=lambda m: m.custom_mode == 5) is not None

    def test_unknown_command_unsupported(self, ardupilot) -> None:
        """A command the stub does not implement is answered MAV_RESULT_UNSUPPORTED."""
        _, client = ardupilot
        assert client.command(31010) == MAV_RESULT_UNSUPPORTED

    def test_takeoff_climbs_to_altitude(self, ardupilot) -> None:
        """NAV_TAKEOFF in GUIDED, armed: LOCAL_POSITION_NED reaches z = -3."""
        _, client = ardupilot
        airborne_guided(client, 3.0)

    def test_position_target_right_after_takeoff_grounds_it_then_it_disarms(
        self, ardupilot
    ) -> None:
        """As ArduCopter (GCS_MAVLINK_Copter::handle_message_set_position_target_local_ned,
        ModeGuided::pos_control_run, Copter::auto_disarm_check): a position target sent right
        after NAV_TAKEOFF ends the take-off, the copter stays on the ground, and it disarms
        itself DISARM_DELAY (10 s) after arming; its HEARTBEAT says so."""
        sitl, client = ardupilot
        ready(client)
        assert client.command(CMD_DO_SET_MODE, 1, 4) == MAV_RESULT_ACCEPTED
        assert client.command(CMD_ARM, 1) == MAV_RESULT_ACCEPTED
        armed_at = sitl.truth().t
        # The target follows the take-off at once, as a companion streaming at 20 Hz sends it:
        # within the copter's spool-up, before it has left the ground.
        client.conn.mav.command_long_send(1, 1, CMD_TAKEOFF, 0, 0, 0, 0, 0, 0, 0, 3.0)
        client.setpoint(TYPE_MASK_POSITION_ONLY, (0.0, 0.0, -3.0))
        ack = client.recv("COMMAND_ACK", 5.0, lambda m: m.command == CMD_TAKEOFF)
        assert ack is not None and ack.result == MAV_RESULT_ACCEPTED
        disarmed = client.recv(
            "HEARTBEAT", 10.0, lambda m: m.autopilot == 3 and not m.base_mode & 128
        )
        assert disarmed is not None
        assert sitl.truth().t - armed_at >= 10.0
        assert sitl.truth().position[2] == 0.0

    def test_position_setpoint_followed(self, ardupilot) -> None:
        """A position-only setpoint (0x0DF8) in GUIDED is flown to."""
        _, client = ardupilot
        airborne_guided(client)
        client.setpoint(TYPE_MASK_POSITION_ONLY, (6.0, -2.0, -4.0))
        client.wait_position(lambda p: abs(p[0] - 6) < 0.2 and abs(p[1] + 2) < 0.2, 10.0)

    def test_velocity_setpoint_followed_then_guid_timeout(self, tmp_path: Path) -> None:
        """A velocity setpoint (0x0DC7) moves the vehicle; GUID_TIMEOUT (3 s) after it, no
        sooner and no later than a tick, the target is dropped and the vehicle brakes to a stop
        (by the stub's log, in simulated time)."""
        log_path = tmp_path / "sitl.jsonl"
        sitl, client = start_stub("ardupilot", log_path=log_path)
        try:
            airborne_guided(client)
            client.setpoint(TYPE_MASK_VELOCITY_ONLY, velocity=(2.0, 0.0, 0.0))
            assert client.recv("LOCAL_POSITION_NED", cond=lambda m: m.vx > 1.9) is not None
            stopped = client.recv("LOCAL_POSITION_NED", 6.0, cond=lambda m: abs(m.vx) < 0.01)
            assert stopped is not None
        finally:
            client.close()
            sitl.stop()
        log = [json.loads(line) for line in log_path.read_text().splitlines()]
        sent = [e["t"] for e in log if e.get("event") == "setpoint"]
        timeouts = [e["t"] for e in log if e.get("event") == "guided_timeout"]
        assert len(sent) == 1 and len(timeouts) == 1, (sent, timeouts)
        tick_s = 1.0 / SitlOptions().rate_hz
        assert 3.0 < timeouts[0] - sent[0] <= 3.0 + 1.5 * tick_s
        # until the timeout it flew at the commanded 2 m/s; from it on, it only slows
        ticks = [e for e in log if "event" not in e and sent[0] + 1.0 <= e["t"]]
        assert all(abs(e["velocity"][0] - 2.0) < 0.01 for e in ticks if e["t"] < timeouts[0])
        after = [e["velocity"][0] for e in ticks if e["t"] > timeouts[0]]
        assert after and after[0] < 2.0 and all(v < 2.0 for v in after)
        assert stopped.time_boot_ms / 1000.0 > timeouts[0]

    def test_setpoint_outside_guided_ignored(self, ardupilot) -> None:
        """In LOITER a setpoint is ignored: the vehicle holds where it is."""
        sitl, client = ardupilot
        airborne_guided(client)
        assert client.command(CMD_DO_SET_MODE, 1, 5) == MAV_RESULT_ACCEPTED
        before = sitl.truth().position
        for _ in range(10):
            client.setpoint(TYPE_MASK_POSITION_ONLY, (20.0, 0.0, -3.0))
            time.sleep(0.05)
        time.sleep(0.5)
        after = sitl.truth()
        assert abs(after.position[0] - before[0]) < 0.05
        assert after.setpoint_outcomes.get("ignored: not in GUIDED", 0) == 10

    def test_arming_refused_before_ekf_and_no_position_sent(self) -> None:
        """Before the EKF delay: arming FAILED, and no LOCAL_POSITION_NED while SYS_STATUS flows."""
        sitl, client = start_stub("ardupilot", ekf_delay_s=120.0)
        try:
            assert client.recv("SYS_STATUS") is not None
            assert client.command(CMD_ARM, 1) == MAV_RESULT_FAILED
            assert client.recv("LOCAL_POSITION_NED", 1.0) is None
            assert client.recv("GLOBAL_POSITION_INT", 0.1) is None
        finally:
            client.close()
            sitl.stop()

    def test_set_message_interval_honoured(self, ardupilot) -> None:
        """SET_MESSAGE_INTERVAL 20 Hz speeds LOCAL_POSITION_NED up; -1 stops it."""
        _, client = ardupilot
        ready(client)
        ok = client.command(CMD_SET_MESSAGE_INTERVAL, MSG_LOCAL_POSITION_NED, 50_000)
        assert ok == MAV_RESULT_ACCEPTED
        client.drain()
        # Counted in the stub's own clock (each message's time_boot_ms), whatever the load: a
        # simulated second holds 20 of them at 20 Hz, 4 at the default rate.
        first = client.recv("LOCAL_POSITION_NED")
        assert first is not None
        start_ms = first.time_boot_ms + 100  # past any sent before the change took
        stamps: list[int] = []
        while not stamps or stamps[-1] < start_ms + 1000:
            msg = client.recv("LOCAL_POSITION_NED", 2.0)
            assert msg is not None
            stamps.append(msg.time_boot_ms)
        count = sum(start_ms <= ms < start_ms + 1000 for ms in stamps)
        assert 18 <= count <= 21, stamps
        assert client.command(CMD_SET_MESSAGE_INTERVAL, MSG_LOCAL_POSITION_NED, -1) == 0
        client.drain()
        assert client.recv("LOCAL_POSITION_NED", 0.6) is None

    def test_message_intervals_it_does_not_stream_as_arducopter_answers(self, ardupilot) -> None:
        """As the real ArduCopter answers with no proximity sensor (measured, see the stub's
        ARDUPILOT_KNOWN_UNSTREAMED): DISTANCE_SENSOR accepted, OBSTACLE_DISTANCE denied."""
        _, client = ardupilot
        ready(client)
        assert client.command(CMD_SET_MESSAGE_INTERVAL, 132, 100_000) == MAV_RESULT_ACCEPTED
        assert client.command(CMD_SET_MESSAGE_INTERVAL, 330, 100_000) == MAV_RESULT_DENIED

    def test_global_position_from_home(self) -> None:
        """GLOBAL_POSITION_INT at the origin is the --home point."""
        sitl, client = start_stub("ardupilot", home=(-35.363261, 149.165230, 584.0))
        try:
            msg = client.recv("GLOBAL_POSITION_INT")
            assert msg is not None
            assert (msg.lat, msg.lon, msg.alt) == (-353632610, 1491652300, 584000)
        finally:
            client.close()
            sitl.stop()


class TestPx4:
    def test_heartbeat_identifies_px4(self, px4) -> None:
        """HEARTBEAT: quadrotor, MAV_AUTOPILOT_PX4, POSCTL packed as main mode 3."""
        _, client = px4
        hb = client.recv("HEARTBEAT")
        assert hb is not None and (hb.type, hb.autopilot, hb.custom_mode) == (2, 12, PX4_POSCTL)

    def test_offboard_without_setpoint_stream_rejected(self, px4) -> None:
        """DO_SET_MODE OFFBOARD before any setpoint: TEMPORARILY_REJECTED, mode unchanged."""
        _, client = px4
        ready(client)
        result = client.command(CMD_DO_SET_MODE, 1, 6, 0)
        assert result == MAV_RESULT_TEMPORARILY_REJECTED
        assert client.recv("HEARTBEAT", cond=lambda m: m.custom_mode == PX4_POSCTL) is not None

    def test_offboard_flight_and_loss(self, px4) -> None:
        """Stream, OFFBOARD accepted, arm, fly up; stop streaming -> AUTO.LOITER holding there."""
        sitl, client = px4
        ready(client)
        target = (2.0, 1.0, -3.0)

        def keep_alive() -> None:
            client.setpoint(TYPE_MASK_POSITION_ONLY, target)

        stream_for_simulated_s(sitl, keep_alive, 1.5)
        keep_alive()
        assert client.command(CMD_DO_SET_MODE, 1, 6, 0) == MAV_RESULT_ACCEPTED
        keep_alive()
        assert client.command(CMD_ARM, 1) == MAV_RESULT_ACCEPTED
        client.wait_position(
            lambda p: sum((a - b) ** 2 for a, b in zip(p, target, strict=True)) < 0.04,
            30.0,
            keep_alive,
        )
        hb = client.recv("HEARTBEAT", cond=lambda m: m.custom_mode == PX4_AUTO_LOITER)
        assert hb is not None and hb.base_mode & MAV_MODE_FLAG_SAFETY_ARMED
        truth = sitl.truth()
        assert truth.mode == "AUTO.LOITER" and truth.armed
        assert abs(truth.position[2] + 3.0) < 0.2


class TestTelemetryExtras:
    def test_request_message_gps_global_origin(self, ardupilot) -> None:
        """MAV_CMD_REQUEST_MESSAGE GPS_GLOBAL_ORIGIN: ACCEPTED and the origin is sent."""
        _, client = ardupilot
        ready(client)
        assert client.command(512, 49) == MAV_RESULT_ACCEPTED
        origin = client.recv("GPS_GLOBAL_ORIGIN", 2.0)
        assert origin is not None and origin.latitude == round(47.397742 * 1e7)

    def test_request_message_unknown_id_failed(self, ardupilot) -> None:
        """REQUEST_MESSAGE of a message the stub cannot produce: FAILED (ArduPilot)."""
        _, client = ardupilot
        assert client.command(512, 147) == MAV_RESULT_FAILED

    def test_px4_streams_extended_sys_state_and_home(self, px4) -> None:
        """PX4 flavour: EXTENDED_SYS_STATE says on the ground; HOME_POSITION once ready."""
        _, client = px4
        state = client.recv("EXTENDED_SYS_STATE")
        assert state is not None and state.landed_state == 1
        assert client.recv("HOME_POSITION", 5.0) is not None


class TestGroundStationView:
    def test_pymavlink_mode_names(self) -> None:
        """pymavlink's mode_string_v10 (MAVProxy's) names the stub's modes: GUIDED, OFFBOARD."""
        for flavor, mode_cmd, expected in (
            ("ardupilot", (1, 4), "GUIDED"),
            ("px4", (1, 6, 0), "OFFBOARD"),
        ):
            # PX4 in real time: see the px4 fixture.
            sitl, client = start_stub(flavor, speedup=SPEEDUP if flavor == "ardupilot" else 1.0)
            try:
                ready(client)
                if flavor == "px4":
                    stream_for_simulated_s(
                        sitl, lambda c=client: c.setpoint(TYPE_MASK_POSITION_ONLY), 1.5
                    )
                assert client.command(CMD_DO_SET_MODE, *mode_cmd) == MAV_RESULT_ACCEPTED
                names: list[str] = []
                deadline = time.monotonic() + 10.0
                while len(names) < 3:
                    assert time.monotonic() < deadline, names
                    if flavor == "px4":  # the stream goes on, a setpoint every tenth of a second
                        client.setpoint(TYPE_MASK_POSITION_ONLY)
                    hb = client.recv("HEARTBEAT", 0.1)
                    if hb is not None:
                        names.append(mavutil.mode_string_v10(hb))
                assert expected in names, names
            finally:
                client.close()
                sitl.stop()

    def test_parameters_and_empty_mission_listed(self, px4) -> None:
        """PARAM_REQUEST_LIST lists the implemented parameters; the mission list is empty."""
        _, client = px4
        client.conn.mav.param_request_list_send(1, 1)
        values: dict[str, float] = {}
        deadline = time.monotonic() + 3.0
        while time.monotonic() < deadline and len(values) < 5:
            msg = client.recv("PARAM_VALUE", 0.5)
            if msg is not None:
                values[msg.param_id] = msg.param_value
        assert values["COM_OF_LOSS_T"] == 1.0 and len(values) == 5
        client.conn.mav.mission_request_list_send(1, 1)
        count = client.recv("MISSION_COUNT", 3.0)
        assert count is not None and count.count == 0
