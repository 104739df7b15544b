"""ROS 2 sensor messages (CDR, as rmw_zenoh carries them) -> one local NED cloud a message: the
stamp rules of every report, the mount and the vehicle's full attitude at the stamp for a
``sensor`` topic (ENU -> NED for ``map_enu``), the entry's crop box and minimum height, the voxel
thinning and the memory of narrow sensors. Owns each source's mount, camera intrinsics and
memory.

Pure: the decoding is `codec.ros2`'s, the frames `frames`', the poses the fusion's
`PoseHistory`; the report it makes is accepted (or the error counted) by `fusion.core`, which
is the only importer. Must not import the links or the fusion's core.
"""

from __future__ import annotations

import math

import numpy as np

from apf_companion import frames
from apf_companion.codec import ros2
from apf_companion.codec.reports import ObstacleReport, ReportLimits
from apf_companion.config import Ros2TopicConfig
from apf_companion.errors import ReportError
from apf_companion.fusion.poses import PoseHistory
from apf_companion.geometry import Primitive
from apf_companion.memory import SensorMemory

# ROS 2 sensor returns are thinned to one a voxel of this size (local NED, m) before they are
# indexed: a 3-D lidar's 30,000 points a scan lie centimetres apart near the vehicle, and the
# index's clustering costs per point while the field it builds does not depend on the sampling
# density (DESIGN.md, ObstacleSet.build). A kept point is a real return, never moved; the points
# dropped lie within one voxel diagonal (0.17 m) of one that is kept, on the same surface.
ROS2_VOXEL_M = 0.1
# A depth image is deprojected at one pixel in ceil(width / DEPTH_COLUMNS) each way (640 x 480:
# one in 8, 80 x 60 points) before the voxel thinning: neighbouring pixels of a VGA camera lie
# millimetres apart at a few metres, far below the index's resolution.
DEPTH_COLUMNS = 80


