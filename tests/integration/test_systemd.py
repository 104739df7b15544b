"""sd_notify over a real unix datagram socket, as systemd would listen on it."""

from __future__ import annotations

import os
import socket
import uuid
from collections.abc import Iterator
from pathlib import Path

import pytest

from apf_companion.links.systemd import SystemdNotifier


@pytest.fixture
def listener(tmp_path: Path) -> Iterator[tuple[socket.socket, str]]:
    """A datagram socket bound to a filesystem path, playing systemd's notify socket."""
    path = str(tmp_path / "notify.sock")
    sock = socket.socket(socket.AF_UNIX, socket.SOCK_DGRAM)
    sock.bind(path)
    sock.settimeout(5.0)
    yield sock, path
    sock.close()


def receive(sock: socket.socket) -> str:
    return sock.recv(4096).decode("utf-8")


class TestNotify:
    def test_ready_watchdog_status_stopping(self, listener: tuple[socket.socket, str]) -> None:
        """Each call sends its protocol line to the socket named by NOTIFY_SOCKET."""
        sock, path = listener
        with SystemdNotifier({"NOTIFY_SOCKET": path}) as notifier:
            assert notifier.ready()
            assert receive(sock) == "READY=1"
            assert notifier.watchdog()
            assert receive(sock) == "WATCHDOG=1"
            assert notifier.status("navigating: 3.2 m to goal")
            assert receive(sock) == "STATUS=navigating: 3.2 m to goal"
            assert notifier.stopping()
            assert receive(sock) == "STOPPING=1"

    def test_ready_with_status_is_one_datagram(self, listener: tuple[socket.socket, str]) -> None:
        """READY=1 and STATUS= given together arrive as one datagram of two lines."""
        sock, path = listener
        with SystemdNotifier({"NOTIFY_SOCKET": path}) as notifier:
            notifier.ready("idle")
            assert receive(sock).split("\n") == ["READY=1", "STATUS=idle"]

    def test_status_newlines_cannot_inject_assignments(
        self, listener: tuple[socket.socket, str]
    ) -> None:
        """A status text with a newline stays one STATUS= line (no forged READY=1)."""
        sock, path = listener
        with SystemdNotifier({"NOTIFY_SOCKET": path}) as notifier:
            notifier.status("bad\nREADY=1")
            assert receive(sock) == "STATUS=bad READY=1"

    def test_abstract_socket(self) -> None:
        """An @name NOTIFY_SOCKET reaches an abstract-namespace socket."""
        name = f"apf-test-{uuid.uuid4().hex}"
        sock = socket.socket(socket.AF_UNIX, socket.SOCK_DGRAM)
        sock.bind(b"\0" + name.encode())
        sock.settimeout(5.0)
        try:
            with SystemdNotifier({"NOTIFY_SOCKET": "@" + name}) as notifier:
                assert notifier.watchdog()
                assert receive(sock) == "WATCHDOG=1"
        finally:
            sock.close()

    def test_no_socket_is_a_noop(self) -> None:
        """Without NOTIFY_SOCKET every call does nothing and reports not sent."""
        notifier = SystemdNotifier({})
        assert not notifier.enabled
        assert notifier.ready() is False
        assert notifier.watchdog() is False
        assert notifier.watchdog_interval_s() is None

    def test_listener_gone_is_counted_not_raised(self, tmp_path: Path) -> None:
        """A notify socket that nobody listens on is a counted failure, never an exception."""
        with SystemdNotifier({"NOTIFY_SOCKET": str(tmp_path / "absent.sock")}) as notifier:
            assert notifier.watchdog() is False
            assert notifier.failures == 1


class TestWatchdogInterval:
    def test_interval_from_usec(self) -> None:
        """WATCHDOG_USEC for our own pid gives the interval in seconds."""
        env = {"WATCHDOG_USEC": "5000000", "WATCHDOG_PID": str(os.getpid())}
        assert SystemdNotifier(env).watchdog_interval_s() == 5.0

    def test_interval_without_pid(self) -> None:
        """WATCHDOG_USEC without WATCHDOG_PID applies to us."""
        assert SystemdNotifier({"WATCHDOG_USEC": "250000"}).watchdog_interval_s() == 0.25

    def test_interval_for_another_pid_is_not_ours(self) -> None:
        """A watchdog meant for another process (an inherited environment) is ignored."""
        env = {"WATCHDOG_USEC": "5000000", "WATCHDOG_PID": str(os.getpid() + 1)}
        assert SystemdNotifier(env).watchdog_interval_s() is None

    def test_malformed_interval_is_ignored(self) -> None:
        """A non-numeric or zero WATCHDOG_USEC means no watchdog."""
        assert SystemdNotifier({"WATCHDOG_USEC": "soon"}).watchdog_interval_s() is None
        assert SystemdNotifier({"WATCHDOG_USEC": "0"}).watchdog_interval_s() is None
