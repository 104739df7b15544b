"""Where a udpin MavlinkLink sends: only to the address of the vehicle it believes.

Real UDP on 127.0.0.1. The rule under the fake clock with small pymavlink peers; then the real
stub from ``sitl/`` as the vehicle, with a rogue process that sprays the link's port (garbage,
unsigned, badly signed and other-id frames, forged as the vehicle) and counts every datagram its
own socket receives: the count must stay 0 while the flight, judged by the stub's truth, goes on.
"""

from __future__ import annotations

import json
import math
import os
import socket
import subprocess
import sys
import threading
import time
from collections.abc import Iterator
from dataclasses import replace
from pathlib import Path
from typing import Any

import pytest

from apf_companion.config import SigningConfig, VehicleConfig
from apf_companion.links.mavlink import MavlinkLink, mavlink
from sitl.runner import Sitl, SitlOptions
from tests.integration.test_mavlink_link import (
    KEY_HEX,
    FakeClock,
    Peer,
    accepted,
    make_link,
    wait_for,
)

REPO = Path(__file__).resolve().parents[2]
ROGUE_RATE_HZ = 2000.0  # datagrams per second from the rogue
LINK_TIMEOUT_S = 1.5  # the stub tests' vehicle.link_timeout_s

# A process without the key (its own interpreter, so its loop does not take the test's GIL):
# it sprays the link's port from a socket of its own and counts what that socket receives.
# Senders by mode: "forged" copies the vehicle's ids (1/1) unsigned, signed with keys of its own
# (one of them with a timestamp far in the future), and adds other ids; "other-ids" only uses
# ids that are not the vehicle's; "copied-ids" is an unsigned forger with the vehicle's ids.
# It stops when its stdin closes, drains its socket a last time and prints the two counts.
ROGUE_SCRIPT = r"""
import json, os, random, select, socket, sys, time
os.environ["MAVLINK20"] = "1"
from pymavlink.dialects.v20 import ardupilotmega as m

port, mode, rate_hz = int(sys.argv[1]), sys.argv[2], float(sys.argv[3])

def mav(system, component, key=None, ahead=0):
    out = m.MAVLink(None, srcSystem=system, srcComponent=component)
    if key is not None:
        out.signing.secret_key = key
        out.signing.sign_outgoing = True
        out.signing.link_id = 0  # the stub's link id: the same stream as the vehicle's
        out.signing.timestamp = int((time.time() - 1420070400) * 100_000) + ahead
    return out

senders = {
    "forged": [mav(1, 1), mav(1, 1, os.urandom(32)), mav(1, 1, os.urandom(32), 10**12),
               mav(2, 1), mav(1, 2)],
    "other-ids": [mav(2, 1), mav(1, 2), mav(255, 190)],
    "copied-ids": [mav(1, 1)],
}[mode]

def frames():
    out = [os.urandom(random.randint(1, 280)), b"\xfd" + os.urandom(40)]
    for s in senders:
        # An ArduCopter heartbeat in LAND, a position 20 m away, an ACK of a disarm.
        out.append(bytes(s.heartbeat_encode(2, 3, 1, 9, 4).pack(s)))
        out.append(bytes(s.local_position_ned_encode(0, 20.0, 20.0, -2.0, 0, 0, 0).pack(s)))
        out.append(bytes(s.command_ack_encode(400, 0).pack(s)))
    out.append(out[-2][:-5])  # a truncated frame
    return out

sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
sock.bind(("127.0.0.1", 0))
sock.setblocking(False)
print(sock.getsockname()[1], flush=True)
sent = received = 0

def drain():
    global received
    while True:
        try:
            sock.recvfrom(65535)
        except BlockingIOError:
            return
        except OSError:
            continue
        received += 1

start = time.monotonic()
while not select.select([sys.stdin], [], [], 0)[0]:
    for data in frames():
        try:
            sock.sendto(data, ("127.0.0.1", port))
        except OSError:
            pass
        sent += 1
    drain()
    ahead = sent / rate_hz - (time.monotonic() - start)
    if ahead > 0:
        time.sleep(ahead)
time.sleep(0.5)  # anything the link sent us just before the end is counted too
drain()
print(json.dumps({"sent": sent, "received": received}), flush=True)
"""


