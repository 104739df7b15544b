"""`apf-companion check-link` against the SITL stub of each flavour, as a user runs it (a
subprocess, its output and exit code): what it reports, and what it says is missing."""

from __future__ import annotations

import re
import subprocess
import sys
from pathlib import Path

import pytest
import yaml

from sitl.runner import Sitl, SitlOptions
from tests.helpers import free_udp_port


def check_link(tmp_path: Path, port: int, wait_s: float = 10.0) -> subprocess.CompletedProcess[str]:
    config = tmp_path / "link.yaml"
    config.write_text(
        yaml.safe_dump({"vehicle": {"mavlink_url": f"udpin:127.0.0.1:{port}"}}), encoding="utf-8"
    )
    return subprocess.run(
        [sys.executable, "-m", "apf_companion", "check-link", str(config), "--wait", str(wait_s)],
        capture_output=True,
        text=True,
        timeout=60,
    )


@pytest.mark.parametrize(
    ("flavor", "kind", "version", "mode"),
    [("ardupilot", "ArduPilot", "4.7.0 dev", "STABILIZE"), ("px4", "PX4", "0.0.0 official", "")],
)
def test_reports_the_stub(tmp_path: Path, flavor: str, kind: str, version: str, mode: str) -> None:
    port = free_udp_port()
    options = SitlOptions(mavlink_url=f"udpout:127.0.0.1:{port}", flavor=flavor, ekf_delay_s=0.2)  # type: ignore[arg-type]
    sitl = Sitl(options).start()
    try:
        done = check_link(tmp_path, port)
    finally:
        sitl.stop()
    assert done.returncode == 0, done.stdout + done.stderr
    out = done.stdout
    assert f"autopilot: {kind} (quadrotor), version {version}\n" in out
    assert "system id: 1, component 1" in out
    assert re.search(rf"mode: {mode}\w*, disarmed", out), out
    rate = re.search(r"LOCAL_POSITION_NED +([\d.]+) Hz / 30 Hz", out)
    assert rate is not None and 20.0 < float(rate.group(1)) < 40.0, out
    attitude = re.search(r"ATTITUDE +([\d.]+) Hz / 20 Hz", out)
    assert attitude is not None and float(attitude.group(1)) > 10.0, out


def test_no_position_yet_is_missing_and_exit_2(tmp_path: Path) -> None:
    """The stub's estimator not ready for a minute: no LOCAL_POSITION_NED, said, exit 2."""
    port = free_udp_port()
    sitl = Sitl(SitlOptions(mavlink_url=f"udpout:127.0.0.1:{port}", ekf_delay_s=60.0)).start()
    try:
        done = check_link(tmp_path, port)
    finally:
        sitl.stop()
    assert done.returncode == 2
    assert re.search(r"LOCAL_POSITION_NED +0\.0 Hz / 30 Hz  MISSING", done.stdout), done.stdout
    assert "no LOCAL_POSITION_NED: the autopilot has no position estimate yet" in done.stderr


def test_no_vehicle_is_said_and_exit_2(tmp_path: Path) -> None:
    port = free_udp_port()
    done = check_link(tmp_path, port, wait_s=2.0)
    assert done.returncode == 2
    assert (
        f"no vehicle: no HEARTBEAT from system 1 component 1 on udpin:127.0.0.1:{port}"
        in done.stderr
    )
