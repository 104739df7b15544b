"""The stub with several MAVLink links (``--mavlink`` repeated), over real UDP on 127.0.0.1.

As an autopilot's serial ports: every link streams the telemetry to whoever talks on it, answers
the sender on its own link, and obeys a mode change or arming from any of them; the log names the
link and sender of each mode change.
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from collections.abc import Iterator
from pathlib import Path

import pytest

from sitl.autopilot import MAV_MODE_FLAG_SAFETY_ARMED, MAV_RESULT_ACCEPTED
from sitl.runner import Sitl, SitlOptions
from tests.helpers import free_udp_port
from tests.integration.test_sitl_mavlink import (
    CMD_ARM,
    CMD_DO_SET_MODE,
    PX4_AUTO_LOITER,
    PX4_OFFBOARD,
    TYPE_MASK_POSITION_ONLY,
    Client,
    airborne_guided,
    stream_for_simulated_s,
)

ROOT = Path(__file__).resolve().parents[2]
ARDUCOPTER_GUIDED = 4
ARDUCOPTER_BRAKE = 17


def two_links(flavor: str, log: Path, speedup: float = 4.0) -> tuple[Sitl, Client, Client]:
    """A stub with two udpin links, a companion client on the first, a GCS on the second."""
    ports = free_udp_port(), free_udp_port()
    sitl = Sitl(
        SitlOptions(
            mavlink_url=f"udpin:127.0.0.1:{ports[0]}",
            extra_mavlink_urls=(f"udpin:127.0.0.1:{ports[1]}",),
            flavor=flavor,  # type: ignore[arg-type]
            speedup=speedup,
            ekf_delay_s=0.5,
            log_path=log,
        )
    ).start()
    assert sitl.local_ports == ports
    return sitl, Client(ports[0]), Client(ports[1])


@pytest.fixture
def ardupilot(tmp_path: Path) -> Iterator[tuple[Sitl, Client, Client, Path]]:
    log = tmp_path / "stub.jsonl"
    sitl, companion, gcs = two_links("ardupilot", log)
    yield sitl, companion, gcs, log
    companion.close()
    gcs.close()
    sitl.stop()


def events(log: Path, kind: str) -> list[dict]:
    out = []
    for line in log.read_text().splitlines():
        record = json.loads(line)
        if record.get("event") == kind:
            out.append(record)
    return out


def test_each_link_streams_its_own_telemetry(ardupilot) -> None:
    _, companion, gcs, _ = ardupilot
    for client in (companion, gcs):
        assert client.recv("HEARTBEAT", 5.0) is not None
        assert client.position(timeout_s=5.0) is not None


def test_a_mode_change_on_the_second_link_is_obeyed_and_answered_there(ardupilot) -> None:
    """The GCS on the second link moves the vehicle out of GUIDED while the companion holds it:
    the ack goes back on the GCS's link only, and both links' heartbeats show the new mode."""
    sitl, companion, gcs, log = ardupilot
    airborne_guided(companion)
    companion.drain()
    assert gcs.command(CMD_DO_SET_MODE, 1, ARDUCOPTER_BRAKE) == MAV_RESULT_ACCEPTED
    # no COMMAND_ACK for DO_SET_MODE reached the companion, who did not ask
    assert companion.recv("COMMAND_ACK", 1.0, lambda m: m.command == CMD_DO_SET_MODE) is None
    for client in (companion, gcs):
        beat = client.recv("HEARTBEAT", 5.0, lambda m: m.custom_mode == ARDUCOPTER_BRAKE)
        assert beat is not None
    assert sitl.truth().mode == "BRAKE"
    ports = list(sitl.local_ports)
    sitl.stop()  # the log is complete once the stub stops
    changes = events(log, "mode")
    by_gcs = [e for e in changes if e["mode"] == "BRAKE"]
    assert by_gcs and by_gcs[0]["link"] == 1 and by_gcs[0]["sender"] == [255, 190]
    guided = [e for e in changes if e["mode"] == "GUIDED"]
    assert guided and guided[0]["link"] == 0
    start = events(log, "start")[0]
    assert [link["port"] for link in start["links"]] == ports


def test_arming_from_the_second_link(ardupilot) -> None:
    sitl, companion, gcs, log = ardupilot
    assert gcs.position(timeout_s=5.0) is not None
    assert gcs.command(CMD_DO_SET_MODE, 1, ARDUCOPTER_GUIDED) == MAV_RESULT_ACCEPTED
    assert gcs.command(CMD_ARM, 1) == MAV_RESULT_ACCEPTED
    beat = companion.recv("HEARTBEAT", 5.0, lambda m: m.base_mode & MAV_MODE_FLAG_SAFETY_ARMED)
    assert beat is not None
    sitl.stop()
    assert events(log, "armed")[0]["link"] == 1


def test_px4_setpoints_on_one_link_mode_from_the_other(tmp_path: Path) -> None:
    """PX4: the companion streams setpoints on the first link; the GCS's OFFBOARD on the second
    is accepted (the stream is PX4's proof of life whichever link it came on), and its HOLD
    (AUTO.LOITER) then takes the vehicle out of OFFBOARD while the stream goes on."""
    log = tmp_path / "stub.jsonl"
    sitl, companion, gcs = two_links("px4", log, speedup=1.0)
    try:
        assert companion.position(timeout_s=5.0) is not None

        def keep_alive() -> None:
            companion.setpoint(TYPE_MASK_POSITION_ONLY, (0.0, 0.0, -2.0))

        stream_for_simulated_s(sitl, keep_alive, 0.3)
        base = 1  # MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
        offboard = (base, PX4_OFFBOARD >> 16 & 0xFF, PX4_OFFBOARD >> 24 & 0xFF)
        keep_alive()
        assert gcs.command(CMD_DO_SET_MODE, *offboard) == MAV_RESULT_ACCEPTED
        keep_alive()
        assert gcs.command(CMD_ARM, 1) == MAV_RESULT_ACCEPTED
        stream_for_simulated_s(sitl, keep_alive, 3.0)
        assert sitl.truth().mode == "OFFBOARD" and not sitl.truth().on_ground
        hold = (base, PX4_AUTO_LOITER >> 16 & 0xFF, PX4_AUTO_LOITER >> 24 & 0xFF)
        assert gcs.command(CMD_DO_SET_MODE, *hold) == MAV_RESULT_ACCEPTED
        stream_for_simulated_s(sitl, keep_alive, 1.0)
        assert sitl.truth().mode == "AUTO.LOITER"
        sitl.stop()
        loiter = [e for e in events(log, "mode") if e["mode"] == "AUTO.LOITER"]
        assert loiter and loiter[0]["link"] == 1 and loiter[0]["reason"] == "command"
    finally:
        companion.close()
        gcs.close()
        sitl.stop()


def test_udpout_first_link_keeps_its_default_behaviour_with_a_second(tmp_path: Path) -> None:
    """The first link sends to its fixed destination unasked (as today); the second, udpin,
    streams only to whoever talked on it."""
    import socket

    out_port = free_udp_port()
    listener = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    listener.bind(("127.0.0.1", out_port))
    listener.settimeout(5.0)
    gcs_port = free_udp_port()
    sitl = Sitl(
        SitlOptions(
            mavlink_url=f"udpout:127.0.0.1:{out_port}",
            extra_mavlink_urls=(f"udpin:127.0.0.1:{gcs_port}",),
            speedup=4.0,
        )
    ).start()
    try:
        data, _ = listener.recvfrom(65535)
        assert data[0] == 0xFD  # a MAVLink 2 frame, sent without being asked
        gcs = Client(gcs_port)
        assert gcs.recv("HEARTBEAT", 5.0) is not None
        gcs.close()
    finally:
        sitl.stop()
        listener.close()


def test_cli_repeated_mavlink_opens_every_link(tmp_path: Path) -> None:
    """``apf-sitl --mavlink A --mavlink B``: both links answer; SIGTERM still exits 0."""
    ports = free_udp_port(), free_udp_port()
    proc = subprocess.Popen(
        [
            sys.executable,
            "-m",
            "sitl",
            "--mavlink",
            f"udpin:127.0.0.1:{ports[0]}",
            "--mavlink",
            f"udpin:127.0.0.1:{ports[1]}",
            "--ekf-delay-s",
            "0.2",
        ],
        cwd=ROOT,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    try:
        deadline = time.monotonic() + 20.0
        clients = []
        for port in ports:
            client = Client(port)
            clients.append(client)
            while client.recv("HEARTBEAT", 0.5) is None:
                assert time.monotonic() < deadline, "no heartbeat on a link"
                client.hello()
        for client in clients:
            client.close()
    finally:
        proc.send_signal(signal.SIGTERM)
        _, err = proc.communicate(timeout=20)
    assert proc.returncode == 0, err
    assert str(ports[0]) in err and str(ports[1]) in err


def test_cli_a_bad_second_url_names_it() -> None:
    out = subprocess.run(
        [sys.executable, "-m", "sitl", "--mavlink", "udpin:127.0.0.1:0", "--mavlink", "tcp:x:1"],
        capture_output=True,
        text=True,
        timeout=30,
        cwd=ROOT,
        env={**os.environ},
    )
    assert out.returncode == 2
    assert "--mavlink" in out.stderr and "tcp:x:1" in out.stderr


def test_broadcasts_are_forwarded_to_the_other_links(ardupilot) -> None:
    """The companion's STATUSTEXT (a broadcast) reaches the ground station on the other link
    with the companion's own ids, as the autopilots route between their ports; a command
    addressed to the autopilot is not forwarded."""
    _, companion, gcs, _ = ardupilot
    assert gcs.recv("HEARTBEAT", 5.0) is not None
    companion.conn.mav.statustext_send(4, b"APF paused: pilot took over")
    text = gcs.recv("STATUSTEXT", 5.0, lambda m: m.text.startswith("APF"))
    assert text is not None and text.text == "APF paused: pilot took over"
    assert (text.get_srcSystem(), text.get_srcComponent()) == (255, 190)
    gcs.drain()
    companion.conn.mav.command_long_send(1, 1, CMD_DO_SET_MODE, 0, 1, 4, 0, 0, 0, 0, 0)
    assert gcs.recv("COMMAND_LONG", 1.0) is None
