"""The MAVLink link to the autopilot: the pymavlink connection and its reader thread, and the
one object (:class:`MavlinkLink`) the daemon holds.

One reader thread receives every message, believes only the configured vehicle
(``vehicle.target_system`` / ``target_component``), counts the rest (other ids, corrupt or
truncated frames, unsigned or badly signed packets) and never stops on bad input. The control
loop reads immutable snapshots (:meth:`MavlinkLink.state`) and sends without waiting: commands
return a :class:`CommandHandle` that fills in when the COMMAND_ACK arrives, retransmitted per the
MAVLink command protocol. On a ``udpin:`` (or ``udp:``) link the one address sent to and believed
is the vehicle's (``peer``); ``udpout:`` and ``tcp:`` links have a fixed destination and are
left as pymavlink opens them (it reconnects tcp itself). A serial device is opened here with
pymavlink's mavserial at ``vehicle.baud``, waited for while it is not there, and closed and
reopened every SERIAL_REOPEN_S when it goes away (a USB cable pulled).

Owns the connection, the I/O lock pymavlink's parser and packer share, the reader thread and its
wake pipe. The package's other modules own the parts (``state``: decoding and snapshots;
``commands``: acks and retransmission; ``outbound``: what is sent; ``signing``; ``peer``) and
none of them imports this one. Of ours it imports config, errors and the package.

References: PX4 custom modes (main mode << 16, sub mode << 24) as pymavlink's ``px4_map``;
ArduPilot's mode numbers as ``mavutil.mode_mapping_byname``.
"""

from __future__ import annotations

import contextlib
import errno
import logging
import math
import os
import select
import stat
import threading
import time
from collections import deque
from collections.abc import Callable, Mapping, Sequence
from typing import Any

from apf_companion.config import VehicleConfig, serial_device
from apf_companion.errors import ConfigError
from apf_companion.geometry import FloatArray
from apf_companion.links.mavlink import outbound
from apf_companion.links.mavlink.commands import CommandHandle, CommandQueue
from apf_companion.links.mavlink.mission import MISSION_MESSAGES, MissionDownload, MissionSender
from apf_companion.links.mavlink.peer import _UdpPeer
from apf_companion.links.mavlink.signing import Signer, load_signing_key
from apf_companion.links.mavlink.state import VehicleState, VehicleTracker
from apf_companion.links.mavlink.wire import (
    DIALECT,
    Address,
    LinkError,
    _enum_name,
    _is_vehicle_heartbeat,
    mavlink,
    mavutil,
)

PROXIMITY_MESSAGES = frozenset({"DISTANCE_SENSOR", "OBSTACLE_DISTANCE"})
PROXIMITY_BACKLOG = 512  # inbound proximity messages kept between two daemon ticks

log = logging.getLogger("apf_companion.links.mavlink")

_POLL_S = 0.05  # with a command in flight, the reader wakes this often to retransmit or time out
_IDLE_POLL_S = 0.5  # with none, it sleeps until input, a new command or close (the wake pipe)
SERIAL_REOPEN_S = (
    1.0  # a serial device that went away (or is not there yet) is looked for this often
)


