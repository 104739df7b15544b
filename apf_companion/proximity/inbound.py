"""The autopilot's own sensors as an obstacle source: DISTANCE_SENSOR and OBSTACLE_DISTANCE received
on the MAVLink link -> the ``mavlink`` source's reports (CONTRACT section 6). Pure: no I/O.

Owns the validation of every inbound field (each problem a `ReportError` naming the message and
field, rejected whole), the mapping of the sender's clock to ours (`BootClock`), one message ->
a `Reading` (points in the body frame, or north-aligned, about the vehicle at the message's own
time), and `Readings`: the latest reading of every sensor, placed in local NED with the vehicle's
pose at its time and each kept for the source's ttl, combined into the one report the fusion
holds for the source (a sensor that reads "nothing in range" clears its own part).

The rules, from MAVLink common.xml:
- DISTANCE_SENSOR: ``current_distance`` along the sensor's ``orientation`` (MAV_SENSOR_ORIENTATION:
  YAW_0..YAW_315 horizontal, PITCH_90 up; ROTATION_CUSTOM: the ``quaternion``, body <- sensor,
  the sensor looking along its x axis), across ``horizontal_fov``; outside [min, max] it sees
  nothing. PITCH_270 looks at the ground: height above it, not an obstacle, so it is ignored
  (counted). Other orientations (roll / pitch combinations) are refused, named. ArduPilot sends
  its proximity faces (ids from 10, AP_Proximity.h PROXIMITY_SENSOR_ID_START) with a field of
  view of 0; each covers its 45-degree face (AP_Proximity_Boundary_3D), and is read so.
- OBSTACLE_DISTANCE: element j at ``angle_offset + j x increment`` (``increment_f`` when non-zero),
  clockwise from the nose (MAV_FRAME_BODY_FRD) or from north (MAV_FRAME_GLOBAL, the default, and
  MAV_FRAME_LOCAL_NED); UINT16_MAX unknown, above ``max_distance`` nothing, below
  ``min_distance`` invalid; each element an arc across its increment.
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass
from typing import Any

import numpy as np

from apf_companion.codec.reports import ObstacleReport
from apf_companion.errors import ReportError
from apf_companion.geometry import FloatArray, Primitive

UINT16_MAX = 65535
PROXIMITY_SENSOR_ID_START = 10  # ArduPilot AP_Proximity.h: its proximity faces' ids
ARDUPILOT_FACE_DEG = 45.0  # AP_Proximity_Boundary_3D: 8 faces
MAV_SENSOR_ROTATION_PITCH_90 = 24
MAV_SENSOR_ROTATION_PITCH_270 = 25
MAV_SENSOR_ROTATION_CUSTOM = 100
# MAV_SENSOR_ORIENTATION values MAVLink defines (common.xml): 0..41 and CUSTOM.
_KNOWN_ORIENTATIONS = frozenset(range(42)) | {MAV_SENSOR_ROTATION_CUSTOM}
_NORTH_FRAMES = {0: "MAV_FRAME_GLOBAL", 1: "MAV_FRAME_LOCAL_NED"}
MAV_FRAME_BODY_FRD = 12
UNIX_US_AFTER = 10**15  # a time_usec beyond this (2001) is UNIX time, else the sender's boot
ARC_STEP_DEG = 5.0  # an arc is sampled at least this finely
REBOOT_BACKSTEP_S = 1.0  # the sender's clock went back this far: it rebooted


@dataclass(frozen=True)
class Reading:
    """One sensor's latest sight: points (K, 3) about the vehicle at ``stamp`` (our wall clock),
    in the body frame (FRD) or north-aligned (NED offsets); none when it sees nothing."""

    key: tuple[int, int, str, int]  # system, component, message, sensor id
    stamp: float
    points: FloatArray
    north_aligned: bool = False


class BootClock:
    """The senders' clocks mapped to ours: per sender, the smallest (arrival - sent) of its
    recent messages is its clock's offset plus the least latency, so a stamp maps to at most
    its arrival; a sender whose clock goes back (a reboot) starts afresh."""

    def __init__(self, window: int = 64) -> None:
        self._window = window
        self._offsets: dict[tuple[int, int], deque[float]] = {}
        self._last: dict[tuple[int, int], float] = {}

    def to_ours(self, sender: tuple[int, int], sent_s: float, arrival: float) -> float:
        last = self._last.get(sender)
        offsets = self._offsets.get(sender)
        if offsets is None or (last is not None and sent_s + REBOOT_BACKSTEP_S < last):
            offsets = self._offsets[sender] = deque(maxlen=self._window)
        self._last[sender] = sent_s
        offsets.append(arrival - sent_s)
        return sent_s + min(offsets)


def _finite(value: float, where: str) -> float:
    number = float(value)
    if not math.isfinite(number):
        raise ReportError(where, f"must be finite, got {number}")
    return number


def _range_cm(msg: Any, kind: str) -> tuple[int, int]:
    low, high = int(msg.min_distance), int(msg.max_distance)
    if low > high:
        raise ReportError(f"{kind}.min_distance", f"{low} cm is above max_distance {high} cm")
    return low, high


def _arc(
    distance_m: float, centre_deg: float, width_deg: float, pitch_deg: float = 0.0
) -> FloatArray:
    """Points at ``distance_m`` across ``width_deg`` about the bearing ``centre_deg``."""
    n = 1 if width_deg <= 0 else max(3, math.ceil(width_deg / ARC_STEP_DEG) + 1)
    bearings = np.radians(centre_deg + np.linspace(-width_deg / 2.0, width_deg / 2.0, n))
    if n == 1:
        bearings = np.radians(np.array([centre_deg]))
    horizontal = distance_m * math.cos(math.radians(pitch_deg))
    z = -distance_m * math.sin(math.radians(pitch_deg))  # FRD: up is -z
    return np.stack(
        [horizontal * np.cos(bearings), horizontal * np.sin(bearings), np.full(n, z)], axis=1
    )


def distance_sensor(
    msg: Any, sender: tuple[int, int], stamp: float, autopilot_faces: bool
) -> Reading | None:
    """DISTANCE_SENSOR -> its reading; None for a downward rangefinder (ignored). Raises
    ReportError naming the field. ``autopilot_faces``: the sender is an ArduPilot autopilot,
    whose ids from 10 are its 45-degree proximity faces."""
    m = msg  # attributes as pymavlink decodes them
    low, high = _range_cm(m, "DISTANCE_SENSOR")
    orientation = int(m.orientation)
    sensor_id = int(m.id)
    key = (sender[0], sender[1], "DISTANCE_SENSOR", sensor_id)
    fov_deg = math.degrees(_finite(m.horizontal_fov, "DISTANCE_SENSOR.horizontal_fov"))
    if not 0.0 <= fov_deg <= 360.0:
        raise ReportError(
            "DISTANCE_SENSOR.horizontal_fov", f"must be in [0, 2 pi], got {fov_deg:g} deg"
        )
    if orientation not in _KNOWN_ORIENTATIONS:
        raise ReportError(
            "DISTANCE_SENSOR.orientation", f"unknown MAV_SENSOR_ORIENTATION {orientation}"
        )
    if orientation == MAV_SENSOR_ROTATION_PITCH_270:
        return None
    pitch_deg = 0.0
    if orientation < 8:
        bearing = 45.0 * orientation
    elif orientation == MAV_SENSOR_ROTATION_PITCH_90:
        bearing, pitch_deg = 0.0, 90.0
    elif orientation == MAV_SENSOR_ROTATION_CUSTOM:
        bearing, pitch_deg = _custom_direction(m.quaternion)
    else:
        raise ReportError(
            "DISTANCE_SENSOR.orientation",
            f"MAV_SENSOR_ORIENTATION {orientation} is not supported (YAW_0..YAW_315, PITCH_90, "
            "PITCH_270 and CUSTOM are)",
        )
    if (
        autopilot_faces
        and sensor_id >= PROXIMITY_SENSOR_ID_START
        and fov_deg == 0.0
        and orientation < 8
    ):
        fov_deg = ARDUPILOT_FACE_DEG
    current = int(m.current_distance)
    if current < low or current > high or current == 0:
        return Reading(key, stamp, np.zeros((0, 3)))  # nothing within its range
    return Reading(key, stamp, _arc(current / 100.0, bearing, fov_deg, pitch_deg))


def _custom_direction(quaternion: Any) -> tuple[float, float]:
    """The sensor's x axis in the body frame (bearing, elevation in degrees) from its quaternion
    (w, x, y, z; body <- sensor)."""
    try:
        q = [float(v) for v in quaternion]
    except TypeError as exc:
        raise ReportError("DISTANCE_SENSOR.quaternion", "expected four numbers") from exc
    if len(q) != 4 or not all(math.isfinite(v) for v in q):
        raise ReportError("DISTANCE_SENSOR.quaternion", f"must be four finite numbers, got {q}")
    norm = math.sqrt(sum(v * v for v in q))
    if not 0.9 <= norm <= 1.1:
        raise ReportError("DISTANCE_SENSOR.quaternion", f"must be a unit rotation, norm {norm:g}")
    w, x, y, z = (v / norm for v in q)
    # first column of the rotation matrix: where the sensor's x axis points
    fx = 1.0 - 2.0 * (y * y + z * z)
    fy = 2.0 * (x * y + w * z)
    fz = 2.0 * (x * z - w * y)
    bearing = math.degrees(math.atan2(fy, fx))
    elevation = math.degrees(math.atan2(-fz, math.hypot(fx, fy)))
    return bearing, elevation


def obstacle_distance(msg: Any, sender: tuple[int, int], stamp: float) -> Reading:
    """OBSTACLE_DISTANCE -> its reading (an arc per valid element). Raises ReportError."""
    m = msg
    low, high = _range_cm(m, "OBSTACLE_DISTANCE")
    increment_f = _finite(m.increment_f, "OBSTACLE_DISTANCE.increment_f")
    increment = increment_f if increment_f != 0 else float(m.increment)
    if increment <= 0:
        raise ReportError("OBSTACLE_DISTANCE.increment", f"must be > 0, got {increment:g}")
    offset = _finite(m.angle_offset, "OBSTACLE_DISTANCE.angle_offset")
    frame = int(m.frame)
    if frame != MAV_FRAME_BODY_FRD and frame not in _NORTH_FRAMES:
        raise ReportError(
            "OBSTACLE_DISTANCE.frame",
            f"frame {frame} is not supported (MAV_FRAME_BODY_FRD, or north-aligned "
            "MAV_FRAME_GLOBAL / MAV_FRAME_LOCAL_NED)",
        )
    distances = [int(v) for v in m.distances]
    used = [j for j, cm in enumerate(distances) if cm != UINT16_MAX]
    if used and (used[-1] + 1) * increment > 360.0 + 1e-6:
        raise ReportError(
            "OBSTACLE_DISTANCE.distances",
            f"{used[-1] + 1} sectors of {increment:g} deg do not fit in 360 deg",
        )
    arcs = [
        _arc(cm / 100.0, offset + j * increment, increment)
        for j, cm in enumerate(distances)
        if cm != UINT16_MAX and low <= cm <= high and cm > 0
    ]
    points = np.concatenate(arcs) if arcs else np.zeros((0, 3))
    key = (sender[0], sender[1], "OBSTACLE_DISTANCE", int(m.sensor_type))
    return Reading(key, stamp, points, north_aligned=frame in _NORTH_FRAMES)


@dataclass(frozen=True)
class _Placed:
    primitives: tuple[Primitive, ...]
    stamp: float
    expires_at: float


class Readings:
    """The latest reading of every sensor, in local NED, each in force for ``ttl_s``."""

    def __init__(self, ttl_s: float, max_sensors: int = 64) -> None:
        self._ttl_s = ttl_s
        self._max = max_sensors
        self._placed: dict[tuple[int, int, str, int], _Placed] = {}
        self._changed = False

    def add(self, reading: Reading, position: FloatArray, yaw_rad: float) -> bool:
        """Place ``reading`` with the vehicle's pose at its time; False when it is older than
        the one in force for its sensor, or a new sensor beyond the bound."""
        previous = self._placed.get(reading.key)
        if previous is not None and reading.stamp < previous.stamp:
            return False
        if previous is None and len(self._placed) >= self._max:
            return False
        pts = reading.points
        primitives: tuple[Primitive, ...] = ()
        if pts.shape[0]:
            angle = 0.0 if reading.north_aligned else yaw_rad
            c, s = math.cos(angle), math.sin(angle)
            pos = np.asarray(position, dtype=np.float64).reshape(-1)
            z0 = float(pos[2]) if pos.shape[0] == 3 else 0.0
            # A level sensor (every point at the vehicle's height: the horizontal faces,
            # OBSTACLE_DISTANCE) gives a bearing and a range, never a height: what it sees is
            # taken to span every altitude (a 2-D cloud), as the autopilots use the same data
            # in the horizontal plane only (ArduPilot AC_Avoid::adjust_velocity_proximity,
            # libraries/AC_Avoidance/AC_Avoid.cpp; PX4 CollisionPrevention, horizontal).
            # Placed at the height it was read at, it would push the vehicle up or down once
            # the vehicle had climbed past it (a CI flight was pushed down to the ground).
            level = not bool(np.any(pts[:, 2]))
            local = np.empty((pts.shape[0], 2 if level else 3))
            local[:, 0] = pos[0] + c * pts[:, 0] - s * pts[:, 1]
            local[:, 1] = pos[1] + s * pts[:, 0] + c * pts[:, 1]
            if not level:
                local[:, 2] = z0 + pts[:, 2]
            primitives = (Primitive("cloud", local),)
        self._placed[reading.key] = _Placed(primitives, reading.stamp, reading.stamp + self._ttl_s)
        self._changed = True
        return True

    def forget_merged(self, component: int) -> None:
        """Drop what ``component`` (the autopilot) sent of its merged proximity: its
        OBSTACLE_DISTANCE and DISTANCE_SENSOR ids from 10 (the echo rule starts)."""
        gone = [
            k
            for k in self._placed
            if k[1] == component
            and (k[2] == "OBSTACLE_DISTANCE" or k[3] >= PROXIMITY_SENSOR_ID_START)
        ]
        for key in gone:
            del self._placed[key]
        self._changed = self._changed or bool(gone)

    def report(self, now: float) -> ObstacleReport | None:
        """The source's report when something changed or expired since the last call: every
        sensor's points in force, stamped ``now``, valid until the first of them expires."""
        expired = [k for k, p in self._placed.items() if p.expires_at <= now]
        for key in expired:
            del self._placed[key]
        if not (self._changed or expired):
            return None
        self._changed = False
        live = list(self._placed.values())
        obstacles = tuple(p for placed in live for p in placed.primitives)
        ttl = min((p.expires_at for p in live), default=now + self._ttl_s) - now
        return ObstacleReport(frame="local_ned", stamp=now, ttl=ttl, obstacles=obstacles)
