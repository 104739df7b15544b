"""The daemon's vehicle bring-up against an autopilot that refuses or disarms: every failed try
is reported with the autopilot's own STATUSTEXT, the tries are bounded, and the daemon then holds
with ``bring-up failed: ...`` instead of looping. The autopilot is a small pymavlink peer on real
UDP that behaves as ArduCopter does when its pre-arm checks fail (COMMAND_ACK FAILED after a
"PreArm: ..." STATUSTEXT, AP_Arming::arm) or when it disarms on the ground (DISARM_DELAY)."""

from __future__ import annotations

import threading
import time
from collections.abc import Iterator
from contextlib import contextmanager
from typing import Any

import pytest

from apf_companion.config import parse_config
from apf_companion.daemon import BRING_UP_ATTEMPTS, Daemon, bringup
from apf_companion.links.mavlink import mavlink, mavutil
from tests.helpers import free_udp_port

GUIDED = 4


class ScriptedArduCopter:
    """Heartbeats as an ArduCopter in GUIDED, landed at the origin; answers arming with
    ``arm_result`` (a STATUSTEXT before a refusal) and NAV_TAKEOFF with ACCEPTED; once armed it
    disarms by itself after ``disarm_after_s`` (its DISARM_DELAY), never climbing."""

    def __init__(self, port: int, arm_result: int, disarm_after_s: float = 0.5) -> None:
        self.conn = mavutil.mavlink_connection(
            f"udpout:127.0.0.1:{port}", source_system=1, source_component=1
        )
        self.arm_result = arm_result
        self.disarm_after_s = disarm_after_s
        self.armed_at: float | None = None
        self.arm_requests = 0
        self.takeoff_requests = 0
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, daemon=True)
        self._thread.start()

    def _run(self) -> None:
        boot = time.monotonic()
        next_beat = 0.0
        while not self._stop.is_set():
            now = time.monotonic()
            if self.armed_at is not None and now - self.armed_at > self.disarm_after_s:
                self.armed_at = None
                self.conn.mav.statustext_send(6, b"Disarming motors")
            if now >= next_beat:
                next_beat = now + 0.2
                base = mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
                if self.armed_at is not None:
                    base |= mavlink.MAV_MODE_FLAG_SAFETY_ARMED
                self.conn.mav.heartbeat_send(2, 3, base, GUIDED, 3)
                self.conn.mav.extended_sys_state_send(0, mavlink.MAV_LANDED_STATE_ON_GROUND)
            ms = int((now - boot) * 1000)
            self.conn.mav.local_position_ned_send(ms, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0)
            msg = self.conn.recv_match(type="COMMAND_LONG", blocking=True, timeout=0.02)
            if msg is not None:
                self._command(msg)

    def _command(self, msg: Any) -> None:
        result = mavlink.MAV_RESULT_ACCEPTED
        if msg.command == mavlink.MAV_CMD_COMPONENT_ARM_DISARM and msg.param1 == 1.0:
            self.arm_requests += 1
            result = self.arm_result
            if result == mavlink.MAV_RESULT_ACCEPTED:
                self.armed_at = time.monotonic()
            else:
                self.conn.mav.statustext_send(3, b"PreArm: Throttle below failsafe")
        elif msg.command == mavlink.MAV_CMD_NAV_TAKEOFF:
            self.takeoff_requests += 1
        self.conn.mav.command_ack_send(msg.command, result)

    def close(self) -> None:
        self._stop.set()
        self._thread.join(2.0)
        self.conn.close()


@contextmanager
def flying(
    arm_result: int, disarm_after_s: float = 0.5
) -> Iterator[tuple[Daemon, ScriptedArduCopter]]:
    port = free_udp_port()
    config = parse_config(
        {
            "vehicle": {
                "mavlink_url": f"udpin:127.0.0.1:{port}",
                "auto_mode": True,
                "auto_arm": True,
            },
            "zenoh": {"listen": ["tcp/127.0.0.1:0"]},
            "mission": {"goal": [5.0, 0.0], "takeoff_altitude_m": 2.0},
        }
    )
    autopilot = ScriptedArduCopter(port, arm_result, disarm_after_s)
    daemon = Daemon(config)
    thread = threading.Thread(target=daemon.run, daemon=True)
    thread.start()
    try:
        yield daemon, autopilot
    finally:
        daemon.stop_event.set()
        thread.join(10.0)
        autopilot.close()


def wait_until(daemon: Daemon, what: str, timeout_s: float = 30.0) -> str:
    """The decision's reason once it contains ``what``."""
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        decision = daemon.last_decision
        if decision is not None and what in (decision.reason or ""):
            return decision.reason or ""
        time.sleep(0.05)
    last = daemon.last_decision
    raise AssertionError(f"no {what!r}; last {last and (last.state, last.reason)}")


@pytest.fixture(autouse=True)
def short_retries(monkeypatch: pytest.MonkeyPatch) -> None:
    """Retries 0.2, 0.4, 0.8, 1.6 s apart instead of 2 ... 16 s: the count is what is tested."""
    monkeypatch.setattr(bringup, "COMMAND_RETRY_S", 0.2)


def test_refused_arming_is_reported_then_given_up() -> None:
    """Each refused arming shows in last_error with the autopilot's STATUSTEXT; after
    BRING_UP_ATTEMPTS refusals the daemon holds, 'bring-up failed', and asks no more."""
    with flying(mavlink.MAV_RESULT_FAILED) as (daemon, autopilot):
        reason = wait_until(daemon, "bring-up failed")
        assert daemon.last_decision is not None and daemon.last_decision.state == "holding"
        assert "refused arm" in reason and "PreArm: Throttle below failsafe" in reason
        assert daemon.last_error is not None and "PreArm" in daemon.last_error
        assert autopilot.arm_requests == BRING_UP_ATTEMPTS
        time.sleep(2.0)
        assert autopilot.arm_requests == BRING_UP_ATTEMPTS  # no endless loop
        assert daemon.last_decision.state == "holding"


def test_disarm_before_the_climb_is_retried_then_given_up() -> None:
    """An autopilot that accepts arming and take-off but disarms on the ground (as ArduCopter
    does after DISARM_DELAY when the climb never started) is armed and asked to take off again,
    BRING_UP_ATTEMPTS times, each disarm reported; then 'bring-up failed'."""
    with flying(mavlink.MAV_RESULT_ACCEPTED, disarm_after_s=2.0) as (daemon, autopilot):
        reason = wait_until(daemon, "bring-up failed", timeout_s=60.0)
        assert "disarmed before the climb was over" in reason
        assert "Disarming motors" in reason
        assert autopilot.arm_requests == BRING_UP_ATTEMPTS
        assert autopilot.takeoff_requests == BRING_UP_ATTEMPTS
        time.sleep(2.0)
        assert autopilot.arm_requests == BRING_UP_ATTEMPTS
