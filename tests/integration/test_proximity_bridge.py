"""The proximity echo rule (proximity/bridge.py `ProximityBridge.ingest`), fast: a real
MavlinkLink on loopback, a pymavlink autopilot, the real fusion. While we send OBSTACLE_DISTANCE
(and for ECHO_HOLD_S after) the autopilot's merged proximity holds our own picture: ArduPilot's
DISTANCE_SENSOR faces (ids from 10) and its OBSTACLE_DISTANCE are dropped as echoes, its own
rangefinders (ids 0-9) are fused; once we have been silent for longer, its faces are fused again.
Without the rule our picture would come back as a new source and keep itself alive."""

from __future__ import annotations

import time
from collections.abc import Iterator

import numpy as np
import pytest

from apf_companion.config import parse_config
from apf_companion.fusion import Fusion
from apf_companion.links.mavlink import MavlinkLink, VehicleState
from apf_companion.proximity.bridge import ECHO_HOLD_S, ProximityBridge
from tests.helpers import free_udp_port
from tests.integration.test_mavlink_link import Peer, make_link, wait_for

POSITION_TIMEOUT_S = 0.5


@pytest.fixture
def link_and_peer() -> Iterator[tuple[MavlinkLink, Peer]]:
    port = free_udp_port()
    with make_link(port, time.monotonic) as link:
        autopilot = Peer(port)
        autopilot.heartbeat()
        assert link.wait_heartbeat(5.0)
        yield link, autopilot
        autopilot.close()


def fresh_pose(link: MavlinkLink, peer: Peer) -> VehicleState:
    """The vehicle at (2, 0, -3) facing north, as the link believes it."""
    before = link.state().position_time
    peer.conn.mav.attitude_send(100, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0)
    peer.position(2.0, 0.0, -3.0)
    return wait_for(
        lambda: (
            vs
            if (vs := link.state()).position_time != before and vs.attitude_time is not None
            else None
        )
    )


def send_proximity(link: MavlinkLink, peer: Peer, boot_ms: int) -> None:
    """ArduPilot's merged face 0 (id 10) at 3 m, its OBSTACLE_DISTANCE and a rangefinder (id 2,
    facing right) at 4 m; returns once the link holds all three."""
    mav = peer.conn.mav
    mav.distance_sensor_send(boot_ms, 20, 2000, 300, 0, 10, 0, 0)
    distances = [65535] * 72
    distances[0] = 300
    mav.obstacle_distance_send(boot_ms * 1000, 0, distances, 5, 20, 2000, 5.0, 0.0, 12)
    mav.distance_sensor_send(boot_ms, 20, 2000, 400, 0, 2, 2, 0)
    wait_for(lambda: len(link._proximity_in) >= 3)


def test_the_autopilots_merged_proximity_is_not_fused_while_we_send(
    link_and_peer: tuple[MavlinkLink, Peer],
) -> None:
    link, peer = link_and_peer
    config = parse_config({"vehicle": {"mavlink_url": "udpin:127.0.0.1:1", "radius_m": 0.3}})
    assert config.proximity.from_autopilot and config.proximity.to_autopilot_hz > 0
    fusion = Fusion(config.feeds, cell_size_m=config.planner.g0)
    drops: list[str] = []
    bridge = ProximityBridge(config, fusion, drops.append)
    vs = fresh_pose(link, peer)
    assert vs.position_time is not None and vs.position_ned is not None
    now_m, now_w = time.monotonic(), time.time()
    fusion.record_pose(now_w - (now_m - vs.position_time) - 1.0, np.asarray(vs.position_ned), 0.0)
    fusion.record_pose(now_w + 5.0, np.asarray(vs.position_ned), 0.0)

    assert bridge.send(link, link.state(), POSITION_TIMEOUT_S, now_m, now_w)
    send_proximity(link, peer, 5000)
    now_m, now_w = time.monotonic(), time.time()
    bridge.ingest(link, link.state(), now_m, now_w)
    # the face and the OBSTACLE_DISTANCE are echoes; only the rangefinder (4 m east) is fused
    assert drops == ["proximity_echo", "proximity_echo"]
    snapshot = fusion.snapshot(now_w)
    source = snapshot.sources.get("mavlink")
    assert source is not None and source.count == 1, source
    east = snapshot.obstacles.distance(np.array([2.0, 4.0, -3.0]))
    ahead = snapshot.obstacles.distance(np.array([5.0, 0.0, -3.0]))
    assert east < 0.1 and ahead > 1.0, (east, ahead)

    # Silent for longer than the echo hold: the autopilot's faces are its own picture again.
    time.sleep(ECHO_HOLD_S + 0.1)
    send_proximity(link, peer, 6200)
    now_m, now_w = time.monotonic(), time.time()
    bridge.ingest(link, link.state(), now_m, now_w)
    assert drops == ["proximity_echo", "proximity_echo"]
    snapshot = fusion.snapshot(now_w)
    ahead = snapshot.obstacles.distance(np.array([5.0, 0.0, -3.0]))
    assert ahead < 0.1, ahead
