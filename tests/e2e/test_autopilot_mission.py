"""The operator's mission from the autopilot (issue 20), on the stub: a ground station uploads a
lat/lon mission over the stub's second MAVLink link with pymavlink's mission protocol, the daemon
(``mission.source: autopilot``) downloads it and flies it with avoidance; judged by the stub's
log (each waypoint passed within its acceptance radius in order, no collision, landed and
disarmed at the end) and by what the ground station hears (the current item, STATUSTEXT).
"""

from __future__ import annotations

import math
import time
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from apf_companion.geo import ned_to_global
from apf_companion.geometry import Primitive
from sitl.groundstation import GroundStation, waypoint
from tests.e2e.rig import rig, world_file
from tests.helpers import free_udp_port

HOME = (47.397742, 8.545594, 488.0)  # the stub's default home and EKF origin
NAV_WAYPOINT, NAV_LAND, NAV_TAKEOFF, DO_CHANGE_SPEED, DO_SET_SERVO = 16, 21, 22, 178, 183
ALT_M = 3.0
# three waypoints (north, east), a wall across the leg from the second to the third that only the
# stub's Zenoh sensor feed reports (the mission knows nothing of it)
WAYPOINTS = [(4.0, 0.0, 0.8), (8.0, 0.0, 1.0), (8.0, 9.0, 0.8)]  # (north, east, radius m)
WALL = Primitive("segment", np.array([[5.5, 4.5], [10.5, 4.5]]), 0.0)
FLIGHT_TIMEOUT_S = 150.0


def _latlon(north: float, east: float) -> tuple[float, float]:
    lat, lon, _ = ned_to_global(HOME, (north, east, 0.0))
    return lat, lon


def mission_items(flavor: str) -> list[Any]:
    """Take-off, three waypoints (a DO_SET_SERVO between, skipped), a speed change, LAND."""
    items = []
    if flavor == "ardupilot":
        items.append(waypoint(0, NAV_WAYPOINT, HOME[0], HOME[1], HOME[2], frame=0))  # home
    items.append(waypoint(0, NAV_TAKEOFF, 0, 0, ALT_M))
    (n1, e1, r1), (n2, e2, r2), (n3, e3, r3) = WAYPOINTS
    items.append(waypoint(0, NAV_WAYPOINT, *_latlon(n1, e1), ALT_M, (0.0, r1, 0, 0)))
    items.append(waypoint(0, DO_SET_SERVO, params=(9, 1500, 0, 0), frame=2))
    items.append(waypoint(0, NAV_WAYPOINT, *_latlon(n2, e2), ALT_M, (1.0, r2, 0, 0)))
    items.append(waypoint(0, DO_CHANGE_SPEED, params=(1, 1.5, -1, 0), frame=2))
    items.append(waypoint(0, NAV_WAYPOINT, *_latlon(n3, e3), ALT_M, (0.0, r3, 0, 0)))
    items.append(waypoint(0, NAV_LAND, *_latlon(n3, e3), 0.0))
    return [_renumber(item, seq) for seq, item in enumerate(items)]


def _renumber(item: Any, seq: int) -> Any:
    from dataclasses import replace

    return replace(item, seq=seq)


def passes_in_order(log: list[dict[str, Any]], points: list[tuple[float, float, float]]) -> bool:
    """Each (north, east, radius) passed (horizontally, at the flown altitude) in order."""
    index = 0
    for line in log:
        if "position" not in line or index == len(points):
            continue
        north, east, radius = points[index]
        x, y, z = line["position"]
        if math.hypot(x - north, y - east) <= radius and abs(-z - ALT_M) < 1.0:
            index += 1
    return index == len(points)


