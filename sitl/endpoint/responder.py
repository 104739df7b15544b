"""The stub's MAVLink answers: :class:`MavlinkEndpoint` turns received messages into
``Autopilot`` calls and answers them as the autopilots do (COMMAND_ACK, PARAM_VALUE, message
intervals), and sends the telemetry streams at their rates (simulated time, so they scale with
``--speedup``).

Owns the stream rates and the parameters the stub implements. Imports ``udp`` of the package,
the autopilot, kinematics and the proximity model; never the runner.
"""

from __future__ import annotations

import logging
import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from sitl.autopilot import (
    COM_OF_LOSS_T_S,
    DISARM_DELAY_S,
    GUID_TIMEOUT_S,
    LAND_SPEED_M_S,
    MAV_CMD_COMPONENT_ARM_DISARM,
    MAV_CMD_DO_SET_MODE,
    MAV_CMD_NAV_LAND,
    MAV_CMD_NAV_TAKEOFF,
    MAV_RESULT_ACCEPTED,
    MAV_RESULT_DENIED,
    MAV_RESULT_FAILED,
    MAV_RESULT_UNSUPPORTED,
    MIS_TAKEOFF_ALT_M,
    Autopilot,
    Event,
    Setpoint,
)
from sitl.autopilot.mission import (
    MAV_CMD_DO_SET_MISSION_CURRENT,
    MissionItem,
    MissionReply,
    MissionStore,
)
from sitl.endpoint.udp import UdpLink
from sitl.kinematics import VehicleState, attitude
from sitl.proximity import ProximityModel

log = logging.getLogger("sitl.endpoint")

MAV_CMD_SET_MESSAGE_INTERVAL = 511
MAV_CMD_GET_MESSAGE_INTERVAL = 510
MAV_CMD_REQUEST_MESSAGE = 512
MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES = 520
ARM_FORCE_MAGIC = 21196
MAV_PARAM_TYPE_REAL32 = 9
EARTH_RADIUS_M = 6378137.0  # WGS-84 equatorial radius, for the flat-earth home conversion

# Message ids the stub can send, and their names.
MSG_SYS_STATUS = 1
MSG_ATTITUDE = 30
MSG_LOCAL_POSITION_NED = 32
MSG_GLOBAL_POSITION_INT = 33
MSG_GPS_GLOBAL_ORIGIN = 49
MSG_AUTOPILOT_VERSION = 148
MSG_HOME_POSITION = 242
MSG_EXTENDED_SYS_STATE = 245
MSG_HEARTBEAT = 0
MSG_DISTANCE_SENSOR = 132
MSG_MISSION_CURRENT = 42
# SET_MESSAGE_INTERVAL for a message ArduPilot knows but the stub's streams do not send
# (DISTANCE_SENSOR: the proximity model sends it, on its own schedule, when it is on):
# ArduPilot maps the id to its ap_message and accepts (GCS_Common.cpp set_message_interval); an
# id it has no ap_message for is refused with MAV_RESULT_DENIED. Measured against the real
# ArduCopter SITL (V4.7.0-dev, ../shared/peers) with no rangefinder or proximity sensor:
# DISTANCE_SENSOR (132) ACCEPTED, OBSTACLE_DISTANCE (330) DENIED.
ARDUPILOT_KNOWN_UNSTREAMED = frozenset({MSG_DISTANCE_SENSOR})
MSG_OBSTACLE_DISTANCE = 330
# PX4 accepts SET_MESSAGE_INTERVAL for any message it has a stream for, sending or not
# (src/modules/mavlink/mavlink_receiver.cpp MavlinkReceiver::set_message_interval: PX4_OK when
# get_stream_name(msgId) finds it in streams_list, src/modules/mavlink/mavlink_messages.cpp,
# which holds DISTANCE_SENSOR and OBSTACLE_DISTANCE); the stub's proximity model sends those on
# its own schedule, so they are accepted and logged like ArduPilot's.
PX4_KNOWN_UNSTREAMED = frozenset({MSG_DISTANCE_SENSOR, MSG_OBSTACLE_DISTANCE})

