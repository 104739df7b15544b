"""record/scene.py: the Foxglove messages the recorder builds from domain values (pure),
read back through their protobuf encoding (foxglove-sdk's messages expose no fields) with the
`mcap_protobuf` decoder and the schema each message carries."""

from __future__ import annotations

import math
from typing import Any

import numpy as np
from hypothesis import given
from hypothesis import strategies as st
from mcap.records import Schema
from mcap_protobuf.decoder import DecoderFactory

from apf_companion.geometry import Primitive
from apf_companion.record import scene

finite = st.floats(-50.0, 50.0, allow_nan=False)


_DECODERS: dict[str, Any] = {}


def read(message: Any) -> Any:
    """A foxglove message as the protobuf message a reader decodes from it."""
    schema = type(message).get_schema()
    if schema.name not in _DECODERS:
        record = Schema(id=1, name=schema.name, encoding=schema.encoding, data=schema.data)
        _DECODERS[schema.name] = DecoderFactory().decoder_for("protobuf", record)
    return _DECODERS[schema.name](message.encode())


def rotate(q: object, v: np.ndarray) -> np.ndarray:
    """``v`` turned by the quaternion ``q`` (x, y, z, w)."""
    w, x, y, z = q.w, q.x, q.y, q.z
    u = np.array([x, y, z])
    return v + 2.0 * np.cross(u, np.cross(u, v) + w * v)


class TestArrows:
    @given(finite, finite, finite)
    def test_an_arrow_points_along_its_force(self, fx: float, fy: float, fz: float) -> None:
        """The arrow's +x, turned by its orientation, is the force's direction; its length is the
        magnitude up to FIELD_ARROW_MAX_M."""
        force = np.array([fx, fy, fz])
        norm = float(np.linalg.norm(force))
        update = read(scene.field_scene(1.0, (1.0, 2.0, -3.0), force, np.zeros(3)))
        (entity,) = update.entities
        if norm < scene.FIELD_ARROW_MIN:
            assert list(entity.arrows) == []
            return
        (arrow,) = entity.arrows
        direction = rotate(arrow.pose.orientation, np.array([1.0, 0.0, 0.0]))
        assert np.allclose(direction, force / norm, atol=1e-6)
        length = arrow.shaft_length + arrow.head_length
        assert math.isclose(length, min(norm, scene.FIELD_ARROW_MAX_M), rel_tol=1e-9)
        p = arrow.pose.position
        assert (p.x, p.y, p.z) == (1.0, 2.0, -3.0)


class TestFrames:
    def test_ned_shown_in_enu(self) -> None:
        """map -> local_ned turns north (NED x) to ENU y, east to ENU x, down to ENU -z."""
        q = read(scene.NED_IN_ENU)
        assert np.allclose(rotate(q, np.array([1.0, 0, 0])), [0, 1, 0])
        assert np.allclose(rotate(q, np.array([0, 1.0, 0])), [1, 0, 0])
        assert np.allclose(rotate(q, np.array([0, 0, 1.0])), [0, 0, -1])

    @given(st.floats(-3.1, 3.1))
    def test_yaw_turns_the_body_about_down(self, yaw: float) -> None:
        """A yaw alone turns the body's forward axis to (cos yaw, sin yaw, 0) in NED."""
        q = read(scene.quaternion_ned(0.0, 0.0, yaw))
        assert np.allclose(rotate(q, np.array([1.0, 0, 0])), [math.cos(yaw), math.sin(yaw), 0])


class TestObstacles:
    def test_each_kind_is_drawn_and_clouds_go_to_the_point_cloud(self) -> None:
        """A 2-D sphere is a column from the ground up, a 3-D one a sphere, a wall lines; a
        cloud's points (2-D ones on the ground) are the point cloud's, not entities."""
        groups = [
            ("lidar", (
                Primitive("sphere", np.array([[1.0, 2.0]]), 0.5),
                Primitive("sphere", np.array([[1.0, 2.0, -4.0]]), 0.5),
                Primitive("polyline", np.array([[0.0, 0.0], [0.0, 3.0]]), 0.2),
                Primitive("cloud", np.array([[5.0, 5.0], [6.0, 5.0]])),
            )),
        ]  # fmt: skip
        message, cloud = scene.obstacles_scene(1.0, groups)
        update = read(message)
        column, ball, wall = update.entities
        assert [e.id for e in update.entities] == ["lidar/0", "lidar/1", "lidar/2"]
        (cyl,) = column.cylinders
        assert cyl.size.z == scene.COLUMN_HEIGHT_M and cyl.pose.position.z == -15.0
        assert cyl.size.x == 1.0
        (sphere,) = ball.spheres
        assert sphere.pose.position.z == -4.0
        assert len(wall.lines) == 2 and wall.lines[0].thickness == 0.4
        assert np.array_equal(cloud, [[5.0, 5.0, 0.0], [6.0, 5.0, 0.0]])
        data = read(scene.point_cloud(1.0, cloud)).data
        assert np.array_equal(np.frombuffer(data, "<f4").reshape(-1, 3), cloud)
