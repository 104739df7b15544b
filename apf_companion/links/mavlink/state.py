"""What the vehicle told us: the decoding of its telemetry into the link's vehicle state, the
link's counters, and the immutable snapshots (:class:`VehicleState`) the control loop reads.

The reader thread calls :meth:`VehicleTracker.believed` once per believed message; it updates a
private, mutable record under one lock (no object is built per message: this is the busiest
path of an idle daemon), and :meth:`VehicleTracker.snapshot` freezes it when asked. A vehicle
that restarts (its boot clock went back, or its heartbeat came back after a lost link) is
forgotten here at once, before the message that revealed it is stored, so nothing stale is flown
on; re-asking for its message intervals is the link's business.

Owns the state lock (and the heartbeat waiters on it). Imports ``wire`` of the package only;
never the connection, the commands, signing or the peer.
"""

from __future__ import annotations

import math
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass, fields
from typing import Any

from apf_companion.links.mavlink.wire import Flavor, Vec3, _is_vehicle_heartbeat, mavlink, mavutil

_REBOOT_BACKSTEP_MS = 1000  # time_boot_ms going back this far means the autopilot restarted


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
    home_ned: Vec3 | None = None  # HOME_POSITION x, y, z: home in the local NED frame, m
    # HOME_POSITION (lat deg, lon deg, alt m AMSL): relative mission altitudes count from it
    home: tuple[float, float, float] | None = None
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


COUNTER_NAMES = tuple(f.name for f in fields(LinkCounters))