@pytest.mark.parametrize("flavor", ["ardupilot", "px4"])
def test_mission_from_the_ground_station_is_flown_with_avoidance(
    tmp_path: Path, flavor: str
) -> None:
    """Uploaded by a ground station, downloaded and flown by the daemon around a wall only the
    feed knows, the speed change in force, landed and disarmed by the autopilot at the end."""
    gcs_port = free_udp_port()
    world = world_file(tmp_path, "wall", [WALL], goal=(8.0, 9.0))
    extra = {"extra_mavlink_urls": (f"udpin:127.0.0.1:{gcs_port}",)}
    with rig(tmp_path, world=world, flavor=flavor, sitl_extra=extra) as r:
        gcs = GroundStation(f"udpout:127.0.0.1:{gcs_port}")
        try:
            gcs.wait_heartbeat()
            gcs.upload(mission_items(flavor))
            r.start_daemon_thread({"mission": {"source": "autopilot"}})
            status = r.wait_status(lambda s: "mission" in s, "a mission in force", 30.0)
            assert status["mission"]["source"] == "autopilot"
            count = len(mission_items(flavor))
            assert status["mission"]["count"] == count
            deadline = time.monotonic() + FLIGHT_TIMEOUT_S
            texts: list[str] = []
            currents: set[int] = set()
            while time.monotonic() < deadline:
                gcs.hello()
                msg = gcs.conn.recv_match(
                    type=["STATUSTEXT", "MISSION_CURRENT"], blocking=True, timeout=0.5
                )
                if msg is not None and msg.get_type() == "STATUSTEXT":
                    texts.append(msg.text)
                elif msg is not None:
                    currents.add(int(msg.seq))
                truth = r.sitl.truth()
                if not truth.armed and any("landing" in t for t in texts):
                    break
            r.stop_daemon()
            r.sitl.stop()  # the log flushed and closed
            log = r.sitl_log()
        finally:
            gcs.close()
    assert passes_in_order(log, WAYPOINTS), "waypoints not passed in order within their radius"
    assert not any(line.get("event") == "collision" for line in log)
    last = [line for line in log if "position" in line][-1]
    assert last["armed"] is False and last["mode"] in ("LAND", "AUTO.LAND")
    assert math.hypot(last["position"][0] - 8.0, last["position"][1] - 9.0) < 1.5
    assert -last["position"][2] < 0.2
    # LAND only once the vehicle has stopped at the LAND point (the autopilot lands where LAND
    # finds it, braking from the speed it has): at the switch, near the point and all but
    # still (the service's `reached`), and down within half a metre of it
    switch = next(
        line
        for line in log
        if line.get("event") == "mode" and line["mode"] in ("LAND", "AUTO.LAND")
    )
    at = [line for line in log if "position" in line and line["t"] <= switch["t"]][-1]
    assert math.hypot(at["position"][0] - 8.0, at["position"][1] - 9.0) <= 0.5, at
    assert math.hypot(*at["velocity"][:2]) < 0.5, at
    assert math.hypot(last["position"][0] - 8.0, last["position"][1] - 9.0) < 0.5, last
    # what the ground station sees: each waypoint's item reached, the progress in step
    first = 1 if flavor == "ardupilot" else 0
    for seq in (first + 1, first + 3, first + 5):
        assert any(f"mission item {seq} reached" in t for t in texts), texts
    assert any("skipped" in t for t in texts), "the DO_SET_SERVO warning"
    assert {first + 1, first + 3, first + 5} <= currents, currents


@pytest.mark.parametrize(
    ("fault", "why"),
    [
        ("lose-item", "no item 1 after 5 re-sends"),
        ("reorder", "came when item 0 was asked for"),
        ("empty", "mission is empty"),
    ],
)
def test_a_malformed_download_is_retried_then_refused_whole(
    tmp_path: Path, fault: str, why: str
) -> None:
    """A download the stub spoils (an item never answered, items out of sequence, a count of
    0) is tried again, then refused whole: named in last_error, counted, and the vehicle stays
    where it is (never armed, no motion setpoint)."""
    gcs_port = free_udp_port()
    extra = {"extra_mavlink_urls": (f"udpin:127.0.0.1:{gcs_port}",), "mission_fault": fault}
    with rig(tmp_path, sitl_extra=extra) as r:
        gcs = GroundStation(f"udpout:127.0.0.1:{gcs_port}")
        try:
            gcs.wait_heartbeat()
            gcs.upload(mission_items("ardupilot"))
        finally:
            gcs.close()
        r.start_daemon_thread({"mission": {"source": "autopilot"}})
        status = r.wait_status(
            lambda s: "mission refused" in (s.get("last_error") or ""), "the refusal", 40.0
        )
        assert "failed 3 times" in status["last_error"] and why in status["last_error"]
        assert status["rejected_goals"] >= 1 and "mission" not in status
        time.sleep(2.0)
        r.stop_daemon()
        r.sitl.stop()
        log = r.sitl_log()
    assert not any(line.get("armed") for line in log if "position" in line)
    assert not any(line.get("event") == "setpoint" and line["target"][2] < -0.5 for line in log), (
        "a setpoint that would have it climb"
    )


