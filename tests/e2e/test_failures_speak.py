"""Failures that speak (issue 21, item 3; issue 22, item 10's first half), on the stub: the
telemetry is asked of each flavour once its heartbeat says which it is (ArduPilot is never asked
for OBSTACLE_DISTANCE, which it does not stream), a command's result names its message, and with
no vehicle at all the log says there is no vehicle."""

from __future__ import annotations

import logging
import time
from pathlib import Path

import pytest

from apf_companion.config import parse_config
from apf_companion.daemon import Daemon
from tests.e2e.rig import base_config, rig
from tests.helpers import free_tcp_port, free_udp_port


@pytest.mark.parametrize("flavor", ["ardupilot", "px4"])
def test_telemetry_is_asked_per_flavour_and_every_answer_names_its_message(
    tmp_path: Path, flavor: str, caplog: pytest.LogCaptureFixture
) -> None:
    caplog.set_level(logging.INFO, logger="apf_companion")
    # the vehicle's own sensors on, so that each flavour streams what it has (PX4 refuses a
    # message it does not send; ArduPilot refuses OBSTACLE_DISTANCE always)
    with rig(tmp_path, flavor=flavor, sitl_extra={"proximity": ("rangefinder", "ring")}) as r:
        r.start_daemon_thread({})
        r.wait_state("idle")
        time.sleep(1.0)  # the acks of the interval commands
        log = r.sitl_log()
    asked = {e["message_id"] for e in log if e.get("event") == "message_interval"}
    assert 132 in asked and 32 in asked  # DISTANCE_SENSOR, LOCAL_POSITION_NED
    assert (330 in asked) == (flavor == "px4")  # OBSTACLE_DISTANCE: PX4 streams it
    results = [
        r.getMessage() for r in caplog.records if "MAV_CMD_SET_MESSAGE_INTERVAL" in r.getMessage()
    ]
    assert results, caplog.text
    assert any("(LOCAL_POSITION_NED at 30 Hz): MAV_RESULT_ACCEPTED" in m for m in results)
    assert not [m for m in results if "DENIED" in m], results
    assert not [m for m in results if "(" not in m], results  # every one names its message


def test_no_vehicle_at_all_is_said_as_such(caplog: pytest.LogCaptureFixture) -> None:
    """Nothing on the MAVLink port: one warning that there is no vehicle, with the ids and the
    URL; no "no COMMAND_ACK", since nothing was asked of a vehicle nobody heard."""
    caplog.set_level(logging.INFO, logger="apf_companion")
    port = free_udp_port()
    config = base_config(port, f"tcp/127.0.0.1:{free_tcp_port()}")
    daemon = Daemon(parse_config(config))
    import threading

    thread = threading.Thread(target=daemon.run, daemon=True)
    thread.start()
    try:
        deadline = time.monotonic() + 15.0
        while not any("no vehicle" in r.getMessage() for r in caplog.records):
            assert time.monotonic() < deadline, caplog.text
            time.sleep(0.1)
        time.sleep(4.0)  # what a command sent at start would have said by now
    finally:
        daemon.stop_event.set()
        thread.join(10.0)
    said = [r for r in caplog.records if "no vehicle" in r.getMessage()]
    assert len(said) == 1 and said[0].levelno == logging.WARNING
    assert f"no HEARTBEAT from system 1 component 1 on udpin:127.0.0.1:{port}" in said[0].message
    assert "COMMAND_ACK" not in caplog.text
