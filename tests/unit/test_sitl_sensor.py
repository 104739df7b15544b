"""The stub's world and simulated range sensor (pure parts): what it sees, in which frame."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from apf_companion.codec.reports import ReportLimits, decode_report
from apf_companion.errors import ScenarioError
from apf_companion.geometry import ObstacleSet, Primitive
from sitl.kinematics import VehicleState
from sitl.sensor import SensorParams, encode_scan, sense, to_body_frd
from sitl.world import World, load_world

NEAR = Primitive("segment", np.array([[3.0, -2.0], [3.0, 2.0]]), 0.0)
FAR = Primitive("sphere", np.array([[40.0, 0.0, -5.0]]), 1.0)
RING = Primitive("sphere", np.array([[0.0, 6.0]]), 0.5)


def world(*prims: Primitive, robot_radius_m: float = 0.2) -> World:
    return World("test", (0.0, 0.0, 0.0), robot_radius_m, prims, ObstacleSet.build(list(prims)))


HOVER = VehicleState(position=(0.0, 0.0, -5.0), on_ground=False)
RNG_SEED = 3


def rng() -> np.random.Generator:
    return np.random.default_rng(RNG_SEED)


class TestWorld:
    def test_load_world_starts_on_the_ground_at_start(self, tmp_path: Path) -> None:
        """A scenario's 2-D start puts the vehicle at (x, y, 0); robot_radius is kept."""
        path = tmp_path / "w.yaml"
        path.write_text(
            "name: w\nstart: [1.5, -2.0]\ngoal: [9, 9]\nrobot_radius: 0.3\n"
            "obstacles:\n  - {type: sphere, c: [5.0, 0.0], r: 1.0}\n"
        )
        w = load_world(path)
        assert w.start == (1.5, -2.0, 0.0) and w.robot_radius_m == 0.3
        assert math.isclose(w.clearance((5.0, 2.0, -3.0)), 1.0, abs_tol=1e-9)

    def test_bad_world_file_names_the_field(self, tmp_path: Path) -> None:
        """A malformed world is a ScenarioError naming the field."""
        path = tmp_path / "w.yaml"
        path.write_text("name: w\nstart: [0, 0]\ngoal: [1, 1]\nobstacles:\n  - {type: blob}\n")
        with pytest.raises(ScenarioError, match=r"obstacles\[0\]\.type"):
            load_world(path)

    def test_collision_within_robot_radius(self) -> None:
        """Closer to a surface than robot_radius is a collision; farther is not."""
        w = world(NEAR, robot_radius_m=0.5)
        assert w.collides(w.clearance((2.6, 0.0, -1.0)))
        assert not w.collides(w.clearance((2.4, 0.0, -1.0)))


class TestSense:
    def test_primitives_within_range_only(self) -> None:
        """Only obstacles whose surface is within range are reported."""
        scan = sense(world(NEAR, FAR), HOVER, SensorParams(range_m=10.0), rng())
        assert len(scan.primitives) == 1 and scan.primitives[0].kind == "segment"

    def test_body_frame_rotates_by_heading(self) -> None:
        """Facing east, an obstacle 6 m east is 6 m ahead (x forward) in body_frd."""
        east = VehicleState(position=(0.0, 0.0, -5.0), yaw_rad=math.pi / 2, on_ground=False)
        scan = sense(world(RING), east, SensorParams(10.0, frame="body_frd"), rng())
        centre = scan.primitives[0].points[0]
        assert np.allclose(centre, [6.0, 0.0], atol=1e-9) and scan.frame == "body_frd"

    @settings(max_examples=25, deadline=None)
    @given(
        x=st.floats(-20, 20),
        y=st.floats(-20, 20),
        yaw=st.floats(-math.pi, math.pi),
        px=st.floats(-20, 20),
        py=st.floats(-20, 20),
    )
    def test_body_frame_preserves_distance(self, x, y, yaw, px, py) -> None:
        """The body transform is a rigid motion: distances to the vehicle are unchanged."""
        state = VehicleState(position=(x, y, -2.0), yaw_rad=yaw, on_ground=False)
        pts = np.array([[px, py, -1.0]])
        body = to_body_frd(pts, state)
        assert math.isclose(
            float(np.linalg.norm(body[0])),
            float(np.linalg.norm(pts[0] - np.array(state.position))),
            abs_tol=1e-9,
        )

    def test_cloud_points_lie_on_surfaces_within_range(self) -> None:
        """Cloud samples sit on obstacle surfaces (clearance 0) and within range."""
        w = world(NEAR, RING, FAR)
        scan = sense(w, HOVER, SensorParams(8.0, format="cloud-json"), rng())
        assert scan.cloud is not None and scan.cloud.shape[0] > 20
        dist = np.linalg.norm(scan.cloud - np.array(HOVER.position), axis=1)
        assert np.all(dist <= 8.0 + 1e-9)
        for point in scan.cloud:
            assert abs(w.clearance(tuple(point))) < 1e-6

    def test_noise_moves_points_by_about_sigma(self) -> None:
        """Sensor noise perturbs coordinates with the given sigma."""
        w = world(NEAR)
        clean = sense(w, HOVER, SensorParams(10.0, format="cloud-json"), rng()).cloud
        noisy = sense(w, HOVER, SensorParams(10.0, format="cloud-json", noise_m=0.05), rng()).cloud
        assert clean is not None and noisy is not None
        spread = float(np.std(noisy - clean))
        assert 0.03 < spread < 0.07

    @pytest.mark.parametrize("fmt", ["primitives", "cloud-json", "cloud-binary"])
    def test_encoded_scan_decodes(self, fmt: str) -> None:
        """Every output format is a valid report for the service's decoder."""
        scan = sense(world(NEAR, RING), HOVER, SensorParams(10.0, format=fmt), rng())  # type: ignore[arg-type]
        payload, attachment = encode_scan(scan, fmt, stamp=1000.0, ttl=1.0)  # type: ignore[arg-type]
        encoding = "application/octet-stream" if fmt == "cloud-binary" else "application/json"
        report = decode_report(payload, encoding, attachment, 1000.0, ReportLimits())
        assert report.count >= 2 and report.ttl == 1.0

    def test_empty_scan_clears(self) -> None:
        """Nothing in range: a report with no obstacles (which clears the source)."""
        scan = sense(world(FAR), HOVER, SensorParams(5.0, format="cloud-json"), rng())
        payload, _ = encode_scan(scan, "cloud-json", 1000.0, 1.0)
        report = decode_report(payload, "application/json", None, 1000.0, ReportLimits())
        assert report.obstacles == ()
