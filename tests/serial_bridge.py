"""A serial cable the tests can unplug: a pseudo-terminal pair (``os.openpty``) whose slave side is
reached through a symlink, as ``/dev/serial/by-id/...`` reaches a USB adapter, and whose master
side is bridged to a UDP port, as mavlink-router or ser2net bridge a flight controller's UART.

The SITL stub speaks ``udpout:`` to the bridge's port; the daemon opens the symlink as its
serial device. Bytes from UDP are written to the pty as they came; bytes read from the pty are
cut into whole MAVLink frames (pymavlink's parser) and sent one frame a datagram. ``unplug``
closes the pty and removes the symlink (the daemon's next read fails as on a pulled USB
cable); ``plug`` makes a new pair and points the symlink at it.
"""

from __future__ import annotations

import contextlib
import os
import select
import socket
import threading
import tty
from pathlib import Path

from pymavlink.dialects.v20 import ardupilotmega as mavlink2


class SerialBridge:
    """UDP port ``port`` <-> a pty reached at ``link`` (the device path for the daemon)."""

    def __init__(self, link: Path) -> None:
        self.link = link
        self._udp = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self._udp.bind(("127.0.0.1", 0))
        self.port: int = self._udp.getsockname()[1]
        self._peer: tuple[str, int] | None = None  # the stub, from its first datagram
        self._lock = threading.Lock()
        self._master = -1
        self._slave = -1
        self._parser = mavlink2.MAVLink(None)
        self._parser.robust_parsing = True
        self._stop = threading.Event()
        self.bytes_to_pty = 0
        self.frames_from_pty = 0
        self.plug()
        self._thread = threading.Thread(target=self._run, name="serial-bridge", daemon=True)
        self._thread.start()

    def plug(self) -> None:
        """A new pty pair, the symlink pointing at its slave (raw: no echo, no line editing)."""
        master, slave = os.openpty()
        tty.setraw(slave)
        os.set_blocking(master, False)  # a full pty buffer drops bytes, as a UART overruns
        with self._lock:
            self._master, self._slave = master, slave
            self._parser = mavlink2.MAVLink(None)
            self._parser.robust_parsing = True
        with contextlib.suppress(FileNotFoundError):
            self.link.unlink()
        self.link.symlink_to(os.ttyname(slave))

    def unplug(self) -> None:
        """The cable pulled: the pty pair closed, the device path gone."""
        with self._lock:
            master, slave = self._master, self._slave
            self._master = self._slave = -1
        with contextlib.suppress(FileNotFoundError):
            self.link.unlink()
        for fd in (master, slave):
            if fd >= 0:
                os.close(fd)

    def close(self) -> None:
        self._stop.set()
        self._thread.join(timeout=2.0)
        self.unplug()
        self._udp.close()

    def _run(self) -> None:
        while not self._stop.is_set():
            with self._lock:
                master = self._master
            fds = [self._udp] + ([master] if master >= 0 else [])
            try:
                readable, _, _ = select.select(fds, [], [], 0.05)
            except (OSError, ValueError):
                continue  # the pty was closed under select: look again
            if self._udp in readable:
                data, source = self._udp.recvfrom(65536)
                self._peer = source
                with self._lock:
                    if self._master >= 0:
                        with contextlib.suppress(OSError):
                            os.write(self._master, data)
                            self.bytes_to_pty += len(data)
            if master in readable:
                with self._lock:
                    if self._master != master:
                        continue
                    try:
                        data = os.read(master, 4096)
                    except OSError:
                        continue  # no slave open at the moment (EIO)
                    messages = self._parser.parse_buffer(data) or []
                for msg in messages:
                    if self._peer is not None:
                        self._udp.sendto(bytes(msg.get_msgbuf()), self._peer)
                        self.frames_from_pty += 1
