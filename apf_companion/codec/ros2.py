"""ROS 2 sensor messages as rmw_zenoh carries them: CDR bytes -> points in the sensor's frame. Pure.

A payload is a CDR stream (OMG DDS-XTypes 1.3, section 7.4, "XCDR1", which ROS 2's rmw layers
write): a 4-byte encapsulation header (``00 00``: big-endian, ``00 01``: little-endian, then two
option bytes), then the message's fields in declaration order, each primitive aligned to its own
size counted from the end of the header; a string is a uint32 length (its NUL included) then its
bytes; a sequence a uint32 count then its elements. The layouts read here are the
``sensor_msgs`` messages of ROS 2 (Humble to Rolling): ``LaserScan``, ``PointCloud2`` and
``Range`` (Jazzy added ``float32 variance`` at its end: read if present).

Decoding uses numpy views of the fixed layouts: the few scalar fields are read with
``struct``, the arrays (ranges, point data) are ``np.frombuffer`` views converted once. A
general CDR library (rosbags) was measured against it (benchmarks/ros2_feeds.py, README "ROS
2"): it builds a Python object per message and per PointField and still leaves the point fields
to be cut out of ``data``, for no gain in exactness on these three layouts, and it would be a
runtime dependency. rosbags stays the independent encoder the tests check this decoder against.

Readings follow REP-117: ``+Inf`` is no return (nothing within range: not an obstacle), ``-Inf``
an object closer than the minimum range (an obstacle at ``range_min``: never dropped), ``NaN``
an invalid reading (dropped), a finite reading outside ``[range_min, range_max]`` dropped.

Every malformed message is rejected whole with a `ReportError` naming the field.
"""

from __future__ import annotations

import math
import struct
from dataclasses import dataclass

import numpy as np

from apf_companion.errors import ReportError

LASER_SCAN = "sensor_msgs/msg/LaserScan"
POINT_CLOUD2 = "sensor_msgs/msg/PointCloud2"
RANGE = "sensor_msgs/msg/Range"
TYPES = (LASER_SCAN, POINT_CLOUD2, RANGE)

# sensor_msgs/msg/PointField datatypes and their sizes in bytes
_FLOAT32, _FLOAT64 = 7, 8
_FIELD_SIZES = {1: 1, 2: 1, 3: 2, 4: 2, 5: 4, 6: 4, 7: 4, 8: 8}
# A Range is drawn as arcs across its field of view, a point every this many radians at most.
RANGE_ARC_STEP_RAD = math.radians(2.0)
# Padding a writer may leave after the last field (alignment of a following message).
_MAX_TRAILING = 7


@dataclass(frozen=True, eq=False)
class SensorPoints:
    """One decoded message: ``header.stamp`` (s since the sender's epoch), ``header.frame_id``,
    and its obstacle points (N, 3) float64 in that frame (ROS: x forward, y left, z up for a
    scanner; whatever the frame is for a cloud)."""

    stamp: float
    frame_id: str
    points: np.ndarray
    # where the sensor saw free space (a scan or a depth image; None: not known), for memory
    view: ScanView | DepthView | None = None


@dataclass(frozen=True, eq=False)
class ScanView:
    """A scan's free space: beam i (at angle_min + i * angle_increment in the x-y plane) saw
    nothing nearer than ``free[i]`` m (its return, range_max for no return, 0 if invalid)."""

    angle_min: float
    angle_increment: float
    free: np.ndarray


@dataclass(frozen=True, eq=False)
class DepthView:
    """A depth image's free space, on the pixels read (one in ``stride``): nothing nearer than
    ``free[row, col]`` m of depth (its reading, inf for too far, 0 for no reading)."""

    camera: CameraModel
    stride: int
    free: np.ndarray


