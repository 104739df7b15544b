"""The MAVLink link to the autopilot: a pymavlink connection, its reader thread, the vehicle state
stamped on arrival with our clock, setpoints, commands with acks, and MAVLink 2 signing.

Owns everything that touches the MAVLink connection; nothing above it sees pymavlink. One reader
thread receives every message, believes only the configured vehicle (``vehicle.target_system`` /
``target_component``), counts the rest (other ids, corrupt or truncated frames, unsigned or badly
signed packets) and never stops on bad input. The control loop reads immutable snapshots
(:meth:`MavlinkLink.state`) and sends without waiting: commands return a :class:`CommandHandle`
that fills in when the COMMAND_ACK arrives, retransmitted per the MAVLink command protocol.

On a ``udpin:`` (or ``udp:``) link the link also owns where it sends (:class:`_UdpPeer`):
pymavlink's mavudp would send to every address it has heard from, so anyone who sprays the port
would receive our setpoints and could crowd the autopilot out. Here the destination is the
address of the vehicle's HEARTBEAT (believed: the configured ids, signed when signing is on), and
only that address is believed afterwards. It moves only on a believed HEARTBEAT from a new address
once the old one has sent nothing believed for ``vehicle.link_timeout_s`` (a rebooted autopilot, a
new source port); before the first, nothing is sent. ``udpout:``, ``tcp:`` and serial links have a
fixed destination and are left as pymavlink opens them.

References: MAVLink command protocol (https://mavlink.io/en/services/command.html), message
signing (https://mavlink.io/en/guide/message_signing.html), ArduPilot's guided-mode commands with
the SET_POSITION_TARGET_LOCAL_NED type masks
(https://ardupilot.org/dev/docs/copter-commands-in-guided-mode.html: position 0x0DF8, position +
velocity 0x0DC0; bit 10 yaw ignore, bit 11 yaw-rate ignore; PX4 uses the same
POSITION_TARGET_TYPEMASK in offboard mode), PX4 custom modes (main mode << 16, sub mode << 24).
"""

from __future__ import annotations

import contextlib
import errno
import hashlib
import hmac
import logging
import math
import os
import select
import socket
import stat
import threading
import time
from collections import deque
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, fields, replace
from pathlib import Path
from typing import Any, Literal

# pymavlink picks its wire protocol from this variable when mavutil (and each dialect) is loaded:
# set it first so that every message we send and parse is MAVLink 2 (needed for signing).
os.environ["MAVLINK20"] = "1"

from pymavlink import mavutil  # must follow the MAVLINK20 switch above

from apf_companion.config import VehicleConfig
from apf_companion.errors import ConfigError
from apf_companion.geometry import FloatArray

DIALECT = "ardupilotmega"
mavutil.set_dialect(DIALECT)
mavlink: Any = mavutil.mavlink
PROXIMITY_MESSAGES = frozenset({"DISTANCE_SENSOR", "OBSTACLE_DISTANCE"})
PROXIMITY_BACKLOG = 512  # inbound proximity messages kept between two daemon ticks

log = logging.getLogger(__name__)

Flavor = Literal["ardupilot", "px4"]
Vec3 = tuple[float, float, float]

# SET_POSITION_TARGET_LOCAL_NED type masks (ArduPilot guided-mode page; PX4 offboard accepts the
# same combinations). A set bit means "ignore this field".
MASK_POSITION = 0x0DF8  # use x, y, z; ignore velocity, acceleration, yaw, yaw rate
MASK_POSITION_VELOCITY = 0x0DC0  # use x, y, z and vx, vy, vz
MASK_IGNORE_YAW = 0x0400  # bit 10
MASK_IGNORE_YAW_RATE = 0x0800  # bit 11

MAV_RESULT_ACCEPTED = 0
MAV_RESULT_IN_PROGRESS = 5
_SIGNING_EPOCH_UNIX_S = 1420070400  # 2015-01-01T00:00:00Z: the signing timestamp's zero
_NEW_STREAM_WINDOW = 6_000_000  # a new signed stream may lag ours by one minute (10 us units)

COMMAND_ATTEMPT_TIMEOUT_S = 1.0  # wait this long for an ACK before retransmitting
COMMAND_ATTEMPTS = 3  # first send plus two retransmissions (confirmation 0, 1, 2)
COMMAND_IN_PROGRESS_TIMEOUT_S = 10.0  # after MAV_RESULT_IN_PROGRESS, how long a final ACK may take
_REBOOT_BACKSTEP_MS = 1000  # time_boot_ms going back this far means the autopilot restarted
_POLL_S = 0.05  # with a command in flight, the reader wakes this often to retransmit or time out
_IDLE_POLL_S = 0.5  # with none, it sleeps until input, a new command or close (the wake pipe)


class LinkError(RuntimeError):
    """A request the link cannot carry out now (e.g. a mode change before any heartbeat)."""


class SigningKeyError(ConfigError):
    """A signing key file that cannot be used: missing, malformed, or open to other users."""


