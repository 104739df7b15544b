"""The operator's mission on the real autopilots (issue 20): uploaded as a ground station does
(ArduCopter: pymavlink's mission protocol on its SERIAL2, as Mission Planner; PX4: MAVSDK's
``mission_raw`` plugin, as QGroundControl's protocol), downloaded and flown by the daemon with
``mission.source: autopilot``: take-off, three waypoints with a wall between the second and the
third that only the Zenoh feed knows, a speed change, LAND. Judged by the autopilot's own
position on its ground-station link: each waypoint passed within its acceptance radius in order,
no collision, the keep-out kept, landed and disarmed at the last one.
"""

from __future__ import annotations

import asyncio
import math
import time
from pathlib import Path
from typing import Any

from apf_companion.geo import ned_to_global
from sitl.groundstation import GroundStation, waypoint
from tests.sitl_real.flight import Flight, flight_metrics, real_flight
from tests.sitl_real.observer import MAV_LANDED_STATE_ON_GROUND, PositionSample

WORLD = Path(__file__).parent / "worlds" / "mission-wall.yaml"
ALT_M = 3.0
WAYPOINTS = [(5.0, 0.0, 1.0), (10.0, 0.0, 1.0), (10.0, 10.0, 1.0)]  # north, east, radius m
NAV_WAYPOINT, NAV_LAND, NAV_TAKEOFF, DO_CHANGE_SPEED = 16, 21, 22, 178
FRAME_GLOBAL, FRAME_MISSION, FRAME_RELATIVE = 0, 2, 6
FLIGHT_S = 240.0
MSG_GPS_GLOBAL_ORIGIN = 49
MSG_HOME_POSITION = 242
MAV_CMD_REQUEST_MESSAGE = 512


def mission(origin: tuple[float, float, float], home_item: bool) -> list[Any]:
    """The planner's mission in lat/lon about the autopilot's origin, altitudes above home."""
    items: list[Any] = []
    if home_item:  # Mission Planner's item 0: home (ArduPilot keeps its own there)
        items.append(waypoint(0, NAV_WAYPOINT, origin[0], origin[1], origin[2], frame=0))
    items.append(waypoint(0, NAV_TAKEOFF, 0.0, 0.0, ALT_M))
    for i, (north, east, radius) in enumerate(WAYPOINTS):
        lat, lon, _ = ned_to_global(origin, (north, east, 0.0))
        items.append(waypoint(0, NAV_WAYPOINT, lat, lon, ALT_M, (0.0, radius, 0.0, 0.0)))
        if i == 1:
            items.append(waypoint(0, DO_CHANGE_SPEED, params=(1.0, 1.5, -1.0, 0.0),
                                  frame=FRAME_MISSION))  # fmt: skip
    lat, lon, _ = ned_to_global(origin, (WAYPOINTS[-1][0], WAYPOINTS[-1][1], 0.0))
    items.append(waypoint(0, NAV_LAND, lat, lon, 0.0))
    from dataclasses import replace

    return [replace(item, seq=seq) for seq, item in enumerate(items)]


def passed_in_order(
    samples: list[PositionSample], offset: tuple[float, float, float] = (0.0, 0.0, 0.0)
) -> list[float]:
    """The time each waypoint was first passed (within its radius, at the mission altitude,
    after the previous one); raises if one never was. ``offset``: the local position of the
    point the mission was planned about, the home its altitudes are above (the waypoints are
    north-east of it, ALT_M above it)."""
    times: list[float] = []
    index = 0
    for s in samples:
        if index == len(WAYPOINTS):
            break
        north, east, radius = WAYPOINTS[index]
        north, east = north + offset[0], east + offset[1]
        height = offset[2] - s.position[2]  # above home: NED's z is down
        if math.dist(s.position[:2], (north, east)) <= radius and abs(height - ALT_M) < 1:
            times.append(s.t)
            index += 1
    if index < len(WAYPOINTS):
        north, east, _ = WAYPOINTS[index]
        near = min(
            samples,
            key=lambda s: math.dist(s.position[:2], (north + offset[0], east + offset[1])),
            default=None,
        )
        raise AssertionError(
            f"waypoints passed: {index} of {len(WAYPOINTS)}; the next, {WAYPOINTS[index]}, "
            f"about home at {offset}: nearest sample {near}"
        )
    return times