class _Cdr:
    """A cursor over one CDR stream; every read checks the bounds and names its field."""

    def __init__(self, payload: bytes, kind: str) -> None:
        self.buf = memoryview(payload)
        if len(payload) < 4:
            raise ReportError("cdr", f"{len(payload)} bytes: no CDR encapsulation header")
        scheme = bytes(payload[:2])
        if scheme == b"\x00\x01":
            self.order = "<"
        elif scheme == b"\x00\x00":
            self.order = ">"
        else:
            raise ReportError(
                "cdr", f"encapsulation {scheme.hex()} is not plain CDR (0000 big, 0001 little)"
            )
        self.kind = kind
        self.pos = 4

    def _take(self, size: int, align: int, field: str) -> int:
        rel = self.pos - 4
        start = self.pos + (-rel % align)
        end = start + size
        if end > len(self.buf):
            raise ReportError(
                field, f"truncated {self.kind}: needs {end} bytes, has {len(self.buf)}"
            )
        self.pos = end
        return start

    def scalar(self, code: str, field: str) -> float:
        size = struct.calcsize(code)
        start = self._take(size, size, field)
        return struct.unpack_from(self.order + code, self.buf, start)[0]

    def scalars(self, code: str, count: int, field: str) -> tuple[float, ...]:
        """``count`` consecutive values of one type, read at once."""
        size = struct.calcsize(code)
        start = self._take(size * count, size, field)
        return struct.unpack_from(f"{self.order}{count}{code}", self.buf, start)

    def uint(self, code: str, field: str) -> int:
        return int(self.scalar(code, field))

    def string(self, field: str) -> str:
        length = self.uint("I", f"{field}.length")
        if length == 0:
            return ""  # some writers send an empty string as a bare zero length
        start = self._take(length, 1, field)
        raw = bytes(self.buf[start : start + length])
        if raw[-1] != 0:
            raise ReportError(field, "string is not NUL-terminated")
        try:
            return raw[:-1].decode("utf-8")
        except UnicodeDecodeError:
            raise ReportError(field, "string is not UTF-8") from None

    def array(self, dtype: str, size: int, field: str, count: int | None = None) -> np.ndarray:
        """A sequence (count read first) or, with ``count``, a fixed array: a view, not a copy."""
        if count is None:
            count = self.uint("I", f"{field}.length")
        start = self._take(count * size, size if count else 1, field)
        return np.frombuffer(self.buf, dtype=self.order + dtype, count=count, offset=start)

    def octets(self, field: str) -> tuple[int, int]:
        """A uint8 sequence: (offset, length) in the buffer."""
        count = self.uint("I", f"{field}.length")
        start = self._take(count, 1, field)
        return start, count

    def end(self) -> None:
        extra = len(self.buf) - self.pos
        if extra > _MAX_TRAILING:
            raise ReportError("cdr", f"{extra} bytes after the end of the {self.kind}")

    def header(self) -> tuple[float, str]:
        sec = self.uint("i", "header.stamp.sec")
        nanosec = self.uint("I", "header.stamp.nanosec")
        if nanosec >= 1_000_000_000:
            raise ReportError("header.stamp.nanosec", f"must be < 1e9, got {nanosec}")
        return sec + nanosec * 1e-9, self.string("header.frame_id")


def decode(kind: str, payload: bytes, max_points: int) -> SensorPoints:
    """Decode a ``kind`` message (one of `TYPES`) to its obstacle points; at most ``max_points``."""
    if kind == LASER_SCAN:
        return decode_laser_scan(payload, max_points)
    if kind == POINT_CLOUD2:
        return decode_point_cloud2(payload, max_points)
    if kind == RANGE:
        return decode_range(payload, max_points)
    raise ReportError("type", f"unknown ROS 2 type {kind!r} (one of {', '.join(TYPES)})")


def _limits(low: float, high: float, what: str) -> None:
    if not (math.isfinite(low) and math.isfinite(high)) or low < 0.0 or high < low:
        raise ReportError(what, f"limits [{low:g}, {high:g}] are not 0 <= min <= max, finite")


def _float64(values: np.ndarray) -> np.ndarray:
    """float32 readings as float64; a signalling NaN (numpy warns on its cast) is a NaN, an
    invalid reading, like any other."""
    with np.errstate(invalid="ignore"):
        return values.astype(np.float64)


def _rep117(r: np.ndarray, low: float, high: float) -> np.ndarray:
    """REP-117 readings (float64) -> the distances that are obstacles (NaN where none)."""
    out = np.where((r >= low) & (r <= high), r, np.nan)  # NaN, +Inf and out of range: none
    return np.where(np.isneginf(r), low, out)  # -Inf: an object inside range_min