# AUTOPILOT_VERSION.flight_sw_version (major << 24 | minor << 16 | patch << 8 | type), as the real
# SITLs of ../shared/peers answer MAV_CMD_REQUEST_MESSAGE 148 (measured with `apf-companion
# check-link`, tests/sitl_real/test_check_link.py): ArduCopter V4.7.0-dev 4.7.0 with
# FIRMWARE_VERSION_TYPE_DEV (0; GCS_Common.cpp send_autopilot_version packs AP_FWVersion so);
# PX4 main built from an untagged tree 0.0.0 with FIRMWARE_VERSION_TYPE_OFFICIAL (255; its
# version is git describe's, px4_firmware_version() in src/lib/version/version.c).
FLIGHT_SW_VERSION = {"ardupilot": (4 << 24) | (7 << 16) | 0, "px4": 255}

# Default rates (Hz, simulated time). ArduPilot: what MAVProxy / the SRx_ stream parameters give
# a GCS link (4 Hz position and attitude, 2 Hz status); PX4: its "onboard" MAVLink mode on the
# companion port 14540, trimmed (PX4 sends LOCAL_POSITION_NED at 30 Hz and ATTITUDE at 100 Hz).
DEFAULT_RATES_HZ: dict[str, dict[int, float]] = {
    "ardupilot": {
        MSG_SYS_STATUS: 2.0,
        MSG_ATTITUDE: 4.0,
        MSG_LOCAL_POSITION_NED: 4.0,
        MSG_GLOBAL_POSITION_INT: 4.0,
        MSG_EXTENDED_SYS_STATE: 0.0,
        MSG_HOME_POSITION: 0.0,
        MSG_GPS_GLOBAL_ORIGIN: 0.0,
        # MSG_CURRENT_WAYPOINT in the EXTENDED_STATUS stream (GCS_MAVLINK::send_message), at
        # the status rate
        MSG_MISSION_CURRENT: 2.0,
    },
    "px4": {
        MSG_SYS_STATUS: 1.0,
        MSG_ATTITUDE: 20.0,
        MSG_LOCAL_POSITION_NED: 30.0,
        MSG_GLOBAL_POSITION_INT: 10.0,
        MSG_EXTENDED_SYS_STATE: 1.0,
        MSG_HOME_POSITION: 0.5,
        MSG_GPS_GLOBAL_ORIGIN: 0.0,
        # MavlinkMissionManager::send: MISSION_CURRENT on its slow rate limiter, 1 Hz
        MSG_MISSION_CURRENT: 1.0,
    },
}
_NEEDS_POSITION = frozenset(
    {MSG_LOCAL_POSITION_NED, MSG_GLOBAL_POSITION_INT, MSG_HOME_POSITION, MSG_GPS_GLOBAL_ORIGIN}
)


@dataclass(frozen=True)
class Home:
    """The geodetic origin of the local NED frame."""

    lat_deg: float = 47.397742  # PX4's default SITL home (Zurich)
    lon_deg: float = 8.545594
    alt_m: float = 488.0

    def to_global(self, position: tuple[float, float, float]) -> tuple[float, float, float]:
        """(lat_deg, lon_deg, alt_m) of a local NED position (flat earth, fine over kilometres)."""
        lat = self.lat_deg + math.degrees(position[0] / EARTH_RADIUS_M)
        lon = self.lon_deg + math.degrees(
            position[1] / (EARTH_RADIUS_M * math.cos(math.radians(self.lat_deg)))
        )
        return lat, lon, self.alt_m - position[2]


def _as_int(value: float, default: int = -1) -> int:
    """A float parameter as the integer it carries; ``default`` for NaN, inf or out of range."""
    if not math.isfinite(value) or abs(value) > 2**31:
        return default
    return round(value)