def judge(
    flight: Flight,
    samples: list[PositionSample],
    diagnostics: str,
    offset: tuple[float, float, float] = (0.0, 0.0, 0.0),
) -> None:
    """Judged in the autopilot's local frame; ``offset``: the local position of the point the
    mission was planned about (ArduCopter: its origin, (0, 0, 0); PX4: its home, which is not
    its local origin: 1.7 m from it in one CI run, where a judge that took them for one failed
    a flight that had passed every waypoint's latitude and longitude; and about 1.2 m above
    it in another, where the estimate of the ground had drifted up as the home was set, so PX4
    flew the mission's 3 m above home 4.2 m over the local origin, and a judge that measured
    the altitude from the origin saw no waypoint passed)."""
    passed = passed_in_order(samples, offset)
    last_point = (WAYPOINTS[-1][0] + offset[0], WAYPOINTS[-1][1] + offset[1])
    metrics = flight_metrics(
        samples,
        flight.world,
        last_point,
        ALT_M - offset[2],
        flight.radius_m,
        flight.keep_out_m,
        1.0,
    )
    assert not metrics.collided, (metrics, diagnostics)
    assert metrics.min_clearance_m >= flight.keep_out_m - 0.1, (metrics, diagnostics)
    last = samples[-1]
    assert math.dist(last.position[:2], last_point) < 1.5, (last, diagnostics)
    # landed by the autopilot's own land detector (EXTENDED_SYS_STATE, on the ground at the
    # end) and disarmed (both disarm on it: "Disarmed by landing"); not by the estimated z:
    # PX4 SIH's estimate of the ground drifted 0.9-1.4 m on the ground before the flight
    states = flight.observer.landed_states
    assert states and states[-1][1] == MAV_LANDED_STATE_ON_GROUND, (states[-5:], diagnostics)
    assert flight.observer.heartbeats and not flight.observer.heartbeats[-1].armed, diagnostics
    print(f"mission flown: passed at {passed}, offset {offset}, {metrics}")


def wait_landed(flight: Flight) -> None:
    deadline = time.monotonic() + FLIGHT_S
    started = flight.started_m
    while time.monotonic() < deadline:
        time.sleep(1.0)
        beats = [b for b in flight.observer.heartbeats if b.t > started + 30]
        if beats and not beats[-1].armed:
            return
    raise AssertionError("the vehicle did not land and disarm: " + flight.diagnostics())


def test_arducopter_flies_the_mission_planner_upload(tmp_path: Path) -> None:
    """ArduCopter: a pymavlink ground station on SERIAL2 uploads; the daemon flies it."""
    with real_flight(
        tmp_path, "arducopter", WORLD, ALT_M,
        config_extra={"mission": {"goal": None, "source": "autopilot"}},
    ) as flight:  # fmt: skip
        gcs_url = flight.sitl.observer_url.rsplit(":", 1)
        gcs = GroundStation(f"{gcs_url[0]}:{int(gcs_url[1]) + 1}")  # SERIAL2, TCP 5763 + 10 N
        try:
            gcs.wait_heartbeat(30.0)
            origin = request_origin(gcs)
            gcs.upload(mission(origin, home_item=True))
        finally:
            gcs.close()
        flight.start_daemon_process()
        wait_landed(flight)
        samples = flight.observer.since(flight.started_m)
        diagnostics = flight.diagnostics()
    judge(flight, samples, diagnostics)


