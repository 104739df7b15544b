"""Where a ``udpin:`` (or ``udp:``) link sends, and whom it believes: one address, the vehicle's.

pymavlink's mavudp would send to every address it has heard from, so anyone who sprays the port
would receive our setpoints and could crowd the autopilot out. Here the destination is the
address of the vehicle's HEARTBEAT (believed: the configured ids, signed when signing is on), and
only that address is believed afterwards. It moves only on a believed HEARTBEAT from a new address
once the old one has sent nothing believed for ``vehicle.link_timeout_s`` (a rebooted autopilot, a
new source port); before the first, nothing is sent.

Owns that address and its last-heard time, behind its own lock. Imports ``wire`` of the package
only; never the link, the state, the commands.
"""

from __future__ import annotations

import contextlib
import socket
import threading
from typing import Literal

from apf_companion.links.mavlink.wire import Address

PeerVerdict = Literal["peer", "adopted", "moved", "refused"]


class _UdpPeer:
    """The one address a udpin link believes and sends to. It is the pymavlink MAVLink object's
    ``file``, so ``MAVLink.send`` writes through :meth:`write` and nothing leaves for any other
    address (pymavlink's own mavudp.write sends to every address it ever heard from).

    The first believed vehicle HEARTBEAT sets the address. A believed vehicle HEARTBEAT from
    another address replaces it only once nothing believed has come from the current one for
    longer than ``timeout_s``: an autopilot that rebooted or came back on a new source port is
    followed, a sender that merely talks louder is not. Everything else from another address is
    refused."""

    def __init__(self, sock: socket.socket, timeout_s: float) -> None:
        self._sock = sock
        self._timeout_s = timeout_s
        self._lock = threading.Lock()  # admit (the reader) against write (any sending thread)
        self._address: Address | None = None
        self._heard = 0.0  # our clock at the last believed packet from _address

    @property
    def address(self) -> Address | None:
        with self._lock:
            return self._address

    def admit(self, source: Address | None, now: float, vehicle_heartbeat: bool) -> PeerVerdict:
        """Whether a packet that passed the id and signature checks comes from the peer; a
        vehicle heartbeat may make its sender the peer ("adopted" first, "moved" later)."""
        with self._lock:
            if source is not None and source == self._address:
                self._heard = now
                return "peer"
            if source is None or not vehicle_heartbeat:
                return "refused"
            if self._address is not None and now - self._heard <= self._timeout_s:
                return "refused"
            verdict: PeerVerdict = "adopted" if self._address is None else "moved"
            self._address, self._heard = source, now
            return verdict

    def silent_s(self, now: float) -> float:
        """Seconds since the peer last sent anything believed."""
        with self._lock:
            return now - self._heard

    def write(self, buf: bytes | bytearray) -> None:
        """Called by ``MAVLink.send`` under the link's _io_lock, which has checked that there is
        an address; like mavudp.write, a socket error loses the datagram, never the caller."""
        address = self.address
        if address is not None:
            with contextlib.suppress(OSError):
                self._sock.sendto(bytes(buf), address)
