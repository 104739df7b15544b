"""MavlinkLink on a serial device (a pty pair): a device plugged in after the daemon started is
opened when it comes, and what the link sends arrives on the other end."""

from __future__ import annotations

import os
import threading
import time
import tty
from pathlib import Path

from pymavlink.dialects.v20 import ardupilotmega as mavlink2

from apf_companion.config import VehicleConfig
from apf_companion.links.mavlink import MavlinkLink


class PtyVehicle:
    """An autopilot on the master side of a pty: heartbeats at 10 Hz, and what it hears."""

    def __init__(self, link: Path) -> None:
        self.master, self.slave = os.openpty()
        tty.setraw(self.slave)
        link.symlink_to(os.ttyname(self.slave))
        self.mav = mavlink2.MAVLink(None, srcSystem=1, srcComponent=1)
        self.heard: list[str] = []
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, daemon=True)
        self._thread.start()

    def _run(self) -> None:
        parser = mavlink2.MAVLink(None)
        os.set_blocking(self.master, False)
        while not self._stop.wait(0.1):
            beat = self.mav.heartbeat_encode(
                mavlink2.MAV_TYPE_QUADROTOR, mavlink2.MAV_AUTOPILOT_ARDUPILOTMEGA, 0, 4, 3
            )
            os.write(self.master, beat.pack(self.mav))
            try:
                data = os.read(self.master, 4096)
            except BlockingIOError:
                continue
            self.heard += [m.get_type() for m in parser.parse_buffer(data) or []]

    def close(self) -> None:
        self._stop.set()
        self._thread.join(2.0)
        os.close(self.master)
        os.close(self.slave)


def test_a_device_plugged_in_late_is_opened_when_it_comes(tmp_path: Path) -> None:
    device = tmp_path / "ttyUSB0"
    link = MavlinkLink(VehicleConfig(mavlink_url=str(device), baud=57600, link_timeout_s=1.0))
    with link:
        assert not link.wait_heartbeat(1.5)  # nothing there: waiting, not failed
        vehicle = PtyVehicle(device)
        try:
            assert link.wait_heartbeat(10.0)
            link.send_heartbeat()
            deadline = time.monotonic() + 5.0
            while "HEARTBEAT" not in vehicle.heard:
                assert time.monotonic() < deadline, "our heartbeat never reached the vehicle"
                link.send_heartbeat()
                time.sleep(0.1)
            assert link.state().flavor == "ardupilot"
        finally:
            vehicle.close()
