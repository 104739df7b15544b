"""A zenoh.connect endpoint nobody answers on is said at WARNING with its name, and again when it
comes up and when it goes (issue 21, item 3), over real Zenoh sessions on loopback."""

from __future__ import annotations

import logging
import subprocess
import sys
import time
from pathlib import Path

import pytest
import zenoh

from apf_companion.config import ZenohConfig
from apf_companion.links.zenoh import ZenohLink
from tests.helpers import free_tcp_port, free_udp_port, zenoh_config


def wait_for_record(caplog: pytest.LogCaptureFixture, text: str, timeout_s: float = 20.0) -> None:
    deadline = time.monotonic() + timeout_s
    while not any(text in r.getMessage() for r in caplog.records):
        assert time.monotonic() < deadline, f"no log record with {text!r}: {caplog.text}"
        time.sleep(0.05)


def test_unreachable_endpoint_is_said_then_its_coming_up_and_going(
    caplog: pytest.LogCaptureFixture,
) -> None:
    caplog.set_level(logging.WARNING, logger="apf_companion.zenoh")
    endpoint = f"tcp/127.0.0.1:{free_tcp_port()}"
    config = ZenohConfig(listen=("tcp/127.0.0.1:0",), connect=(endpoint,))
    with ZenohLink(config, "vehicle1") as link:
        down = [r for r in caplog.records if "cannot reach zenoh.connect endpoint" in r.message]
        assert len(down) == 1 and endpoint in down[0].message
        assert down[0].levelno == logging.WARNING
        assert link.endpoints_up() == {endpoint: False}
        router = zenoh.open(zenoh_config(listen=[endpoint], mode="router"))
        try:
            wait_for_record(caplog, f"zenoh.connect endpoint {endpoint} is up")
            assert link.endpoints_up() == {endpoint: True}
        finally:
            router.close()
        wait_for_record(caplog, f"lost the link to zenoh.connect endpoint {endpoint}")
        assert link.endpoints_up() == {endpoint: False}


def test_a_reachable_endpoint_says_nothing(caplog: pytest.LogCaptureFixture) -> None:
    """Named by host (localhost), up at once: no warning at all."""
    caplog.set_level(logging.WARNING, logger="apf_companion.zenoh")
    port = free_tcp_port()
    router = zenoh.open(zenoh_config(listen=[f"tcp/127.0.0.1:{port}"], mode="router"))
    try:
        config = ZenohConfig(listen=("tcp/127.0.0.1:0",), connect=(f"tcp/localhost:{port}",))
        with ZenohLink(config, "vehicle1") as link:
            time.sleep(0.5)
            assert link.endpoints_up() == {f"tcp/localhost:{port}": True}
    finally:
        router.close()
    assert not [r for r in caplog.records if "zenoh.connect endpoint" in r.getMessage()]


def test_a_client_with_no_router_exits_1_saying_so(tmp_path: Path) -> None:
    """`run` as a Zenoh client whose router is not there: exit 1 with the endpoint and the key,
    no traceback (systemd's Restart=on-failure tries again)."""
    endpoint = f"tcp/127.0.0.1:{free_tcp_port()}"
    config = tmp_path / "client.yaml"
    config.write_text(
        f"vehicle: {{mavlink_url: 'udpin:127.0.0.1:{free_udp_port()}'}}\n"
        f"zenoh: {{mode: client, connect: ['{endpoint}'], listen: []}}\n",
        encoding="utf-8",
    )
    done = subprocess.run(
        [sys.executable, "-m", "apf_companion", "run", "--config", str(config)],
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert done.returncode == 1, done.stderr
    assert "Traceback" not in done.stderr
    assert f"zenoh: cannot open the session (zenoh.mode client, zenoh.connect ['{endpoint}'])" in (
        done.stderr
    )
