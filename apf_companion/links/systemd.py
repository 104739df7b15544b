"""The sd_notify protocol: readiness, watchdog, status and stopping, sent to systemd.

systemd passes ``NOTIFY_SOCKET`` (a filesystem path, or ``@name`` for an abstract socket) and, with
``WatchdogSec=``, ``WATCHDOG_USEC`` and ``WATCHDOG_PID``. Each notification is one datagram of
``KEY=VALUE`` lines on an AF_UNIX SOCK_DGRAM socket (sd_notify(3)). Without ``NOTIFY_SOCKET``
(run by hand, or under a supervisor that is not systemd) every call is a no-op, so the daemon needs
no special case. A notification that cannot be delivered is dropped and counted: systemd's
watchdog judges a daemon that stops notifying, so the daemon never stops because a send failed.
"""

from __future__ import annotations

import os
import socket
from collections.abc import Mapping


class SystemdNotifier:
    """One datagram socket to ``NOTIFY_SOCKET``; owns the address and the watchdog settings read
    from the environment at construction (the process's own, unless ``environ`` is given)."""

    def __init__(self, environ: Mapping[str, str] | None = None) -> None:
        env = os.environ if environ is None else environ
        self._address = _address(env.get("NOTIFY_SOCKET", ""))
        self._watchdog_s = _watchdog_interval(env, os.getpid())
        self._sock: socket.socket | None = None
        self.failures = 0  # notifications that could not be delivered
        if self._address is not None:
            self._sock = socket.socket(socket.AF_UNIX, socket.SOCK_DGRAM)
            self._sock.setblocking(False)  # systemd reads promptly; never stall the control loop

    @property
    def enabled(self) -> bool:
        """True when a notify socket is configured."""
        return self._sock is not None

    def notify(self, **fields: str) -> bool:
        """Send ``KEY=VALUE`` lines (keys upper-cased); True when the datagram was delivered."""
        if self._sock is None or self._address is None:
            return False
        text = "\n".join(f"{key.upper()}={_one_line(value)}" for key, value in fields.items())
        try:
            self._sock.sendto(text.encode("utf-8"), self._address)
        except OSError:
            self.failures += 1
            return False
        return True

    def ready(self, status: str | None = None) -> bool:
        """READY=1: the daemon is up (link and Zenoh session open)."""
        return self.notify(ready="1") if status is None else self.notify(ready="1", status=status)

    def watchdog(self) -> bool:
        """WATCHDOG=1: call from the control loop only, so that a stuck loop gets restarted."""
        return self.notify(watchdog="1")

    def status(self, text: str) -> bool:
        """STATUS=: the one line ``systemctl status`` shows."""
        return self.notify(status=text)

    def stopping(self) -> bool:
        """STOPPING=1: shutdown has begun."""
        return self.notify(stopping="1")

    def watchdog_interval_s(self) -> float | None:
        """systemd's watchdog timeout for this process, s (None: no watchdog). Notify at least
        twice per interval, as sd_watchdog_enabled(3) recommends."""
        return self._watchdog_s

    def close(self) -> None:
        if self._sock is not None:
            self._sock.close()
            self._sock = None

    def __enter__(self) -> SystemdNotifier:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def _address(value: str) -> str | bytes | None:
    if not value:
        return None
    if value.startswith("@"):
        # Abstract namespace: a leading NUL byte instead of the "@" (unix(7)).
        return b"\0" + value[1:].encode("utf-8")
    if value.startswith("/"):
        return value
    # vsock: and other families are not ours to speak; behave as without systemd.
    return None


def _watchdog_interval(env: Mapping[str, str], pid: int) -> float | None:
    usec_text = env.get("WATCHDOG_USEC", "")
    if not usec_text.isdigit() or int(usec_text) == 0:
        return None
    pid_text = env.get("WATCHDOG_PID", "")
    # WATCHDOG_PID names the process the watchdog is meant for; a child that inherited the
    # environment must not take it over (sd_watchdog_enabled(3)).
    if pid_text and (not pid_text.isdigit() or int(pid_text) != pid):
        return None
    return int(usec_text) / 1e6


def _one_line(value: str) -> str:
    # A newline would start a new KEY=VALUE assignment inside the datagram.
    return value.replace("\r", " ").replace("\n", " ")
