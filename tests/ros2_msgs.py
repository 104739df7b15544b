"""ROS 2 messages for the tests, serialized by rosbags (its Jazzy typestore): an encoder that is
not ours, so that the decoder is checked against someone else's reading of the CDR rules."""

from __future__ import annotations

import math
from typing import Any

import numpy as np
from rosbags.typesys import Stores, get_typestore

STORE = get_typestore(Stores.ROS2_JAZZY)
T = STORE.types


def header(stamp: float, frame_id: str) -> Any:
    sec = math.floor(stamp)
    time = T["builtin_interfaces/msg/Time"](
        sec=sec, nanosec=min(round((stamp - sec) * 1e9), 999_999_999)
    )
    return T["std_msgs/msg/Header"](stamp=time, frame_id=frame_id)


def cdr(msg: Any, little: bool = True) -> bytes:
    return bytes(STORE.serialize_cdr(msg, msg.__msgtype__, little_endian=little))


def laser_scan(
    ranges: np.ndarray, stamp: float, angle_min: float = -math.pi, frame_id: str = "laser"
) -> bytes:
    """A full-circle scan: beam i at angle_min + i * 2 pi / len(ranges)."""
    n = len(ranges)
    inc = 2.0 * math.pi / n
    return cdr(
        T["sensor_msgs/msg/LaserScan"](
            header=header(stamp, frame_id),
            angle_min=angle_min,
            angle_max=angle_min + inc * (n - 1),
            angle_increment=inc,
            time_increment=0.0,
            scan_time=0.025,
            range_min=0.1,
            range_max=30.0,
            ranges=np.asarray(ranges, dtype=np.float32),
            intensities=np.zeros(n, dtype=np.float32),
        )
    )


def point_cloud2(points: np.ndarray, stamp: float, frame_id: str = "map") -> bytes:
    """An unorganized cloud of float32 x, y, z and an intensity, 16 bytes a point."""
    pts = np.asarray(points, dtype=np.float64).reshape(-1, 3)
    n = pts.shape[0]
    data = np.zeros((n, 4), dtype="<f4")
    data[:, :3] = pts
    fields = [
        T["sensor_msgs/msg/PointField"](name=name, offset=4 * i, datatype=7, count=1)
        for i, name in enumerate(("x", "y", "z", "intensity"))
    ]
    return cdr(
        T["sensor_msgs/msg/PointCloud2"](
            header=header(stamp, frame_id),
            height=1,
            width=n,
            fields=fields,
            is_bigendian=False,
            point_step=16,
            row_step=16 * n,
            data=data.view(np.uint8).reshape(-1),
            is_dense=True,
        )
    )


def key(domain_id: int, topic: str, typename: str) -> str:
    """The rmw_zenoh data key: <domain>/<topic without leading slash>/<DDS type>/<RIHS01 hash>."""
    package, kind, name = typename.split("/")
    dds = f"{package}::{kind}::dds_::{name}_"
    return f"{domain_id}/{topic.lstrip('/')}/{dds}/{STORE.hash_rihs01(typename)}"


def camera_info(
    width: int, height: int, fx: float, fy: float, cx: float, cy: float, stamp: float = 0.0
) -> bytes:
    k = np.array([fx, 0.0, cx, 0.0, fy, cy, 0.0, 0.0, 1.0])
    p = np.array([fx, 0.0, cx, 0.0, 0.0, fy, cy, 0.0, 0.0, 0.0, 1.0, 0.0])
    return cdr(
        T["sensor_msgs/msg/CameraInfo"](
            header=header(stamp, "camera_optical"),
            height=height,
            width=width,
            distortion_model="plumb_bob",
            d=np.zeros(5),
            k=k,
            r=np.eye(3).reshape(-1),
            p=p,
            binning_x=0,
            binning_y=0,
            roi=T["sensor_msgs/msg/RegionOfInterest"](
                x_offset=0, y_offset=0, height=0, width=0, do_rectify=False
            ),
        )
    )


def depth_image(
    depth: np.ndarray, stamp: float, encoding: str = "32FC1", little: bool = True, pad: int = 0
) -> bytes:
    """A depth image: ``depth`` in metres (32FC1) or millimetres (16UC1), rows padded by
    ``pad`` bytes."""
    height, width = depth.shape
    dtype = np.dtype(("<" if little else ">") + ("f4" if encoding == "32FC1" else "u2"))
    rows = depth.astype(dtype).view(np.uint8).reshape(height, -1)
    data = np.hstack((rows, np.zeros((height, pad), dtype=np.uint8)))
    return cdr(
        T["sensor_msgs/msg/Image"](
            header=header(stamp, "camera_optical"),
            height=height,
            width=width,
            encoding=encoding,
            is_bigendian=not little,
            step=data.shape[1],
            data=data.reshape(-1),
        )
    )