def load_signing_key(path: str | Path, where: str = "vehicle.signing.key_file") -> bytes:
    """The 32-byte key from a file of 64 hex digits (surrounding whitespace allowed). Refused if
    it is not a regular file, or if group or others may read or write it (chmod 600)."""
    file = Path(path)
    try:
        info = file.stat()
    except OSError as error:
        raise SigningKeyError(where, f"cannot read {file}: {error.strerror}") from error
    if not stat.S_ISREG(info.st_mode):
        raise SigningKeyError(where, f"{file} is not a regular file")
    if info.st_mode & (stat.S_IRWXG | stat.S_IRWXO):
        mode = stat.S_IMODE(info.st_mode)
        raise SigningKeyError(
            where, f"{file} is open to group or others (mode {mode:04o}); chmod 600 {file}"
        )
    try:
        text = file.read_text(encoding="ascii").strip()
    except (OSError, UnicodeDecodeError) as error:
        raise SigningKeyError(where, f"cannot read {file} as 64 hex digits") from error
    if len(text) != 64 or any(c not in "0123456789abcdefABCDEF" for c in text):
        raise SigningKeyError(where, f"{file} must hold exactly 64 hex digits (a 32-byte key)")
    return bytes.fromhex(text)


@dataclass(frozen=True)
class LinkCounters:
    """What arrived and what was made of it, since the link opened."""

    believed: int = 0  # messages from the configured vehicle, acted on
    other_source: int = 0  # well-formed messages from any other system/component id
    bad_data: int = 0  # garbage, bad CRC, truncated frames (pymavlink BAD_DATA)
    unsigned_dropped: int = 0  # unsigned packets refused while signing is on
    bad_signature: int = 0  # signed with another key, or a replayed (old) timestamp
    reader_errors: int = 0  # unexpected errors in the reader (logged; the reader goes on)
    other_address: int = 0  # the vehicle's ids, not from its address (udpin; or before it is known)
    sent: int = 0  # messages written
    unsent: int = 0  # not written: a udpin link before the vehicle's first heartbeat
    address_moves: int = 0  # times a udpin link followed the vehicle to a new address
    restarts: int = 0  # times the vehicle came back after a lost link or rebooted


@dataclass(frozen=True)
class VehicleState:
    """A snapshot of what the vehicle last told us; every ``*_time`` is our clock on arrival."""

    now: float  # our clock when the snapshot was taken
    heartbeat_time: float | None = None
    flavor: Flavor | None = None  # from HEARTBEAT.autopilot
    vehicle_type: int | None = None  # HEARTBEAT.type (MAV_TYPE)
    mode: str | None = None  # GUIDED, OFFBOARD, LOITER, POSCTL, ... (Mode(N) when unknown)
    armed: bool = False
    system_status: int | None = None  # MAV_STATE
    position_ned: Vec3 | None = None  # LOCAL_POSITION_NED, m
    velocity_ned: Vec3 | None = None  # LOCAL_POSITION_NED, m/s
    position_time: float | None = None
    yaw_rad: float | None = None  # ATTITUDE.yaw, rad, 0 = north
    roll_rad: float | None = None  # ATTITUDE.roll, rad (FRD body about NED, 3-2-1 Euler angles)
    pitch_rad: float | None = None  # ATTITUDE.pitch, rad
    attitude_time: float | None = None
    global_origin: tuple[float, float, float] | None = None  # lat deg, lon deg, alt m AMSL
    landed: bool | None = None  # EXTENDED_SYS_STATE; None when the vehicle does not say
    landed_state: int | None = None  # EXTENDED_SYS_STATE.landed_state (MAV_LANDED_STATE) as sent
    last_statustext: str | None = None  # the vehicle's last STATUSTEXT
    peer_address: tuple[str, int] | None = None  # where a udpin link sends; None before, or fixed
    link_timeout_s: float = 3.0
    counters: LinkCounters = LinkCounters()

    @property
    def heartbeat_age_s(self) -> float | None:
        """Seconds since the vehicle's last heartbeat; None before the first."""
        return None if self.heartbeat_time is None else self.now - self.heartbeat_time

    @property
    def link_ok(self) -> bool:
        """A heartbeat came within ``link_timeout_s``."""
        age = self.heartbeat_age_s
        return age is not None and age <= self.link_timeout_s

    @property
    def position_age_s(self) -> float | None:
        return None if self.position_time is None else self.now - self.position_time


class CommandHandle:
    """One COMMAND_LONG in flight. ``result()`` is None until its COMMAND_ACK arrives, then the
    MAV_RESULT; ``timed_out`` turns true after every attempt went unanswered. Never blocks."""

    def __init__(self, command: int, params: Sequence[float], name: str) -> None:
        self.command = command
        self.name = name  # the MAV_CMD name, for logs
        self.params = tuple(float(p) for p in params)
        self.attempts = 0
        self.started: float | None = None  # our clock at the first send
        self.deadline: float | None = None  # next retransmission or give-up time
        self._result: int | None = None
        self._timed_out = False
        self._done = threading.Event()

    def result(self) -> int | None:
        """The MAV_RESULT of the final ACK, or None (pending or timed out)."""
        return self._result

    @property
    def timed_out(self) -> bool:
        return self._timed_out

    @property
    def done(self) -> bool:
        """An ACK with a final result arrived, or the command timed out."""
        return self._done.is_set()

    @property
    def accepted(self) -> bool:
        return self._result == MAV_RESULT_ACCEPTED

    def wait(self, timeout_s: float) -> int | None:
        """Block until done or ``timeout_s``; for start-up code and tests, not the control loop."""
        self._done.wait(timeout_s)
        return self._result

    def describe(self) -> str:
        """One line for a log or STATUSTEXT: the command and its outcome."""
        if self._timed_out:
            return f"{self.name}: no COMMAND_ACK after {self.attempts} attempts"
        if self._result is None:
            return f"{self.name}: pending"
        return f"{self.name}: {_enum_name('MAV_RESULT', self._result)}"

    def _finish(self, result: int | None, timed_out: bool = False) -> None:
        self._result = result
        self._timed_out = timed_out
        self._done.set()


