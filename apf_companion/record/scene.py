"""Domain values -> Foxglove's well-known messages (``foxglove.messages``): the frames, the
vehicle's pose, the fused obstacles as scene entities and a point cloud, the route, the field's
arrows. Pure: no file, no clock, no thread; the recorder's writer thread calls it.

Frames (docs/recording.md): ``local_ned`` is the vehicle's local NED frame (x north, y east, z
down), the frame of every position; ``body_frd`` the vehicle (x forward, y right, z down);
``map`` the same origin in ENU (x east, y north, z up), the display frame under which Foxglove's
3-D panel shows the scene the right way up (the transform ``map`` -> ``local_ned`` is fixed).
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np
from foxglove import messages as m

from apf_companion.geometry import FloatArray, Primitive

Vec = Sequence[float] | FloatArray  # a point, as a tuple or an array

LOCAL_FRAME = "local_ned"
BODY_FRAME = "body_frd"
DISPLAY_FRAME = "map"
# NED in ENU: the half turn about (1, 1, 0)/sqrt(2) swaps x and y and turns z over
NED_IN_ENU = m.Quaternion(x=math.sqrt(0.5), y=math.sqrt(0.5), z=0.0, w=0.0)
# 2-D obstacles span every altitude: drawn this tall, from the ground (z = 0) up
COLUMN_HEIGHT_M = 30.0
MIN_LINE_M = 0.05  # a line primitive with no radius is drawn this thick, m
OBSTACLE_RGBA = (0.85, 0.25, 0.2, 0.6)
CLOUD_RGBA = (0.85, 0.25, 0.2, 1.0)
ROUTE_RGBA = (0.2, 0.5, 0.95, 1.0)
ATTRACTION_RGBA = (0.2, 0.75, 0.3, 1.0)
REPULSION_RGBA = (0.9, 0.3, 0.2, 1.0)
# The field's arrows are as long as the force's magnitude up to this, m: the repulsion near a
# surface grows without bound (its true size is in /planner/field_vectors)
FIELD_ARROW_MAX_M = 3.0
FIELD_ARROW_MIN = 1e-9  # a force below this has no direction to draw: no arrow


def timestamp(t_s: float) -> m.Timestamp:
    """Unix seconds -> a Foxglove timestamp."""
    sec = math.floor(t_s)
    return m.Timestamp(sec=int(sec), nsec=min(round((t_s - sec) * 1e9), 999_999_999))


def _color(rgba: tuple[float, float, float, float]) -> m.Color:
    return m.Color(r=rgba[0], g=rgba[1], b=rgba[2], a=rgba[3])


def _point(p: Vec, z: float = 0.0) -> m.Point3:
    return m.Point3(x=float(p[0]), y=float(p[1]), z=float(p[2]) if len(p) > 2 else z)


def quaternion_ned(roll: float, pitch: float, yaw: float) -> m.Quaternion:
    """The body's attitude in NED from its 3-2-1 Euler angles (ATTITUDE's), as a quaternion."""
    cr, sr = math.cos(roll / 2), math.sin(roll / 2)
    cp, sp = math.cos(pitch / 2), math.sin(pitch / 2)
    cy, sy = math.cos(yaw / 2), math.sin(yaw / 2)
    return m.Quaternion(
        w=cr * cp * cy + sr * sp * sy,
        x=sr * cp * cy - cr * sp * sy,
        y=cr * sp * cy + sr * cp * sy,
        z=cr * cp * sy - sr * sp * cy,
    )


def pose(t_s: float, position: Vec, orientation: m.Quaternion) -> m.PoseInFrame:
    """The vehicle (or a setpoint) in the local NED frame."""
    return m.PoseInFrame(
        timestamp=timestamp(t_s),
        frame_id=LOCAL_FRAME,
        pose=m.Pose(
            position=m.Vector3(x=float(position[0]), y=float(position[1]), z=float(position[2])),
            orientation=orientation,
        ),
    )


def transforms(
    t_s: float, position: Vec | None, orientation: m.Quaternion, with_display: bool
) -> m.FrameTransforms:
    """With ``with_display`` ``map`` -> ``local_ned`` (fixed, so sent only now and then); with
    a position, ``local_ned`` -> ``body_frd``."""
    ts = timestamp(t_s)
    items = []
    if with_display:
        items.append(
            m.FrameTransform(
                timestamp=ts,
                parent_frame_id=DISPLAY_FRAME,
                child_frame_id=LOCAL_FRAME,
                translation=m.Vector3(x=0.0, y=0.0, z=0.0),
                rotation=NED_IN_ENU,
            )
        )
    if position is not None:
        items.append(
            m.FrameTransform(
                timestamp=ts,
                parent_frame_id=LOCAL_FRAME,
                child_frame_id=BODY_FRAME,
                translation=m.Vector3(
                    x=float(position[0]), y=float(position[1]), z=float(position[2])
                ),
                rotation=orientation,
            )
        )
    return m.FrameTransforms(transforms=items)


def _identity() -> m.Pose:
    return m.Pose(
        position=m.Vector3(x=0.0, y=0.0, z=0.0), orientation=m.Quaternion(x=0, y=0, z=0, w=1)
    )


def _at(x: float, y: float, z: float) -> m.Pose:
    return m.Pose(position=m.Vector3(x=x, y=y, z=z), orientation=m.Quaternion(x=0, y=0, z=0, w=1))


def _entity(
    t_s: float, ident: str, kind: str, primitive: Primitive, source: str
) -> m.SceneEntity | None:
    """One primitive as a scene entity (a cloud is the point cloud's, not an entity)."""
    pts = primitive.points
    radius = float(primitive.radius)
    flat = pts.shape[1] == 2
    meta = [
        m.KeyValuePair(key="kind", value=kind),
        m.KeyValuePair(key="source", value=source),
        m.KeyValuePair(key="radius_m", value=repr(radius)),
        m.KeyValuePair(key="dim", value=str(pts.shape[1])),
    ]

    def entity(
        spheres: list[m.SpherePrimitive] | None = None,
        cylinders: list[m.CylinderPrimitive] | None = None,
        lines: list[m.LinePrimitive] | None = None,
    ) -> m.SceneEntity:
        return m.SceneEntity(
            timestamp=timestamp(t_s),
            frame_id=LOCAL_FRAME,
            id=ident,
            metadata=meta,
            spheres=spheres,
            cylinders=cylinders,
            lines=lines,
        )

    color = _color(OBSTACLE_RGBA)
    if kind in ("sphere", "point") and flat:
        diameter = max(2.0 * radius, MIN_LINE_M)
        cylinder = m.CylinderPrimitive(
            pose=_at(float(pts[0, 0]), float(pts[0, 1]), -COLUMN_HEIGHT_M / 2),
            size=m.Vector3(x=diameter, y=diameter, z=COLUMN_HEIGHT_M),
            bottom_scale=1.0,
            top_scale=1.0,
            color=color,
        )
        return entity(cylinders=[cylinder])
    if kind in ("sphere", "point"):
        diameter = max(2.0 * radius, MIN_LINE_M)
        sphere = m.SpherePrimitive(
            pose=_at(float(pts[0, 0]), float(pts[0, 1]), float(pts[0, 2])),
            size=m.Vector3(x=diameter, y=diameter, z=diameter),
            color=color,
        )
        return entity(spheres=[sphere])
    if kind in ("segment", "polyline", "polygon"):
        line_type = (
            m.LinePrimitiveLineType.LineLoop
            if kind == "polygon"
            else (m.LinePrimitiveLineType.LineStrip)
        )
        thickness = max(2.0 * radius, MIN_LINE_M)
        if flat:
            # a wall spanning every altitude: its line on the ground and at the column's top
            lines = [
                m.LinePrimitive(
                    type=line_type,
                    pose=_identity(),
                    thickness=thickness,
                    points=[_point(p, z) for p in pts],
                    color=color,
                )
                for z in (0.0, -COLUMN_HEIGHT_M)
            ]
        else:
            lines = [
                m.LinePrimitive(
                    type=line_type,
                    pose=_identity(),
                    thickness=thickness,
                    points=[_point(p) for p in pts],
                    color=color,
                )
            ]
        return entity(lines=lines)
    return None


def obstacles_scene(
    t_s: float, groups: Sequence[tuple[str, Sequence[Primitive]]]
) -> tuple[m.SceneUpdate, FloatArray]:
    """The fused obstacles, (source, primitives) per source: one scene update that replaces
    every entity (all deleted, then each primitive an entity ``<source>/<i>``), and the cloud
    points (N, 3) for the point cloud (2-D points on the ground)."""
    entities = []
    clouds: list[FloatArray] = []
    for source, primitives in groups:
        for i, primitive in enumerate(primitives):
            kind = str(primitive.kind)
            if kind == "cloud":
                pts = primitive.points
                if pts.shape[1] == 2:
                    pts = np.column_stack([pts, np.zeros(len(pts))])
                clouds.append(pts)
                continue
            entity = _entity(t_s, f"{source}/{i}", kind, primitive, source)
            if entity is not None:
                entities.append(entity)
    update = m.SceneUpdate(
        deletions=[
            m.SceneEntityDeletion(timestamp=timestamp(t_s), type=m.SceneEntityDeletionType.All)
        ],
        entities=entities,
    )
    points = np.concatenate(clouds) if clouds else np.zeros((0, 3))
    return update, points


def point_cloud(t_s: float, points: FloatArray) -> m.PointCloud:
    """(N, 3) points in the local NED frame as little-endian float32 x, y, z."""
    data = np.ascontiguousarray(points, dtype="<f4").tobytes()
    f32 = m.PackedElementFieldNumericType.Float32
    return m.PointCloud(
        timestamp=timestamp(t_s),
        frame_id=LOCAL_FRAME,
        pose=_identity(),
        point_stride=12,
        fields=[
            m.PackedElementField(name="x", offset=0, type=f32),
            m.PackedElementField(name="y", offset=4, type=f32),
            m.PackedElementField(name="z", offset=8, type=f32),
        ],
        data=data,
    )


def route_scene(t_s: float, points: FloatArray | None, z_m: float) -> m.SceneUpdate:
    """The global route as a line strip (2-D corners drawn at the flight's altitude ``z_m``);
    None: the route is deleted."""
    deletion = m.SceneEntityDeletion(
        timestamp=timestamp(t_s), type=m.SceneEntityDeletionType.MatchingId, id="route"
    )
    if points is None:
        return m.SceneUpdate(deletions=[deletion])
    line = m.LinePrimitive(
        type=m.LinePrimitiveLineType.LineStrip,
        pose=_identity(),
        thickness=0.1,
        points=[_point(p, z_m) for p in points],
        color=_color(ROUTE_RGBA),
    )
    entity = m.SceneEntity(timestamp=timestamp(t_s), frame_id=LOCAL_FRAME, id="route", lines=[line])
    return m.SceneUpdate(deletions=[deletion], entities=[entity])


def _arrow(
    origin: Vec, vector: FloatArray, rgba: tuple[float, float, float, float]
) -> m.ArrowPrimitive | None:
    """An arrow from ``origin`` along ``vector`` (NED), its length the vector's norm."""
    vx, vy = float(vector[0]), float(vector[1])
    vz = float(vector[2]) if len(vector) > 2 else 0.0
    length = math.sqrt(vx * vx + vy * vy + vz * vz)
    if not math.isfinite(length) or length < FIELD_ARROW_MIN:
        return None
    # an arrow points along its pose's +x: the shortest rotation taking x to v is the
    # quaternion (x . h, x cross h) = (h_x, 0, -h_z, h_y), h the direction of x + v (the
    # half-way vector); only for v straight back is x + v zero, and then a half turn about z
    ux, uy, uz = vx / length, vy / length, vz / length
    length = min(length, FIELD_ARROW_MAX_M)
    n = math.sqrt((1.0 + ux) ** 2 + uy * uy + uz * uz)
    if n < 1e-12:
        q = m.Quaternion(x=0.0, y=0.0, z=1.0, w=0.0)
    else:
        q = m.Quaternion(x=0.0, y=-uz / n, z=uy / n, w=(1.0 + ux) / n)
    z = float(origin[2]) if len(origin) > 2 else 0.0
    return m.ArrowPrimitive(
        pose=m.Pose(position=m.Vector3(x=float(origin[0]), y=float(origin[1]), z=z), orientation=q),
        shaft_length=length * 0.8,
        shaft_diameter=0.05,
        head_length=length * 0.2,
        head_diameter=0.15,
        color=_color(rgba),
    )


def field_scene(
    t_s: float, position: Vec, attraction: FloatArray, repulsion: FloatArray
) -> m.SceneUpdate:
    """The planner's attraction (green) and repulsion (red) at the vehicle, as arrows from it."""
    arrows = [
        a
        for a in (
            _arrow(position, attraction, ATTRACTION_RGBA),
            _arrow(position, repulsion, REPULSION_RGBA),
        )
        if a is not None
    ]
    deletion = m.SceneEntityDeletion(
        timestamp=timestamp(t_s), type=m.SceneEntityDeletionType.MatchingId, id="field"
    )
    entity = m.SceneEntity(
        timestamp=timestamp(t_s), frame_id=LOCAL_FRAME, id="field", arrows=arrows
    )
    return m.SceneUpdate(deletions=[deletion], entities=[entity])
