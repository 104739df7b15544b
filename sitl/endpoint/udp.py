"""The stub's UDP side: one socket speaking MAVLink 2 (pymavlink's codec, with signing), packet
loss and latency in both directions (seeded; the latency is wall-clock, a network's), the peers
it answers, and the counters of what it dropped.

Owns the socket and the codec. Imports pymavlink and nothing of the stub; never the responder,
the autopilot or the runner.
"""

from __future__ import annotations

import heapq
import logging
import math
import select
import socket
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from pymavlink.dialects.v20 import ardupilotmega as mavlink2

log = logging.getLogger("sitl.endpoint")

SIGNING_EPOCH_UNIX_S = 1420070400  # MAVLink 2 signing timestamps count from 2015-01-01
_SIGNED_FLAG = 0x01
_MAX_PEERS = 8
_PEER_EXPIRY_S = 30.0


class LinkError(ValueError):
    """A MAVLink URL or signing key that cannot be used."""


@dataclass(frozen=True)
class UdpAddress:
    """Parsed ``udpout:HOST:PORT`` / ``udpin:HOST:PORT`` (``udp:`` is ``udpin:``, as pymavlink)."""

    mode: str  # "out" or "in"
    host: str
    port: int


def parse_mavlink_url(url: str) -> UdpAddress:
    scheme, sep, rest = url.partition(":")
    host, sep2, port_text = rest.rpartition(":")
    if not sep or not sep2 or scheme not in ("udpout", "udpin", "udp"):
        raise LinkError(f"--mavlink {url!r}: expected udpout:HOST:PORT or udpin:HOST:PORT")
    try:
        port = int(port_text)
    except ValueError:
        raise LinkError(f"--mavlink {url!r}: port {port_text!r} is not a number") from None
    if not 0 <= port <= 65535 or (scheme == "udpout" and port == 0):
        raise LinkError(f"--mavlink {url!r}: port {port} out of range")
    return UdpAddress("out" if scheme == "udpout" else "in", host or "0.0.0.0", port)


def read_signing_key(path: Path) -> bytes:
    """The 32-byte key written in ``path`` as 64 hex digits (whitespace around it allowed)."""
    try:
        text = path.read_text(encoding="ascii").strip()
    except (OSError, UnicodeDecodeError) as exc:
        raise LinkError(f"--signing-key-file {path}: cannot read: {exc}") from None
    if len(text) != 64:
        raise LinkError(f"--signing-key-file {path}: expected 64 hex digits, got {len(text)}")
    try:
        return bytes.fromhex(text)
    except ValueError:
        raise LinkError(f"--signing-key-file {path}: not hexadecimal") from None


@dataclass
class LinkCounters:
    """What the link saw and did; read under the runner's lock."""

    datagrams_in: int = 0
    messages_in: int = 0
    datagrams_out: int = 0
    dropped_in: int = 0
    dropped_out: int = 0
    garbage: int = 0  # bytes that were not MAVLink, or bad CRC / length
    truncated: int = 0  # datagrams ending in a partial packet
    unknown: int = 0  # valid framing, message id not in the dialect
    unsigned_rejected: int = 0
    bad_signature: int = 0
    not_for_us: int = 0  # addressed to another system
    handler_errors: int = 0  # decoded, but its values broke a handler (logged with the error)

    def as_dict(self) -> dict[str, int]:
        return dict(self.__dict__)


@dataclass(order=True)
class _Delayed:
    due_s: float
    seq: int
    data: bytes = field(compare=False)
    addr: tuple[str, int] = field(compare=False)