Address = tuple[str, int]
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


class MavlinkLink:
    """The pymavlink connection from ``VehicleConfig``, as a context manager. ``clock`` stamps
    every arrival and drives command timeouts (monotonic seconds)."""

    def __init__(self, cfg: VehicleConfig, clock: Callable[[], float] = time.monotonic) -> None:
        self.cfg = cfg
        self._clock = clock
        self._key: bytes | None = None
        if cfg.signing.key_file is not None:
            # I/O at open time, not in the config parser: the file is checked where it is used.
            self._key = load_signing_key(cfg.signing.key_file)
        self._conn: Any = None
        self._peer: _UdpPeer | None = None  # a udpin link's one address (see _UdpPeer)
        self._io_lock = threading.Lock()  # pymavlink's parser and packer share state
        self._state_lock = threading.Lock()
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self._wake_r, self._wake_w = -1, -1  # the reader's wake pipe, while open
        self._state = VehicleState(now=clock(), link_timeout_s=cfg.link_timeout_s)
        # Counted in place under _state_lock (every message and every send counts): frozen into
        # a LinkCounters only when a snapshot is asked for.
        self._counts = {f.name: 0 for f in fields(LinkCounters)}
        self._last_boot_ms: int | None = None
        self._origin_from_ekf = False
        self._intervals: dict[int, float] = {}  # re-sent to an autopilot that restarted
        self._pending: dict[int, CommandHandle] = {}  # by MAV_CMD: one in flight per command
        self._queued: dict[int, deque[CommandHandle]] = {}
        self._unsigned_seen = 0
        self._boot = clock()
        # appended by the reader thread, drained by the daemon (deque ops are atomic)
        self._proximity_in: deque[tuple[float, Any]] = deque(maxlen=PROXIMITY_BACKLOG)
        self._heartbeat_waiters = threading.Condition(self._state_lock)
        self._handlers: dict[str, Callable[[Any, float], None]] = {
            "HEARTBEAT": self._on_heartbeat,
            "LOCAL_POSITION_NED": self._on_local_position_ned,
            "ATTITUDE": self._on_attitude,
            "GPS_GLOBAL_ORIGIN": self._on_gps_global_origin,
            "HOME_POSITION": self._on_home_position,
            "EXTENDED_SYS_STATE": self._on_extended_sys_state,
            "STATUSTEXT": self._on_statustext,
            "COMMAND_ACK": self._on_command_ack,
        }

    # ---- lifetime --------------------------------------------------------------------------

    def open(self) -> MavlinkLink:
        """Open the connection and start the reader thread."""
        url = self.cfg.mavlink_url
        reconnect = url.startswith("tcp:") or not url.startswith(("udp", "tcp"))
        if not url.startswith(("udp", "tcp")):
            _check_serial_device(url)
        self._conn = mavutil.mavlink_connection(
            url,
            baud=self.cfg.baud,
            source_system=self.cfg.system_id,
            source_component=self.cfg.component_id,
            dialect=DIALECT,
            autoreconnect=reconnect,
        )
        self._conn.mav.robust_parsing = True
        self._peer = None
        if isinstance(self._conn, mavutil.mavudp) and self._conn.udp_server:
            self._peer = _UdpPeer(self._conn.port, self.cfg.link_timeout_s)
            self._conn.mav.file = self._peer
        if self._key is not None:
            self._conn.setup_signing(
                self._key,
                sign_outgoing=True,
                allow_unsigned_callback=self._allow_unsigned,
                initial_timestamp=self._signing_now(),
                link_id=self.cfg.signing.link_id,
            )
            # pymavlink's own check records a packet's timestamp before it verifies the
            # signature, so one forged packet with a far-future timestamp would make every
            # genuine packet after it look like a replay: verify first, then move the window.
            self._conn.mav.check_signature = self._check_signature
        self._stop.clear()
        self._wake_r, self._wake_w = os.pipe()
        os.set_blocking(self._wake_r, False)
        os.set_blocking(self._wake_w, False)
        self._thread = threading.Thread(target=self._run, name="mavlink-reader", daemon=True)
        self._thread.start()
        log.info("MAVLink link open on %s as %d/%d%s", url, self.cfg.system_id,
                 self.cfg.component_id, " (signed)" if self._key else "")  # fmt: skip
        return self

    def close(self) -> None:
        """Stop the reader and close the connection; pending commands end as timed out."""
        self._stop.set()
        with self._io_lock:
            self._wake_reader()
        if self._thread is not None:
            self._thread.join(timeout=2.0)
            self._thread = None
        with self._io_lock:
            if self._wake_r >= 0:
                os.close(self._wake_r)
                os.close(self._wake_w)
                self._wake_r, self._wake_w = -1, -1
            for handle in list(self._pending.values()):
                handle._finish(None, timed_out=True)
            for queue in self._queued.values():
                for handle in queue:
                    handle._finish(None, timed_out=True)
            self._pending.clear()
            self._queued.clear()
            if self._conn is not None:
                self._conn.close()
                self._conn = None

    def __enter__(self) -> MavlinkLink:
        return self.open()

    def __exit__(self, *exc: object) -> None:
        self.close()

    # ---- reading ---------------------------------------------------------------------------

    def state(self) -> VehicleState:
        """An immutable snapshot of the vehicle, with the counters and our clock's now."""
        with self._state_lock:
            return replace(self._state, now=self._clock(), counters=self._counters_now())

    def drain_proximity(self) -> list[tuple[float, Any]]:
        """DISTANCE_SENSOR / OBSTACLE_DISTANCE of the vehicle's system received since the last
        call, with our clock on arrival (the latest PROXIMITY_BACKLOG are kept)."""
        out = []
        while self._proximity_in:
            out.append(self._proximity_in.popleft())
        return out

    def heartbeat_age_s(self) -> float | None:
        """Seconds since the vehicle's last heartbeat (None before the first)."""
        return self.state().heartbeat_age_s

    def link_lost(self) -> bool:
        """No heartbeat within ``vehicle.link_timeout_s`` (or none yet)."""
        return not self.state().link_ok

    def wait_heartbeat(self, timeout_s: float) -> bool:
        """Block until the first vehicle heartbeat, up to ``timeout_s`` of real time."""
        deadline = time.monotonic() + timeout_s
        with self._heartbeat_waiters:
            while self._state.heartbeat_time is None:
                left = deadline - time.monotonic()
                if left <= 0:
                    return False
                self._heartbeat_waiters.wait(left)
        return True

    def _counters_now(self) -> LinkCounters:
        """The counts frozen; caller holds _state_lock."""
        counts = self._counts
        if self._conn is not None and self._key is not None:
            signing = self._conn.mav.signing
            # pymavlink asks the unsigned callback about badly signed frames too: count each
            # refused frame once, under the reason it was refused for.
            counts = dict(
                counts,
                unsigned_dropped=self._unsigned_seen - signing.badsig_count,
                bad_signature=signing.badsig_count,
            )
        return LinkCounters(**counts)

    def _run(self) -> None:
        while not self._stop.is_set():
            try:
                conn = self._conn
                if conn is None:
                    return
                # Idle, the reader wakes only for input: no polling while nothing is in flight.
                timeout = _POLL_S if self._pending else _IDLE_POLL_S
                readable, _, _ = select.select([conn.fd, self._wake_r], [], [], timeout)
                if self._wake_r in readable:
                    with contextlib.suppress(BlockingIOError):
                        os.read(self._wake_r, 512)
                if conn.fd in readable:
                    self._drain()
                self._service_commands()
            except (OSError, ValueError) as error:
                # A closed or reconnecting descriptor: pymavlink reopens tcp/serial links itself.
                if self._stop.is_set():
                    return
                self._count(reader_errors=1)
                log.warning("MAVLink reader: %s", error)
                self._stop.wait(_POLL_S)

    def _drain(self) -> None:
        while not self._stop.is_set():
            try:
                with self._io_lock:
                    if self._conn is None:
                        return
                    received: tuple[list[Any], Address | None] | None
                    if isinstance(self._conn, mavutil.mavudp):
                        received = self._read_datagram(self._conn)
                    else:
                        msg = self._conn.recv_msg()
                        received = None if msg is None else ([msg], None)  # a fixed peer
                if received is None:
                    return
                messages, source = received
                for msg in messages:
                    self._handle(msg, source)
            except (OSError, ValueError):
                raise
            except Exception:  # the reader must outlive any input; counted and logged, not hidden
                self._count(reader_errors=1)
                log.exception("MAVLink reader: unexpected error on input")

    def _read_datagram(self, conn: Any) -> tuple[list[Any], Address] | None:
        """Parse one UDP datagram whole; its messages and the address it came from. Caller
        holds _io_lock. A frame never spans datagrams, so what a truncated frame left in the
        parser is dropped before the next datagram; otherwise one bad sender's fragment would
        swallow the vehicle's next good frame. Read from the socket itself, not mavudp.recv,
        which would add every sender to the addresses pymavlink writes to."""
        try:
            data, source = conn.port.recvfrom(mavutil.UDP_MAX_PACKET_LEN)
        except OSError as error:
            # As mavudp.recv: nothing waiting, or an ICMP error from an earlier send.
            if error.errno in (errno.EAGAIN, errno.EWOULDBLOCK, errno.ECONNREFUSED):
                return None
            raise
        if not data:
            return None
        mav = conn.mav
        if mav.buf_len() > 0:
            self._count(bad_data=1)
            mav.buf = bytearray()
            mav.buf_index = 0
            mav.expected_length = mavlink.HEADER_LEN_V1 + 2
        # Not handed to conn.post_message: pymavlink's per-system bookkeeping (last messages,
        # sequence loss, its own idea of the target) is not read here, and costs every message.
        return (mav.parse_buffer(data) or []), (str(source[0]), int(source[1]))

    def _handle(self, msg: Any, source: Address | None = None) -> None:
        kind = msg.get_type()
        if kind == "BAD_DATA":
            if "signature" not in str(getattr(msg, "reason", "")):
                self._count(bad_data=1)  # signature refusals are counted by the signing counters
            return
        if kind in PROXIMITY_MESSAGES and msg.get_srcSystem() == self.cfg.target_system:
            # the autopilot's sensors, and other components of the vehicle (a sensor board):
            # handed to the daemon as they came, with our clock on arrival
            now = self._clock()
            if self._peer is None or self._from_peer(msg, kind, source, now):
                self._count(believed=1)
                self._proximity_in.append((now, msg))
            else:
                self._count(other_address=1)
            return
        if (msg.get_srcSystem(), msg.get_srcComponent()) != (
            self.cfg.target_system,
            self.cfg.target_component,
        ):
            self._count(other_source=1)
            return
        now = self._clock()
        if self._peer is not None and not self._from_peer(msg, kind, source, now):
            self._count(other_address=1)
            return
        self._count(believed=1)
        handler = self._handlers.get(kind)
        if handler is not None:
            handler(msg, now)

    def _from_peer(self, msg: Any, kind: str, source: Address | None, now: float) -> bool:
        """Whether a udpin packet from the vehicle's ids comes from the address we talk to,
        after letting a vehicle heartbeat set or move that address (see _UdpPeer)."""
        assert self._peer is not None
        vehicle_heartbeat = kind == "HEARTBEAT" and _is_vehicle_heartbeat(msg)
        silent_s = self._peer.silent_s(now)
        verdict = self._peer.admit(source, now, vehicle_heartbeat)
        if verdict == "refused":
            return False
        if verdict != "peer":
            assert source is not None  # admit sets or moves the address only to a real one
            with self._state_lock:
                self._state = replace(self._state, peer_address=source)
                if verdict == "moved":
                    self._counts["address_moves"] += 1
            where = f"{source[0]}:{source[1]}"
            if verdict == "adopted":
                log.info("MAVLink: vehicle heard from %s; sending there", where)
            else:
                log.warning(
                    "MAVLink: vehicle now at %s (old address silent %.1f s)", where, silent_s
                )
        return True

    def _count(self, **increments: int) -> None:
        with self._state_lock:
            for name, increment in increments.items():
                self._counts[name] += increment

    def _allow_unsigned(self, mav: Any, msg_id: int) -> bool:
        # Called by pymavlink for every packet without a valid signature while signing is on;
        # badly signed ones are also counted in signing.badsig_count, unsigned ones only here.
        del mav, msg_id
        self._unsigned_seen += 1
        return False

    def _check_signature(self, msgbuf: bytearray, src_system: int, src_component: int) -> bool:
        """The signing spec's acceptance test for one signed frame (called by pymavlink's
        parser, under _io_lock): a valid signature, then a timestamp newer than the last one of
        its (link id, system, component) stream, or for a new stream at most a minute behind
        ours."""
        assert self._key is not None
        signing = self._conn.mav.signing
        digest = hashlib.sha256(self._key + bytes(msgbuf[:-6])).digest()[:6]
        if not hmac.compare_digest(digest, bytes(msgbuf[-6:])):
            return False
        link_id = msgbuf[-13]
        timestamp = int.from_bytes(bytes(msgbuf[-12:-6]), "little")
        stream = (link_id, src_system, src_component)
        last = signing.stream_timestamps.get(stream)
        if last is not None and timestamp <= last:
            return False  # a replay, or out of order
        if last is None and timestamp + _NEW_STREAM_WINDOW < signing.timestamp:
            return False
        signing.stream_timestamps[stream] = timestamp
        signing.timestamp = max(signing.timestamp, timestamp)
        return True

    def _on_heartbeat(self, msg: Any, now: float) -> None:
        if not _is_vehicle_heartbeat(msg):
            return  # another onboard component or a GCS using the autopilot's ids: not a vehicle
        flavor: Flavor | None = None
        if msg.autopilot == mavlink.MAV_AUTOPILOT_PX4:
            flavor = "px4"
        elif msg.autopilot == mavlink.MAV_AUTOPILOT_ARDUPILOTMEGA:
            flavor = "ardupilot"
        regained = False
        with self._state_lock:
            old = self._state
            if (
                old.heartbeat_time is not None
                and now - old.heartbeat_time > self.cfg.link_timeout_s
            ):
                regained = True
            self._state = replace(
                old,
                heartbeat_time=now,
                flavor=flavor,
                vehicle_type=int(msg.type),
                mode=str(mavutil.mode_string_v10(msg)),
                armed=bool(msg.base_mode & mavlink.MAV_MODE_FLAG_SAFETY_ARMED),
                system_status=int(msg.system_status),
            )
            self._heartbeat_waiters.notify_all()
        if regained:
            self._vehicle_restarted("heartbeat back after a lost link")

    def _vehicle_restarted(self, why: str) -> None:
        """Forget everything the old session told us, so nothing stale is flown on."""
        log.warning("MAVLink: vehicle restarted or link regained (%s)", why)
        with self._state_lock:
            self._state = replace(
                self._state,
                position_ned=None,
                velocity_ned=None,
                position_time=None,
                yaw_rad=None,
                roll_rad=None,
                pitch_rad=None,
                attitude_time=None,
                global_origin=None,
                landed=None,
                landed_state=None,
            )
            self._counts["restarts"] += 1
            self._last_boot_ms = None
            self._origin_from_ekf = False
            intervals = dict(self._intervals)
        # A rebooted autopilot has forgotten our SET_MESSAGE_INTERVAL requests.
        if intervals:
            self.request_intervals(intervals)

    def _boot_time(self, time_boot_ms: int) -> bool:
        """Track the autopilot's boot clock; False (and a restart) when it went back."""
        last = self._last_boot_ms
        if last is not None and time_boot_ms + _REBOOT_BACKSTEP_MS < last:
            self._vehicle_restarted(f"time_boot_ms went from {last} to {time_boot_ms}")
            self._last_boot_ms = time_boot_ms
            return True
        self._last_boot_ms = max(time_boot_ms, last or 0)
        return True

    def _on_local_position_ned(self, msg: Any, now: float) -> None:
        values = (msg.x, msg.y, msg.z, msg.vx, msg.vy, msg.vz)
        if not all(math.isfinite(v) for v in values):
            self._count(bad_data=1)  # a NaN position is no position
            return
        self._boot_time(int(msg.time_boot_ms))
        with self._state_lock:
            self._state = replace(
                self._state,
                position_ned=(float(msg.x), float(msg.y), float(msg.z)),
                velocity_ned=(float(msg.vx), float(msg.vy), float(msg.vz)),
                position_time=now,
            )

    def _on_attitude(self, msg: Any, now: float) -> None:
        if not (math.isfinite(msg.yaw) and math.isfinite(msg.roll) and math.isfinite(msg.pitch)):
            self._count(bad_data=1)
            return
        self._boot_time(int(msg.time_boot_ms))
        with self._state_lock:
            self._state = replace(
                self._state,
                yaw_rad=float(msg.yaw),
                roll_rad=float(msg.roll),
                pitch_rad=float(msg.pitch),
                attitude_time=now,
            )

    def _on_gps_global_origin(self, msg: Any, now: float) -> None:
        # The EKF origin is the local NED frame's origin, so it wins over HOME_POSITION.
        with self._state_lock:
            self._origin_from_ekf = True
            self._state = replace(self._state, global_origin=_geodetic(msg))

    def _on_home_position(self, msg: Any, now: float) -> None:
        with self._state_lock:
            if not self._origin_from_ekf:
                self._state = replace(self._state, global_origin=_geodetic(msg))

    def _on_extended_sys_state(self, msg: Any, now: float) -> None:
        landed_state = int(msg.landed_state)
        landed = None
        if landed_state == mavlink.MAV_LANDED_STATE_ON_GROUND:
            landed = True
        elif landed_state != mavlink.MAV_LANDED_STATE_UNDEFINED:
            landed = False
        with self._state_lock:
            self._state = replace(self._state, landed=landed, landed_state=landed_state)

    def _on_statustext(self, msg: Any, now: float) -> None:
        text = msg.text if isinstance(msg.text, str) else bytes(msg.text).decode("utf-8", "replace")
        with self._state_lock:
            self._state = replace(self._state, last_statustext=text.rstrip("\0"))

    def _on_command_ack(self, msg: Any, now: float) -> None:
        target = (getattr(msg, "target_system", 0), getattr(msg, "target_component", 0))
        if target not in ((0, 0), (self.cfg.system_id, self.cfg.component_id)):
            return  # an ACK for another component's command
        with self._io_lock:
            handle = self._pending.get(int(msg.command))
            if handle is None:
                return
            result = int(msg.result)
            if result == MAV_RESULT_IN_PROGRESS:
                handle.deadline = now + COMMAND_IN_PROGRESS_TIMEOUT_S
                handle.attempts = COMMAND_ATTEMPTS  # no retransmission while it is in progress
                return
            del self._pending[handle.command]
            handle._finish(result)
            self._start_next(handle.command, now)
        level = logging.INFO if result == MAV_RESULT_ACCEPTED else logging.WARNING
        log.log(level, "MAVLink %s", handle.describe())

    # ---- commands --------------------------------------------------------------------------

    def _service_commands(self) -> None:
        """Retransmit unanswered commands, give up on those out of attempts (reader thread)."""
        now = self._clock()
        expired: list[CommandHandle] = []
        with self._io_lock:
            for command, handle in list(self._pending.items()):
                if handle.deadline is None or now < handle.deadline:
                    continue
                if handle.attempts < COMMAND_ATTEMPTS:
                    self._transmit(handle, now)
                else:
                    del self._pending[command]
                    handle._finish(None, timed_out=True)
                    expired.append(handle)
                    self._start_next(command, now)
        for handle in expired:
            log.warning("MAVLink %s", handle.describe())

    def _command(self, command: int, params: Sequence[float]) -> CommandHandle:
        padded = list(params) + [0.0] * (7 - len(params))
        handle = CommandHandle(command, padded, _enum_name("MAV_CMD", command))
        with self._io_lock:
            if self._conn is None:
                handle._finish(None, timed_out=True)
                return handle
            if command in self._pending:
                # The command protocol allows one of each command in flight: queue the rest.
                self._queued.setdefault(command, deque()).append(handle)
            else:
                self._pending[command] = handle
                self._transmit(handle, self._clock())
            self._wake_reader()
        return handle

    def _wake_reader(self) -> None:
        """Make the reader look again now (a command to time, or close); the pipe is closed
        under _io_lock, so other threads call this holding it."""
        if self._wake_w >= 0:
            with contextlib.suppress(BlockingIOError):
                os.write(self._wake_w, b"\0")  # a full pipe already wakes it

    def _start_next(self, command: int, now: float) -> None:
        queue = self._queued.get(command)
        if queue:
            handle = queue.popleft()
            self._pending[command] = handle
            self._transmit(handle, now)

    def _transmit(self, handle: CommandHandle, now: float) -> None:
        # Caller holds _io_lock. confirmation counts the retransmissions (command protocol).
        if handle.started is None:
            handle.started = now
        confirmation = handle.attempts
        handle.attempts += 1
        handle.deadline = now + COMMAND_ATTEMPT_TIMEOUT_S
        self._send_locked(
            self._conn.mav.command_long_encode(
                self.cfg.target_system,
                self.cfg.target_component,
                handle.command,
                confirmation,
                *handle.params,
            )
        )

    def request_intervals(self, rates_hz: Mapping[int, float]) -> list[CommandHandle]:
        """MAV_CMD_SET_MESSAGE_INTERVAL for each message id; a rate <= 0 stops that message.
        Remembered, and asked again if the autopilot restarts."""
        handles = []
        for msg_id, rate_hz in rates_hz.items():
            interval_us = -1.0 if rate_hz <= 0 else 1e6 / rate_hz
            self._intervals[int(msg_id)] = float(rate_hz)
            handles.append(
                self._command(mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, [float(msg_id), interval_us])
            )
        return handles

    def set_mode(self, name: str) -> CommandHandle:
        """MAV_CMD_DO_SET_MODE to a mode by name (GUIDED on ArduPilot, OFFBOARD on PX4, ...)."""
        state = self.state()
        custom = mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
        if state.flavor == "ardupilot":
            mapping = mavutil.mode_mapping_byname(state.vehicle_type) or {}
            if name not in mapping:
                raise ValueError(f"ArduPilot has no mode {name!r} for this vehicle type")
            params = [custom, float(mapping[name]), 0.0]
        elif state.flavor == "px4":
            if name not in mavutil.px4_map:
                raise ValueError(f"PX4 has no mode {name!r}")
            _, main_mode, sub_mode = mavutil.px4_map[name]
            params = [custom, float(main_mode), float(sub_mode)]
        else:
            raise LinkError("no autopilot heartbeat yet: the mode numbering is unknown")
        return self._command(mavlink.MAV_CMD_DO_SET_MODE, params)

    def arm(self, armed: bool = True) -> CommandHandle:
        """MAV_CMD_COMPONENT_ARM_DISARM."""
        return self._command(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, [1.0 if armed else 0.0])

    def takeoff(self, altitude_m: float) -> CommandHandle:
        """MAV_CMD_NAV_TAKEOFF to ``altitude_m`` above the take-off point. ArduPilot reads
        param7 as relative altitude; PX4 as AMSL, so it gets origin altitude + altitude_m (NaN,
        its MIS_TAKEOFF_ALT, while the origin is unknown)."""
        state = self.state()
        if state.flavor == "px4":
            origin = state.global_origin
            amsl = math.nan if origin is None else origin[2] + altitude_m
            params = [0.0, 0.0, 0.0, math.nan, math.nan, math.nan, amsl]
        else:
            params = [0.0, 0.0, 0.0, 0.0, 0.0, 0.0, float(altitude_m)]
        return self._command(mavlink.MAV_CMD_NAV_TAKEOFF, params)

    def land(self) -> CommandHandle:
        """MAV_CMD_NAV_LAND where the vehicle is (ArduPilot: lat/lon 0; PX4: NaN)."""
        if self.state().flavor == "px4":
            params = [0.0, 0.0, 0.0, math.nan, math.nan, math.nan, math.nan]
        else:
            params = [0.0] * 7
        return self._command(mavlink.MAV_CMD_NAV_LAND, params)

    # ---- streaming -------------------------------------------------------------------------

    def send_heartbeat(self) -> None:
        """Our HEARTBEAT: an onboard controller, not an autopilot (call at 1 Hz)."""
        self._send(
            lambda mav: mav.heartbeat_encode(
                mavlink.MAV_TYPE_ONBOARD_CONTROLLER,
                mavlink.MAV_AUTOPILOT_INVALID,
                0,
                0,
                mavlink.MAV_STATE_ACTIVE,
            )
        )

    def send_position_target(
        self,
        position_ned: Sequence[float] | FloatArray,
        velocity_ned: Sequence[float] | FloatArray | None = None,
        yaw_rad: float | None = None,
    ) -> int:
        """SET_POSITION_TARGET_LOCAL_NED in MAV_FRAME_LOCAL_NED; returns the type mask used.
        Non-finite values are refused (ValueError): such a setpoint must never leave."""
        position = _vec3(position_ned, "position_ned")
        velocity = (0.0, 0.0, 0.0) if velocity_ned is None else _vec3(velocity_ned, "velocity_ned")
        mask = MASK_POSITION if velocity_ned is None else MASK_POSITION_VELOCITY
        yaw = 0.0
        if yaw_rad is not None:
            if not math.isfinite(yaw_rad):
                raise ValueError(f"yaw_rad must be finite, got {yaw_rad}")
            yaw = float(yaw_rad)
            mask &= ~MASK_IGNORE_YAW
        boot_ms = int((self._clock() - self._boot) * 1000) & 0xFFFFFFFF
        self._send(
            lambda mav: mav.set_position_target_local_ned_encode(
                boot_ms,
                self.cfg.target_system,
                self.cfg.target_component,
                mavlink.MAV_FRAME_LOCAL_NED,
                mask,
                *position,
                *velocity,
                0.0,
                0.0,
                0.0,
                yaw,
                0.0,
            )
        )
        return mask

    def send_obstacle_distance(
        self,
        time_usec: int,
        distances_cm: Sequence[int],
        min_distance_cm: int,
        max_distance_cm: int,
    ) -> None:
        """OBSTACLE_DISTANCE (MAVLink common.xml) in MAV_FRAME_BODY_FRD: 72 elements of 5 degrees,
        element 0 straight ahead (angle_offset 0), cm, measured at ``time_usec`` (UNIX epoch us:
        ArduPilot maps it to its boot clock through its RTC, AP_Proximity_MAV.cpp).
        Anything but 72 values in 0..65535 is refused (ValueError)."""
        values = [int(v) for v in distances_cm]
        if len(values) != 72 or not all(0 <= v <= 0xFFFF for v in values):
            raise ValueError("OBSTACLE_DISTANCE needs 72 distances in 0..65535 cm")
        if not 0 <= min_distance_cm <= max_distance_cm < 0xFFFF:
            raise ValueError(f"bad distance range {min_distance_cm}..{max_distance_cm} cm")
        self._send(
            lambda mav: mav.obstacle_distance_encode(
                int(time_usec),
                mavlink.MAV_DISTANCE_SENSOR_UNKNOWN,
                values,
                5,
                int(min_distance_cm),
                int(max_distance_cm),
                5.0,
                0.0,
                mavlink.MAV_FRAME_BODY_FRD,
            )
        )

    def statustext(self, severity: int, text: str) -> None:
        """STATUSTEXT to the ground station (MAV_SEVERITY_*); longer than 50 bytes is cut."""
        data = text.encode("utf-8")[:50]
        self._send(lambda mav: mav.statustext_encode(int(severity), data))

    def _send(self, build: Callable[[Any], Any]) -> None:
        with self._io_lock:
            if self._conn is None:
                raise LinkError("the MAVLink link is closed")
            self._send_locked(build(self._conn.mav))

    def _send_locked(self, msg: Any) -> None:
        # Caller holds _io_lock. pymavlink's mavudp swallows socket errors on write, so a send
        # never blocks or raises beyond the socket write itself.
        if self._peer is not None and self._peer.address is None:
            # A udpin link before the vehicle's first heartbeat has nobody to send to: the
            # datagram is dropped here rather than sent to whoever happened to talk first.
            with self._state_lock:
                self._counts["unsent"] += 1
            return
        mav = self._conn.mav
        if self._key is not None:
            # The signing spec wants the timestamp to follow real time (10 us units since
            # 2015-01-01), not only count packets: a vehicle that restarts accepts a new stream
            # only if its timestamp is no more than a minute behind its own.
            mav.signing.timestamp = max(mav.signing.timestamp, self._signing_now())
        mav.send(msg)
        with self._state_lock:
            self._counts["sent"] += 1

    @staticmethod
    def _signing_now() -> int:
        return max(0, int((time.time() - _SIGNING_EPOCH_UNIX_S) * 100_000))