class Ros2Returns:
    """The ROS 2 topics' returns: per source its mount (cached), CameraInfo and memory."""

    def __init__(self, limits: ReportLimits) -> None:
        self.limits = limits
        self._mounts: dict[str, tuple[np.ndarray, np.ndarray]] = {}  # source -> (R, t)
        self._cameras: dict[str, ros2.CameraModel] = {}  # depth source -> its CameraInfo
        self._memories: dict[str, SensorMemory] = {}  # sources with a memory_s

    def camera_info(self, entry: Ros2TopicConfig, payload: bytes) -> None:
        """Keep the intrinsics of ``entry``'s camera for its images (ReportError if malformed:
        the last good one stays)."""
        self._cameras[entry.source] = ros2.decode_camera_info(payload)

    def report(
        self,
        entry: Ros2TopicConfig,
        payload: bytes,
        now: float,
        ttl_s: float,
        poses: PoseHistory,
    ) -> ObstacleReport:
        """Decode a message of ``entry``'s topic and place its points in local NED: a local
        report of one cloud (none: no return). ReportError for anything wrong, whole.

        A ``sensor`` topic is placed with its mount and the vehicle's full attitude and position
        at the message's stamp; a ``map_enu`` one is turned from ENU into NED. The stamp is
        ``header.stamp`` (unix time), held to the rules of every report: further ahead than
        ``feeds.max_future_s`` or older than the source's ttl is rejected (a sender on simulated
        time: ``stamp: receipt`` takes the time of arrival instead)."""
        limits = self.limits
        if len(payload) > limits.max_payload_bytes:
            raise ReportError(
                "payload", f"{len(payload)} bytes, more than {limits.max_payload_bytes}"
            )
        if entry.type == ros2.IMAGE:
            camera, stride = self._camera(entry)
            message = ros2.decode_depth_image(payload, camera, stride, limits.max_points)
        else:
            message = ros2.decode(entry.type, payload, limits.max_points)
        stamp = self._stamp(entry, message.stamp, now, ttl_s)
        points = self._place(entry, message, stamp, poses)
        if points.shape[0] and float(np.abs(points).max()) > limits.max_coordinate_m:
            raise ReportError(
                "points", f"a point lies beyond +-{limits.max_coordinate_m:g} m of the origin"
            )
        cloud = (Primitive("cloud", points, 0.0),) if points.shape[0] else ()
        return ObstacleReport("local_ned", stamp, None, cloud)

    def reach(
        self,
        entry: Ros2TopicConfig,
        payload: bytes,
        now: float,
        ttl_s: float,
        poses: PoseHistory,
        position: np.ndarray,
        extent_m: float,
    ) -> float:
        """A distance from ``position`` (local NED, x, y, z) within which `report` would place
        no point of this message: the nearest return's range (a depth image's: its least
        depth) less how far the sensor was from ``position`` at the stamp (every placed point
        is a return, that far from the sensor or farther; the crop box, the minimum height and
        the thinning only drop points). inf: no return.

        -inf when it cannot tell without placing the points, or when `report` would raise or a
        point could lie beyond ``extent_m`` of the local origin on an axis (the caller's own
        limit), so that the caller decodes such a message at once and its error is counted:
        only a LaserScan or a depth Image of a ``sensor`` topic without a memory is told (a
        memory keeps older points; a ``map_enu`` scan has no sensor position; a cloud's points
        are its payload)."""
        limits = self.limits
        if (
            not entry.reach_readable
            or position.shape != (3,)
            or len(payload) > limits.max_payload_bytes
        ):
            return -math.inf
        try:
            if entry.type == ros2.IMAGE:
                camera, stride = self._camera(entry)
                read = ros2.depth_image_reach(payload, camera, stride, limits.max_points)
            else:
                read = ros2.laser_scan_reach(payload, limits.max_points)
            if read is None:
                return -math.inf
            header_stamp, nearest, farthest = read
            stamp = self._stamp(entry, header_stamp, now, ttl_s)
            where, yaw, roll, pitch = poses.at(stamp, f"{entry.topic} message")
        except ReportError:
            return -math.inf
        if math.isinf(nearest):
            return nearest  # no return: an empty report, nothing placed
        # the sensor's origin, in Python floats (numpy's calls on 3-vectors cost more)
        tx, ty, tz = self._mount(entry)[1].tolist()
        wx, wy, wz = where.tolist()
        a, b, c = frames.rpy_rows(roll, pitch, yaw)
        sensor = (
            wx + a[0] * tx + a[1] * ty + a[2] * tz,
            wy + b[0] * tx + b[1] * ty + b[2] * tz,
            wz + c[0] * tx + c[1] * ty + c[2] * tz,
        )
        # every coordinate of a point lies within its distance from the sensor of the sensor's
        if max(map(abs, sensor)) + farthest > min(extent_m, limits.max_coordinate_m):
            return -math.inf
        return nearest - math.dist(sensor, position.tolist())

    def _stamp(self, entry: Ros2TopicConfig, stamp: float, now: float, ttl_s: float) -> float:
        """The message's stamp as every report's is held (``stamp: receipt``: ``now``)."""
        limits = self.limits
        if entry.stamp == "receipt":
            stamp = now
        if stamp > now + limits.max_future_s:
            raise ReportError(
                "header.stamp",
                f"{stamp - now:.3f} s in the future (limit {limits.max_future_s} s): clocks apart?",
            )
        if stamp + ttl_s <= now:
            raise ReportError(
                "header.stamp",
                f"stale: {now - stamp:.3f} s old, beyond its ttl of {ttl_s:g} s (a sender on "
                "simulated time? then set stamp: receipt)",
            )
        return stamp

    def _camera(self, entry: Ros2TopicConfig) -> tuple[ros2.CameraModel, int]:
        """A depth entry's camera (its last CameraInfo) and the pixel stride its images are
        read at; ReportError before the first CameraInfo."""
        camera = self._cameras.get(entry.source)
        if camera is None:
            raise ReportError("camera_info", f"no CameraInfo on {entry.camera_info} yet: K unknown")
        return camera, max(1, math.ceil(camera.width / DEPTH_COLUMNS))

    def _mount(self, entry: Ros2TopicConfig) -> tuple[np.ndarray, np.ndarray]:
        """The entry's mount (R, t): sensor frame -> body FRD, made once a source."""
        mount = self._mounts.get(entry.source)
        if mount is None:
            mount = frames.mount_to_frd(entry.mount.xyz, entry.mount.rpy_deg)
            self._mounts[entry.source] = mount
        return mount

    def _place(
        self,
        entry: Ros2TopicConfig,
        message: ros2.SensorPoints,
        stamp: float,
        poses: PoseHistory,
    ) -> np.ndarray:
        """The entry's points in local NED, without those its crop box and minimum height
        ignore, and with what its memory still holds."""
        if entry.frame == "map_enu":
            return _thin(_above(entry, frames.enu_to_ned(message.points)), ROS2_VOXEL_M)
        mount = self._mount(entry)
        position, yaw, roll, pitch = poses.at(stamp, f"{entry.topic} message")
        body = frames.apply(message.points, *mount)
        if entry.crop_box is not None:
            flu = body @ frames.FLU_TO_FRD  # FRD -> FLU (the matrix is its own inverse)
            low, high = (np.asarray(c) for c in entry.crop_box)
            body = body[~((flu >= low) & (flu <= high)).all(axis=1)]
        placed = _above(entry, frames.frd_to_ned(body, position, roll, pitch, yaw))
        placed = _thin(placed, ROS2_VOXEL_M)
        if entry.memory_s is None:
            return placed
        memory = self._memories.get(entry.source)
        if memory is None:
            memory = SensorMemory(entry.memory_s, self.limits.max_points)
            self._memories[entry.source] = memory
        attitude = frames.rpy_matrix(roll, pitch, yaw)
        rotation = attitude @ mount[0]  # the sensor's frame -> local NED
        origin = position + attitude @ mount[1]
        remembered = memory.update(placed, stamp, message.view, rotation, origin)
        return _thin(remembered, ROS2_VOXEL_M)