class MavlinkLink:
    """The pymavlink connection from ``VehicleConfig``, as a context manager. ``clock`` stamps
    every arrival and drives command timeouts (monotonic seconds)."""

    def __init__(self, cfg: VehicleConfig, clock: Callable[[], float] = time.monotonic) -> None:
        self.cfg = cfg
        self._clock = clock
        self._signer: Signer | None = None
        if cfg.signing.key_file is not None:
            # I/O at open time, not in the config parser: the file is checked where it is used.
            self._signer = Signer(load_signing_key(cfg.signing.key_file))
        self._conn: Any = None
        self._peer: _UdpPeer | None = None  # a udpin link's one address (see peer.py)
        self._io_lock = threading.Lock()  # pymavlink's parser and packer share state
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self._wake_r, self._wake_w = -1, -1  # the reader's wake pipe, while open
        self._vehicle = VehicleTracker(cfg.link_timeout_s)
        self._intervals: dict[int, float] = {}  # re-sent to an autopilot that restarted
        self._commands = CommandQueue(self._send_command)  # under _io_lock
        self._boot = clock()
        # appended by the reader thread, drained by the daemon (deque ops are atomic)
        self._proximity_in: deque[tuple[float, Any]] = deque(maxlen=PROXIMITY_BACKLOG)
        serial = serial_device(cfg.mavlink_url)
        self._serial_path = None if serial is None else serial[0]  # None: a network link
        self._serial_lost_at: float | None = None  # our clock when the device went away
        self._serial_error: str | None = None  # why it last failed to open
        self._download: MissionDownload | None = None  # run by the reader thread

    # ---- lifetime --------------------------------------------------------------------------

    def open(self) -> MavlinkLink:
        """Open the connection and start the reader thread. A serial device that is not there
        yet (a USB adapter not plugged in) is waited for: the reader opens it when it comes."""
        url = self.cfg.mavlink_url
        self._peer = None
        if self._serial_path is not None:
            _check_serial_device(self._serial_path)
            if not self._open_serial():
                log.warning(
                    "MAVLink: serial device %s (vehicle.mavlink_url) is not there; waiting "
                    "for it (looked for every %.0f s)",
                    self._serial_path,
                    SERIAL_REOPEN_S,
                )
        else:
            self._conn = mavutil.mavlink_connection(
                url,
                baud=self.cfg.baud,
                source_system=self.cfg.system_id,
                source_component=self.cfg.component_id,
                dialect=DIALECT,
                autoreconnect=url.startswith("tcp:"),
            )
            self._conn.mav.robust_parsing = True
            if isinstance(self._conn, mavutil.mavudp) and self._conn.udp_server:
                self._peer = _UdpPeer(self._conn.port, self.cfg.link_timeout_s)
                self._conn.mav.file = self._peer
            if self._signer is not None:
                self._signer.attach(self._conn, self.cfg.signing.link_id)
        self._stop.clear()
        self._wake_r, self._wake_w = os.pipe()
        os.set_blocking(self._wake_r, False)
        os.set_blocking(self._wake_w, False)
        self._thread = threading.Thread(target=self._run, name="mavlink-reader", daemon=True)
        self._thread.start()
        log.info("MAVLink link open on %s as %d/%d%s", url, self.cfg.system_id,
                 self.cfg.component_id, " (signed)" if self._signer else "")  # fmt: skip
        return self

    def _open_serial(self) -> bool:
        """Open the serial device at ``vehicle.baud`` (caller: open, or the reader while the
        device is lost); False while it is not there or cannot be opened. Opened as
        pymavlink's mavserial itself, never through mavlink_connection, which would replay a
        regular file as a log."""
        assert self._serial_path is not None
        try:
            _check_serial_device(self._serial_path)
            conn = _QuietSerial(
                self._serial_path,
                baud=self.cfg.baud,
                autoreconnect=False,
                source_system=self.cfg.system_id,
                source_component=self.cfg.component_id,
            )
        except (OSError, ConfigError) as error:
            self._serial_error = str(error)
            return False
        conn.mav.robust_parsing = True
        if self._signer is not None:
            self._signer.attach(conn, self.cfg.signing.link_id)
        with self._io_lock:
            self._conn = conn
        self._serial_lost_at = None
        return True

    def _serial_lost(self, error: BaseException) -> None:
        """The serial device went away (unplugged, or its driver reset): close it; the reader
        reopens it every SERIAL_REOPEN_S. Meanwhile nothing is sent (counted ``unsent``), and
        the vehicle's heartbeat times out as on any lost link."""
        with self._io_lock:
            conn, self._conn = self._conn, None
        if conn is not None:
            with contextlib.suppress(Exception):
                conn.close()
        self._serial_lost_at = self._clock()
        self._vehicle.count("reader_errors")
        log.warning(
            "MAVLink: serial device %s lost (%s); reopening it every %.0f s",
            self._serial_path,
            error,
            SERIAL_REOPEN_S,
        )

    def _reopen_serial(self) -> None:
        """Reader thread, while the device is lost: try it again every SERIAL_REOPEN_S."""
        if self._open_serial():
            lost = self._serial_lost_at
            log.warning(
                "MAVLink: serial device %s open at %d baud%s",
                self._serial_path,
                self.cfg.baud,
                "" if lost is None else f" again after {self._clock() - lost:.1f} s",
            )
        else:
            self._service_commands()  # unanswered commands still time out
            self._stop.wait(SERIAL_REOPEN_S)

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
            self._commands.abandon()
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
        signing = None
        if self._conn is not None and self._signer is not None:
            signing = self._signer.counts()
        return self._vehicle.snapshot(self._clock(), signing)

    def drain_proximity(self) -> list[tuple[float, Any]]:
        """DISTANCE_SENSOR / OBSTACLE_DISTANCE of the vehicle's system received since the last
        call, with our clock on arrival (the latest PROXIMITY_BACKLOG are kept)."""
        out = []
        while self._proximity_in:
            out.append(self._proximity_in.popleft())
        return out

    def message_counts(self) -> dict[str, int]:
        """How many of each message type were believed since the link opened."""
        return self._vehicle.message_counts()

    def autopilot_version(self) -> str | None:
        """The firmware version from AUTOPILOT_VERSION (``request_message(148)`` asks for it)."""
        with self._vehicle.lock:
            return self._vehicle.autopilot_version

    def heartbeat_age_s(self) -> float | None:
        """Seconds since the vehicle's last heartbeat (None before the first)."""
        return self.state().heartbeat_age_s

    def link_lost(self) -> bool:
        """No heartbeat within ``vehicle.link_timeout_s`` (or none yet)."""
        return not self.state().link_ok

    def no_vehicle_reason(self) -> str:
        """Why no vehicle is believed, in a user's words: what was heard and where to look."""
        cfg = self.cfg
        vs = self.state()
        ids = f"system {cfg.target_system} component {cfg.target_component}"
        if self._serial_path is not None and self._conn is None:
            return f"no vehicle: serial device {self._serial_path} is not there"
        if vs.heartbeat_age_s is not None:
            return f"no vehicle: the last HEARTBEAT from {ids} was {vs.heartbeat_age_s:.1f} s ago"
        counts = vs.counters
        heard = ""
        if counts.other_source:
            heard = (
                f"; {counts.other_source} message(s) from other ids were heard (check "
                "vehicle.target_system / target_component)"
            )
        elif counts.bad_data or counts.unsigned_dropped or counts.bad_signature:
            heard = "; only unreadable, unsigned or badly signed data was heard"
        return f"no vehicle: no HEARTBEAT from {ids} on {cfg.mavlink_url}{heard}"

    def wait_heartbeat(self, timeout_s: float) -> bool:
        """Block until the first vehicle heartbeat, up to ``timeout_s`` of real time."""
        return self._vehicle.wait_heartbeat(timeout_s)

    def _run(self) -> None:
        while not self._stop.is_set():
            try:
                conn = self._conn
                if conn is None:
                    if self._serial_path is None:
                        return  # closed
                    self._reopen_serial()
                    continue
                # Idle, the reader wakes only for input: no polling while nothing is in flight.
                download = self._download
                busy = self._commands.in_flight or (download is not None and download.active)
                timeout = _POLL_S if busy else _IDLE_POLL_S
                readable, _, _ = select.select([conn.fd, self._wake_r], [], [], timeout)
                if self._wake_r in readable:
                    with contextlib.suppress(BlockingIOError):
                        os.read(self._wake_r, 512)
                if conn.fd in readable:
                    self._drain()
                self._service_commands()
            except (OSError, ValueError) as error:
                # A closed or reconnecting descriptor: pymavlink reopens tcp links itself, the
                # serial device is reopened here (pyserial's SerialException is an OSError).
                if self._stop.is_set():
                    return
                if self._serial_path is not None:
                    self._serial_lost(error)
                    continue
                self._vehicle.count("reader_errors")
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
                self._vehicle.count("reader_errors")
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
            self._vehicle.count("bad_data")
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
                self._vehicle.count("bad_data")  # signature refusals: the signing counters
            return
        system = msg.get_srcSystem()
        if kind in PROXIMITY_MESSAGES and system == self.cfg.target_system:
            # the autopilot's sensors, and other components of the vehicle (a sensor board):
            # handed to the daemon as they came, with our clock on arrival
            now = self._clock()
            if self._peer is None or self._from_peer(msg, kind, source, now):
                self._vehicle.count("believed")
                self._proximity_in.append((now, msg))
            else:
                self._vehicle.count("other_address")
            return
        if system != self.cfg.target_system or msg.get_srcComponent() != self.cfg.target_component:
            self._vehicle.count("other_source")
            return
        now = self._clock()
        if self._peer is not None and not self._from_peer(msg, kind, source, now):
            self._vehicle.count("other_address")
            return
        restarted = self._vehicle.believed(kind, msg, now)
        if restarted is not None:
            self._vehicle_restarted(restarted)
        if kind == "COMMAND_ACK":
            self._on_command_ack(msg, now)
        elif kind in MISSION_MESSAGES:
            download = self._download
            target = (getattr(msg, "target_system", 0), getattr(msg, "target_component", 0))
            if download is not None and target in ((0, 0), self._ids()):
                download.on_message(kind, msg, now)

    def _from_peer(self, msg: Any, kind: str, source: Address | None, now: float) -> bool:
        """Whether a udpin packet from the vehicle's ids comes from the address we talk to,
        after letting a vehicle heartbeat set or move that address (see peer.py)."""
        assert self._peer is not None
        vehicle_heartbeat = kind == "HEARTBEAT" and _is_vehicle_heartbeat(msg)
        silent_s = self._peer.silent_s(now)
        verdict = self._peer.admit(source, now, vehicle_heartbeat)
        if verdict == "refused":
            return False
        if verdict != "peer":
            assert source is not None  # admit sets or moves the address only to a real one
            self._vehicle.moved_to(source, moved=verdict == "moved")
            where = f"{source[0]}:{source[1]}"
            if verdict == "adopted":
                log.info("MAVLink: vehicle heard from %s; sending there", where)
            else:
                log.warning(
                    "MAVLink: vehicle now at %s (old address silent %.1f s)", where, silent_s
                )
        return True

    def _vehicle_restarted(self, why: str) -> None:
        """The tracker has forgotten the old session; a rebooted autopilot has also forgotten
        our SET_MESSAGE_INTERVAL requests, so they are asked again."""
        log.warning("MAVLink: vehicle restarted or link regained (%s)", why)
        with self._vehicle.lock:
            intervals = dict(self._intervals)
        if intervals:
            self.request_intervals(intervals)

    def _on_command_ack(self, msg: Any, now: float) -> None:
        target = (getattr(msg, "target_system", 0), getattr(msg, "target_component", 0))
        if target not in ((0, 0), (self.cfg.system_id, self.cfg.component_id)):
            return  # an ACK for another component's command
        with self._io_lock:
            handle = self._commands.ack(int(msg.command), int(msg.result), now)
        if handle is not None:
            level = logging.INFO if handle.accepted else logging.WARNING
            log.log(level, "MAVLink %s", handle.describe())

    # ---- commands --------------------------------------------------------------------------

    def _ids(self) -> tuple[int, int]:
        return (self.cfg.system_id, self.cfg.component_id)

    def _service_commands(self) -> None:
        """Retransmit unanswered commands, give up on those out of attempts, and run the mission
        download's timers (reader thread)."""
        now = self._clock()
        download = self._download
        if download is not None:
            download.service(now)
        with self._io_lock:
            expired = self._commands.service(now)
        if not expired:
            return
        vehicle = self.state()
        for handle in expired:
            if vehicle.link_ok:
                log.warning("MAVLink %s", handle.describe())
            else:
                # Unanswered because nobody is there: say that, not "no COMMAND_ACK".
                log.warning("MAVLink %s: not done: %s", handle.name, self.no_vehicle_reason())

    def _command(
        self, command: int, params: Sequence[float], label: str | None = None
    ) -> CommandHandle:
        padded = list(params) + [0.0] * (7 - len(params))
        name = _enum_name("MAV_CMD", command)
        handle = CommandHandle(command, padded, name if label is None else f"{name} {label}")
        with self._io_lock:
            if self._conn is None and (self._serial_path is None or self._thread is None):
                handle._finish(None, timed_out=True)
                return handle
            self._commands.submit(handle, self._clock())
            self._wake_reader()
        return handle

    def _send_command(self, handle: CommandHandle, confirmation: int) -> None:
        # Caller holds _io_lock (the command queue is only used under it).
        if self._conn is None:
            self._vehicle.count("unsent")  # a serial device away: retransmitted, or timed out
            return
        self._send_locked(
            self._conn.mav.command_long_encode(
                self.cfg.target_system,
                self.cfg.target_component,
                handle.command,
                confirmation,
                *handle.params,
            )
        )

    def _wake_reader(self) -> None:
        """Make the reader look again now (a command to time, or close); the pipe is closed
        under _io_lock, so other threads call this holding it."""
        if self._wake_w >= 0:
            with contextlib.suppress(BlockingIOError):
                os.write(self._wake_w, b"\0")  # a full pipe already wakes it

    def request_intervals(self, rates_hz: Mapping[int, float]) -> list[CommandHandle]:
        """MAV_CMD_SET_MESSAGE_INTERVAL for each message id; a rate <= 0 stops that message.
        Remembered, and asked again if the autopilot restarts."""
        handles = []
        for msg_id, rate_hz in rates_hz.items():
            interval_us = -1.0 if rate_hz <= 0 else 1e6 / rate_hz
            self._intervals[int(msg_id)] = float(rate_hz)
            what = "off" if rate_hz <= 0 else f"at {rate_hz:g} Hz"
            handles.append(
                self._command(
                    mavlink.MAV_CMD_SET_MESSAGE_INTERVAL,
                    [float(msg_id), interval_us],
                    f"({_message_name(int(msg_id))} {what})",
                )
            )
        return handles

    def request_message(self, msg_id: int) -> CommandHandle:
        """MAV_CMD_REQUEST_MESSAGE: the autopilot sends that message once (AUTOPILOT_VERSION,
        HOME_POSITION, ...)."""
        return self._command(
            mavlink.MAV_CMD_REQUEST_MESSAGE, [float(msg_id)], f"({_message_name(msg_id)})"
        )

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

    def download_mission(self) -> MissionDownload:
        """Start downloading the autopilot's mission (replacing one in progress); the handle's
        ``done``, ``items`` and ``error`` fill in from the reader thread (see mission.py)."""
        system, component = self.cfg.target_system, self.cfg.target_component
        sender = MissionSender(
            request_list=lambda: self._send(
                lambda mav: mav.mission_request_list_encode(system, component, 0)
            ),
            request_item=lambda seq: self._send(
                lambda mav: mav.mission_request_int_encode(system, component, seq, 0)
            ),
            ack=lambda result: self._send(
                lambda mav: mav.mission_ack_encode(system, component, result, 0)
            ),
        )
        download = MissionDownload(sender)
        self._download = download
        with self._io_lock:
            self._wake_reader()
        return download

    def set_mission_current(self, seq: int) -> CommandHandle:
        """MAV_CMD_DO_SET_MISSION_CURRENT: the autopilot's current mission item."""
        return self._command(mavlink.MAV_CMD_DO_SET_MISSION_CURRENT, [float(seq)])

    def send_mission_set_current(self, seq: int) -> None:
        """MISSION_SET_CURRENT, for an autopilot that refuses the command."""
        system, component = self.cfg.target_system, self.cfg.target_component
        self._send(lambda mav: mav.mission_set_current_encode(system, component, seq))

    # ---- streaming (outbound.py checks and encodes) ----------------------------------------

    def send_heartbeat(self) -> None:
        """Our HEARTBEAT: an onboard controller, not an autopilot (call at 1 Hz)."""
        self._send(outbound.heartbeat())

    def send_position_target(
        self,
        position_ned: Sequence[float] | FloatArray,
        velocity_ned: Sequence[float] | FloatArray | None = None,
        yaw_rad: float | None = None,
    ) -> int:
        """SET_POSITION_TARGET_LOCAL_NED in MAV_FRAME_LOCAL_NED; returns the type mask used.
        Non-finite values are refused (ValueError): such a setpoint must never leave."""
        boot_ms = int((self._clock() - self._boot) * 1000) & 0xFFFFFFFF
        target = (self.cfg.target_system, self.cfg.target_component)
        mask, encode = outbound.position_target(
            boot_ms, target, position_ned, velocity_ned, yaw_rad
        )
        self._send(encode)
        return mask

    def send_obstacle_distance(
        self,
        time_usec: int,
        distances_cm: Sequence[int],
        min_distance_cm: int,
        max_distance_cm: int,
    ) -> None:
        """OBSTACLE_DISTANCE to the autopilot (see outbound.obstacle_distance)."""
        self._send(
            outbound.obstacle_distance(time_usec, distances_cm, min_distance_cm, max_distance_cm)
        )

    def statustext(self, severity: int, text: str) -> None:
        """STATUSTEXT to the ground station (MAV_SEVERITY_*); longer than 50 bytes is cut."""
        self._send(outbound.statustext(severity, text))

    def _send(self, build: outbound.Encoder) -> None:
        with self._io_lock:
            if self._conn is None and self._serial_path is not None and self._thread is not None:
                self._vehicle.count("unsent")  # the serial device is away: reopened by the reader
                return
            if self._conn is None:
                raise LinkError("the MAVLink link is closed")
            self._send_locked(build(self._conn.mav))

    def _send_locked(self, msg: Any) -> None:
        # Caller holds _io_lock. pymavlink's mavudp swallows socket errors on write, so a send
        # never blocks or raises beyond the socket write itself.
        if self._peer is not None and self._peer.address is None:
            # A udpin link before the vehicle's first heartbeat has nobody to send to: the
            # datagram is dropped here rather than sent to whoever happened to talk first.
            self._vehicle.count("unsent")
            return
        mav = self._conn.mav
        if self._signer is not None:
            self._signer.stamp(mav)
        mav.send(msg)
        if getattr(self._conn, "portdead", False):
            # mavserial.write swallowed the error of a device that went away: the reader,
            # woken, finds it lost on its next read and reopens it
            self._vehicle.count("unsent")
            self._wake_reader()
            return
        self._vehicle.count("sent")


