"""MAVLink proximity both ways, for the daemon: OBSTACLE_DISTANCE out from the fused picture (at
proximity.to_autopilot_hz, never from a stale pose or heading) and the autopilot's own
DISTANCE_SENSOR / OBSTACLE_DISTANCE in, as the fusion's source ``mavlink``, with the echo rule
(never fuse our own picture back).

Owns the time of the last message out, the sector map kept between messages, the senders' boot
clocks and the readings in force. The sectors are `proximity.out`'s, the readings
`proximity.inbound`'s; this module only moves them between the link and the fusion.
Must not import zenoh or the loop (`daemon.core`).
"""

from __future__ import annotations

import logging
import math
from collections.abc import Callable

import numpy as np

from apf_companion.config import Config
from apf_companion.errors import ReportError
from apf_companion.fusion import Fusion
from apf_companion.links.mavlink import MavlinkLink, VehicleState
from apf_companion.proximity import inbound as proximity_in
from apf_companion.proximity.out import MAVLINK_SOURCE, SectorMap

log = logging.getLogger("apf_companion.daemon")

# The autopilot's merged proximity may still hold our OBSTACLE_DISTANCE this long after the last
# one: ArduPilot's MAVLink backend times out after 500 ms (AP_Proximity_MAV.cpp), PX4's
# CollisionPrevention after RANGE_STREAM_TIMEOUT_US (500 ms); twice that, for the link's delay.
ECHO_HOLD_S = 1.0
# The autopilot's own sensors, when proximity.from_autopilot is on: ArduPilot streams
# DISTANCE_SENSOR to a link only when asked (it is not in the daemon's default streams).
PROXIMITY_RATES_HZ = {
    132: 10.0,  # DISTANCE_SENSOR
    330: 10.0,  # OBSTACLE_DISTANCE (PX4's CollisionPrevention map)
}


class ProximityBridge:
    """OBSTACLE_DISTANCE out and the autopilot's proximity in, for one daemon and its fusion;
    ``drop`` counts a reading left out, by reason (the status ``dropped``)."""

    def __init__(self, config: Config, fusion: Fusion, drop: Callable[[str], None]) -> None:
        self.config = config
        self.fusion = fusion
        self._drop = drop
        self._last_sent_m = -math.inf
        self._boot_clock = proximity_in.BootClock()
        self._readings = proximity_in.Readings(fusion.default_ttl_s(MAVLINK_SOURCE))
        # each source's obstacles cut (and gridded) once while in force: a message costs what
        # lies within max_distance of the vehicle, not the size of the map
        self._sectors = SectorMap()

    def send(
        self,
        mav: MavlinkLink,
        vs: VehicleState,
        position_timeout_s: float,
        now_m: float,
        now_w: float,
    ) -> bool:
        """OBSTACLE_DISTANCE at proximity.to_autopilot_hz from the fused picture without what the
        autopilot itself sent (no echo), around the vehicle's fresh pose; none on a stale pose, so
        the autopilot's MAVLink proximity times out (500 ms, AP_Proximity_MAV.cpp) rather than
        trusting distances from the wrong place. True when one went out."""
        rate = self.config.proximity.to_autopilot_hz
        if rate <= 0 or now_m - self._last_sent_m < 1.0 / rate:
            return False
        age = vs.position_age_s
        if vs.position_ned is None or vs.yaw_rad is None or age is None:
            return False
        heading_age = math.inf if vs.attitude_time is None else vs.now - vs.attitude_time
        if max(age, heading_age) > position_timeout_s:
            return False  # the sectors are body-frame: a stale heading turns them all
        msg = self._sectors.obstacle_distance(
            self.fusion.groups_except(frozenset({MAVLINK_SOURCE})),
            np.asarray(vs.position_ned),
            vs.yaw_rad,
            self.config.planner.robot_radius_m,
            self.config.proximity.min_distance_m,
            self.config.proximity.max_distance_m,
        )
        mav.send_obstacle_distance(
            int(now_w * 1e6), msg.distances_cm, msg.min_distance_cm, msg.max_distance_cm
        )
        self._last_sent_m = now_m
        return True

    def ingest(self, mav: MavlinkLink, vs: VehicleState, now_m: float, now_w: float) -> None:
        """The vehicle's DISTANCE_SENSOR / OBSTACLE_DISTANCE -> the source ``mavlink``, each
        placed with the pose at its own time. The echo rule: while we send OBSTACLE_DISTANCE (and
        for ECHO_HOLD_S after), the autopilot's merged proximity (ArduPilot's DISTANCE_SENSOR
        ids from 10, its or PX4's OBSTACLE_DISTANCE) holds our own picture too and is not fused;
        its rangefinders (ids 0-9) and other components' messages still are."""
        received = mav.drain_proximity()
        if not self.config.proximity.from_autopilot:
            return
        autopilot = self.config.vehicle.target_component
        echoing = now_m - self._last_sent_m <= ECHO_HOLD_S
        if echoing:
            self._readings.forget_merged(autopilot)
        for arrival_m, msg in received:
            arrival_w = now_w - (now_m - arrival_m)
            sender = (int(msg.get_srcSystem()), int(msg.get_srcComponent()))
            kind = msg.get_type()
            from_autopilot = sender[1] == autopilot
            if echoing and from_autopilot and (kind == "OBSTACLE_DISTANCE" or msg.id >= 10):
                self._drop("proximity_echo")
                continue
            try:
                if kind == "DISTANCE_SENSOR":
                    stamp = self._boot_clock.to_ours(sender, msg.time_boot_ms / 1e3, arrival_w)
                    faces = from_autopilot and vs.flavor == "ardupilot"
                    reading = proximity_in.distance_sensor(msg, sender, stamp, faces)
                else:
                    usec = int(msg.time_usec)
                    if usec >= proximity_in.UNIX_US_AFTER:
                        stamp = min(usec / 1e6, arrival_w)
                    else:
                        stamp = self._boot_clock.to_ours(sender, usec / 1e6, arrival_w)
                    reading = proximity_in.obstacle_distance(msg, sender, stamp)
                if reading is None:
                    self._drop("proximity_downward")  # the ground, not an obstacle
                    continue
                position, yaw = self.fusion.pose_at(reading.stamp)
            except ReportError as exc:
                self.fusion.reject(MAVLINK_SOURCE, exc, now_w)
                log.warning("rejected %s: %s", kind, exc)
                continue
            if not self._readings.add(reading, position, yaw):
                self._drop("proximity_out_of_order")
        report = self._readings.report(now_w)
        if report is not None:
            self.fusion.accept(MAVLINK_SOURCE, report, now_w)