class Rogue:
    """The rogue process; ``port`` is its socket's, ``stop()`` returns (sent, received)."""

    def __init__(self, target_port: int, mode: str) -> None:
        self.process = subprocess.Popen(
            [sys.executable, "-c", ROGUE_SCRIPT, str(target_port), mode, str(ROGUE_RATE_HZ)],
            cwd=REPO,
            stdin=subprocess.PIPE,
            stdout=subprocess.PIPE,
            text=True,
        )
        assert self.process.stdout is not None
        self.port = int(self.process.stdout.readline())

    def stop(self) -> tuple[int, int]:
        assert self.process.stdin is not None and self.process.stdout is not None
        self.process.stdin.close()
        counts = json.loads(self.process.stdout.readline())
        self.process.wait(10.0)
        return int(counts["sent"]), int(counts["received"])

    def kill(self) -> None:
        if self.process.poll() is None:
            self.process.kill()
            self.process.wait(10.0)


@pytest.fixture
def rogues() -> Iterator[list[Rogue]]:
    """Rogues a test starts; killed at the end whatever happened."""
    started: list[Rogue] = []
    yield started
    for rogue in started:
        rogue.kill()


@pytest.fixture
def port() -> int:
    from tests.helpers import free_udp_port

    return free_udp_port()


@pytest.fixture
def key_file(tmp_path: Path) -> Path:
    path = tmp_path / "signing.key"
    path.write_text(KEY_HEX + "\n")
    path.chmod(0o600)
    return path


def raw_socket() -> socket.socket:
    """A UDP socket on its own loopback port, as another process would have."""
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    sock.bind(("127.0.0.1", 0))
    sock.setblocking(False)
    return sock


def pending(sock: socket.socket) -> int:
    """How many datagrams wait on ``sock`` (read and dropped)."""
    count = 0
    while True:
        try:
            sock.recvfrom(65535)
        except BlockingIOError:
            return count
        count += 1


def peer_port(peer: Peer) -> int:
    return int(peer.conn.port.getsockname()[1])


# ---- the rule, under the fake clock ------------------------------------------------------


class TestPeerRule:
    def test_nothing_sent_before_the_vehicle_heartbeat(self, port: int) -> None:
        """Before a believed vehicle heartbeat nothing leaves (counted unsent): not to a sender of
        garbage, other ids, a companion's heartbeat with the vehicle's ids, nor the vehicle's
        own position. Its heartbeat then sets the address, and only it receives."""
        clock = FakeClock()
        rogue = raw_socket()
        with make_link(port, clock) as link:
            vehicle = Peer(port)
            companion, other = Peer(port), Peer(port, system=2)
            rogue.sendto(os.urandom(100), ("127.0.0.1", port))
            other.heartbeat()
            companion.heartbeat(autopilot=mavlink.MAV_AUTOPILOT_INVALID)
            vehicle.position(1.0, 2.0, -3.0)
            wait_for(lambda: link.state().counters.other_address >= 2)
            link.send_heartbeat()
            link.send_position_target((0.0, 0.0, -1.0))
            state = link.state()
            assert (state.counters.sent, state.counters.unsent) == (0, 2)
            assert state.peer_address is None and state.position_ned is None
            vehicle.heartbeat()
            assert link.wait_heartbeat(5.0)
            assert link.state().peer_address == ("127.0.0.1", peer_port(vehicle))
            link.send_heartbeat()
            vehicle.receive("HEARTBEAT")
            time.sleep(0.2)  # a datagram to a wrong address would have arrived by now
            assert [pending(s) for s in (rogue, companion.conn.port, other.conn.port)] == [0] * 3
            for peer in (vehicle, companion, other):
                peer.close()
        rogue.close()

    def test_moves_only_on_a_heartbeat_after_the_link_timeout(self, port: int) -> None:
        """A second sender with the vehicle's ids is refused while the first has been heard
        within link_timeout_s (its positions count, not only its heartbeats); once the first is
        silent longer, the second's position still does not move the link, a companion's
        heartbeat does not either, its vehicle heartbeat does, and only it receives after."""
        clock = FakeClock()
        with make_link(port, clock) as link:
            first, second = Peer(port), Peer(port)
            first.heartbeat()
            assert link.wait_heartbeat(5.0)
            for _ in range(3):  # 3 x 1.2 s of positions only, then the second's heartbeat
                clock.t += 1.2
                first.position(1.0, 0.0, -1.0)
                wait_for(lambda: link.state().position_time == clock.t)
            second.heartbeat()
            wait_for(lambda: link.state().counters.other_address == 1)
            assert link.state().peer_address == ("127.0.0.1", peer_port(first))
            clock.t += 3.1  # the first has now been silent for longer than link_timeout_s (3 s)
            second.position(9.0, 9.0, -9.0)
            second.heartbeat(autopilot=mavlink.MAV_AUTOPILOT_INVALID)
            wait_for(lambda: link.state().counters.other_address == 3)
            assert link.state().peer_address == ("127.0.0.1", peer_port(first))
            second.heartbeat()
            wait_for(lambda: link.state().counters.address_moves == 1)
            state = link.state()
            assert state.peer_address == ("127.0.0.1", peer_port(second))
            assert state.counters.restarts == 1 and state.position_ned is None
            first.position(5.0, 5.0, -5.0)  # the old address, back: now it is the stranger
            wait_for(lambda: link.state().counters.other_address == 4)
            assert link.state().position_ned is None
            link.send_heartbeat()
            second.receive("HEARTBEAT")
            time.sleep(0.2)
            assert pending(first.conn.port) == 0
            first.close()
            second.close()


