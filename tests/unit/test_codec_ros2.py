"""ROS 2 CDR decoding (codec/ros2.py) against an independent encoder: rosbags' CDR serializer
with its ROS 2 Jazzy typestore. REP-117 readings, any PointCloud2 layout, both byte orders, and
every malformed message rejected whole with a named field."""

from __future__ import annotations

import math
from typing import Any

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

# A dev dependency (pyproject's dev extra): missing, the import fails the run, never skips it.
from rosbags.typesys import Stores, get_typestore

from apf_companion.codec import ros2
from apf_companion.errors import ReportError

STORE = get_typestore(Stores.ROS2_JAZZY)
T = STORE.types


def header(stamp: float = 1765500000.25, frame_id: str = "laser") -> Any:
    sec = math.floor(stamp)
    time = T["builtin_interfaces/msg/Time"](sec=sec, nanosec=round((stamp - sec) * 1e9))
    return T["std_msgs/msg/Header"](stamp=time, frame_id=frame_id)


def cdr(msg: Any, little: bool = True) -> bytes:
    return bytes(STORE.serialize_cdr(msg, msg.__msgtype__, little_endian=little))


def scan(ranges: list[float], a_min: float = -math.pi, inc: float = math.pi / 2, **kw: Any) -> Any:
    values = {"range_min": 0.2, "range_max": 10.0, **kw}
    return T["sensor_msgs/msg/LaserScan"](
        header=header(),
        angle_min=a_min,
        angle_max=a_min + inc * max(len(ranges) - 1, 0),
        angle_increment=inc,
        time_increment=0.0,
        scan_time=0.025,
        ranges=np.array(ranges, dtype=np.float32),
        intensities=np.ones(len(ranges), dtype=np.float32),
        **values,
    )


def field(name: str, offset: int, datatype: int) -> Any:
    return T["sensor_msgs/msg/PointField"](name=name, offset=offset, datatype=datatype, count=1)


def cloud_msg(
    points: np.ndarray,
    offsets: tuple[int, int, int] = (0, 4, 8),
    wide: bool = False,
    point_step: int = 16,
    row_pad: int = 0,
    height: int = 1,
    big: bool = False,
) -> Any:
    """A PointCloud2 laid out by hand (numpy), independent of the decoder's views."""
    n = points.shape[0]
    width = n // height
    dtype = np.dtype((">" if big else "<") + ("f8" if wide else "f4"))
    row_step = width * point_step + row_pad
    data = np.zeros(height * row_step, dtype=np.uint8)
    for axis, off in enumerate(offsets):
        values = points[:, axis].astype(dtype).view(np.uint8).reshape(n, dtype.itemsize)
        for i in range(n):
            row, col = divmod(i, width)
            at = row * row_step + col * point_step + off
            data[at : at + dtype.itemsize] = values[i]
    datatype = 8 if wide else 7
    return T["sensor_msgs/msg/PointCloud2"](
        header=header(frame_id="cloud"),
        height=height,
        width=width,
        fields=[field("intensity", 12 if not wide else 24, 7)]
        + [field(a, o, datatype) for a, o in zip("xyz", offsets, strict=True)],
        is_bigendian=big,
        point_step=point_step,
        row_step=row_step,
        data=data,
        is_dense=False,
    )


def test_rihs01_hash_is_the_one_rmw_zenoh_keys_carry() -> None:
    # the example key of the issue, 0/scan/sensor_msgs::msg::dds_::LaserScan_/RIHS01_64c1...
    assert STORE.hash_rihs01("sensor_msgs/msg/LaserScan").startswith("RIHS01_64c1")


@pytest.mark.parametrize("little", [True, False])
def test_laser_scan_directions_and_stamp(little: bool) -> None:
    # rays at -180, -90, 0 and +90 degrees: +90 is on the scanner's left (+y)
    out = ros2.decode_laser_scan(cdr(scan([1.0, 2.0, 3.0, 4.0]), little), 100)
    assert out.stamp == pytest.approx(1765500000.25)
    assert out.frame_id == "laser"
    np.testing.assert_allclose(
        out.points, [[-1, 0, 0], [0, -2, 0], [3, 0, 0], [0, 4, 0]], atol=1e-6
    )