def request_origin(gcs: GroundStation) -> tuple[float, float, float]:
    """GPS_GLOBAL_ORIGIN, as a ground station shows it (asked with MAV_CMD_REQUEST_MESSAGE)."""
    deadline = time.monotonic() + 60.0
    while time.monotonic() < deadline:
        gcs.conn.mav.command_long_send(1, 1, 512, 0, MSG_GPS_GLOBAL_ORIGIN, 0, 0, 0, 0, 0, 0)
        msg = gcs.conn.recv_match(type="GPS_GLOBAL_ORIGIN", blocking=True, timeout=2.0)
        if msg is not None:
            return (msg.latitude * 1e-7, msg.longitude * 1e-7, msg.altitude * 1e-3)
    raise AssertionError("no GPS_GLOBAL_ORIGIN from the autopilot")


def test_px4_flies_the_mavsdk_mission_raw_upload(tmp_path: Path) -> None:
    """PX4: MAVSDK's mission_raw (QGroundControl's protocol) uploads; the daemon flies it.
    mavsdk is a dev dependency: missing, the import fails the test. PX4's GCS port answers
    only the first address it heard (the observer's), so MAVSDK takes the SITL's third MAVLink
    instance (px4-rc.mavlink: local 14280 + N, sending to 14030 + N), a link of its own as a
    ground station's telemetry radio is."""
    from mavsdk.asyncio import ComponentType, Configuration, Mavsdk
    from mavsdk.asyncio.plugins.mission_raw import MissionItem, MissionRawAsync
    from mavsdk.asyncio.plugins.telemetry import TelemetryAsync

    with real_flight(
        tmp_path, "px4", WORLD, ALT_M,
        config_extra={"mission": {"goal": None, "source": "autopilot"}},
    ) as flight:  # fmt: skip
        gcs_port = 14030 + flight.sitl.instance

        async def upload() -> None:
            config = Configuration.create_with_component_type(ComponentType.GROUND_STATION)
            async with Mavsdk(config) as sdk:
                await sdk.add_any_connection(f"udpin://127.0.0.1:{gcs_port}")
                system = await sdk.first_autopilot(timeout_s=30.0)
                assert system is not None, "MAVSDK found no autopilot"
                # where QGroundControl's map puts the vehicle's home: the planner's reference
                # (PX4's home is where its estimator started, its local frame's origin)
                async for got in TelemetryAsync(system).subscribe_home():
                    origin = (got.latitude_deg, got.longitude_deg, got.absolute_altitude_m)
                    break
                homes.append(origin)
                items = [
                    MissionItem(
                        seq=i.seq, frame=i.frame, command=i.command,
                        current=1 if i.seq == 0 else 0, autocontinue=i.autocontinue,
                        param1=i.param1, param2=i.param2, param3=i.param3, param4=i.param4,
                        x=i.x, y=i.y, z=i.z, mission_type=0,
                    )
                    for i in mission(origin, home_item=False)
                ]  # fmt: skip
                await MissionRawAsync(system).upload_mission(items)

        homes: list[tuple[float, float, float]] = []
        asyncio.run(asyncio.wait_for(upload(), 120.0))
        offset = home_in_local(flight, homes[0])
        flight.start_daemon_process()
        wait_landed(flight)
        samples = flight.observer.since(flight.started_m)
        diagnostics = flight.diagnostics()
    judge(flight, samples, diagnostics, offset)


def home_in_local(flight: Flight, home: tuple[float, float, float]) -> tuple[float, float, float]:
    """Where the autopilot's local frame puts the home the mission was planned about: the x, y,
    z of its HOME_POSITION (asked for on the observer's link) with that latitude and longitude."""
    deadline = time.monotonic() + 30.0
    while time.monotonic() < deadline:
        asked = time.monotonic()
        flight.observer.command(MAV_CMD_REQUEST_MESSAGE, MSG_HOME_POSITION, timeout_s=2.0)
        time.sleep(0.5)
        for t, (lat, lon), (x, y, z) in flight.observer.homes:
            if t >= asked and abs(lat - home[0]) < 1e-6 and abs(lon - home[1]) < 1e-6:
                return (x, y, z)
    raise AssertionError(f"no HOME_POSITION at {home[:2]} from the autopilot")
