"""The daemon on a serial link (issue 21, item 1): `vehicle.mavlink_url` a device path, the SITL
stub at the other end of a pseudo-terminal pair (tests/serial_bridge.py: the pty bridged to the
stub's UDP port, as mavlink-router bridges a flight controller's UART). The cable is unplugged
mid-flight and plugged back; judged by the stub's own position."""

from __future__ import annotations

import time
from pathlib import Path

import numpy as np

from tests.e2e.rig import rig, wait_truth
from tests.serial_bridge import SerialBridge


def test_flies_over_serial_and_comes_back_after_the_cable_is_pulled(tmp_path: Path) -> None:
    """Over the pty at 57600 baud: take-off and a first goal, reached in the stub's world; the
    cable pulled for 3 s (more than the link timeout) -> failsafe; plugged back -> the daemon
    reopens the device by itself, hears the vehicle again and flies a second goal there."""
    device = tmp_path / "ttyFC"
    bridge = SerialBridge(device)
    try:
        with rig(tmp_path, sitl_extra={"mavlink_url": f"udpout:127.0.0.1:{bridge.port}"}) as r:
            r.start_daemon_thread(
                {
                    "vehicle": {"mavlink_url": str(device), "baud": 57600},
                    "mission": {"goal": [3.0, 0.0, -2.0]},
                }
            )
            first = np.array([3.0, 0.0, -2.0])
            wait_truth(
                r,
                lambda t: np.linalg.norm(np.subtract(t.position, first)) < 0.3,
                "the first goal, over serial",
                60.0,
            )
            frames_before = bridge.frames_from_pty
            bridge.unplug()
            r.wait_state("failsafe", timeout_s=15.0)
            time.sleep(1.5)
            bridge.plug()
            r.wait_status(lambda s: s["state"] != "failsafe", "the link back", 20.0)
            r.publish_goal({"position": [3.0, 3.0, -2.0]})
            second = np.array([3.0, 3.0, -2.0])
            wait_truth(
                r,
                lambda t: np.linalg.norm(np.subtract(t.position, second)) < 0.3,
                "the second goal, after the replug",
                60.0,
            )
            assert bridge.frames_from_pty > frames_before  # the daemon spoke on the new pty
    finally:
        bridge.close()