def test_lost_item_once_is_retried_and_flown(tmp_path: Path) -> None:
    """One lost MISSION_ITEM_INT: re-requested, the download completes, the mission is in force."""
    gcs_port = free_udp_port()
    extra = {
        "extra_mavlink_urls": (f"udpin:127.0.0.1:{gcs_port}",),
        "mission_fault": "lose-item-once",
    }
    with rig(tmp_path, sitl_extra=extra) as r:
        gcs = GroundStation(f"udpout:127.0.0.1:{gcs_port}")
        try:
            gcs.wait_heartbeat()
            gcs.upload(mission_items("ardupilot"))
        finally:
            gcs.close()
        r.start_daemon_thread({"mission": {"source": "autopilot"}})
        status = r.wait_status(lambda s: "mission" in s, "a mission in force", 30.0)
        assert status["mission"]["count"] == len(mission_items("ardupilot"))
        assert status["last_error"] is None


def test_global_goal_refused_before_the_origin_is_known(tmp_path: Path) -> None:
    """A global goal while the autopilot has told no origin (its estimate not ready): refused,
    counted, named; nothing flown."""
    with rig(tmp_path, sitl_extra={"ekf_delay_s": 600.0}) as r:
        r.start_daemon_thread()
        r.wait_status(lambda s: s["flavor"] is not None, "the vehicle", 20.0)
        r.publish_goal({"global": [HOME[0], HOME[1], 3.0]})
        status = r.wait_status(lambda s: s["rejected_goals"] >= 1, "the refusal", 20.0)
        assert "global" in status["last_error"] and "origin" in status["last_error"]
        assert status["goal"] is None
        r.stop_daemon()
        r.sitl.stop()
        log = r.sitl_log()
    assert not any(line.get("armed") for line in log if "position" in line)


def test_global_goal_is_flown_about_the_origin(tmp_path: Path) -> None:
    """{"global": [lat, lon, alt above home]}: flown to its place in the local frame."""
    north, east = 6.0, -3.0
    lat, lon = _latlon(north, east)
    with rig(tmp_path) as r:
        r.start_daemon_thread()
        r.wait_status(lambda s: s["position"] is not None, "a position", 20.0)
        deadline = time.monotonic() + 20.0
        while True:  # HOME_POSITION comes at 0.5 Hz once asked: retried until it is known
            r.publish_goal({"global": [lat, lon, 2.5]})
            time.sleep(1.0)
            status = r.status.latest()
            if status is not None and status["goal"] is not None:
                break
            assert time.monotonic() < deadline, f"global goal never accepted: {status}"
        assert status["goal"] == pytest.approx([north, east, -2.5], abs=0.05)
        assert status["mission"] == {"source": "zenoh", "item": 0, "count": 1}
        r.wait_state("reached", 60.0)
        truth = r.sitl.truth()
    assert math.dist(truth.position, (north, east, -2.5)) < 0.5