# ---- against the real stub -------------------------------------------------------------


def stub_options(port: int, **changes: Any) -> SitlOptions:
    return replace(SitlOptions(mavlink_url=f"udpout:127.0.0.1:{port}", ekf_delay_s=0.3), **changes)


def stub_link(port: int, **overrides: Any) -> MavlinkLink:
    """A udpin link on ``port`` on the real clock, with the stub tests' link timeout."""
    cfg = VehicleConfig(
        mavlink_url=f"udpin:127.0.0.1:{port}", link_timeout_s=LINK_TIMEOUT_S, **overrides
    )
    return MavlinkLink(cfg)


def setpoints_received(sitl: Sitl) -> int:
    """SET_POSITION_TARGET_LOCAL_NED messages the stub handled, whatever their outcome."""
    return sum(sitl.truth().setpoint_outcomes.values())


class Streamer:
    """Streams one position target at 20 Hz from a thread and counts what it sent."""

    def __init__(self, link: MavlinkLink, target: tuple[float, float, float]) -> None:
        self.link, self.target, self.sent = link, target, 0
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, daemon=True)
        self._thread.start()

    def _run(self) -> None:
        while not self._stop.wait(0.05):
            self.link.send_position_target(self.target)
            self.sent += 1

    def stop(self) -> int:
        self._stop.set()
        self._thread.join(5.0)
        return self.sent


def fly(link: MavlinkLink, sitl: Sitl, target: tuple[float, float, float]) -> int:
    """Take off and fly to ``target`` (ArduPilot: GUIDED, arm, take-off, then setpoints; PX4:
    setpoints first, then OFFBOARD and arm); returns how many setpoints were streamed once
    the stub's truth is within 0.3 m of it."""
    assert link.wait_heartbeat(10.0)
    accepted(link.request_intervals({32: 20.0})[0])
    wait_for(lambda: link.state().position_ned is not None, 10.0)
    if sitl.options.flavor == "ardupilot":
        accepted(link.set_mode("GUIDED"))
        accepted(link.arm(True))
        accepted(link.takeoff(-target[2]))
        wait_for(lambda: sitl.truth().position[2] < target[2] + 0.3, 20.0)
    streamer = Streamer(link, target)
    try:
        if sitl.options.flavor == "px4":
            time.sleep(1.5)  # PX4 wants a live setpoint stream (over 1 s) before OFFBOARD
            accepted(link.set_mode("OFFBOARD"))
            accepted(link.arm(True))
        wait_for(lambda: math.dist(sitl.truth().position, target) < 0.3, 30.0)
    finally:
        sent = streamer.stop()
    return sent


