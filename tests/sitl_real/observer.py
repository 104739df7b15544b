"""A second MAVLink link to a real autopilot: what the vehicle itself reports, to judge a flight.

The daemon's status is its own word; a flight is judged by the autopilot's LOCAL_POSITION_NED, its
HEARTBEAT (mode, armed) and its STATUSTEXT, read here on a link of their own (ArduCopter's SERIAL1
TCP port, PX4's GCS UDP link). The observer identifies as a GCS (component 190), sends a
heartbeat at 1 Hz and asks for LOCAL_POSITION_NED at `rate_hz` with MAV_CMD_SET_MESSAGE_INTERVAL
(both autopilots honour it: ArduPilot GCS_MAVLINK::handle_command_set_message_interval, PX4
MavlinkReceiver::handle_message_command_long).
"""

from __future__ import annotations

import math
import os
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass

os.environ.setdefault("MAVLINK20", "1")

from pymavlink import mavutil  # MAVLINK20 must be set before the import

LOCAL_POSITION_NED = 32
EXTENDED_SYS_STATE = 245
EXTENDED_SYS_STATE_HZ = 2.0
MAV_LANDED_STATE_ON_GROUND = 1
HEARTBEAT_INTERVAL_S = 1.0


@dataclass(frozen=True)
class PositionSample:
    t: float  # our monotonic clock at receipt, s
    position: tuple[float, float, float]  # local NED, m
    velocity: tuple[float, float, float]  # local NED, m/s

    @property
    def speed_m_s(self) -> float:
        return math.hypot(*self.velocity)


@dataclass(frozen=True)
class DistanceSample:
    """One DISTANCE_SENSOR as the autopilot sent it (ArduPilot: rangefinders ids 0-9, its
    proximity sectors from id 10, AP_Proximity.h PROXIMITY_SENSOR_ID_START)."""

    t: float  # our monotonic clock at receipt, s
    sensor_id: int
    orientation: int  # MAV_SENSOR_ORIENTATION: 0 forward, 2 right (yaw 90)
    distance_cm: int
    min_cm: int
    max_cm: int


@dataclass(frozen=True)
class Heartbeat:
    t: float
    custom_mode: int
    armed: bool


