"""The stub's MAVLink proximity (sitl/proximity.py): ArduPilot's MAVLink proximity backend's rules
and what each flavour streams back."""

from __future__ import annotations

import os

import numpy as np

os.environ.setdefault("MAVLINK20", "1")

from pymavlink.dialects.v20 import ardupilotmega as mavlink

from apf_companion.geometry import Primitive
from sitl.kinematics import VehicleState
from sitl.proximity import MavProximity, ProximityModel

MAV = mavlink.MAVLink(None)


def od(distances: list[int], increment_f: float = 5.0, increment: int = 5, offset: float = 0.0):
    return MAV.obstacle_distance_encode(
        0, 0, distances, increment, 20, 3000, increment_f, offset, 12
    )


def free() -> list[int]:
    return [3001] * 72


class TestMavProximity:
    def test_faces_keep_their_nearest_element(self) -> None:
        """Element j at j x 5 degrees; face = wrap(yaw + 22.5) / 45: element 4 (20 deg) is face
        0, element 5 (25 deg) face 1, element 18 (90 deg) face 2."""
        d = free()
        d[4], d[0], d[5], d[18] = 700, 800, 600, 350
        prx = MavProximity()
        assert prx.handle_obstacle_distance(od(d), 1.0)
        assert prx.believed(1.0) == [7.0, 6.0, 3.5, None, None, None, None, None]

    def test_skipped_values(self) -> None:
        """0, 65535, below min_distance and above max_distance are skipped (AP_Proximity_MAV)."""
        d = free()
        d[0], d[18], d[36], d[54] = 0, 65535, 10, 3001
        prx = MavProximity()
        assert prx.handle_obstacle_distance(od(d), 1.0)
        assert prx.believed(1.0) == [None] * 8

    def test_increment_and_offset(self) -> None:
        """increment_f wins over increment; neither: the message is ignored; angle_offset turns
        every element; only round(360 / increment) elements are read."""
        d = free()
        d[9] = 500  # 9 x 10 = 90 deg with increment 10
        d[40] = 400  # beyond 36 elements: not read
        prx = MavProximity()
        assert prx.handle_obstacle_distance(od(d, increment_f=10.0, increment=5), 0.0)
        assert prx.believed(0.0)[2] == 5.0 and 4.0 not in prx.believed(0.0)
        assert prx.handle_obstacle_distance(od(d, increment_f=10.0, offset=90.0), 0.0)
        assert prx.believed(0.0)[4] == 5.0  # 180 deg: behind
        assert not prx.handle_obstacle_distance(od(d, increment_f=0.0, increment=0), 0.0)
        assert prx.ignored == 1

    def test_times_out_after_500_ms(self) -> None:
        d = free()
        d[0] = 500
        prx = MavProximity()
        prx.handle_obstacle_distance(od(d), 10.0)
        assert prx.good(10.5) and prx.believed(10.5)[0] == 5.0
        assert not prx.good(10.51) and prx.believed(10.51) == [None] * 8

    def test_each_message_replaces_the_last(self) -> None:
        d = free()
        d[0] = 500
        prx = MavProximity()
        prx.handle_obstacle_distance(od(d), 0.0)
        prx.handle_obstacle_distance(od(free()), 0.1)
        assert prx.believed(0.1) == [None] * 8


def state(x: float = 0.0, y: float = 0.0, yaw: float = 0.0) -> VehicleState:
    return VehicleState(position=(x, y, -3.0), yaw_rad=yaw)


POST = (Primitive("sphere", np.array([[5.0, 0.0]]), 1.0),)  # 4 m ahead of the origin


def decoded(msgs: list) -> list:
    return [MAV.decode(bytearray(m.pack(MAV))) for m in msgs]


class TestStreams:
    def test_ardupilot_echoes_the_companion_in_ids_from_10(self) -> None:
        """PRX1_TYPE 2: the companion's obstacle comes back as DISTANCE_SENSOR id 10 + face,
        orientation = face; never-valid faces are not sent; nothing after the timeout."""
        model = ProximityModel("ardupilot", (), 20.0)
        d = free()
        d[18] = 350
        model.mav.handle_obstacle_distance(od(d), 1.0)
        msgs = decoded(model.messages(MAV, 1.1, 1100, (), state()))
        assert [(m.id, m.orientation, m.current_distance) for m in msgs] == [(12, 2, 350)]
        model.mav.handle_obstacle_distance(od(free()), 1.2)
        msgs = decoded(model.messages(MAV, 1.3, 1300, (), state()))
        assert [(m.id, m.current_distance) for m in msgs] == [(12, 3000)]  # invalid: max
        assert model.messages(MAV, 2.0, 2000, (), state()) == []

    def test_ardupilot_ring_merges_with_the_companion(self) -> None:
        """A proximity sensor of its own and ours write one boundary: nearest per face."""
        model = ProximityModel("ardupilot", ("ring",), 20.0)
        msgs = decoded(model.messages(MAV, 1.0, 1000, POST, state()))
        assert [(m.id, m.current_distance) for m in msgs] == [(10, 400)]
        d = free()
        d[0], d[18] = 250, 300
        model.mav.handle_obstacle_distance(od(d), 1.0)
        msgs = decoded(model.messages(MAV, 1.1, 1100, POST, state()))
        assert [(m.id, m.current_distance) for m in msgs] == [(10, 250), (12, 300)]

    def test_rangefinder_reads_ahead_along_the_heading(self) -> None:
        model = ProximityModel("ardupilot", ("rangefinder",), 20.0)
        (m,) = decoded(model.messages(MAV, 1.0, 1000, POST, state()))
        assert (m.id, m.orientation, m.current_distance, m.max_distance) == (0, 0, 400, 2000)
        (m,) = decoded(model.messages(MAV, 1.0, 1000, POST, state(yaw=np.pi / 2)))
        assert m.current_distance == 2001  # facing east: nothing within range

    def test_px4_streams_its_fused_map(self) -> None:
        """PX4: OBSTACLE_DISTANCE of 36 bins of 10 degrees, the rest unknown, ours merged."""
        model = ProximityModel("px4", ("ring",), 20.0)
        d = free()
        d[18] = 300
        model.mav.handle_obstacle_distance(od(d), 1.0)
        (m,) = decoded(model.messages(MAV, 1.1, 1100, POST, state()))
        assert m.get_type() == "OBSTACLE_DISTANCE" and m.increment_f == 10.0 and m.frame == 12
        assert m.distances[0] == 400 and m.distances[9] == 300
        assert m.distances[18] == 2001 and list(m.distances[36:]) == [65535] * 36


def test_command_line() -> None:
    """--proximity is repeatable, --proximity-range bounded; a bad kind is a usage error."""
    import pytest

    from sitl.cli import build_parser, options_from_args

    args = build_parser().parse_args(
        ["--proximity", "ring", "--proximity", "rangefinder", "--proximity", "ring",
         "--proximity-range", "12"]
    )  # fmt: skip
    options = options_from_args(args)
    assert options.proximity == ("ring", "rangefinder") and options.proximity_range_m == 12.0
    options.validate()
    with pytest.raises(SystemExit):
        build_parser().parse_args(["--proximity", "sonar"])
    bad = options_from_args(build_parser().parse_args(["--proximity-range", "0.1"]))
    with pytest.raises(ValueError, match="--proximity-range"):
        bad.validate()
