"""The autopilot's sensors in (apf_companion.proximity.inbound): validation of every field,
directions, the clock mapping, and the combined report."""

from __future__ import annotations

import math
import os

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

os.environ.setdefault("MAVLINK20", "1")

from pymavlink.dialects.v20 import ardupilotmega as mavlink

from apf_companion.errors import ReportError
from apf_companion.geometry.distance import distance_to
from apf_companion.proximity.inbound import (
    MAV_SENSOR_ROTATION_PITCH_90,
    BootClock,
    Readings,
    distance_sensor,
    obstacle_distance,
)

MAV = mavlink.MAVLink(None)
SENDER = (1, 1)


def ds(
    current: int = 500,
    orientation: int = 0,
    sensor_id: int = 0,
    low: int = 20,
    high: int = 2000,
    fov: float = 0.0,
    q: tuple[float, float, float, float] = (0.0, 0.0, 0.0, 0.0),
):
    msg = MAV.distance_sensor_encode(
        0, low, high, current, 0, sensor_id, orientation, 0, fov, fov, q
    )
    return MAV.decode(bytearray(msg.pack(MAV)))


def od(distances: list[int], increment_f: float = 5.0, frame: int = 12, offset: float = 0.0,
       low: int = 20, high: int = 3000):  # fmt: skip
    msg = MAV.obstacle_distance_encode(0, 0, distances, 5, low, high, increment_f, offset, frame)
    return MAV.decode(bytearray(msg.pack(MAV)))


def bearing_deg(points: np.ndarray) -> float:
    return math.degrees(math.atan2(points[:, 1].mean(), points[:, 0].mean())) % 360.0


class TestDistanceSensor:
    @given(st.integers(0, 7), st.integers(20, 2000))
    def test_yaw_orientations(self, orientation: int, cm: int) -> None:
        """YAW_0..YAW_315: the reading lies at 45 x orientation degrees, at its distance."""
        r = distance_sensor(ds(cm, orientation), SENDER, 1.0, False)
        assert r is not None and r.points.shape == (1, 3)
        assert np.hypot(*r.points[0, :2]) == pytest.approx(cm / 100.0)
        assert abs((bearing_deg(r.points) - 45.0 * orientation + 180) % 360 - 180) < 1e-6

    def test_up_down_and_out_of_range(self) -> None:
        """PITCH_90 is above (FRD: -z); PITCH_270 (the ground) is ignored; out of range: none."""
        r = distance_sensor(ds(300, 24), SENDER, 1.0, False)
        assert r is not None and r.points[0] == pytest.approx([0.0, 0.0, -3.0])
        assert distance_sensor(ds(300, 25), SENDER, 1.0, False) is None
        for current in (2001, 10, 0):
            r = distance_sensor(ds(current), SENDER, 1.0, False)
            assert r is not None and r.points.shape == (0, 3)

    def test_custom_quaternion(self) -> None:
        """CUSTOM: the sensor's x axis rotated by the quaternion: yaw 90 deg looks right."""
        h = math.sqrt(0.5)
        r = distance_sensor(ds(400, 100, q=(h, 0.0, 0.0, h)), SENDER, 1.0, False)
        assert r is not None and r.points[0] == pytest.approx([0.0, 4.0, 0.0], abs=1e-6)

    def test_fov_and_ardupilot_faces(self) -> None:
        """A field of view is an arc; ArduPilot's faces (ids >= 10, fov 0) cover 45 degrees."""
        r = distance_sensor(ds(400, 0, fov=math.radians(30)), SENDER, 1.0, False)
        assert r is not None and r.points.shape[0] >= 3
        spread = np.degrees(np.arctan2(r.points[:, 1], r.points[:, 0]))
        assert spread.min() == pytest.approx(-15.0) and spread.max() == pytest.approx(15.0)
        r = distance_sensor(ds(400, 2, sensor_id=12), SENDER, 1.0, True)
        assert r is not None
        spread = np.degrees(np.arctan2(r.points[:, 1], r.points[:, 0]))
        assert spread.min() == pytest.approx(67.5) and spread.max() == pytest.approx(112.5)

    @pytest.mark.parametrize(
        ("msg", "where"),
        [
            (ds(low=500, high=100), "DISTANCE_SENSOR.min_distance: 500 cm is above"),
            (ds(orientation=77), "DISTANCE_SENSOR.orientation: unknown"),
            (ds(orientation=9), "DISTANCE_SENSOR.orientation: MAV_SENSOR_ORIENTATION 9 is not"),
            (ds(orientation=100, q=(math.nan, 0, 0, 1)), "DISTANCE_SENSOR.quaternion: must be"),
            (ds(orientation=100), "DISTANCE_SENSOR.quaternion: must be a unit rotation"),
            (ds(fov=math.nan), "DISTANCE_SENSOR.horizontal_fov: must be finite"),
            (ds(fov=-1.0), "DISTANCE_SENSOR.horizontal_fov: must be in"),
        ],
    )
    def test_rejected_whole_and_named(self, msg: object, where: str) -> None:
        with pytest.raises(ReportError) as caught:
            distance_sensor(msg, SENDER, 1.0, False)
        assert str(caught.value).startswith(where), str(caught.value)