class VehicleTracker:
    """The link's vehicle state while it changes: the fields of :class:`VehicleState` and the
    counts, mutated in place under :attr:`lock` by the reader (and, for the send counts, by any
    sending thread); :meth:`snapshot` is the only way out."""

    def __init__(self, link_timeout_s: float) -> None:
        self.link_timeout_s = link_timeout_s
        self.lock = threading.Lock()
        self.heartbeat_waiters = threading.Condition(self.lock)
        # Counted in place (every message and every send counts): frozen into a LinkCounters
        # only when a snapshot is asked for.
        self.counts = dict.fromkeys(COUNTER_NAMES, 0)
        self.heartbeat_time: float | None = None
        self.flavor: Flavor | None = None
        self.vehicle_type: int | None = None
        self.mode: str | None = None
        self.armed = False
        self.system_status: int | None = None
        self.peer_address: tuple[str, int] | None = None
        self.last_statustext: str | None = None
        self.kinds: dict[str, int] = {}  # believed messages by type (check-link's rates)
        # AUTOPILOT_VERSION: "4.6.2 official" and the firmware's git hash, once asked and sent
        self.autopilot_version: str | None = None
        self._forget()
        self._decoders: dict[str, Callable[[Any, float], str | None]] = {
            "HEARTBEAT": self._on_heartbeat,
            "LOCAL_POSITION_NED": self._on_local_position_ned,
            "ATTITUDE": self._on_attitude,
            "GPS_GLOBAL_ORIGIN": self._on_gps_global_origin,
            "HOME_POSITION": self._on_home_position,
            "EXTENDED_SYS_STATE": self._on_extended_sys_state,
            "STATUSTEXT": self._on_statustext,
            "AUTOPILOT_VERSION": self._on_autopilot_version,
        }

    def _forget(self) -> None:
        """What a vehicle's session told us about where it is (caller holds the lock, or is
        __init__). The heartbeat fields stay: the next heartbeat replaces them."""
        self.position_ned: Vec3 | None = None
        self.velocity_ned: Vec3 | None = None
        self.position_time: float | None = None
        self.yaw_rad: float | None = None
        self.roll_rad: float | None = None
        self.pitch_rad: float | None = None
        self.attitude_time: float | None = None
        self.global_origin: tuple[float, float, float] | None = None
        self.home_ned: Vec3 | None = None
        self.home: tuple[float, float, float] | None = None
        self.landed: bool | None = None
        self.landed_state: int | None = None
        self._last_boot_ms: int | None = None
        self._origin_from_ekf = False

    def snapshot(self, now: float, counts: dict[str, int] | None = None) -> VehicleState:
        """The state frozen at our clock's ``now``; ``counts`` overrides some of the counters
        (the signing ones, which pymavlink keeps)."""
        with self.lock:
            tally = self.counts if counts is None else {**self.counts, **counts}
            return VehicleState(
                now=now,
                heartbeat_time=self.heartbeat_time,
                flavor=self.flavor,
                vehicle_type=self.vehicle_type,
                mode=self.mode,
                armed=self.armed,
                system_status=self.system_status,
                position_ned=self.position_ned,
                velocity_ned=self.velocity_ned,
                position_time=self.position_time,
                yaw_rad=self.yaw_rad,
                roll_rad=self.roll_rad,
                pitch_rad=self.pitch_rad,
                attitude_time=self.attitude_time,
                global_origin=self.global_origin,
                home_ned=self.home_ned,
                home=self.home,
                landed=self.landed,
                landed_state=self.landed_state,
                last_statustext=self.last_statustext,
                peer_address=self.peer_address,
                link_timeout_s=self.link_timeout_s,
                counters=LinkCounters(**tally),
            )

    def count(self, name: str, increment: int = 1) -> None:
        with self.lock:
            self.counts[name] += increment

    def believed(self, kind: str, msg: Any, now: float) -> str | None:
        """One message from the vehicle, counted and decoded; the reason when it revealed a
        restarted vehicle (already forgotten here), else None."""
        decode = self._decoders.get(kind)
        with self.lock:
            self.counts["believed"] += 1
            self.kinds[kind] = self.kinds.get(kind, 0) + 1
            return None if decode is None else decode(msg, now)

    def message_counts(self) -> dict[str, int]:
        """How many of each message type were believed since the link opened."""
        with self.lock:
            return dict(self.kinds)

    def moved_to(self, address: tuple[str, int], moved: bool) -> None:
        """A udpin link now sends to ``address`` (its first, or a move)."""
        with self.lock:
            self.peer_address = address
            if moved:
                self.counts["address_moves"] += 1

    def wait_heartbeat(self, timeout_s: float) -> bool:
        """Block until the first vehicle heartbeat, up to ``timeout_s`` of real time."""
        deadline = time.monotonic() + timeout_s
        with self.heartbeat_waiters:
            while self.heartbeat_time is None:
                left = deadline - time.monotonic()
                if left <= 0:
                    return False
                self.heartbeat_waiters.wait(left)
        return True

    # ---- decoders: each called with the lock held; a restart reason or None ----------------

    def _restarted(self, why: str) -> str:
        """Forget everything the old session told us, so nothing stale is flown on."""
        self._forget()
        self.counts["restarts"] += 1
        return why

    def _boot_time(self, time_boot_ms: int) -> str | None:
        """Track the autopilot's boot clock; a restart when it went back."""
        last = self._last_boot_ms
        if last is not None and time_boot_ms + _REBOOT_BACKSTEP_MS < last:
            why = self._restarted(f"time_boot_ms went from {last} to {time_boot_ms}")
            self._last_boot_ms = time_boot_ms
            return why
        self._last_boot_ms = max(time_boot_ms, last or 0)
        return None

    def _on_heartbeat(self, msg: Any, now: float) -> str | None:
        if not _is_vehicle_heartbeat(msg):
            return None  # another onboard component or a GCS using the autopilot's ids
        flavor: Flavor | None = None
        if msg.autopilot == mavlink.MAV_AUTOPILOT_PX4:
            flavor = "px4"
        elif msg.autopilot == mavlink.MAV_AUTOPILOT_ARDUPILOTMEGA:
            flavor = "ardupilot"
        last = self.heartbeat_time
        regained = last is not None and now - last > self.link_timeout_s
        self.heartbeat_time = now
        self.flavor = flavor
        self.vehicle_type = int(msg.type)
        self.mode = str(mavutil.mode_string_v10(msg))
        self.armed = bool(msg.base_mode & mavlink.MAV_MODE_FLAG_SAFETY_ARMED)
        self.system_status = int(msg.system_status)
        self.heartbeat_waiters.notify_all()
        return self._restarted("heartbeat back after a lost link") if regained else None

    def _on_local_position_ned(self, msg: Any, now: float) -> str | None:
        x, y, z, vx, vy, vz = msg.x, msg.y, msg.z, msg.vx, msg.vy, msg.vz
        isfinite = math.isfinite
        if not (
            isfinite(x) and isfinite(y) and isfinite(z)
            and isfinite(vx) and isfinite(vy) and isfinite(vz)
        ):  # fmt: skip
            self.counts["bad_data"] += 1  # a NaN position is no position
            return None
        why = self._boot_time(int(msg.time_boot_ms))
        self.position_ned = (float(x), float(y), float(z))
        self.velocity_ned = (float(vx), float(vy), float(vz))
        self.position_time = now
        return why

    def _on_attitude(self, msg: Any, now: float) -> str | None:
        if not (math.isfinite(msg.yaw) and math.isfinite(msg.roll) and math.isfinite(msg.pitch)):
            self.counts["bad_data"] += 1
            return None
        why = self._boot_time(int(msg.time_boot_ms))
        self.yaw_rad = float(msg.yaw)
        self.roll_rad = float(msg.roll)
        self.pitch_rad = float(msg.pitch)
        self.attitude_time = now
        return why

    def _on_gps_global_origin(self, msg: Any, now: float) -> None:
        # The EKF origin is the local NED frame's origin, so it wins over HOME_POSITION.
        self._origin_from_ekf = True
        self.global_origin = _geodetic(msg)

    def _on_home_position(self, msg: Any, now: float) -> None:
        home = (float(msg.x), float(msg.y), float(msg.z))
        if all(math.isfinite(v) for v in home):
            self.home_ned = home
        self.home = _geodetic(msg)
        if not self._origin_from_ekf:
            self.global_origin = _geodetic(msg)

    def _on_extended_sys_state(self, msg: Any, now: float) -> None:
        landed_state = int(msg.landed_state)
        landed = None
        if landed_state == mavlink.MAV_LANDED_STATE_ON_GROUND:
            landed = True
        elif landed_state != mavlink.MAV_LANDED_STATE_UNDEFINED:
            landed = False
        self.landed, self.landed_state = landed, landed_state

    def _on_autopilot_version(self, msg: Any, now: float) -> None:
        self.autopilot_version = firmware_version(
            int(msg.flight_sw_version), bytes(msg.flight_custom_version)
        )

    def _on_statustext(self, msg: Any, now: float) -> None:
        text = msg.text if isinstance(msg.text, str) else bytes(msg.text).decode("utf-8", "replace")
        self.last_statustext = text.rstrip("\0")