class _QuietSerial(mavutil.mavserial):
    """pymavlink's serial port, but a failed write only marks the port dead (``portdead``):
    mavserial.write prints "Device ... is dead" on stdout, which under systemd is the journal
    without a priority; the link logs the loss itself, once, when it notices (`_serial_lost`)."""

    def write(self, buf: Any) -> int:
        try:
            return int(self.port.write(bytes(buf)))
        except Exception:  # pyserial raises SerialException, OSError or its port-closed error
            self.portdead = True
            return -1


def _message_name(msg_id: int) -> str:
    """A MAVLink message's name (``LOCAL_POSITION_NED``), or its id where the dialect has none."""
    message = mavlink.mavlink_map.get(msg_id)
    return f"message {msg_id}" if message is None else str(message.msgname)


def _check_serial_device(path: str) -> None:
    """Refuse a device path that is not a serial port (a character device, through any
    symlink such as /dev/serial/by-id/...): the link opens it with pyserial alone, but a
    regular file or a program must never pass for the vehicle. A path that does not exist yet
    (a USB adapter not plugged in) passes: the open fails and is tried again."""
    try:
        info = os.stat(path)
    except OSError:
        return
    if not stat.S_ISCHR(info.st_mode):
        raise ConfigError("vehicle.mavlink_url", f"{path} is not a serial device")
