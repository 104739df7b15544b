"""The stub's MAVLink proximity: what the autopilot believes of the companion's OBSTACLE_DISTANCE,
and a simulated rangefinder / 360-degree proximity sensor on the vehicle, streamed back as each
autopilot flavour streams its own. Pure (the endpoint sends what `ProximityModel.messages`
builds); time is the stub's simulated time.

ArduPilot flavour (the vehicle has ``PRX1_TYPE 2``, MAVLink proximity), read in its source:
- AP_Proximity_MAV.cpp handle_obstacle_distance_msg: the increment is ``increment_f`` if non-zero,
  else ``increment``, else the message is ignored; ``min(round(360 / |increment|), 72)`` elements
  are read, element j at ``j x increment + angle_offset``; 0, 65535 and values outside
  [min_distance, max_distance] are skipped; the 45-degree faces of AP_Proximity_Boundary_3D
  (``face = wrap_360(yaw + 22.5) / 45``) keep their nearest element, the boundary reset by every
  message; the frame field is not read. 500 ms after the last message the backend reports NoData
  (PROXIMITY_MAV_TIMEOUT_MS). The stub takes the message's time of arrival as its time (ArduPilot
  maps ``time_usec`` through its RTC, which here is the same clock).
- All proximity backends write one boundary (AP_Proximity_Backend's ``boundary`` is the
  frontend's), so a proximity sensor of its own merges with ours, face by face, nearest wins.
- GCS_Common.cpp send_proximity: while the status is Good, one DISTANCE_SENSOR per face, id
  PROXIMITY_SENSOR_ID_START (10) + face, orientation = face, type LASER; a face that was never
  valid is not sent, an invalid one reads max_distance (AP_Proximity_Boundary_3D
  get_layer_distances).
- A rangefinder (RNGFND1, forward): GCS_Common.cpp send_distance_sensor, id = instance (0),
  orientation RNGFND1_ORIENT (0 forward), fov and quaternion 0.

PX4 flavour:
- A rangefinder: src/modules/mavlink/streams/DISTANCE_SENSOR.hpp, id = the uORB instance (0),
  orientation from the driver, h_fov / v_fov in radians, its quaternion.
- A 360-degree sensor: OBSTACLE_DISTANCE.hpp streams ``obstacle_distance_fused``, the map of
  CollisionPrevention.cpp: MAV_FRAME_BODY_FRD, 36 bins of 10 degrees (INTERNAL_MAP_INCREMENT_DEG,
  the rest UINT16_MAX), every source merged, the companion's OBSTACLE_DISTANCE included.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any, Literal

import numpy as np

from apf_companion.geometry import Primitive
from sitl.kinematics import VehicleState
from sitl.measure import Scanner

ProximityKind = Literal["rangefinder", "ring"]
PROXIMITY_KINDS: tuple[ProximityKind, ...] = ("rangefinder", "ring")
FACES = 8  # AP_Proximity_Boundary_3D PROXIMITY_NUM_SECTORS
FACE_DEG = 45.0
PROXIMITY_MAV_TIMEOUT_S = 0.5  # AP_Proximity_MAV.cpp PROXIMITY_MAV_TIMEOUT_MS
PROXIMITY_SENSOR_ID_START = 10  # AP_Proximity.h
PX4_BIN_DEG = 10  # CollisionPrevention.cpp INTERNAL_MAP_INCREMENT_DEG
UINT16_MAX = 65535
MAV_DISTANCE_SENSOR_LASER = 0
MAV_FRAME_BODY_FRD = 12
SENSOR_MIN_M = 0.2  # what the simulated sensors report as min_distance
RANGEFINDER_FOV_DEG = 5.0  # the simulated rangefinder's beam: one 5-degree element


@dataclass
class MavProximity:
    """ArduPilot's MAVLink proximity backend fed by the companion (AP_Proximity_MAV.cpp)."""

    faces: list[float | None] = field(default_factory=lambda: [None] * FACES)
    elements: list[tuple[float, float]] = field(default_factory=list)  # (angle deg, m) kept
    last_update_t: float | None = None
    min_m: float = 0.0
    max_m: float = 0.0
    accepted: int = 0
    ignored: int = 0

    def handle_obstacle_distance(self, msg: Any, t: float) -> bool:
        """One OBSTACLE_DISTANCE at ``t``; False when ArduPilot would ignore it whole."""
        increment = float(msg.increment_f) if msg.increment_f != 0 else float(msg.increment)
        if increment == 0 or not math.isfinite(increment):
            self.ignored += 1
            return False
        total = min(int(360.0 / abs(increment) + 0.5), len(msg.distances))
        self.min_m, self.max_m = msg.min_distance * 0.01, msg.max_distance * 0.01
        self.last_update_t = t
        faces: list[float | None] = [None] * FACES
        elements: list[tuple[float, float]] = []
        for j in range(total):
            cm = int(msg.distances[j])
            if cm in (0, UINT16_MAX) or cm < msg.min_distance or cm > msg.max_distance:
                continue
            angle = (j * increment + float(msg.angle_offset)) % 360.0
            face = int(((angle + FACE_DEG / 2.0) % 360.0) // FACE_DEG)
            d = cm * 0.01
            elements.append((angle, d))
            current = faces[face]
            if current is None or d < current:
                faces[face] = d
        self.faces = faces
        self.elements = elements
        self.accepted += 1
        return True

    def good(self, t: float) -> bool:
        """AP_Proximity_MAV::update: Good within 500 ms of the last message, else NoData."""
        return self.last_update_t is not None and t - self.last_update_t <= PROXIMITY_MAV_TIMEOUT_S

    def believed(self, t: float) -> list[float | None]:
        """The faces the autopilot holds at ``t`` (all None once the backend has timed out)."""
        return list(self.faces) if self.good(t) else [None] * FACES

    def believed_elements(self, t: float) -> list[tuple[float, float]]:
        """The valid elements of the last message (angle deg, m), none once timed out (PX4's
        CollisionPrevention drops a source after RANGE_STREAM_TIMEOUT_US, 500 ms, too)."""
        return list(self.elements) if self.good(t) else []


@dataclass
class ProximityModel:
    """The autopilot's proximity picture and the messages it streams about it."""

    flavor: str
    kinds: tuple[ProximityKind, ...]
    range_m: float
    system_id: int = 1
    mav: MavProximity = field(default_factory=MavProximity)
    _ever_valid: set[int] = field(default_factory=set)
    _scanner: tuple[tuple[Primitive, ...], Scanner] | None = None  # the world's, cut once

    def sensed_cm(self, primitives: tuple[Primitive, ...], state: VehicleState) -> tuple[int, ...]:
        """The vehicle's own 72 x 5-degree scan of the world (cm, max + 1 where nothing),
        in the horizontal plane through it: an ideal scanning sensor at its altitude, measured
        by the stub's own geometry (sitl.measure), not the product's OBSTACLE_DISTANCE code."""
        if self._scanner is None or self._scanner[0] is not primitives:
            self._scanner = (primitives, Scanner.of(primitives))
        return self._scanner[1].scan_cm(
            np.asarray(state.position), state.yaw_rad, 0.0, SENSOR_MIN_M, self.range_m
        )

    def messages(
        self, mav: Any, t: float, boot_ms: int, primitives: tuple[Primitive, ...], state: Any
    ) -> list[Any]:
        """What the autopilot streams at ``t`` (built with ``mav``'s encoders)."""
        out: list[Any] = []
        scan = self.sensed_cm(primitives, state) if self.kinds else None
        free = round(self.range_m * 100.0) + 1
        min_cm, max_cm = round(SENSOR_MIN_M * 100.0), round(self.range_m * 100.0)
        if scan is not None and "rangefinder" in self.kinds:
            fov = math.radians(RANGEFINDER_FOV_DEG) if self.flavor == "px4" else 0.0
            out.append(
                mav.distance_sensor_encode(
                    boot_ms, min_cm, max_cm, scan[0], MAV_DISTANCE_SENSOR_LASER, 0, 0, 0, fov, fov
                )
            )
        if self.flavor == "ardupilot":
            out.extend(self._ardupilot_proximity(mav, t, boot_ms, scan, free))
        elif scan is not None and "ring" in self.kinds:
            out.append(self._px4_fused(mav, t, scan, min_cm, max_cm, free))
        return out

    def _ardupilot_proximity(
        self, mav: Any, t: float, boot_ms: int, scan: tuple[int, ...] | None, free: int
    ) -> list[Any]:
        faces = self.mav.believed(t)
        own = scan is not None and "ring" in self.kinds
        if own:
            assert scan is not None
            for j, cm in enumerate(scan):
                if cm >= free:
                    continue
                face = int(((j * 5.0 + FACE_DEG / 2.0) % 360.0) // FACE_DEG)
                current = faces[face]
                faces[face] = cm * 0.01 if current is None else min(current, cm * 0.01)
        if not own and not self.mav.good(t):
            return []  # status NoData: send_proximity sends nothing
        max_m = max(self.mav.max_m, self.range_m if own else 0.0)
        min_m = self.mav.min_m if self.mav.last_update_t is not None else SENSOR_MIN_M
        out = []
        for face, reading in enumerate(faces):
            if reading is not None:
                self._ever_valid.add(face)
            elif face not in self._ever_valid:
                continue
            cm = int((reading if reading is not None else max_m) * 100.0)
            out.append(
                mav.distance_sensor_encode(
                    boot_ms,
                    round(min_m * 100.0),
                    round(max_m * 100.0),
                    cm,
                    MAV_DISTANCE_SENSOR_LASER,
                    PROXIMITY_SENSOR_ID_START + face,
                    face,
                    0,
                )
            )
        return out

    def _px4_fused(
        self, mav: Any, t: float, scan: tuple[int, ...], min_cm: int, max_cm: int, free: int
    ) -> Any:
        bins = 360 // PX4_BIN_DEG
        fused = [UINT16_MAX] * 72
        for b in range(bins):
            # each 10-degree bin centred on b x 10: the nearest of the 5-degree elements that
            # touch it
            fused[b] = min(scan[(2 * b + k) % 72] for k in (-1, 0, 1))
        for angle, d in self.mav.believed_elements(t):
            b = int(((angle + PX4_BIN_DEG / 2.0) % 360.0) // PX4_BIN_DEG)
            fused[b] = min(fused[b], round(d * 100.0))
        fused[:bins] = [min(v, free) for v in fused[:bins]]
        return mav.obstacle_distance_encode(
            int(t * 1e6),
            MAV_DISTANCE_SENSOR_LASER,
            fused,
            PX4_BIN_DEG,
            min_cm,
            max_cm,
            float(PX4_BIN_DEG),
            0.0,
            MAV_FRAME_BODY_FRD,
        )