class UdpLink:
    """One UDP socket speaking MAVLink 2 as system ``system_id`` component 1 (the autopilot)."""

    def __init__(
        self,
        url: str,
        system_id: int = 1,
        packet_loss: float = 0.0,
        latency_ms: float = 0.0,
        seed: int = 0,
        signing_key: bytes | None = None,
        clock: Callable[[], float] = time.monotonic,
        link_id: int = 0,
    ) -> None:
        self.address = parse_mavlink_url(url)
        self.packet_loss = packet_loss
        # Loss of what the stub receives, when it differs from packet_loss (None: the same): a
        # telemetry-only blackout leaves the companion's setpoints arriving.
        self.inbound_loss: float | None = None
        self.latency_s = latency_ms / 1000.0
        self._rng = np.random.default_rng(seed)
        self._clock = clock
        self.counters = LinkCounters()
        self.mav = mavlink2.MAVLink(None, srcSystem=system_id, srcComponent=1)
        self.mav.robust_parsing = True
        if signing_key is not None:
            self.mav.signing.secret_key = signing_key
            self.mav.signing.sign_outgoing = True
            self.mav.signing.link_id = link_id  # MAVLink 2 signing: one id per link
            self.mav.signing.timestamp = int((time.time() - SIGNING_EPOCH_UNIX_S) * 100_000)
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self._fixed_peer: tuple[str, int] | None = None
        if self.address.mode == "in":
            self.sock.bind((self.address.host, self.address.port))
        else:
            self.sock.bind(("0.0.0.0", 0))
            self._fixed_peer = (self.address.host, self.address.port)
        self.sock.setblocking(False)
        self._peers: dict[tuple[str, int], float] = {}  # address -> wall time last heard
        self._outbox: list[_Delayed] = []
        self._inbox: list[_Delayed] = []
        self._seq = 0

    @property
    def local_port(self) -> int:
        return int(self.sock.getsockname()[1])

    def close(self) -> None:
        self.sock.close()

    def peers(self) -> list[tuple[str, int]]:
        now = self._clock()
        peers = [a for a, heard in self._peers.items() if now - heard < _PEER_EXPIRY_S]
        if self._fixed_peer is not None and self._fixed_peer not in peers:
            peers.append(self._fixed_peer)
        return peers

    def _lost(self, loss: float | None = None) -> bool:
        loss = self.packet_loss if loss is None else loss
        return loss > 0 and bool(self._rng.random() < loss)

    def send(self, msg: Any, addr: tuple[str, int] | None = None) -> None:
        """Send to ``addr``, or to every peer (the fixed destination and whoever talked to us)."""
        self.send_bytes(bytes(msg.pack(self.mav)), addr)

    def send_bytes(self, data: bytes, addr: tuple[str, int] | None = None) -> None:
        """Packed MAVLink (ours, or another component's forwarded as it came) to ``addr`` or to
        every peer, through this link's fault injection."""
        for peer in [addr] if addr is not None else self.peers():
            if self._lost():
                self.counters.dropped_out += 1
                continue
            if self.latency_s > 0:
                self._seq += 1
                heapq.heappush(
                    self._outbox, _Delayed(self._clock() + self.latency_s, self._seq, data, peer)
                )
            else:
                self._sendto(data, peer)

    def _sendto(self, data: bytes, addr: tuple[str, int]) -> None:
        try:
            self.sock.sendto(data, addr)
            self.counters.datagrams_out += 1
        except OSError as exc:
            # Nobody listening (ICMP port unreachable) is normal for udpout before the companion
            # starts; the datagram is gone like any lost packet.
            log.debug("send to %s failed: %s", addr, exc)

    def _flush(self) -> None:
        now = self._clock()
        while self._outbox and self._outbox[0].due_s <= now:
            item = heapq.heappop(self._outbox)
            self._sendto(item.data, item.addr)

    def poll(self, timeout_s: float) -> list[tuple[Any, tuple[str, int]]]:
        """Messages that arrived (after the injected latency) within ``timeout_s``."""
        return [(m, addr) for _, m, addr in poll_links([self], timeout_s)]

    def _due(self, now: float) -> list[tuple[Any, tuple[str, int]]]:
        """Send what is due of the outbox; the received messages whose latency has passed."""
        self._flush()
        out: list[tuple[Any, tuple[str, int]]] = []
        while self._inbox and self._inbox[0].due_s <= now:
            item = heapq.heappop(self._inbox)
            out.extend((m, item.addr) for m in self._decode(item.data, item.addr))
        return out

    def _next_due_s(self) -> float:
        """The clock time of the next delayed datagram (either direction), inf if none."""
        return min((q[0].due_s for q in (self._outbox, self._inbox) if q), default=math.inf)

    def _receive_all(self) -> None:
        while True:
            try:
                data, addr = self.sock.recvfrom(65535)
            except (BlockingIOError, InterruptedError):
                return
            except OSError as exc:
                # Linux reports an earlier ICMP port-unreachable on the next recv; not our input.
                log.debug("recv: %s", exc)
                return
            self.counters.datagrams_in += 1
            if self._lost(self.inbound_loss):
                self.counters.dropped_in += 1
                continue
            self._seq += 1
            heapq.heappush(
                self._inbox, _Delayed(self._clock() + self.latency_s, self._seq, data, addr)
            )

    def _decode(self, data: bytes, addr: tuple[str, int]) -> list[Any]:
        """Valid messages of one datagram; everything else is counted and dropped."""
        try:
            msgs = self.mav.parse_buffer(data) or []
        except Exception as exc:
            log.debug("unparseable datagram from %s: %s", addr, exc)
            msgs = []
            self.counters.garbage += 1
        if self.mav.buf_len() > 0:
            # A datagram carries whole packets; a tail is a truncated packet, never completed by
            # the next datagram (which may come from another peer).
            self.counters.truncated += 1
        self.mav.buf = bytearray()
        self.mav.buf_index = 0
        self.mav.expected_length = mavlink2.HEADER_LEN_V1 + 2
        good = []
        for m in msgs:
            if isinstance(m, mavlink2.MAVLink_bad_data):
                if m.reason == "Invalid signature":
                    raw = bytes(m.data)
                    if len(raw) > 2 and raw[2] & _SIGNED_FLAG:
                        self.counters.bad_signature += 1
                    else:
                        self.counters.unsigned_rejected += 1
                else:
                    self.counters.garbage += 1
            elif isinstance(m, mavlink2.MAVLink_unknown):
                self.counters.unknown += 1
            else:
                self.counters.messages_in += 1
                good.append(m)
        if good:
            if len(self._peers) >= _MAX_PEERS and addr not in self._peers:
                oldest = min(self._peers, key=lambda a: self._peers[a])
                del self._peers[oldest]
            self._peers[addr] = self._clock()
        return good


def poll_links(links: list[UdpLink], timeout_s: float) -> list[tuple[int, Any, tuple[str, int]]]:
    """Messages that arrived on any of ``links`` (after each one's injected latency) within
    ``timeout_s``, as (index of the link, message, sender); returns as soon as there are some.

    One select over every socket, as an autopilot serves all its serial ports in one loop. The
    links share ``links[0]``'s clock."""
    clock = links[0]._clock
    deadline = clock() + max(timeout_s, 0.0)
    while True:
        now = clock()
        out = [(i, m, addr) for i, link in enumerate(links) for m, addr in link._due(now)]
        if out:
            return out
        wait = min([deadline - now, *(link._next_due_s() - now for link in links)])
        if wait <= 0 and now >= deadline:
            return out
        try:
            readable, _, _ = select.select([link.sock for link in links], [], [], max(wait, 0.0))
        except (OSError, ValueError):
            return out
        for link in links:
            if link.sock in readable:
                link._receive_all()