def test_laser_scan_rep117() -> None:
    inf, nan = math.inf, math.nan
    readings = [inf, -inf, nan, 0.1, 11.0, 5.0]
    out = ros2.decode_laser_scan(cdr(scan(readings, a_min=0.0, inc=0.1)), 100)
    # +inf: no return; -inf: an obstacle at range_min; NaN and out of range: dropped
    angles = np.array([0.1, 0.5], dtype=np.float32).astype(np.float64)
    dist = np.array([0.2, 5.0])
    expected = np.column_stack((dist * np.cos(angles), dist * np.sin(angles), [0.0, 0.0]))
    np.testing.assert_allclose(out.points, expected, rtol=1e-5)


reading = st.one_of(
    st.floats(0.0, 40.0, width=32),
    st.sampled_from([math.inf, -math.inf, math.nan]),
)


@settings(max_examples=60, deadline=None)
@given(st.lists(reading, max_size=400), st.booleans(), st.floats(-3.0, 3.0, width=32))
def test_laser_scan_matches_rep117_for_any_readings(
    readings: list[float], little: bool, a_min: float
) -> None:
    inc = np.float32(2 * math.pi / 360)
    msg = scan(readings, a_min=a_min, inc=float(inc), range_min=0.5, range_max=30.0)
    out = ros2.decode_laser_scan(cdr(msg, little), 1000)
    expected = []
    for i, r in enumerate(np.array(readings, dtype=np.float32).astype(np.float64)):
        d = 0.5 if r == -math.inf else r
        if math.isnan(d) or not 0.5 <= d <= 30.0:
            continue
        a = float(np.float32(a_min)) + i * float(inc)
        expected.append((d * math.cos(a), d * math.sin(a), 0.0))
    np.testing.assert_allclose(out.points, np.array(expected).reshape(-1, 3), atol=1e-9)


def reach_and_decode(
    payload: bytes, max_points: int
) -> tuple[tuple[float, float, float], ros2.SensorPoints | None]:
    """`laser_scan_reach` and `decode_laser_scan` of one payload, the reach held to answer
    None exactly where the decoder raises: (the reach, the decoded scan), or (NaNs, None)
    where the decoder raised."""
    read = ros2.laser_scan_reach(payload, max_points)
    try:
        out = ros2.decode_laser_scan(payload, max_points)
    except ReportError:
        assert read is None
        return (math.nan, math.nan, math.nan), None
    assert read is not None
    return read, out