def _geodetic(msg: Any) -> tuple[float, float, float]:
    return (msg.latitude * 1e-7, msg.longitude * 1e-7, msg.altitude * 1e-3)


# FIRMWARE_VERSION_TYPE, the low byte of AUTOPILOT_VERSION.flight_sw_version (common.xml)
_VERSION_TYPES = {0: "dev", 64: "alpha", 128: "beta", 192: "rc", 255: "official"}


def firmware_version(flight_sw_version: int, custom: bytes = b"") -> str:
    """AUTOPILOT_VERSION's flight_sw_version (major << 24 | minor << 16 | patch << 8 | type,
    as ArduPilot's GCS_Common.cpp and PX4's px4_firmware_version() pack it) as text, with the
    firmware's git hash (flight_custom_version, first 8 bytes) when it is there."""
    major = (flight_sw_version >> 24) & 0xFF
    minor = (flight_sw_version >> 16) & 0xFF
    patch = (flight_sw_version >> 8) & 0xFF
    kind = flight_sw_version & 0xFF
    text = f"{major}.{minor}.{patch} {_VERSION_TYPES.get(kind, f'type {kind}')}"
    raw = bytes(custom[:8])
    digest = raw.rstrip(b"\0")
    if digest and all(32 < b < 127 for b in digest):
        text += f" ({digest.decode('ascii')})"  # ArduPilot: the hash's first 8 characters
    elif digest:
        # PX4: the hash's first 16 hex digits as a little-endian uint64 (mavlink_messages.cpp
        # copies px4_firmware_version_binary() into the array), so read back to front
        text += f" ({raw[::-1].hex()})"
    return text
