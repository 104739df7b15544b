"""Fault injection, hostile input and signing of the SITL stub, over real UDP on 127.0.0.1."""

from __future__ import annotations

import math
import socket
import struct
import time
from pathlib import Path

from sitl.autopilot import MAV_RESULT_UNSUPPORTED
from sitl.runner import Sitl, SitlOptions
from tests.helpers import free_udp_port
from tests.integration.test_sitl_mavlink import Client, mavutil, start_stub

KEY_HEX = "8f" * 16 + "0123456789abcdef" * 2
UNSUPPORTED_COMMAND = 31010  # MAV_CMD_USER_1: the stub answers it UNSUPPORTED, a cheap echo


def count_acks(client: Client, sent: int, timeout_s: float = 2.0) -> int:
    acks, deadline = 0, time.monotonic() + timeout_s
    while time.monotonic() < deadline and acks < sent:
        msg = client.conn.recv_match(type="COMMAND_ACK", blocking=True, timeout=0.1)
        if msg is not None and msg.command == UNSUPPORTED_COMMAND:
            acks += 1
    return acks


def test_packet_loss_rate_within_tolerance() -> None:
    """--packet-loss 0.3 drops each direction: (1 - 0.3)^2 = 49 % of 400 commands get an ack."""
    sitl, client = start_stub("ardupilot", packet_loss=0.3, seed=7)
    try:
        sent = 400
        for _ in range(sent):
            client.conn.mav.command_long_send(1, 1, UNSUPPORTED_COMMAND, 0, 0, 0, 0, 0, 0, 0, 0)
            time.sleep(0.002)
        ratio = count_acks(client, sent) / sent
        assert 0.39 <= ratio <= 0.59, ratio
        counters = sitl.truth().counters
        assert 0.2 <= counters["dropped_in"] / counters["datagrams_in"] <= 0.4
    finally:
        client.close()
        sitl.stop()


def test_latency_delays_both_directions() -> None:
    """--latency-ms 150: a command's ack takes at least 2 x 150 ms to come back."""
    sitl, client = start_stub("ardupilot", latency_ms=150.0)
    try:
        time.sleep(0.2)
        client.drain()
        t0 = time.monotonic()
        client.conn.mav.command_long_send(1, 1, UNSUPPORTED_COMMAND, 0, 0, 0, 0, 0, 0, 0, 0)
        assert count_acks(client, 1, timeout_s=3.0) == 1
        assert time.monotonic() - t0 >= 0.3
    finally:
        client.close()
        sitl.stop()


def mavlink2_frame(msg_id: int, payload: bytes) -> bytes:
    """A MAVLink 2 frame with any id (the CRC is not checked for ids the dialect lacks)."""
    header = struct.pack("<BBBBBBB", 0xFD, len(payload), 0, 0, 0, 255, 190)
    return header + struct.pack("<I", msg_id)[:3] + payload + b"\x00\x00"


def test_garbage_counted_and_survived() -> None:
    """Junk, truncated, bad-CRC and unknown-id datagrams are counted; the stub still answers."""
    sitl, client = start_stub("ardupilot")
    try:
        good = client.conn.mav.heartbeat_encode(6, 8, 0, 0, 0).pack(client.conn.mav)
        bad_crc = bytes(good[:-1]) + bytes([good[-1] ^ 0xFF])
        junk = [
            b"GET / HTTP/1.1\r\n\r\n",
            bytes(good[: len(good) // 2]),
            bad_crc,
            mavlink2_frame(50000, b"\x01\x02\x03"),
            b"\xfd",
            b"",
        ]
        with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as sock:
            for data in junk * 5:
                sock.sendto(data, ("127.0.0.1", sitl.local_port))
        time.sleep(0.3)
        assert client.command(UNSUPPORTED_COMMAND) == MAV_RESULT_UNSUPPORTED
        counters = sitl.truth().counters
        assert counters["garbage"] >= 10
        assert counters["truncated"] >= 5
        assert counters["unknown"] >= 5
        assert sitl.error is None
    finally:
        client.close()
        sitl.stop()


def test_signing_rejects_unsigned_and_badly_signed(tmp_path: Path) -> None:
    """With a key: unsigned and wrongly signed commands go unanswered; signed ones are acked."""
    key_file = tmp_path / "key.hex"
    key_file.write_text(KEY_HEX + "\n")
    key = bytes.fromhex(KEY_HEX)
    sitl, signed = start_stub("ardupilot", client_key=key, signing_key_file=key_file)
    unsigned = Client(sitl.local_port)
    forger = Client(sitl.local_port, key=bytes(32))
    try:
        assert signed.command(UNSUPPORTED_COMMAND) == MAV_RESULT_UNSUPPORTED
        assert unsigned.command(UNSUPPORTED_COMMAND, timeout_s=1.0) is None
        assert forger.command(UNSUPPORTED_COMMAND, timeout_s=1.0) is None
        counters = sitl.truth().counters
        assert counters["unsigned_rejected"] >= 2  # hello heartbeat and the command
        assert counters["bad_signature"] >= 2
        hb = signed.recv("HEARTBEAT")
        assert hb is not None and hb.get_signed()
    finally:
        for c in (signed, unsigned, forger):
            c.close()
        sitl.stop()


def test_udpout_streams_to_the_companion_and_answers_it() -> None:
    """udpout: the stub streams to a listening companion unasked, and answers its commands."""
    port = free_udp_port()
    companion = mavutil.mavlink_connection(
        f"udpin:127.0.0.1:{port}", source_system=255, source_component=191
    )
    sitl = Sitl(SitlOptions(mavlink_url=f"udpout:127.0.0.1:{port}", flavor="px4", speedup=4.0))
    sitl.start()
    try:
        hb = companion.recv_match(type="HEARTBEAT", blocking=True, timeout=5.0)
        assert hb is not None and hb.autopilot == 12
        companion.mav.command_long_send(1, 1, UNSUPPORTED_COMMAND, 0, 0, 0, 0, 0, 0, 0, 0)
        ack = companion.recv_match(type="COMMAND_ACK", blocking=True, timeout=5.0)
        assert ack is not None and ack.result == MAV_RESULT_UNSUPPORTED
    finally:
        companion.close()
        sitl.stop()


def test_hostile_command_values_answered_not_crashing() -> None:
    """NaN, inf and huge parameters in every handled command are answered; the stub lives on."""
    sitl, client = start_stub("px4")
    try:
        nan, inf = float("nan"), float("inf")
        for command in (400, 176, 22, 21, 511, 510, 512, 520):
            for value in (nan, inf, -inf, 3e38):
                client.conn.mav.command_long_send(1, 1, command, 0, *([value] * 7))
        client.conn.mav.set_position_target_local_ned_send(
            0, 1, 1, 1, 0x0000, nan, inf, 3e38, nan, nan, nan, 0, 0, 0, nan, inf
        )
        client.conn.mav.set_position_target_local_ned_send(
            0, 1, 1, 1, 0x09F8, 1.0, 1.0, -1.0, 0, 0, 0, 0, 0, 0, nan, 0
        )
        assert client.command(UNSUPPORTED_COMMAND) == MAV_RESULT_UNSUPPORTED
        time.sleep(0.1)  # the truth snapshot is taken at the end of the tick that answered
        assert sitl.error is None
        truth = sitl.truth()
        assert all(map(math.isfinite, (*truth.position, truth.yaw_rad)))
        assert truth.setpoint_outcomes.get("ignored: yaw not finite") == 1
        assert truth.counters["handler_errors"] == 0
    finally:
        client.close()
        sitl.stop()