class TestRogue:
    def test_signed_flight_sends_nothing_to_a_rogue(
        self, port: int, key_file: Path, rogues: list[Rogue]
    ) -> None:
        """Signing on; a rogue sprays garbage and frames forged as the vehicle (unsigned, signed
        with other keys, one far in the future) from before the vehicle's first heartbeat to the
        end of a flight: not one datagram reaches it, the stub reaches the goal in GUIDED and
        armed, and every setpoint streamed during the spray arrived at the stub."""
        signing = SigningConfig(key_file=str(key_file), link_id=1)
        target = (3.0, 0.0, -2.0)
        with stub_link(port, signing=signing) as link:
            rogue = Rogue(port, "forged")
            rogues.append(rogue)
            wait_for(lambda: link.state().counters.bad_signature > 0)
            with Sitl(stub_options(port, signing_key_file=key_file)) as sitl:
                before = setpoints_received(sitl)
                streamed = fly(link, sitl, target)
                wait_for(lambda: setpoints_received(sitl) - before == streamed)
                truth = sitl.truth()
                sent, received = rogue.stop()
                counters = link.state().counters
        assert received == 0, f"{received} datagrams reached the rogue"
        assert (truth.mode, truth.armed, truth.collision) == ("GUIDED", True, False)
        assert math.dist(truth.position, target) < 0.3
        assert sent > 1000 and counters.address_moves == 0
        assert min(counters.unsigned_dropped, counters.bad_signature, counters.bad_data) > 100

    def test_unsigned_link_sends_nothing_to_other_ids(self, port: int, rogues: list[Rogue]) -> None:
        """No signing; the PX4-flavour stub flies to its target while a rogue sprays garbage and
        frames from other ids (from before the vehicle's first heartbeat), then a forger with
        the vehicle's own ids joins on a third address: neither receives a datagram, and every
        setpoint reached the stub."""
        target = (2.0, 1.0, -2.0)
        with stub_link(port) as link:
            rogue = Rogue(port, "other-ids")
            rogues.append(rogue)
            wait_for(lambda: link.state().counters.other_source > 0)
            with Sitl(stub_options(port, flavor="px4")) as sitl:
                assert link.wait_heartbeat(10.0)
                copier = Rogue(port, "copied-ids")
                rogues.append(copier)
                before = setpoints_received(sitl)
                streamed = fly(link, sitl, target)
                wait_for(lambda: setpoints_received(sitl) - before == streamed)
                truth = sitl.truth()
                results = [rogue.stop(), copier.stop()]
                counters = link.state().counters
        assert [received for _, received in results] == [0, 0]
        assert (truth.mode, truth.armed) == ("OFFBOARD", True)
        assert math.dist(truth.position, target) < 0.3
        assert counters.other_source > 1000 and counters.other_address > 1000
        assert counters.address_moves == 0


class TestVehicleMoves:
    def test_restarted_stub_on_a_new_port_followed_after_the_timeout(self, port: int) -> None:
        """The autopilot comes back on a new source port (a second stub, started while the first
        still talks, then the first stops): the new one's heartbeats are refused and no setpoint
        reaches it until the old port has been silent for the link timeout; then the link
        moves, the restart is noticed, the telemetry rate asked for again, and the new stub
        receives the setpoints."""
        with stub_link(port) as link, Sitl(stub_options(port)) as first:
            assert link.wait_heartbeat(10.0)
            accepted(link.request_intervals({32: 10.0})[0])
            wait_for(lambda: link.state().position_ned is not None)
            assert link.state().peer_address == ("127.0.0.1", first.local_port)
            streamer = Streamer(link, (0.0, 0.0, -1.0))
            try:
                wait_for(lambda: setpoints_received(first) > 0)
                with Sitl(stub_options(port)) as second:
                    assert second.local_port != first.local_port
                    wait_for(lambda: link.state().counters.other_address > 0)  # its heartbeat
                    # The old stub's last believed packet came no earlier than this arrival.
                    last_heard = link.state().position_time
                    assert last_heard is not None
                    first.stop()
                    while True:
                        # Read before the check: a count taken while the link had not moved
                        # must be zero, whenever the move comes.
                        received = setpoints_received(second)
                        if link.state().counters.address_moves:
                            moved_at = time.monotonic()
                            break
                        assert received == 0, "the new stub got setpoints before the move"
                        assert time.monotonic() - last_heard < 10.0, "the link never moved"
                        time.sleep(0.01)
                    assert link.state().peer_address == ("127.0.0.1", second.local_port)
                    wait_for(lambda: link.state().position_ned is not None)
                    wait_for(lambda: setpoints_received(second) > 0)
            finally:
                streamer.stop()
            state = link.state()
        assert moved_at - last_heard > LINK_TIMEOUT_S
        assert (state.counters.address_moves, state.counters.restarts) == (1, 1)