class MavlinkEndpoint:
    """Answers MAVLink as the chosen autopilot and streams its telemetry."""

    def __init__(
        self,
        link: UdpLink,
        autopilot: Autopilot,
        home: Home,
        position_noise_m: float = 0.0,
        seed: int = 0,
        link_index: int = 0,
        mission: MissionStore | None = None,
    ) -> None:
        self.link = link
        self.link_index = link_index  # which of the stub's links (0: the first --mavlink)
        self.autopilot = autopilot
        # The stored mission, shared by every link of the one autopilot.
        self.mission = mission or MissionStore(
            autopilot.flavor, (home.lat_deg, home.lon_deg, home.alt_m)
        )
        self.proximity: ProximityModel | None = None  # set by the runner
        self.home = home
        self.position_noise_m = position_noise_m
        self._rng = np.random.default_rng(seed + 1)
        self.system_id = link.mav.srcSystem
        rates = DEFAULT_RATES_HZ[autopilot.flavor]
        self._default_interval_s = {
            mid: (1.0 / hz if hz > 0 else math.inf) for mid, hz in rates.items()
        }
        self._default_interval_s[MSG_HEARTBEAT] = 1.0
        self.interval_s = dict(self._default_interval_s)
        self._next_due: dict[int, float] = {mid: 0.0 for mid in self.interval_s}
        self.setpoint_outcomes: dict[str, int] = {}
        # SET_POSITION_TARGET_LOCAL_NED handled since the last drain, for the log: a flight is
        # judged by what the vehicle was told and when, not by the sender's word.
        self.handled_setpoints: list[tuple[float, Setpoint, str]] = []
        self._after_ack: list[Any] = []
        # The parameters whose behaviour the stub implements, by the autopilot's names.
        if autopilot.flavor == "ardupilot":
            self.params: dict[str, float] = {
                "SYSID_THISMAV": float(self.system_id),
                "GUID_TIMEOUT": GUID_TIMEOUT_S,
                "DISARM_DELAY": DISARM_DELAY_S,
                "LAND_SPEED": LAND_SPEED_M_S * 100.0,
            }
        else:
            self.params = {
                "MAV_SYS_ID": float(self.system_id),
                "COM_OF_LOSS_T": COM_OF_LOSS_T_S,
                "COM_DISARM_PRFLT": DISARM_DELAY_S,
                "MIS_TAKEOFF_ALT": MIS_TAKEOFF_ALT_M,
                "MPC_LAND_SPEED": LAND_SPEED_M_S,
            }

    # -- input -------------------------------------------------------------------------------

    def handle(self, msg: Any, addr: tuple[str, int], now: float, state: VehicleState) -> None:
        """One received message at simulated time ``now``."""
        target = getattr(msg, "target_system", 0)
        if target not in (0, self.system_id):
            self.link.counters.not_for_us += 1
            return
        kind = msg.get_type()
        if kind == "COMMAND_LONG":
            params = [msg.param1, msg.param2, msg.param3, msg.param4, msg.param5, msg.param6]
            self._command(msg.command, [*params, msg.param7], msg, addr, now, state)
        elif kind == "COMMAND_INT":
            params = [msg.param1, msg.param2, msg.param3, msg.param4]
            self._command(
                msg.command, [*params, float(msg.x), float(msg.y), msg.z], msg, addr, now, state
            )
        elif kind == "SET_MODE":
            result = self.autopilot.request_mode_number(
                now, msg.base_mode, msg.custom_mode, state, self._sender(msg)
            )
            # ArduPilot acks SET_MODE with command = the message id (11); PX4 turns it into
            # VEHICLE_CMD_DO_SET_MODE and acks that.
            command = 11 if self.autopilot.flavor == "ardupilot" else MAV_CMD_DO_SET_MODE
            self._ack(command, result, msg, addr)
        elif kind == "PARAM_REQUEST_LIST":
            for index in range(len(self.params)):
                self._send_param(index, addr)
        elif kind in ("PARAM_REQUEST_READ", "PARAM_SET"):
            # Parameters are read-only here: a PARAM_SET is answered with the value unchanged,
            # which is how an autopilot reports a refused set.
            name = msg.param_id if isinstance(msg.param_id, str) else msg.param_id.decode()
            names = list(self.params)
            index = names.index(name) if name in names else getattr(msg, "param_index", -1)
            if 0 <= index < len(names):
                self._send_param(index, addr)
        elif kind.startswith("MISSION_"):
            self._mission(kind, msg, addr, now)
        elif kind == "OBSTACLE_DISTANCE" and self.proximity is not None:
            # ArduPilot with PRX1_TYPE 2 (AP_Proximity_MAV.cpp), PX4 with CP_DIST > 0
            # (CollisionPrevention.cpp): the companion's picture, see sitl/proximity.py
            self.proximity.mav.handle_obstacle_distance(msg, now)
        elif kind == "SET_POSITION_TARGET_LOCAL_NED":
            sp = Setpoint(
                frame=msg.coordinate_frame,
                type_mask=msg.type_mask,
                position=(msg.x, msg.y, msg.z),
                velocity=(msg.vx, msg.vy, msg.vz),
                yaw_rad=msg.yaw,
                yaw_rate_rad_s=msg.yaw_rate,
            )
            outcome = self.autopilot.setpoint(now, sp, state)
            self.setpoint_outcomes[outcome] = self.setpoint_outcomes.get(outcome, 0) + 1
            self.handled_setpoints.append((now, sp, outcome))

    def _sender(self, msg: Any) -> dict[str, Any]:
        """Who sent ``msg``, for the log: the link and the MAVLink system and component."""
        return {"link": self.link_index, "sender": [msg.get_srcSystem(), msg.get_srcComponent()]}

    def _mission(self, kind: str, msg: Any, addr: tuple[str, int], now: float) -> None:
        """The mission protocol's messages, answered by the store (sitl/autopilot/mission.py)."""
        store = self.mission
        sender = (msg.get_srcSystem(), msg.get_srcComponent())
        mission_type = getattr(msg, "mission_type", 0)
        replies: list[MissionReply]
        if kind == "MISSION_COUNT":
            # the partner: where the upload's re-requests go (this link, this address)
            replies = store.on_count(now, sender, msg.count, mission_type, partner=(self, addr))
        elif kind in ("MISSION_ITEM_INT", "MISSION_ITEM"):
            scale = 1 if kind == "MISSION_ITEM_INT" else 1e7  # MISSION_ITEM: degrees as floats
            item = MissionItem(
                msg.seq,
                msg.frame,
                msg.command,
                msg.current,
                msg.autocontinue,
                msg.param1,
                msg.param2,
                msg.param3,
                msg.param4,
                round(msg.x * scale),
                round(msg.y * scale),
                msg.z,
                mission_type,
            )
            uploads = store.uploads
            replies = store.on_item(now, sender, item)
            if store.uploads != uploads:
                self.autopilot.events.append(
                    Event(now, "mission_uploaded", {"count": store.count(), "from": list(sender)})
                )
        elif kind == "MISSION_REQUEST_LIST":
            replies = store.on_request_list(sender, mission_type)
        elif kind in ("MISSION_REQUEST_INT", "MISSION_REQUEST"):
            replies = store.on_request_int(sender, msg.seq, mission_type)
            if kind == "MISSION_REQUEST":
                # ArduPilot's handle_mission_request and PX4's float mode answer MISSION_ITEM
                replies = [_as_float_item(r) for r in replies]
        elif kind == "MISSION_ACK":
            store.on_ack(sender)
            replies = []
        elif kind == "MISSION_CLEAR_ALL":
            replies = store.on_clear_all(sender, mission_type)
        elif kind == "MISSION_SET_CURRENT":
            replies = store.on_set_current(msg.seq)
        else:
            return
        for reply in replies:
            self._send_mission(reply, addr)

    def _send_mission(self, reply: MissionReply, addr: tuple[str, int] | None) -> None:
        """A reply to the sender it answers, or to everyone (no ``to``)."""
        msg = self._encode_mission(reply)
        self.link.send(msg, None if reply.to is None else addr)  # None: every peer

    def _encode_mission(self, reply: MissionReply) -> Any:
        mav = self.link.mav
        f = reply.fields
        to = reply.to or (0, 0)
        if reply.kind == "MISSION_COUNT":
            return mav.mission_count_encode(to[0], to[1], f["count"], f["mission_type"])
        if reply.kind == "MISSION_REQUEST_INT":
            return mav.mission_request_int_encode(to[0], to[1], f["seq"], f["mission_type"])
        if reply.kind == "MISSION_ACK":
            return mav.mission_ack_encode(to[0], to[1], f["type"], f["mission_type"])
        if reply.kind == "MISSION_ITEM_INT":
            return mav.mission_item_int_encode(to[0], to[1], *_item_values(f))
        if reply.kind == "MISSION_ITEM":
            return mav.mission_item_encode(to[0], to[1], *_item_values(f))
        if reply.kind == "MISSION_CURRENT":
            return mav.mission_current_encode(f["seq"], f["total"])
        return mav.statustext_encode(f["severity"], f["text"].encode()[:50])

    def _send_param(self, index: int, addr: tuple[str, int]) -> None:
        name, value = list(self.params.items())[index]
        self.link.send(
            self.link.mav.param_value_encode(
                name.encode(), value, MAV_PARAM_TYPE_REAL32, len(self.params), index
            ),
            addr,
        )

    def _ack(self, command: int, result: int, msg: Any, addr: tuple[str, int]) -> None:
        ack = self.link.mav.command_ack_encode(
            command, result, 0, 0, msg.get_srcSystem(), msg.get_srcComponent()
        )
        self.link.send(ack, addr)

    def _command(
        self,
        command: int,
        params: list[float],
        msg: Any,
        addr: tuple[str, int],
        now: float,
        state: VehicleState,
    ) -> None:
        ap = self.autopilot
        if command == MAV_CMD_COMPONENT_ARM_DISARM:
            force = _as_int(params[1]) == ARM_FORCE_MAGIC
            result = ap.arm(now, params[0] >= 0.5, force, state, self._sender(msg))
        elif command == MAV_CMD_DO_SET_MODE:
            base = _as_int(params[0], 0)
            if ap.flavor == "ardupilot":
                custom = _as_int(params[1])
            else:
                custom = (_as_int(params[1], 0) & 0xFF) << 16 | (_as_int(params[2], 0) & 0xFF) << 24
            result = ap.request_mode_number(now, base, custom, state, self._sender(msg))
        elif command == MAV_CMD_NAV_TAKEOFF:
            result = ap.takeoff(now, params[6], state)
        elif command == MAV_CMD_NAV_LAND:
            result = ap.land(now, state, self._sender(msg))
        elif command == MAV_CMD_SET_MESSAGE_INTERVAL:
            result = self._set_interval(_as_int(params[0]), params[1], now)
        elif command == MAV_CMD_GET_MESSAGE_INTERVAL:
            result = self._get_interval(_as_int(params[0]), addr)
        elif command == MAV_CMD_REQUEST_MESSAGE:
            result = self._request_message(_as_int(params[0]), addr, now, state)
        elif command == MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES:
            result = self._request_message(MSG_AUTOPILOT_VERSION, addr, now, state)
        elif command == MAV_CMD_DO_SET_MISSION_CURRENT:
            # ArduPilot: GCS_MAVLINK::handle_command_do_set_mission_current (FAILED when
            # set_current_cmd refuses); PX4: the navigator's VEHICLE_CMD_DO_SET_MISSION_CURRENT
            # (DENIED out of range). On success MISSION_CURRENT follows, to everyone.
            if self.mission.set_current(_as_int(params[0])):
                result = MAV_RESULT_ACCEPTED
                self._after_ack.append(self._encode_mission(self.mission.mission_current()))
            else:
                result = self._unavailable()
        else:
            result = MAV_RESULT_UNSUPPORTED
        self._ack(command, result, msg, addr)
        # Requested messages follow their ack, as ArduPilot sends them (queued after the reply).
        for reply in self._after_ack:
            self.link.send(reply, addr)
        self._after_ack.clear()

    def _unavailable(self) -> int:
        return MAV_RESULT_FAILED if self.autopilot.flavor == "ardupilot" else MAV_RESULT_DENIED

    def _set_interval(self, message_id: int, interval_us: float, now: float) -> int:
        """MAV_CMD_SET_MESSAGE_INTERVAL: -1 stops the stream, 0 restores its default."""
        if message_id == MSG_HEARTBEAT:
            return self._unavailable()
        if not math.isfinite(interval_us) or interval_us < -1:
            return MAV_RESULT_DENIED
        if message_id not in self.interval_s:
            # PX4 and ArduPilot refuse a message they have no stream for (*_KNOWN_UNSTREAMED)
            known = (
                ARDUPILOT_KNOWN_UNSTREAMED
                if self.autopilot.flavor == "ardupilot"
                else PX4_KNOWN_UNSTREAMED
            )
            if message_id not in known:
                return MAV_RESULT_DENIED
            asked = None if interval_us <= 0 else interval_us / 1e6
            self.autopilot.events.append(
                Event(now, "message_interval", {"message_id": message_id, "interval_s": asked})
            )
            return MAV_RESULT_ACCEPTED
        if interval_us == -1:
            self.interval_s[message_id] = math.inf
        elif interval_us == 0:
            self.interval_s[message_id] = self._default_interval_s[message_id]
        else:
            self.interval_s[message_id] = interval_us / 1e6
        self._next_due[message_id] = now
        interval = self.interval_s[message_id]
        # In the log (event "message_interval"), so that tests judge the rates the companion
        # asked for by what the vehicle was told.
        self.autopilot.events.append(
            Event(
                now,
                "message_interval",
                {
                    "message_id": message_id,
                    "interval_s": None if math.isinf(interval) else interval,
                },
            )
        )
        return MAV_RESULT_ACCEPTED

    def _get_interval(self, message_id: int, addr: tuple[str, int]) -> int:
        if message_id not in self.interval_s:
            return self._unavailable()
        interval = self.interval_s[message_id]
        interval_us = -1 if math.isinf(interval) else round(interval * 1e6)
        self._after_ack.append(self.link.mav.message_interval_encode(message_id, interval_us))
        return MAV_RESULT_ACCEPTED

    def _request_message(
        self, message_id: int, addr: tuple[str, int], now: float, state: VehicleState
    ) -> int:
        msg = self._build(message_id, now, state)
        if msg is None:
            return self._unavailable()
        self._after_ack.append(msg)
        return MAV_RESULT_ACCEPTED

    # -- output ------------------------------------------------------------------------------

    def send_due(self, now: float, state: VehicleState) -> None:
        """Every stream whose interval has passed at simulated time ``now``, and the mission
        upload's re-requests and time-out."""
        if self.link_index == 0:  # the store's timers once, whichever link uploads
            for reply in self.mission.update(now):
                if reply.partner is None:
                    self._send_mission(reply, None)
                else:
                    endpoint, addr = reply.partner
                    endpoint._send_mission(reply, addr)
        for message_id, interval in self.interval_s.items():
            if math.isinf(interval) or now < self._next_due[message_id]:
                continue
            # Catch up without bursts after a stall: the next one is an interval from now.
            self._next_due[message_id] = max(self._next_due[message_id] + interval, now)
            msg = self._build(message_id, now, state)
            if msg is not None:
                self.link.send(msg)

    def _reported_position(self, state: VehicleState) -> tuple[float, float, float]:
        if self.position_noise_m <= 0:
            return state.position
        noise = self._rng.normal(0.0, self.position_noise_m, 3)
        x, y, z = state.position
        return (x + float(noise[0]), y + float(noise[1]), z + float(noise[2]))

    def _build(self, message_id: int, now: float, state: VehicleState) -> Any | None:
        mav = self.link.mav
        ap = self.autopilot
        boot_ms = int(now * 1000) & 0xFFFFFFFF
        if message_id in _NEEDS_POSITION and not ap.position_ready(now):
            # Like ArduPilot (and PX4), no position output before the estimate is ready.
            return None
        if message_id == MSG_HEARTBEAT:
            vtype, autopilot, base_mode, custom_mode, status = ap.heartbeat()
            return mav.heartbeat_encode(vtype, autopilot, base_mode, custom_mode, status)
        if message_id == MSG_SYS_STATUS:
            sensors = 0x0020_002F  # 3D gyro, accel, mag, abs pressure, GPS; AHRS health
            health = sensors if ap.position_ready(now) else sensors & ~0x0020_0020
            return mav.sys_status_encode(
                sensors, sensors, health, 250, 12600, 500, 95, 0, 0, 0, 0, 0, 0
            )
        if message_id == MSG_ATTITUDE:
            roll, pitch = attitude(state)
            return mav.attitude_encode(
                boot_ms, roll, pitch, state.yaw_rad, 0.0, 0.0, state.yaw_rate_rad_s
            )
        if message_id == MSG_LOCAL_POSITION_NED:
            x, y, z = self._reported_position(state)
            vx, vy, vz = state.velocity
            return mav.local_position_ned_encode(boot_ms, x, y, z, vx, vy, vz)
        if message_id == MSG_GLOBAL_POSITION_INT:
            lat, lon, alt = self.home.to_global(self._reported_position(state))
            vx, vy, vz = state.velocity
            heading_cdeg = round(math.degrees(state.yaw_rad) % 360.0 * 100) % 36000
            return mav.global_position_int_encode(
                boot_ms,
                round(lat * 1e7),
                round(lon * 1e7),
                round(alt * 1000),
                round(-state.position[2] * 1000),
                round(vx * 100),
                round(vy * 100),
                round(vz * 100),
                heading_cdeg,
            )
        if message_id == MSG_HOME_POSITION:
            lat7, lon7, alt_mm = self._home_int()
            return mav.home_position_encode(
                lat7, lon7, alt_mm, 0.0, 0.0, 0.0, [1.0, 0.0, 0.0, 0.0], 0.0, 0.0, 0.0
            )
        if message_id == MSG_GPS_GLOBAL_ORIGIN:
            lat7, lon7, alt_mm = self._home_int()
            return mav.gps_global_origin_encode(lat7, lon7, alt_mm)
        if message_id == MSG_MISSION_CURRENT:
            return self._encode_mission(self.mission.mission_current())
        if message_id == MSG_EXTENDED_SYS_STATE:
            return mav.extended_sys_state_encode(0, ap.landed_state(state))
        if message_id == MSG_AUTOPILOT_VERSION:
            # MAV_PROTOCOL_CAPABILITY_ MAVLINK2 | SET_POSITION_TARGET_LOCAL_NED | COMMAND_INT
            capabilities = 8192 | 128 | 8
            return mav.autopilot_version_encode(
                capabilities,
                FLIGHT_SW_VERSION[self.autopilot.flavor],
                0,
                0,
                0,
                [0] * 8,
                [0] * 8,
                [0] * 8,
                0,
                0,
                self.system_id,
            )
        return None

    def _home_int(self) -> tuple[int, int, int]:
        return (
            round(self.home.lat_deg * 1e7),
            round(self.home.lon_deg * 1e7),
            round(self.home.alt_m * 1000),
        )


def _item_values(f: dict[str, Any]) -> list[Any]:
    return [
        f["seq"], f["frame"], f["command"], f["current"], f["autocontinue"],
        f["param1"], f["param2"], f["param3"], f["param4"], f["x"], f["y"], f["z"],
        f["mission_type"],
    ]  # fmt: skip


def _as_float_item(reply: MissionReply) -> MissionReply:
    """MISSION_ITEM_INT as MISSION_ITEM (degrees as floats), for a MISSION_REQUEST."""
    if reply.kind != "MISSION_ITEM_INT":
        return reply
    fields = dict(reply.fields, x=reply.fields["x"] / 1e7, y=reply.fields["y"] / 1e7)
    return MissionReply("MISSION_ITEM", fields, reply.to, reply.partner)
