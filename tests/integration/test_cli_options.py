"""Options a user types either way (issue 21, item 4): `--log-level` in any case for both
commands, and `apf-sitl --zenoh-listen` without a sensor refused with the reason."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[2]


def run(*args: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [sys.executable, "-m", *args], capture_output=True, text=True, timeout=30, cwd=REPO
    )


@pytest.mark.parametrize("level", ["debug", "DEBUG", "Info", "warning", "ERROR"])
def test_log_level_in_any_case(level: str) -> None:
    done = run("apf_companion", "--log-level", level, "check-config", "config/companion.yaml")
    assert done.returncode == 0, done.stderr
    done = run("sitl", "--log-level", level, "--mavlink", "udpin:127.0.0.1:0", "--help")
    assert done.returncode == 0, done.stderr


def test_sitl_log_level_lower_case_is_taken(tmp_path: Path) -> None:
    """Not only parsed: a bad option after it still fails on that option, not on the level."""
    done = run("sitl", "--log-level", "debug", "--speedup", "0")
    assert done.returncode == 2 and "--speedup" in done.stderr
    assert "--log-level" not in done.stderr.splitlines()[-1]


@pytest.mark.parametrize("option", ["--zenoh-listen", "--zenoh-connect"])
def test_zenoh_endpoints_without_a_sensor_are_refused(option: str) -> None:
    done = run("sitl", "--mavlink", "udpin:127.0.0.1:0", option, "tcp/127.0.0.1:0")
    assert done.returncode == 2
    assert "give --sensor-range M as well" in done.stderr