def test_hand_over_to_guided_starts_the_mission(tmp_path: Path) -> None:
    """With neither auto_mode nor auto_arm, the pilot flies the vehicle up, then hands it over
    by switching to GUIDED while the service is idle: the stored mission is downloaded and
    flown from where the vehicle is."""
    gcs_port = free_udp_port()
    extra = {"extra_mavlink_urls": (f"udpin:127.0.0.1:{gcs_port}",)}
    with rig(tmp_path, sitl_extra=extra) as r:
        gcs = GroundStation(f"udpout:127.0.0.1:{gcs_port}")
        try:
            gcs.wait_heartbeat()
            items = [item for item in mission_items("ardupilot") if item.command != NAV_TAKEOFF]
            gcs.upload([_renumber(item, seq) for seq, item in enumerate(items)])

            def command(cmd: int, *params: float) -> None:
                p = [*params, 0, 0, 0, 0, 0, 0, 0][:7]
                gcs.conn.mav.command_long_send(1, 1, cmd, 0, *p)
                ack = gcs.conn.recv_match(type="COMMAND_ACK", blocking=True, timeout=3)
                assert ack is not None and ack.result == 0, (cmd, ack)

            time.sleep(2.0)  # the estimate ready
            command(176, 1, 4)  # DO_SET_MODE GUIDED
            command(400, 1)  # arm
            command(NAV_TAKEOFF, 0, 0, 0, 0, 0, 0, ALT_M)
            deadline = time.monotonic() + 30
            while -r.sitl.truth().position[2] < ALT_M - 0.3:
                assert time.monotonic() < deadline, "the pilot's take-off"
                time.sleep(0.2)
            # the companion comes up once the pilot's climb is over (its idle hold in GUIDED
            # would end ArduCopter's take-off, as a position target does)
            r.start_daemon_thread(
                {
                    "vehicle": {"auto_mode": False, "auto_arm": False},
                    "mission": {"source": "autopilot"},
                }
            )
            r.wait_state("idle", 20.0)
            command(176, 1, 5)  # LOITER: the pilot flies
            time.sleep(1.5)
            assert "mission" not in (r.status.latest() or {})
            command(176, 1, 4)  # GUIDED: handed over
            status = r.wait_status(lambda s: "mission" in s, "the mission started", 20.0)
            assert status["mission"]["item"] == 1
            r.wait_status(
                lambda s: s.get("mission", {}).get("item", 0) >= 3, "the second waypoint", 60.0
            )
        finally:
            gcs.close()


def test_pilot_takes_over_mid_mission_and_hands_back(tmp_path: Path) -> None:
    """Mid-mission a ground station switches to BRAKE: paused, the leg and the autopilot's item
    kept, no leg begun while the pilot has it; back to GUIDED, the mission flies on to its LAND."""
    gcs_port = free_udp_port()
    world = world_file(tmp_path, "wall", [WALL], goal=(8.0, 9.0))
    extra = {"extra_mavlink_urls": (f"udpin:127.0.0.1:{gcs_port}",)}
    with rig(tmp_path, world=world, sitl_extra=extra) as r:
        gcs = GroundStation(f"udpout:127.0.0.1:{gcs_port}")
        try:
            gcs.wait_heartbeat()
            gcs.upload(mission_items("ardupilot"))
            r.start_daemon_thread({"mission": {"source": "autopilot"}})
            r.wait_status(
                lambda s: s.get("mission", {}).get("item") == 4, "on the way to item 4", 90.0
            )
            gcs.conn.mav.command_long_send(1, 1, 176, 0, 1, 17, 0, 0, 0, 0, 0)  # BRAKE
            paused = r.wait_status(lambda s: s["state"] == "paused", "paused", 10.0)
            assert paused["mission"]["item"] == 4
            time.sleep(4.0)
            still = r.status.latest()
            assert still is not None and still["state"] == "paused"
            assert still["mission"]["item"] == 4
            gcs.conn.mav.command_long_send(1, 1, 176, 0, 1, 4, 0, 0, 0, 0, 0)  # GUIDED
            deadline = time.monotonic() + FLIGHT_TIMEOUT_S
            while time.monotonic() < deadline:
                gcs.hello()
                time.sleep(0.5)
                truth = r.sitl.truth()
                if not truth.armed and truth.mode == "LAND":
                    break
            r.stop_daemon()
            r.sitl.stop()
            log = r.sitl_log()
        finally:
            gcs.close()
    assert passes_in_order(log, WAYPOINTS)
    assert not any(line.get("event") == "collision" for line in log)
    last = [line for line in log if "position" in line][-1]
    assert (
        last["armed"] is False
        and math.hypot(last["position"][0] - 8, last["position"][1] - 9) < 1.5
    )
