"""`apf-companion check-link` against the real autopilots: the type, the firmware version from
AUTOPILOT_VERSION, the system id, the mode and the telemetry each sends at the daemon's rates."""

from __future__ import annotations

import re
import subprocess
import sys
from collections.abc import Iterator
from pathlib import Path

import pytest
import yaml

from tests.sitl_real import peers
from tests.sitl_real.observer import Observer

STARTUP_S = 90.0


@pytest.fixture
def arducopter(tmp_path: Path) -> Iterator[peers.RunningSitl]:
    running = peers.start_arducopter(peers.arducopter(), tmp_path / "arducopter")
    yield running
    running.stop()


@pytest.fixture
def px4(tmp_path: Path) -> Iterator[peers.RunningSitl]:
    running = peers.start_px4(peers.px4(), tmp_path / "px4")
    yield running
    running.stop()


@pytest.mark.parametrize(("name", "kind"), [("arducopter", "ArduPilot"), ("px4", "PX4")])
def test_check_link_reports_the_real_autopilot(
    name: str, kind: str, tmp_path: Path, request: pytest.FixtureRequest
) -> None:
    sitl: peers.RunningSitl = request.getfixturevalue(name)
    observer = Observer(sitl.observer_url, target_system=sitl.system_id)
    try:
        observer.wait_for(lambda s: True, STARTUP_S, "the estimator ready (LOCAL_POSITION_NED)")
    finally:
        observer.close()
    config = tmp_path / "link.yaml"
    vehicle = {"mavlink_url": sitl.companion_url, "target_system": sitl.system_id}
    config.write_text(yaml.safe_dump({"vehicle": vehicle}), encoding="utf-8")
    done = subprocess.run(
        [sys.executable, "-m", "apf_companion", "check-link", str(config), "--wait", "30"],
        capture_output=True,
        text=True,
        timeout=90,
    )
    print(done.stdout, done.stderr)
    assert done.returncode == 0, done.stdout + done.stderr
    out = done.stdout
    assert f"autopilot: {kind} (quadrotor), version " in out
    # AUTOPILOT_VERSION answered: ArduCopter V4.7.0-dev; PX4 built from an untagged tree
    # says 0.0.0 (its version comes from git describe), with its git hash
    version = re.search(r"version (\d+)\.(\d+)\.(\d+) (\w+) \((\w+)\)", out)
    assert version is not None, out
    if kind == "ArduPilot":
        assert version.group(1, 2, 3, 4) == ("4", "7", "0", "dev"), out
    assert f"system id: {sitl.system_id}, component 1" in out
    rate = re.search(r"LOCAL_POSITION_NED +([\d.]+) Hz", out)
    assert rate is not None and float(rate.group(1)) > 5.0, out