class TestObstacleDistance:
    def test_elements_and_frames(self) -> None:
        """Element 18 of 5 degrees: right of the nose in BODY_FRD, east in a north frame."""
        d = [65535] * 72
        d[18] = 500
        r = obstacle_distance(od(d), SENDER, 1.0)
        assert not r.north_aligned and abs(bearing_deg(r.points) - 90.0) < 1e-6
        assert obstacle_distance(od(d, frame=1), SENDER, 1.0).north_aligned
        d[18], d[0] = 3001, 10  # beyond max: nothing; below min: invalid
        assert obstacle_distance(od(d), SENDER, 1.0).points.shape == (0, 3)

    @pytest.mark.parametrize(
        ("msg", "where"),
        [
            (od([100] * 72, increment_f=10.0), "OBSTACLE_DISTANCE.distances: 72 sectors of 10"),
            (od([100] * 72, low=500, high=100), "OBSTACLE_DISTANCE.min_distance"),
            (od([100] * 72, increment_f=math.nan), "OBSTACLE_DISTANCE.increment_f: must be"),
            (od([100] * 72, offset=math.inf), "OBSTACLE_DISTANCE.angle_offset: must be"),
            (od([100] * 72, frame=8), "OBSTACLE_DISTANCE.frame: frame 8 is not supported"),
        ],
    )
    def test_rejected_whole_and_named(self, msg: object, where: str) -> None:
        with pytest.raises(ReportError) as caught:
            obstacle_distance(msg, SENDER, 1.0)
        assert str(caught.value).startswith(where), str(caught.value)

    def test_a_partial_arc_fits(self) -> None:
        """36 sectors of 10 degrees (PX4's fused map) fill 360: accepted."""
        d = [65535] * 72
        d[:36] = [3001] * 36
        d[9] = 400
        r = obstacle_distance(od(d, increment_f=10.0), SENDER, 1.0)
        assert abs(bearing_deg(r.points) - 90.0) < 1e-6


class TestClockAndReadings:
    @given(st.floats(-1e5, 1e5), st.lists(st.floats(0.0, 0.2), min_size=1, max_size=20))
    def test_boot_clock_maps_to_at_most_the_arrival(
        self, offset: float, delays: list[float]
    ) -> None:
        clock = BootClock()
        for i, delay in enumerate(delays):
            sent = 10.0 + 0.1 * i
            stamp = clock.to_ours(SENDER, sent, sent + offset + delay)
            assert stamp <= sent + offset + delay + 1e-9
            assert stamp >= sent + offset - 1e-6  # within the least latency seen

    def test_readings_place_with_the_pose_and_expire(self) -> None:
        """Facing east from (10, 0): a reading 5 m ahead is at (10, 5); sensors combine;
        each expires at its stamp + ttl; a later 'nothing' clears its sensor only."""
        readings = Readings(ttl_s=1.0)
        ahead = distance_sensor(ds(500, 0, sensor_id=0), SENDER, 100.0, False)
        behind = distance_sensor(ds(300, 4, sensor_id=1), SENDER, 100.5, False)
        assert ahead is not None and behind is not None
        readings.add(ahead, np.array([10.0, 0.0, -3.0]), math.pi / 2)
        readings.add(behind, np.array([10.0, 0.0, -3.0]), math.pi / 2)
        report = readings.report(100.6)
        assert report is not None and report.count == 2 and report.ttl == pytest.approx(0.4)
        points = np.concatenate([p.points for p in report.obstacles])
        # Level sensors: a bearing and a range, no height: 2-D points, spanning every altitude.
        assert points[0] == pytest.approx([10.0, 5.0], abs=1e-9)
        assert points[1] == pytest.approx([10.0, -3.0], abs=1e-9)
        assert readings.report(100.7) is None  # nothing changed
        report = readings.report(101.0)  # the first expired
        assert report is not None and report.count == 1
        clear = distance_sensor(ds(5000, 4, sensor_id=1), SENDER, 101.1, False)
        assert clear is not None
        readings.add(clear, np.zeros(3), 0.0)
        report = readings.report(101.2)
        assert report is not None and report.count == 0

    def test_a_level_sensor_spans_every_altitude_a_pitched_one_keeps_its_height(self) -> None:
        """A level ring reading is placed as a 2-D cloud, so a vehicle that has climbed or
        descended since is pushed sideways only, never up or down; an upward-looking sensor
        (PITCH_90) sees a height, placed in 3-D above the vehicle."""
        readings = Readings(ttl_s=1.0)
        level = distance_sensor(ds(200, 0, sensor_id=0), SENDER, 100.0, False)
        up = distance_sensor(
            ds(150, MAV_SENSOR_ROTATION_PITCH_90, sensor_id=1), SENDER, 100.0, False
        )
        assert level is not None and up is not None
        readings.add(level, np.array([0.0, 0.0, -1.7]), 0.0)
        readings.add(up, np.array([0.0, 0.0, -1.7]), 0.0)
        report = readings.report(100.1)
        assert report is not None
        dims = sorted(p.dim for p in report.obstacles)
        assert dims == [2, 3]
        flat = next(p for p in report.obstacles if p.dim == 2)
        assert flat.points[0] == pytest.approx([2.0, 0.0], abs=1e-9)
        # The vehicle 0.5 m higher than at the reading: the level obstacle is straight ahead.
        assert distance_to((flat,), np.array([0.0, 0.0, -2.2])) == pytest.approx(2.0, abs=1e-9)
        high = next(p for p in report.obstacles if p.dim == 3)
        assert high.points[0] == pytest.approx([0.0, 0.0, -3.2], abs=1e-9)
