"""The stub's mission protocol over real UDP, with pymavlink as the ground station
(sitl/groundstation.py: upload and download as Mission Planner / QGroundControl do)."""

from __future__ import annotations

import time
from collections.abc import Iterator

import pytest

from sitl.groundstation import GroundStation, MissionTransferError, waypoint
from sitl.runner import Sitl, SitlOptions
from tests.helpers import free_udp_port

NAV_TAKEOFF, NAV_WAYPOINT, NAV_LAND, DO_CHANGE_SPEED = 22, 16, 21, 178
CMD_DO_SET_MISSION_CURRENT = 224


def _stub(flavor: str, **extra: object) -> tuple[Sitl, GroundStation]:
    port = free_udp_port()
    sitl = Sitl(
        SitlOptions(
            mavlink_url=f"udpin:127.0.0.1:{port}",
            flavor=flavor,  # type: ignore[arg-type]
            speedup=2.0,
            ekf_delay_s=0.2,
            **extra,  # type: ignore[arg-type]
        )
    ).start()
    gcs = GroundStation(f"udpout:127.0.0.1:{port}")
    gcs.wait_heartbeat()
    return sitl, gcs


@pytest.fixture(params=["ardupilot", "px4"])
def stub(request: pytest.FixtureRequest) -> Iterator[tuple[Sitl, GroundStation, str]]:
    sitl, gcs = _stub(request.param)
    yield sitl, gcs, request.param
    gcs.close()
    sitl.stop()


def _mission(home: bool) -> list:  # type: ignore[type-arg]
    lat, lon = 47.397742, 8.545594
    items = [waypoint(0, NAV_WAYPOINT, lat, lon, 0.0, frame=0)] if home else []
    base = len(items)
    items += [
        waypoint(base, NAV_TAKEOFF, 0, 0, 5.0),
        waypoint(base + 1, NAV_WAYPOINT, lat + 1e-4, lon, 5.0, (0, 1.5, 0, 0)),
        waypoint(base + 2, DO_CHANGE_SPEED, params=(1, 2.0, -1, 0)),
        waypoint(base + 3, NAV_LAND, lat + 1e-4, lon + 1e-4, 0.0),
    ]
    return items


def test_upload_then_download_gives_the_mission_back(stub) -> None:  # type: ignore[no-untyped-def]
    """What a ground station uploads is what it downloads (ArduPilot: item 0 is home)."""
    _sitl, gcs, flavor = stub
    items = _mission(home=flavor == "ardupilot")
    gcs.upload(items)
    back = gcs.download()
    assert len(back) == len(items)
    start = 1 if flavor == "ardupilot" else 0
    for sent, got in zip(items[start:], back[start:], strict=True):
        assert (got.command, got.frame, got.x, got.y, got.z, got.param2) == (
            sent.command, sent.frame, sent.x, sent.y, sent.z, sent.param2,
        )  # fmt: skip
    if flavor == "ardupilot":
        assert (back[0].x, back[0].y) == (473977420, 85455940)  # the stub's home


def test_set_current_by_command_and_mission_current(stub) -> None:  # type: ignore[no-untyped-def]
    """MAV_CMD_DO_SET_MISSION_CURRENT is accepted within the list and MISSION_CURRENT follows;
    beyond it, refused."""
    _sitl, gcs, flavor = stub
    items = _mission(home=flavor == "ardupilot")
    gcs.upload(items)
    gcs.conn.mav.command_long_send(1, 1, CMD_DO_SET_MISSION_CURRENT, 0, 2, 0, 0, 0, 0, 0, 0)
    ack = gcs.conn.recv_match(type="COMMAND_ACK", blocking=True, timeout=3)
    assert ack is not None and ack.result == 0
    deadline = time.monotonic() + 5
    seen = None
    while time.monotonic() < deadline:
        msg = gcs.conn.recv_match(type="MISSION_CURRENT", blocking=True, timeout=1)
        if msg is not None and msg.seq == 2:
            seen = msg
            break
    assert seen is not None and seen.total == len(items)
    gcs.conn.mav.command_long_send(1, 1, CMD_DO_SET_MISSION_CURRENT, 0, 99, 0, 0, 0, 0, 0, 0)
    ack = gcs.conn.recv_match(type="COMMAND_ACK", blocking=True, timeout=3)
    assert ack is not None and ack.result != 0


def test_clear_all_empties_the_mission(stub) -> None:  # type: ignore[no-untyped-def]
    """MISSION_CLEAR_ALL is acknowledged and the list is empty after (ArduPilot keeps home)."""
    _sitl, gcs, flavor = stub
    gcs.upload(_mission(home=flavor == "ardupilot"))
    gcs.conn.mav.mission_clear_all_send(1, 1, 0)
    ack = gcs.conn.recv_match(type="MISSION_ACK", blocking=True, timeout=3)
    assert ack is not None and ack.type == 0
    assert len(gcs.download()) == (1 if flavor == "ardupilot" else 0)


def test_lost_item_fault_fails_the_download() -> None:
    """--mission-fault lose-item: a ground station's download of item 1 never completes."""
    sitl, gcs = _stub("px4", mission_fault="lose-item")
    try:
        gcs.upload(_mission(home=False))
        with pytest.raises(MissionTransferError, match="item 1"):
            gcs.download()
    finally:
        gcs.close()
        sitl.stop()