def _above(entry: Ros2TopicConfig, points: np.ndarray) -> np.ndarray:
    """``points`` without those below the entry's minimum height (the ground)."""
    if entry.min_height_m is None:
        return points
    return points[-points[:, 2] >= entry.min_height_m]


def _thin(points: np.ndarray, voxel_m: float) -> np.ndarray:
    """The first point of ``points`` in each voxel of size ``voxel_m``, in their order."""
    n = points.shape[0]
    if n < 2:
        return points
    cells = np.floor(points / voxel_m).astype(np.int64)
    lows = [int(cells[:, k].min()) for k in range(3)]  # a column at a time: ten times faster
    spans = [int(cells[:, k].max()) - lows[k] + 1 for k in range(3)]  # Python ints: no wrap
    index_bits = (n - 1).bit_length()
    if (spans[0] * spans[1] * spans[2] - 1).bit_length() + index_bits > 63:
        _, first = np.unique(cells, axis=0, return_index=True)
    else:
        # One integer a voxel (exact), with the point's index in its low bits: one plain sort
        # (several times cheaper than np.unique's stable argsort) puts each voxel's points
        # together, its first point at the head.
        key = (cells[:, 0] - lows[0]) * spans[1] + (cells[:, 1] - lows[1])
        key *= spans[2]
        key += cells[:, 2] - lows[2]
        key <<= index_bits
        key |= np.arange(n)
        key.sort()
        voxel = key >> index_bits
        head = np.empty(n, dtype=bool)
        head[0] = True
        np.not_equal(voxel[1:], voxel[:-1], out=head[1:])
        first = key[head] & ((1 << index_bits) - 1)
    if first.shape[0] == n:
        return points
    first.sort()
    return points[first]