@settings(max_examples=60, deadline=None)
@given(
    st.lists(reading, max_size=400),
    st.booleans(),
    st.sampled_from([None, 3, 10, 100]),
    st.sampled_from([(0.5, 30.0), (5.0, 1.0), (math.nan, 30.0)]),
    st.integers(0, 60),
)
def test_laser_scan_reach_is_decode_laser_scans_nearest_and_farthest(
    readings: list[float],
    little: bool,
    cut: int | None,
    limits: tuple[float, float],
    trailing: int,
) -> None:
    """The look at a scan as it arrives: the stamp, and the least and greatest distance from the
    scanner of the points `decode_laser_scan` makes; None exactly where that raises."""
    msg = scan(readings, inc=0.01, range_min=limits[0], range_max=limits[1])
    payload = cdr(msg, little) + bytes(trailing)
    if cut is not None:
        payload = payload[: len(payload) * cut // 100]
    read, out = reach_and_decode(payload, 300)
    if out is None:
        return
    stamp, nearest, farthest = read
    assert stamp == out.stamp
    norms = np.linalg.norm(out.points, axis=1)
    if norms.shape[0]:
        assert nearest == pytest.approx(norms.min(), rel=1e-12)
        assert farthest == pytest.approx(norms.max(), rel=1e-12)
    else:
        assert (nearest, farthest) == (math.inf, 0.0)


def range_msg(value: float, fov: float = math.radians(30.0)) -> Any:
    return T["sensor_msgs/msg/Range"](
        header=header(frame_id="sonar"),
        radiation_type=0,
        field_of_view=fov,
        min_range=0.3,
        max_range=4.0,
        range=value,
        variance=0.0,
    )


@pytest.mark.parametrize("little", [True, False])
def test_range_is_an_arc_across_its_field_of_view(little: bool) -> None:
    out = ros2.decode_range(cdr(range_msg(2.0), little), 1000)
    distances = np.linalg.norm(out.points, axis=1)
    np.testing.assert_allclose(distances, 2.0, rtol=1e-6)
    assert (out.points[:, 0] > 0).all()  # along the sensor's +x
    half = math.radians(15.0)
    np.testing.assert_allclose(out.points[:, 1].max(), 2.0 * math.sin(half), rtol=1e-6)
    np.testing.assert_allclose(out.points[:, 2].min(), -2.0 * math.sin(half), rtol=1e-6)
    assert out.points.shape[0] > 10


def test_range_rep117() -> None:
    assert ros2.decode_range(cdr(range_msg(math.inf)), 100).points.shape == (0, 3)
    assert ros2.decode_range(cdr(range_msg(math.nan)), 100).points.shape == (0, 3)
    assert ros2.decode_range(cdr(range_msg(9.0)), 100).points.shape == (0, 3)
    close = ros2.decode_range(cdr(range_msg(-math.inf)), 100).points
    assert close.shape[0] > 10
    np.testing.assert_allclose(np.linalg.norm(close, axis=1), 0.3, rtol=1e-6)


def test_range_without_variance_as_humble_writes_it() -> None:
    jazzy = cdr(range_msg(2.0))
    humble = jazzy[:-4]  # the Jazzy layout minus its trailing float32 variance
    np.testing.assert_allclose(
        ros2.decode_range(humble, 1000).points, ros2.decode_range(jazzy, 1000).points
    )


layouts = st.tuples(
    st.booleans(),  # float64
    st.booleans(),  # big-endian
    st.integers(0, 8),  # row padding
    st.sampled_from([1, 2, 3]),  # height
    st.permutations([0, 1, 2]),  # field order in the point
)


@settings(max_examples=60, deadline=None)
@given(
    st.lists(
        st.tuples(
            st.floats(-100.0, 100.0, width=32),
            st.floats(-100.0, 100.0, width=32),
            st.one_of(st.floats(-100.0, 100.0, width=32), st.just(math.nan)),
        ),
        max_size=30,
    ),
    layouts,
    st.booleans(),
)
def test_point_cloud2_any_layout(
    raw: list[tuple[float, float, float]], layout: tuple[Any, ...], little: bool
) -> None:
    wide, big, row_pad, height, order = layout
    size = 8 if wide else 4
    n = len(raw) - len(raw) % height
    points = np.array(raw[:n], dtype=np.float64).reshape(-1, 3)
    offsets = tuple(4 + size * k for k in order)  # x, y, z after a 4-byte leading field
    step = 4 + 3 * size + 4 + (size if wide else 0)
    msg = cloud_msg(points, offsets, wide, step, row_pad, height, big)  # type: ignore[arg-type]
    out = ros2.decode_point_cloud2(cdr(msg, little), 1000)
    expected = points[np.isfinite(points).all(axis=1)]
    np.testing.assert_array_equal(out.points, expected)


def test_point_cloud2_nan_points_are_dropped() -> None:
    pts = np.array([[1, 2, 3], [np.nan, 0, 0], [4, 5, 6]], dtype=np.float64)
    out = ros2.decode_point_cloud2(cdr(cloud_msg(pts)), 100)
    np.testing.assert_array_equal(out.points, [[1, 2, 3], [4, 5, 6]])
    assert out.frame_id == "cloud"


def _bad_cloud(**changes: Any) -> bytes:
    msg = cloud_msg(np.ones((4, 3)))
    for key, value in changes.items():
        setattr(msg, key, value)
    return cdr(msg)


@pytest.mark.parametrize(
    ("payload", "path"),
    [
        (_bad_cloud(point_step=8), "fields[z].offset"),
        (_bad_cloud(row_step=10), "row_step"),
        (_bad_cloud(data=np.zeros(10, dtype=np.uint8)), "data"),
        (_bad_cloud(fields=[field("x", 0, 7), field("y", 4, 7)]), "fields"),
        (
            _bad_cloud(fields=[field("x", 0, 7), field("y", 4, 7), field("z", 8, 5)]),
            "fields[z].datatype",
        ),
        (b"\x00\x03\x00\x00" + bytes(64), "cdr"),
        (b"\x00", "cdr"),
    ],
)
def test_malformed_clouds_are_named(payload: bytes, path: str) -> None:
    with pytest.raises(ReportError) as info:
        ros2.decode_point_cloud2(payload, 100)
    assert info.value.path == path


def test_too_many_points_is_rejected() -> None:
    with pytest.raises(ReportError, match="more than 3"):
        ros2.decode_point_cloud2(cdr(cloud_msg(np.ones((4, 3)))), 3)
    with pytest.raises(ReportError, match="more than 3"):
        ros2.decode_laser_scan(cdr(scan([1.0] * 4)), 3)


def test_bad_scan_limits_and_trailing_bytes() -> None:
    with pytest.raises(ReportError) as info:
        ros2.decode_laser_scan(cdr(scan([1.0], range_min=5.0, range_max=1.0)), 10)
    assert info.value.path == "range_min"
    with pytest.raises(ReportError) as info:
        ros2.decode_laser_scan(cdr(scan([1.0])) + bytes(16), 10)
    assert info.value.path == "cdr"


@pytest.mark.parametrize(
    "msg", [scan([1.0, 2.0, 3.0]), range_msg(2.0), cloud_msg(np.ones((3, 3)))], ids=str
)
def test_every_truncation_is_rejected_whole(msg: Any) -> None:
    full = cdr(msg)
    kind = msg.__msgtype__
    ros2.decode(kind, full, 100)
    # Range: the last 4 bytes are Jazzy's optional variance, so a Humble-length message is whole
    shortest_whole = len(full) - (4 if kind == ros2.RANGE else 0)
    for cut in range(shortest_whole):
        with pytest.raises(ReportError):
            ros2.decode(kind, full[:cut], 100)


@settings(max_examples=200, deadline=None)
@given(st.binary(max_size=200), st.sampled_from(ros2.TYPES))
def test_garbage_raises_only_report_errors(payload: bytes, kind: str) -> None:
    try:
        out = ros2.decode(kind, b"\x00\x01\x00\x00" + payload, 1000)
    except ReportError:
        return
    assert out.points.ndim == 2 and out.points.shape[1] == 3


@settings(max_examples=300, deadline=None)
@given(
    st.binary(max_size=120),
    st.integers(0, 400),
    st.sampled_from([b"", b"laser", b"\xff\xfe", b"a\x00b"]),
    st.booleans(),
)
def test_laser_scan_reach_refuses_exactly_what_the_decoder_refuses(
    noise: bytes, at: int, frame_id: bytes, little: bool
) -> None:
    """A scan with bytes overwritten, cut or grown, any frame_id bytes: `laser_scan_reach`
    answers None where `decode_laser_scan` raises, and its stamp where it does not."""
    payload = bytearray(cdr(scan([1.0, -math.inf, 3.0, math.nan]), little))
    name_at = 16
    length = int.from_bytes(payload[12:16], "little" if little else "big")
    named = frame_id + b"\x00" if frame_id else b""
    payload[12:16] = len(named).to_bytes(4, "little" if little else "big")
    payload[name_at : name_at + length] = named
    payload[at : at + len(noise)] = noise
    read, out = reach_and_decode(bytes(payload), 10)
    assert out is None or read[0] == out.stamp


CAMERA = ros2.CameraModel(width=8, height=6, fx=4.0, fy=4.0, cx=4.0, cy=3.0)


@pytest.mark.parametrize(("encoding", "scale"), [("32FC1", 1.0), ("16UC1", 1000.0)])
@pytest.mark.parametrize("little", [True, False])
def test_depth_image_deprojection(encoding: str, scale: float, little: bool) -> None:
    from tests import ros2_msgs

    depth = np.zeros((6, 8))
    depth[3, 4] = 2.0  # the principal point
    depth[3, 6] = 2.0  # two pixels right of it
    depth[5, 4] = 4.0  # two pixels below it
    payload = ros2_msgs.depth_image(depth * scale, 1.0, encoding, little, pad=3)
    out = ros2.decode_depth_image(payload, CAMERA, 1, 100)
    # the optical frame: z forward, x right, y down
    expected = sorted([(0.0, 0.0, 2.0), (1.0, 0.0, 2.0), (0.0, 2.0, 4.0)])
    np.testing.assert_allclose(sorted(map(tuple, out.points)), expected, atol=1e-9)


def test_depth_image_readings_and_stride() -> None:
    from tests import ros2_msgs

    depth = np.full((6, 8), np.nan)
    depth[0, 0], depth[0, 2], depth[2, 0], depth[2, 2] = 1.0, np.inf, -np.inf, 3.0
    depth[1, 1] = 5.0  # off the stride: not read
    out = ros2.decode_depth_image(ros2_msgs.depth_image(depth, 1.0), CAMERA, 2, 100)
    np.testing.assert_allclose(out.points[:, 2], [1.0, 3.0])


depth_reading = st.one_of(
    st.floats(0.0, 60.0, width=32), st.sampled_from([math.inf, -math.inf, math.nan])
)


def depth_reach_and_decode(
    payload: bytes, camera: ros2.CameraModel, stride: int
) -> tuple[tuple[float, float, float], ros2.SensorPoints | None]:
    """`depth_image_reach` and `decode_depth_image` of one payload, the reach held to answer
    None exactly where the decoder raises (then (NaNs, None))."""
    read = ros2.depth_image_reach(payload, camera, stride, 100)
    try:
        out = ros2.decode_depth_image(payload, camera, stride, 100)
    except ReportError:
        assert read is None
        return (math.nan, math.nan, math.nan), None
    assert read is not None
    return read, out


@settings(max_examples=80, deadline=None)
@given(
    st.lists(depth_reading, min_size=48, max_size=48),
    st.sampled_from(["32FC1", "16UC1"]),
    st.booleans(),
    st.integers(1, 3),
    st.tuples(st.floats(0.5, 20.0), st.floats(0.5, 20.0), st.floats(-4.0, 12.0)),
)
def test_depth_image_reach_bounds_the_decoded_points(
    readings: list[float],
    encoding: str,
    little: bool,
    stride: int,
    k: tuple[float, float, float],
) -> None:
    """The look at a depth image: its stamp, a nearest distance from the camera no farther than
    any point `decode_depth_image` makes (the least depth read, exactly) and a farthest no
    nearer than any, over random readings, both encodings and byte orders, strides and
    intrinsics (the principal point off the image too)."""
    from tests import ros2_msgs

    depth = np.array(readings).reshape(6, 8)
    if encoding == "16UC1":
        depth = np.where(np.isfinite(depth), depth * 1000.0, 0.0)  # mm; no NaN nor inf there
    camera = ros2.CameraModel(8, 6, k[0], k[1], k[2], 3.0)
    payload = ros2_msgs.depth_image(depth, 7.25, encoding, little)
    read, out = depth_reach_and_decode(payload, camera, stride)
    assert out is not None
    stamp, nearest, farthest = read
    assert stamp == out.stamp == 7.25
    norms = np.linalg.norm(out.points, axis=1)
    if not norms.shape[0]:
        assert (nearest, farthest) == (math.inf, 0.0)
        return
    assert nearest == out.points[:, 2].min()  # the least depth
    assert nearest <= norms.min() + 1e-12
    assert farthest >= norms.max() * (1.0 - 1e-12)


@settings(max_examples=200, deadline=None)
@given(st.binary(max_size=40), st.integers(0, 140), st.booleans())
def test_depth_image_reach_refuses_exactly_what_the_decoder_refuses(
    noise: bytes, at: int, little: bool
) -> None:
    """An image with bytes overwritten, cut or grown: `depth_image_reach` answers None where
    `decode_depth_image` raises, and its stamp where it does not."""
    from tests import ros2_msgs

    depth = np.full((6, 8), 2.0)
    payload = bytearray(ros2_msgs.depth_image(depth, 1.0, "32FC1", little))
    payload[at : at + len(noise)] = noise
    read, out = depth_reach_and_decode(bytes(payload), CAMERA, 1)
    assert out is None or read[0] == out.stamp


def test_camera_info_and_bad_images() -> None:
    from tests import ros2_msgs

    camera = ros2.decode_camera_info(ros2_msgs.camera_info(8, 6, 4.0, 4.0, 4.0, 3.0))
    assert camera == CAMERA
    with pytest.raises(ReportError) as info:
        ros2.decode_camera_info(ros2_msgs.camera_info(8, 6, 0.0, 4.0, 4.0, 3.0))
    assert info.value.path == "k"
    image = ros2_msgs.depth_image(np.ones((6, 8)), 1.0)
    with pytest.raises(ReportError) as info:
        ros2.decode_depth_image(image, ros2.CameraModel(640, 480, 1, 1, 1, 1), 1, 100)
    assert info.value.path == "width"
    rgb = ros2_msgs.depth_image(np.ones((6, 8)), 1.0).replace(b"32FC1", b"rgb8\x00")
    with pytest.raises(ReportError):
        ros2.decode_depth_image(rgb, CAMERA, 1, 100)
    for cut in range(len(image) - 1):
        with pytest.raises(ReportError):
            ros2.decode_depth_image(image[:cut], CAMERA, 1, 100)
