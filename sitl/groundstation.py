"""A ground station's side of the MAVLink mission protocol, with pymavlink: upload and download a
mission as Mission Planner or QGroundControl do (mavlink.io/en/services/mission.html: a timeout
on every message that needs an answer, 1500 ms, 250 ms for items, at most 5 retries).

For the demo (`apf-companion demo --mission`) and the tests: a mission is uploaded to the stub or
a real autopilot the way an operator's ground station uploads it. Imports pymavlink and the
stub's :class:`MissionItem` record only.
"""

from __future__ import annotations

import os
import time
from typing import Any

os.environ.setdefault("MAVLINK20", "1")
from pymavlink import mavutil, mavwp

from sitl.autopilot.mission import MissionItem

TIMEOUT_S = 1.5  # the protocol's default timeout
ITEM_TIMEOUT_S = 0.25  # for plan items
RETRIES = 5
MAV_FRAME_GLOBAL_RELATIVE_ALT_INT = 6


class MissionTransferError(RuntimeError):
    """An upload or download that failed: the autopilot's MISSION_ACK or the time-out."""


def waypoint(
    seq: int,
    command: int,
    lat_deg: float = 0.0,
    lon_deg: float = 0.0,
    alt_m: float = 0.0,
    params: tuple[float, float, float, float] = (0.0, 0.0, 0.0, 0.0),
    frame: int = MAV_FRAME_GLOBAL_RELATIVE_ALT_INT,
) -> MissionItem:
    """One mission item as a planner makes it (lat/lon in degrees, altitude above home)."""
    return MissionItem(
        seq, frame, command, 0, 1, *params, round(lat_deg * 1e7), round(lon_deg * 1e7), alt_m
    )


def load_waypoints(path: str, home_item: bool) -> list[MissionItem]:
    """A mission file as Mission Planner and QGroundControl save it (``QGC WPL 110``, read by
    pymavlink's MAVWPLoader): row 0 is home. ``home_item``: keep it (an ArduPilot upload sends
    it as item 0); without, the items are numbered from 0 (PX4 has no home item)."""
    loader = mavwp.MAVWPLoader()
    loader.load(path)
    items: list[MissionItem] = []
    for index in range(0 if home_item else 1, loader.count()):
        wp = loader.wp(index)
        params = (wp.param1, wp.param2, wp.param3, wp.param4)
        x, y = round(wp.x * 1e7), round(wp.y * 1e7)
        items.append(MissionItem(len(items), wp.frame, wp.command, 0, wp.autocontinue,
                                 *params, x, y, wp.z))  # fmt: skip
    return items


class GroundStation:
    """A pymavlink connection speaking as a ground station (system 255, component 190)."""

    def __init__(self, url: str, target_system: int = 1, target_component: int = 1) -> None:
        self.conn: Any = mavutil.mavlink_connection(url, source_system=255, source_component=190)
        self.target = (target_system, target_component)

    def close(self) -> None:
        self.conn.close()

    def hello(self) -> None:
        """A GCS heartbeat (MAV_TYPE_GCS), so that an autopilot on udpin answers here."""
        self.conn.mav.heartbeat_send(6, 8, 0, 0, 0)

    def wait_heartbeat(self, timeout_s: float = 10.0) -> None:
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            self.hello()
            msg = self.conn.recv_match(type="HEARTBEAT", blocking=True, timeout=0.5)
            if msg is not None and msg.get_srcSystem() == self.target[0] and msg.type != 6:
                return
        raise MissionTransferError(f"no autopilot heartbeat in {timeout_s} s")

    def _recv(self, kinds: list[str], timeout_s: float) -> Any:
        deadline = time.monotonic() + timeout_s
        while True:
            left = deadline - time.monotonic()
            if left <= 0:
                return None
            msg = self.conn.recv_match(type=kinds, blocking=True, timeout=left)
            if msg is not None and msg.get_srcSystem() == self.target[0]:
                target = getattr(msg, "target_system", 255)
                if target in (0, 255):
                    return msg

    def upload(self, items: list[MissionItem]) -> None:
        """Upload ``items`` (seq 0..n-1); raise MissionTransferError unless accepted."""
        system, component = self.target
        tries = 0
        self.conn.mav.mission_count_send(system, component, len(items), 0)
        while True:
            timeout = TIMEOUT_S if tries == 0 else ITEM_TIMEOUT_S * 4
            msg = self._recv(["MISSION_REQUEST_INT", "MISSION_REQUEST", "MISSION_ACK"], timeout)
            if msg is None:
                tries += 1
                if tries > RETRIES:
                    raise MissionTransferError("upload: no answer from the autopilot")
                self.conn.mav.mission_count_send(system, component, len(items), 0)
                continue
            if msg.get_type() == "MISSION_ACK":
                if msg.type == 0:
                    return
                raise MissionTransferError(f"upload refused: MAV_MISSION_RESULT {msg.type}")
            seq = msg.seq
            if not 0 <= seq < len(items):
                raise MissionTransferError(f"upload: the autopilot asked for item {seq}")
            it = items[seq]
            self.conn.mav.mission_item_int_send(
                system, component, seq, it.frame, it.command, it.current, it.autocontinue,
                it.param1, it.param2, it.param3, it.param4, it.x, it.y, it.z, 0,
            )  # fmt: skip

    def download(self) -> list[MissionItem]:
        """The autopilot's stored mission, item by item."""
        system, component = self.target
        count = None
        for _ in range(RETRIES + 1):
            self.conn.mav.mission_request_list_send(system, component, 0)
            msg = self._recv(["MISSION_COUNT"], TIMEOUT_S)
            if msg is not None:
                count = msg.count
                break
        if count is None:
            raise MissionTransferError("download: no MISSION_COUNT")
        items: list[MissionItem] = []
        while len(items) < count:
            seq = len(items)
            for _ in range(RETRIES + 1):
                self.conn.mav.mission_request_int_send(system, component, seq, 0)
                msg = self._recv(["MISSION_ITEM_INT", "MISSION_ACK"], TIMEOUT_S)
                if msg is not None and msg.get_type() == "MISSION_ACK":
                    raise MissionTransferError(f"download refused: MAV_MISSION_RESULT {msg.type}")
                if msg is not None and msg.seq == seq:
                    break
            else:
                raise MissionTransferError(f"download: item {seq} never came")
            fields = (msg.param1, msg.param2, msg.param3, msg.param4, msg.x, msg.y, msg.z)
            items.append(
                MissionItem(msg.seq, msg.frame, msg.command, msg.current, msg.autocontinue, *fields)
            )
        self.conn.mav.mission_ack_send(system, component, 0, 0)
        return items
