"""``apf-sitl`` as a process: --help, bad arguments exit 2, SIGTERM stops it cleanly."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
from pathlib import Path

import pytest

from tests.helpers import free_udp_port
from tests.integration.test_sitl_mavlink import Client

ROOT = Path(__file__).resolve().parents[2]


def run(*args: str, timeout_s: float = 30.0) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [sys.executable, "-m", "sitl", *args],
        capture_output=True,
        text=True,
        timeout=timeout_s,
        cwd=ROOT,
    )


def test_help_lists_the_contract_options() -> None:
    """--help exits 0 and names every option of CONTRACT section 5."""
    out = run("--help")
    assert out.returncode == 0
    for option in (
        "--mavlink",
        "--flavor",
        "--world",
        "--home",
        "--speedup",
        "--vehicle-id",
        "--sensor-range",
        "--zenoh-connect",
        "--zenoh-listen",
        "--log",
        "--max-speed",
        "--max-accel",
        "--packet-loss",
        "--latency-ms",
        "--signing-key-file",
        "--seed",
        "--ekf-delay-s",
        "--log-level",
    ):
        assert option in out.stdout


@pytest.mark.parametrize(
    ("args", "message"),
    [
        (["--packet-loss", "1.5"], "--packet-loss"),
        (["--mavlink", "tcp:127.0.0.1:5"], "--mavlink"),
        (["--flavor", "inav"], "--flavor"),
        (["--home", "47.0,8.0"], "--home"),
        (["--speedup", "0"], "--speedup"),
        (["--world", "/nonexistent/world.yaml"], "world.yaml"),
        (["--max-accel", "-1"], "--max-accel"),
        (
            ["--mavlink", "udpin:127.0.0.1:0", "--sensor-range", "5", "--zenoh-connect", "x"],
            "--zenoh-connect",
        ),
    ],
)
def test_bad_arguments_exit_2_naming_the_option(args: list[str], message: str) -> None:
    """A bad argument or file: exit 2 and a message naming it, no traceback."""
    out = run(*args)
    assert out.returncode == 2
    assert message in out.stderr and "Traceback" not in out.stderr


def test_bad_signing_key_file_exit_2(tmp_path: Path) -> None:
    """A key file that is not 64 hex digits is refused with exit 2."""
    key = tmp_path / "key"
    key.write_text("abcd")
    out = run("--signing-key-file", str(key))
    assert out.returncode == 2 and "64 hex digits" in out.stderr


def test_sigterm_stops_cleanly(tmp_path: Path) -> None:
    """Running, it answers MAVLink; SIGTERM ends it with exit 0 and a closed log."""
    port = free_udp_port()
    log = tmp_path / "run.jsonl"
    proc = subprocess.Popen(
        [
            sys.executable,
            "-m",
            "sitl",
            "--mavlink",
            f"udpin:127.0.0.1:{port}",
            "--flavor",
            "px4",
            "--speedup",
            "4",
            "--log",
            str(log),
            "--log-level",
            "WARNING",
        ],
        cwd=ROOT,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        env={**os.environ, "PYTHONUNBUFFERED": "1"},
    )
    client = None
    try:
        client = Client(port)
        hb = None
        for _ in range(50):
            client.hello()
            hb = client.recv("HEARTBEAT", timeout_s=0.2)
            if hb is not None:
                break
        assert hb is not None and hb.autopilot == 12
        proc.send_signal(signal.SIGTERM)
        assert proc.wait(timeout=10.0) == 0
    finally:
        if client is not None:
            client.close()
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    lines = [json.loads(line) for line in log.read_text().splitlines()]
    assert lines[0]["event"] == "start" and lines[-1]["event"] == "stop"