def decode_laser_scan(payload: bytes, max_points: int) -> SensorPoints:
    """sensor_msgs/msg/LaserScan: ray i at angle_min + i * angle_increment about z (counter-
    clockwise seen from above, 0 along x), in the scanner's x-y plane."""
    stamp, frame_id, a_min, a_inc, high, raw, dist = _laser_scan(payload, max_points)
    keep = ~np.isnan(dist)
    angles = a_min + a_inc * np.arange(raw.shape[0], dtype=np.float64)[keep]
    d = dist[keep]
    points = np.column_stack((d * np.cos(angles), d * np.sin(angles), np.zeros_like(d)))
    free = np.where(np.isposinf(raw), high, np.nan_to_num(dist, nan=0.0))
    return SensorPoints(stamp, frame_id, points, ScanView(a_min, a_inc, free))


def laser_scan_reach(payload: bytes, max_points: int) -> tuple[float, float, float] | None:
    """A LaserScan's ``header.stamp`` and the distances of its nearest and its farthest return
    from the scanner (inf and 0: no return), read without making a point: how near and how far
    `decode_laser_scan`'s points can be, for a look at every scan as it arrives
    (`fusion.ros2.Ros2Returns.reach`). None where `decode_laser_scan` would raise (call it for
    the error): its rules, checked here in one pass over the fixed layout, which costs about
    half of `_Cdr`'s field-by-field reads (18 against 32 us in a loop; the decode: 80 us)."""
    size = len(payload)
    if size < 16 or payload[0] != 0 or payload[1] > 1:
        return None
    order = "<" if payload[1] == 1 else ">"
    sec, nanosec, length = struct.unpack_from(order + "iII", payload, 4)
    pos = 16 + length
    if nanosec >= 1_000_000_000 or pos > size:
        return None
    if length:
        if payload[pos - 1] != 0:
            return None
        try:
            payload[16 : pos - 1].decode("utf-8")
        except UnicodeDecodeError:
            return None
    pos += -(pos - 4) % 4  # the float32 fields align to 4 (counted after the header)
    if pos + 32 > size:
        return None
    a_min, _, a_inc, _, _, low, high, count = struct.unpack_from(order + "7fI", payload, pos)
    first = pos + 32
    after = first + 4 * count
    if after + 4 > size:
        return None
    (intensities,) = struct.unpack_from(order + "I", payload, after)
    end = after + 4 + 4 * intensities
    if (
        end > size
        or size - end > _MAX_TRAILING
        or not (math.isfinite(a_min) and math.isfinite(a_inc))
        or not (math.isfinite(low) and math.isfinite(high))
        or low < 0.0
        or high < low
        or count > max_points
    ):
        return None
    stamp = sec + nanosec * 1e-9
    ranges = np.frombuffer(payload, dtype=order + "f4", count=count, offset=first)
    # REP-117 as `_rep117`: a return is a reading in [range_min, range_max], or -Inf (at
    # range_min); NaN, +Inf and the rest are none
    inside = ranges[(ranges >= low) & (ranges <= high)]
    nearest, farthest = math.inf, 0.0
    if inside.shape[0]:
        nearest, farthest = float(inside.min()), float(inside.max())
    if bool((ranges == -math.inf).any()):
        nearest, farthest = min(nearest, low), max(farthest, low)
    return stamp, nearest, farthest


def _laser_scan(
    payload: bytes, max_points: int
) -> tuple[float, str, float, float, float, np.ndarray, np.ndarray]:
    """A LaserScan read and checked whole: stamp, frame_id, angle_min, angle_increment,
    range_max, the raw ranges (float64) and their distances (`_rep117`)."""
    c = _Cdr(payload, "LaserScan")
    stamp, frame_id = c.header()
    # angle_min, angle_max, angle_increment, time_increment, scan_time, range_min, range_max
    a_min, _a_max, a_inc, _t_inc, _scan, low, high = c.scalars("f", 7, "angle_min")
    ranges = c.array("f4", 4, "ranges")
    c.array("f4", 4, "intensities")
    c.end()
    if not (math.isfinite(a_min) and math.isfinite(a_inc)):
        raise ReportError("angle_min", f"angles must be finite, got {a_min:g} + i * {a_inc:g}")
    _limits(low, high, "range_min")
    if ranges.shape[0] > max_points:
        raise ReportError("ranges", f"{ranges.shape[0]} readings, more than {max_points}")
    raw = _float64(ranges)
    return stamp, frame_id, a_min, a_inc, high, raw, _rep117(raw, low, high)