class Observer:
    """Reads one autopilot on its own link in a thread; every record is stamped on receipt."""

    def __init__(
        self,
        url: str,
        target_system: int = 1,
        rate_hz: float = 20.0,
        extra_rates_hz: dict[int, float] | None = None,
    ) -> None:
        self.url = url
        self.target_system = target_system
        self.rate_hz = rate_hz
        # further messages (id -> Hz) asked for with the position stream, e.g. DISTANCE_SENSOR
        self.extra_rates_hz = dict(extra_rates_hz or {})
        self.positions: list[PositionSample] = []
        self.distances: list[DistanceSample] = []
        self.heartbeats: list[Heartbeat] = []
        self.statustexts: list[tuple[float, str]] = []
        self.acks: list[tuple[float, int, int]] = []  # (t, command, result) of COMMAND_ACKs
        # (t, MAV_LANDED_STATE) of EXTENDED_SYS_STATE: the autopilot's own land detector
        self.landed_states: list[tuple[float, int]] = []
        # (t, (lat, lon) in degrees, (x, y, z) in the local frame) of HOME_POSITION
        self.homes: list[tuple[float, tuple[float, float], tuple[float, float, float]]] = []
        self._lock = threading.Lock()
        self._stop = threading.Event()
        self._conn = mavutil.mavlink_connection(
            url, source_system=255, source_component=190, autoreconnect=True
        )
        self._thread = threading.Thread(target=self._run, name="observer", daemon=True)
        self._thread.start()

    def _request_stream(self) -> None:
        rates = {
            LOCAL_POSITION_NED: self.rate_hz,
            EXTENDED_SYS_STATE: EXTENDED_SYS_STATE_HZ,
            **self.extra_rates_hz,
        }
        for message_id, hz in rates.items():
            self._conn.mav.command_long_send(
                self.target_system,
                1,
                mavutil.mavlink.MAV_CMD_SET_MESSAGE_INTERVAL,
                0,
                message_id,
                1e6 / hz,
                0,
                0,
                0,
                0,
                0,
            )

    def _run(self) -> None:
        next_beat = 0.0
        while not self._stop.is_set():
            now = time.monotonic()
            if now >= next_beat:
                next_beat = now + HEARTBEAT_INTERVAL_S
                try:
                    self._conn.mav.heartbeat_send(mavutil.mavlink.MAV_TYPE_GCS, 8, 0, 0, 0)
                    if not self.positions or now - self.positions[-1].t > 1.0:
                        self._request_stream()
                except OSError:
                    pass  # the TCP link may not be up yet; autoreconnect retries
            msg = self._conn.recv_match(blocking=True, timeout=0.1)
            if msg is None or msg.get_srcSystem() != self.target_system:
                continue
            kind = msg.get_type()
            t = time.monotonic()
            with self._lock:
                if kind == "LOCAL_POSITION_NED":
                    self.positions.append(
                        PositionSample(t, (msg.x, msg.y, msg.z), (msg.vx, msg.vy, msg.vz))
                    )
                elif kind == "HEARTBEAT" and msg.get_srcComponent() == 1:
                    armed = bool(msg.base_mode & mavutil.mavlink.MAV_MODE_FLAG_SAFETY_ARMED)
                    self.heartbeats.append(Heartbeat(t, int(msg.custom_mode), armed))
                elif kind == "DISTANCE_SENSOR":
                    self.distances.append(
                        DistanceSample(
                            t,
                            int(msg.id),
                            int(msg.orientation),
                            int(msg.current_distance),
                            int(msg.min_distance),
                            int(msg.max_distance),
                        )
                    )
                elif kind == "EXTENDED_SYS_STATE":
                    self.landed_states.append((t, int(msg.landed_state)))
                elif kind == "HOME_POSITION":
                    self.homes.append(
                        (t, (msg.latitude * 1e-7, msg.longitude * 1e-7), (msg.x, msg.y, msg.z))
                    )
                elif kind == "STATUSTEXT":
                    self.statustexts.append((t, str(msg.text)))
                elif kind == "COMMAND_ACK" and msg.get_srcComponent() == 1:
                    self.acks.append((t, int(msg.command), int(msg.result)))

    def command(self, command: int, *params: float, timeout_s: float = 5.0) -> int | None:
        """COMMAND_LONG to the autopilot as this ground station (e.g. MAV_CMD_DO_SET_MODE: a
        pilot's mode switch); the result of its COMMAND_ACK, None if none came."""
        p = [*params, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0][:7]
        sent = time.monotonic()
        self._conn.mav.command_long_send(self.target_system, 1, command, 0, *p)
        deadline = sent + timeout_s
        while time.monotonic() < deadline:
            with self._lock:
                for t, acked, result in self.acks:
                    if t >= sent and acked == command:
                        return result
            time.sleep(0.02)
        return None

    def heartbeats_since(self, t: float) -> list[Heartbeat]:
        with self._lock:
            return [h for h in self.heartbeats if h.t >= t]

    def distances_since(self, t: float) -> list[DistanceSample]:
        with self._lock:
            return [d for d in self.distances if d.t >= t]

    def latest(self) -> PositionSample | None:
        with self._lock:
            return self.positions[-1] if self.positions else None

    def since(self, t: float) -> list[PositionSample]:
        with self._lock:
            return [s for s in self.positions if s.t >= t]

    def wait_for(
        self, predicate: Callable[[PositionSample], bool], timeout_s: float, what: str
    ) -> PositionSample:
        """The first new sample meeting `predicate`, or AssertionError naming `what`."""
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            sample = self.latest()
            if sample is not None and predicate(sample):
                return sample
            time.sleep(0.05)
        last = self.latest()
        texts = [text for _, text in self.statustexts[-10:]]
        raise AssertionError(
            f"the autopilot did not report {what} within {timeout_s} s "
            f"(last position {last.position if last else None}, last STATUSTEXT {texts})"
        )

    def wait_heartbeat(self, timeout_s: float = 10.0) -> Heartbeat:
        """The autopilot's next HEARTBEAT (mode and armed state), or AssertionError."""
        deadline = time.monotonic() + timeout_s
        start = time.monotonic()
        while time.monotonic() < deadline:
            with self._lock:
                if self.heartbeats and self.heartbeats[-1].t >= start:
                    return self.heartbeats[-1]
            time.sleep(0.05)
        raise AssertionError(f"no HEARTBEAT from the autopilot within {timeout_s} s")

    def close(self) -> None:
        self._stop.set()
        self._thread.join(timeout=2.0)
        self._conn.close()