def _is_vehicle_heartbeat(msg: Any) -> bool:
    """A HEARTBEAT from an autopilot; MAV_AUTOPILOT_INVALID is what companions and ground
    stations send (MAVLink HEARTBEAT docs), so it neither sets the mode nor moves the link."""
    return bool(msg.autopilot != mavlink.MAV_AUTOPILOT_INVALID)


def _check_serial_device(path: str) -> None:
    """Refuse a device path that is not a serial port. pymavlink replays a regular file as a
    log and executes one whose path holds /bin/ or ends in .elf, so ``/dev/../usr/bin/x`` would
    run a program as the vehicle link. A path that does not exist yet (a USB adapter not plugged
    in) is left to pymavlink's serial open."""
    try:
        info = os.stat(path)
    except OSError:
        return
    if not stat.S_ISCHR(info.st_mode):
        raise ConfigError("vehicle.mavlink_url", f"{path} is not a serial device")


def _vec3(values: Sequence[float] | FloatArray, name: str) -> Vec3:
    if len(values) != 3:
        raise ValueError(f"{name} must have 3 components, got {len(values)}")
    x, y, z = float(values[0]), float(values[1]), float(values[2])
    if not (math.isfinite(x) and math.isfinite(y) and math.isfinite(z)):
        raise ValueError(f"{name} must be finite, got {values!r}")
    return (x, y, z)


def _geodetic(msg: Any) -> tuple[float, float, float]:
    return (msg.latitude * 1e-7, msg.longitude * 1e-7, msg.altitude * 1e-3)


def _enum_name(enum: str, value: int) -> str:
    entry = mavlink.enums.get(enum, {}).get(value)
    return entry.name if entry is not None else f"{enum}({value})"