def decode_range(payload: bytes, max_points: int) -> SensorPoints:
    """sensor_msgs/msg/Range: an obstacle at ``range`` along x anywhere in the cone of
    ``field_of_view``, drawn as two arcs of its cap (in the x-y and the x-z plane)."""
    c = _Cdr(payload, "Range")
    stamp, frame_id = c.header()
    radiation = c.uint("B", "radiation_type")
    fov = c.scalar("f", "field_of_view")
    low, high = c.scalar("f", "min_range"), c.scalar("f", "max_range")
    reading = c.scalar("f", "range")
    if len(c.buf) - c.pos >= 4:
        c.scalar("f", "variance")  # Jazzy and later
    c.end()
    if radiation > 1:
        raise ReportError(
            "radiation_type", f"must be 0 (ULTRASOUND) or 1 (INFRARED), got {radiation}"
        )
    if not math.isfinite(fov) or not 0.0 <= fov < math.pi:
        raise ReportError("field_of_view", f"must be in [0, pi) rad, got {fov:g}")
    _limits(low, high, "min_range")
    (dist,) = _rep117(_float64(np.array([reading], dtype=np.float32)), low, high)
    if math.isnan(dist):
        return SensorPoints(stamp, frame_id, np.empty((0, 3)))
    n = max(1, math.ceil(fov / RANGE_ARC_STEP_RAD))
    n += 1 - n % 2  # odd: the axis itself is one of the points
    if 2 * n - 1 > max_points:
        raise ReportError("field_of_view", f"{2 * n - 1} arc points, more than {max_points}")
    t = np.linspace(-fov / 2.0, fov / 2.0, n)
    across = dist * np.sin(t)
    along = dist * np.cos(t)
    flat = np.zeros(n)
    horizontal = np.column_stack((along, across, flat))
    vertical = np.column_stack((along, flat, across))
    vertical = np.delete(vertical, n // 2, axis=0)  # the axis point is in both arcs
    return SensorPoints(stamp, frame_id, np.vstack((horizontal, vertical)))


def decode_point_cloud2(payload: bytes, max_points: int) -> SensorPoints:
    """sensor_msgs/msg/PointCloud2 with float32 or float64 x, y, z at any offsets, any
    point_step and row_step, either byte order; points with a NaN or infinite coordinate are
    dropped (REP-117 and is_dense=false clouds mark missing returns so)."""
    c = _Cdr(payload, "PointCloud2")
    stamp, frame_id = c.header()
    height, width = c.uint("I", "height"), c.uint("I", "width")
    nfields = c.uint("I", "fields.length")
    fields: dict[str, tuple[int, int, int]] = {}
    for i in range(nfields):
        where = f"fields[{i}]"
        name = c.string(f"{where}.name")
        offset = c.uint("I", f"{where}.offset")
        datatype = c.uint("B", f"{where}.datatype")
        count = c.uint("I", f"{where}.count")
        if name in ("x", "y", "z"):
            if name in fields:
                raise ReportError(f"{where}.name", f"field {name!r} given twice")
            fields[name] = (offset, datatype, count)
    big = c.uint("B", "is_bigendian")
    point_step, row_step = c.uint("I", "point_step"), c.uint("I", "row_step")
    data_at, data_len = c.octets("data")
    c.uint("B", "is_dense")
    c.end()
    if big > 1:
        raise ReportError("is_bigendian", f"must be 0 or 1, got {big}")
    n = height * width
    if n > max_points:
        raise ReportError("width", f"{height} x {width} points, more than {max_points}")
    if n and width * point_step > row_step:
        raise ReportError(
            "row_step", f"{row_step} is less than width x point_step = {width * point_step}"
        )
    if n and (height - 1) * row_step + width * point_step > data_len:
        need = (height - 1) * row_step + width * point_step
        raise ReportError("data", f"{data_len} bytes, the layout needs {need}")
    order = ">" if big else "<"
    points = np.empty((n, 3))
    for column, axis in enumerate(("x", "y", "z")):
        if axis not in fields:
            raise ReportError("fields", f"no {axis!r} field (has {nfields} fields)")
        offset, datatype, count = fields[axis]
        where = f"fields[{axis}]"
        if datatype not in (_FLOAT32, _FLOAT64):
            raise ReportError(
                f"{where}.datatype", f"must be FLOAT32 (7) or FLOAT64 (8), got {datatype}"
            )
        if count != 1:
            raise ReportError(f"{where}.count", f"must be 1, got {count}")
        size = _FIELD_SIZES[datatype]
        if offset + size > point_step:
            raise ReportError(
                f"{where}.offset", f"{offset} + {size} bytes do not fit point_step {point_step}"
            )
        if n == 0:
            continue
        # a strided view of the field in place (no copy), converted once into its column
        view = np.ndarray(
            (height, width),
            dtype=np.dtype(order + ("f4" if size == 4 else "f8")),
            buffer=c.buf,
            offset=data_at + offset,
            strides=(row_step, point_step),
        )
        points[:, column] = view.reshape(-1) if height == 1 else view.ravel()
    # one finite test for the three coordinates: a NaN or an infinity anywhere makes the sum
    # non-finite (float32 values cannot overflow a float64 sum; float64 ones beyond 1e307
    # would, and are dropped as though missing, far beyond any index anyway); summed a column
    # at a time, as sum(axis=1) would add them, several times faster over three columns
    total = points[:, 0] + points[:, 1]
    total += points[:, 2]
    finite = np.isfinite(total)
    if not finite.all():
        points = points[finite]
    return SensorPoints(stamp, frame_id, points)


IMAGE = "sensor_msgs/msg/Image"
CAMERA_INFO = "sensor_msgs/msg/CameraInfo"
DEPTH_ENCODINGS = ("16UC1", "32FC1")  # millimetres (0: no reading), metres (REP-118)


@dataclass(frozen=True)
class CameraModel:
    """A camera's image size and pinhole intrinsics from CameraInfo's K (pixels)."""

    width: int
    height: int
    fx: float
    fy: float
    cx: float
    cy: float


def decode_camera_info(payload: bytes) -> CameraModel:
    """sensor_msgs/msg/CameraInfo: the size and K = [fx 0 cx; 0 fy cy; 0 0 1] of its camera."""
    c = _Cdr(payload, "CameraInfo")
    c.header()
    height, width = c.uint("I", "height"), c.uint("I", "width")
    c.string("distortion_model")
    c.array("f8", 8, "d")
    k = c.array("f8", 8, "k", count=9)
    c.array("f8", 8, "r", count=9)
    c.array("f8", 8, "p", count=12)
    c.scalars("I", 2, "binning_x")
    c.scalars("I", 4, "roi")
    c.uint("B", "roi.do_rectify")
    c.end()
    fx, fy, cx, cy = float(k[0]), float(k[4]), float(k[2]), float(k[5])
    if not all(math.isfinite(v) for v in (fx, fy, cx, cy)) or fx <= 0.0 or fy <= 0.0:
        raise ReportError("k", f"fx and fy must be finite and > 0, got {fx:g}, {fy:g}")
    if width == 0 or height == 0:
        raise ReportError("width", f"an image of {width} x {height} pixels")
    return CameraModel(width, height, fx, fy, cx, cy)


def decode_depth_image(
    payload: bytes, camera: CameraModel, stride: int, max_points: int
) -> SensorPoints:
    """sensor_msgs/msg/Image of depth (16UC1 in mm, 32FC1 in m) deprojected with ``camera``
    into its optical frame (z forward, x right, y down), one pixel in ``stride`` each way.
    Readings as REP-117 and REP-118 define them: 0 or NaN no reading (dropped), +Inf too far
    (no obstacle), -Inf too close (no distance to place it at: dropped)."""
    stamp, frame_id, rows, cols, z = _depth_image(payload, camera, stride, max_points)
    keep = np.isfinite(z) & (z > 0.0)
    v, u = np.nonzero(keep)
    depth = z[keep]
    x = (cols[u] - camera.cx) * depth / camera.fx
    y = (rows[v] - camera.cy) * depth / camera.fy
    free = np.where(np.isposinf(z), np.inf, np.where(keep, z, 0.0))
    view = DepthView(camera, stride, free)
    return SensorPoints(stamp, frame_id, np.column_stack((x, y, depth)), view)


def depth_image_reach(
    payload: bytes, camera: CameraModel, stride: int, max_points: int
) -> tuple[float, float, float] | None:
    """A depth image's ``header.stamp`` and bounds on the distances from the camera of the
    points `decode_depth_image` makes (its nearest no nearer than the least depth read, for a
    pixel's distance is its depth times the length of its ray, 1 at the principal point; its
    farthest no farther than the greatest depth times the longest ray of the pixels read; inf
    and 0: no point), read without deprojecting: the look at an image as it arrives
    (`fusion.ros2.Ros2Returns.reach`). None where `decode_depth_image` would raise."""
    try:
        stamp, _, rows, cols, z = _depth_image(payload, camera, stride, max_points)
    except ReportError:
        return None
    depth = z[np.isfinite(z) & (z > 0.0)]
    if not depth.shape[0]:
        return stamp, math.inf, 0.0
    du = max(abs(float(cols[0]) - camera.cx), abs(float(cols[-1]) - camera.cx)) / camera.fx
    dv = max(abs(float(rows[0]) - camera.cy), abs(float(rows[-1]) - camera.cy)) / camera.fy
    return stamp, float(depth.min()), float(depth.max()) * math.sqrt(1.0 + du * du + dv * dv)


def _depth_image(
    payload: bytes, camera: CameraModel, stride: int, max_points: int
) -> tuple[float, str, np.ndarray, np.ndarray, np.ndarray]:
    """A depth Image read and checked whole against ``camera``: stamp, frame_id, the rows and
    columns read (one in ``stride``) and their readings in m (float64, (rows, columns): 0, NaN
    and the infinities as they came)."""
    c = _Cdr(payload, "Image")
    stamp, frame_id = c.header()
    height, width = c.uint("I", "height"), c.uint("I", "width")
    encoding = c.string("encoding")
    big = c.uint("B", "is_bigendian")
    step = c.uint("I", "step")
    data_at, data_len = c.octets("data")
    c.end()
    if encoding not in DEPTH_ENCODINGS:
        raise ReportError("encoding", f"{encoding!r} is not a depth encoding (16UC1, 32FC1)")
    if (width, height) != (camera.width, camera.height):
        raise ReportError(
            "width",
            f"{width} x {height} pixels, the CameraInfo says {camera.width} x {camera.height}",
        )
    if big > 1:
        raise ReportError("is_bigendian", f"must be 0 or 1, got {big}")
    size = 2 if encoding == "16UC1" else 4
    if step < width * size:
        raise ReportError("step", f"{step} bytes is less than width x {size} = {width * size}")
    if (height - 1) * step + width * size > data_len:
        raise ReportError("data", f"{data_len} bytes, the image needs {height * step}")
    rows = np.arange(0, height, stride)
    cols = np.arange(0, width, stride)
    if rows.shape[0] * cols.shape[0] > max_points:
        raise ReportError(
            "width", f"{rows.shape[0] * cols.shape[0]} pixels, more than {max_points}"
        )
    dtype = np.dtype((">" if big else "<") + ("u2" if size == 2 else "f4"))
    view = np.ndarray(
        (rows.shape[0], cols.shape[0]),
        dtype=dtype,
        buffer=c.buf,
        offset=data_at,
        strides=(step * stride, size * stride),
    )
    z = _float64(view)
    if size == 2:
        z *= 0.001  # millimetres
    return stamp, frame_id, rows, cols, z
