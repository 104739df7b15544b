"""Serial links in the config and check-config (issue 21, item 1): the URL forms, the baud rate
given once, schemes the link supports, and the device on this machine."""

from __future__ import annotations

import os
import tty
from pathlib import Path

import pytest

from apf_companion.cli import main
from apf_companion.config import parse_config, serial_device
from tests.unit.test_config import errors_of


class TestUrls:
    @pytest.mark.parametrize(
        ("url", "expected"),
        [
            ("/dev/ttyUSB0", ("/dev/ttyUSB0", None)),
            ("/dev/ttyACM0,57600", ("/dev/ttyACM0", 57600)),
            (
                "/dev/serial/by-id/usb-ArduPilot_fmuv3-if00",
                ("/dev/serial/by-id/usb-ArduPilot_fmuv3-if00", None),
            ),
            ("COM3", ("COM3", None)),
            ("udpin:127.0.0.1:14540", None),
            ("tcp:10.0.0.2:5760", None),
        ],
    )
    def test_serial_device(self, url: str, expected: tuple[str, int | None] | None) -> None:
        assert serial_device(url) == expected

    def test_the_baud_in_the_url_is_the_baud(self) -> None:
        vehicle = parse_config({"vehicle": {"mavlink_url": "/dev/ttyACM0,57600"}}).vehicle
        assert vehicle.baud == 57600
        vehicle = parse_config({"vehicle": {"mavlink_url": "/dev/ttyAMA0", "baud": 115200}}).vehicle
        assert vehicle.baud == 115200

    def test_two_different_baud_rates_are_an_error(self) -> None:
        errors = errors_of({"vehicle": {"mavlink_url": "/dev/ttyACM0,57600", "baud": 115200}})
        assert errors == [
            "vehicle.baud: 115200 differs from the baud rate in vehicle.mavlink_url (57600): "
            "give it once"
        ]

    @pytest.mark.parametrize(
        ("url", "says"),
        [
            ("udp://127.0.0.1:14550", "not a form pymavlink reads: write udp:HOST:PORT"),
            ("udpin://0.0.0.0:14550", "write udpin:HOST:PORT"),
            ("serial:/dev/ttyUSB0", "unsupported scheme 'serial:'"),
            ("tcpin:0.0.0.0:5760", "unsupported scheme 'tcpin:'"),
            ("ttyUSB0", "unsupported URL 'ttyUSB0'"),
            ("udpin:bad host:14550", "expected udpin:HOST:PORT"),
            ("/dev/ttyUSB0,10", "baud rate 10 out of range"),
        ],
    )
    def test_urls_the_link_cannot_open_fail_with_the_key(self, url: str, says: str) -> None:
        errors = errors_of({"vehicle": {"mavlink_url": url}})
        assert len(errors) == 1 and errors[0].startswith("vehicle.mavlink_url: ")
        assert says in errors[0]


class TestCheckConfigDevice:
    def write(self, tmp_path: Path, url: str) -> Path:
        file = tmp_path / "serial.yaml"
        file.write_text(f'vehicle:\n  mavlink_url: "{url}"\n', encoding="utf-8")
        return file

    def test_a_missing_device_is_exit_2_naming_the_key(
        self, tmp_path: Path, capsys: pytest.CaptureFixture[str]
    ) -> None:
        file = self.write(tmp_path, str(tmp_path / "ttyUSB9"))
        assert main(["check-config", str(file)]) == 2
        err = capsys.readouterr().err
        assert f"{file}: vehicle.mavlink_url: {tmp_path / 'ttyUSB9'} does not exist" in err

    def test_a_regular_file_is_not_a_serial_device(
        self, tmp_path: Path, capsys: pytest.CaptureFixture[str]
    ) -> None:
        fake = tmp_path / "ttyFAKE"
        fake.write_text("not a tty")
        assert main(["check-config", str(self.write(tmp_path, str(fake)))]) == 2
        assert "vehicle.mavlink_url: " in (err := capsys.readouterr().err)
        assert "is not a serial device" in err

    def test_a_pty_passes_through_a_symlink(
        self, tmp_path: Path, capsys: pytest.CaptureFixture[str]
    ) -> None:
        master, slave = os.openpty()
        tty.setraw(slave)
        try:
            link = tmp_path / "ttyFC"
            link.symlink_to(os.ttyname(slave))
            assert main(["check-config", str(self.write(tmp_path, f"{link},57600"))]) == 0
            assert ": ok: vehicle vehicle1 on " in capsys.readouterr().out
        finally:
            os.close(master)
            os.close(slave)
