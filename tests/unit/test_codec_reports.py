"""Obstacle report decoding: every malformed input rejected whole with its field named."""

from __future__ import annotations

import json
import math
import zlib
from typing import Any

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from apf_companion.codec.obstacles import parse_obstacle
from apf_companion.codec.reports import (
    BoundCache,
    ObstacleReport,
    RepeatDecoder,
    ReportLimits,
    decode_report,
    encode_cloud,
    encode_report,
    nearest_bound,
)
from apf_companion.config import FeedsConfig
from apf_companion.errors import ReportError
from apf_companion.geometry import Primitive, distance_to

NOW = 1_765_500_000.0
LIMITS = ReportLimits()
JSON = "application/json"
BIN = "application/octet-stream"

CONTRACT_EXAMPLE = {
    "frame": "local_ned",
    "stamp": NOW - 0.25,
    "ttl": 1.0,
    "obstacles": [
        {"type": "point", "p": [3.0, 1.0, -2.0]},
        {"type": "sphere", "c": [5.0, 0.0], "r": 0.5},
        {"type": "segment", "a": [4, 4], "b": [4, 7]},
        {"type": "polyline", "points": [[0, 4], [2, 4], [2, 6]]},
        {"type": "polygon", "points": [[0, 0], [1, 0], [1, 1]]},
        {"type": "cloud", "points": [[1, 2, -2], [1.1, 2, -2]]},
    ],
}


def decode_obj(obj: Any, limits: ReportLimits = LIMITS) -> ObstacleReport:
    return decode_report(json.dumps(obj).encode(), JSON, None, NOW, limits)


def error_of(obj: Any, limits: ReportLimits = LIMITS) -> ReportError:
    with pytest.raises(ReportError) as info:
        decode_obj(obj, limits)
    return info.value


def with_obstacle(obstacle: Any) -> dict[str, Any]:
    return {"obstacles": [{"type": "point", "p": [0, 0]}, obstacle]}


class TestValidJson:
    def test_contract_example_decodes(self) -> None:
        """The report of CONTRACT section 3 decodes into its six primitives, header kept."""
        report = decode_obj(CONTRACT_EXAMPLE)
        assert [p.kind for p in report.obstacles] == [
            "point",
            "sphere",
            "segment",
            "polyline",
            "polygon",
            "cloud",
        ]
        assert (report.frame, report.stamp, report.ttl) == ("local_ned", NOW - 0.25, 1.0)

    def test_count_counts_cloud_points(self) -> None:
        """`count` is primitives, a cloud counting its points (5 + 2 here)."""
        assert decode_obj(CONTRACT_EXAMPLE).count == 7

    def test_stamp_defaults_to_receipt_time_and_ttl_to_none(self) -> None:
        """Without stamp the receipt time is used; without ttl it is left to the source default."""
        report = decode_obj({"obstacles": []})
        assert report.stamp == NOW and report.ttl is None and report.obstacles == ()

    def test_round_trip_of_encode_report(self) -> None:
        """encode_report then decode_report gives back the same primitives."""
        prims = [
            Primitive("sphere", np.array([[1.0, 2.0, 3.0]]), 0.5),
            Primitive("polyline", np.array([[0.0, 0.0], [1.0, 0.0], [1.0, 1.0]]), 0.2),
            Primitive("cloud", np.arange(30, dtype=float).reshape(10, 3)),
        ]
        report = decode_report(encode_report(prims, "body_frd", NOW, 0.5), JSON, None, NOW, LIMITS)
        assert report.frame == "body_frd" and report.ttl == 0.5
        for got, want in zip(report.obstacles, prims, strict=True):
            assert got.kind == want.kind and got.radius == want.radius
            np.testing.assert_array_equal(got.points, want.points)

    def test_default_zenoh_encoding_is_read_as_json(self) -> None:
        """A publisher that sets no encoding (zenoh/bytes) is read as JSON."""
        report = decode_report(b'{"obstacles": []}', "zenoh/bytes", None, NOW, LIMITS)
        assert report.obstacles == ()

    def test_limits_from_feeds_config(self) -> None:
        """ReportLimits.from_feeds takes the four limits of the feeds section."""
        feeds = FeedsConfig(max_primitives=3, max_points=4, max_payload_bytes=5, max_future_s=6.0)
        assert ReportLimits.from_feeds(feeds) == ReportLimits(3, 4, 5, 6.0)


class TestRejectedJson:
    @pytest.mark.parametrize(
        ("obj", "path", "words"),
        [
            (with_obstacle({"type": "sphere", "c": [0, 0], "r": -1}), "obstacles[1].r", "radius"),
            (with_obstacle({"type": "cube", "c": [0, 0]}), "obstacles[1].type", "unknown"),
            (with_obstacle({"type": "point"}), "obstacles[1].p", "missing"),
            (with_obstacle({"type": "point", "p": [0, 0], "q": 1}), "obstacles[1].q", "unknown"),
            (with_obstacle({"type": "point", "p": [0, 0, 0, 0]}), "obstacles[1].p", "coordinates"),
            (
                with_obstacle({"type": "polygon", "points": [[0, 0], [1, 1]]}),
                "obstacles[1].points",
                "at least 3",
            ),
            (
                with_obstacle({"type": "cloud", "points": [[0, 0], [1, 1, 1]]}),
                "obstacles[1].points",
                "same dimension",
            ),
            (
                with_obstacle({"type": "cloud", "points": [[0, True]]}),
                "obstacles[1].points[0][1]",
                "number",
            ),
            (with_obstacle({"type": "point", "p": [0, "1"]}), "obstacles[1].p[1]", "number"),
            ({"obstacles": [], "colour": "red"}, "colour", "unknown key"),
            ({"frame": "local_ned"}, "obstacles", "missing"),
            ({"obstacles": {}}, "obstacles", "list"),
            ({"frame": "map", "obstacles": []}, "frame", "unknown frame"),
            ({"ttl": 0, "obstacles": []}, "ttl", "> 0"),
            ({"stamp": NOW + 60, "obstacles": []}, "stamp", "future"),
            ({"stamp": "now", "obstacles": []}, "stamp", "number"),
            ([], "payload", "object"),
        ],
    )
    def test_rejected_with_field_named(self, obj: Any, path: str, words: str) -> None:
        """Each malformed report raises ReportError with the field's path and the reason."""
        err = error_of(obj)
        assert err.path == path
        assert words in err.reason

    def test_huge_integer_literal_rejected_not_crashing(self) -> None:
        """An integer literal beyond float range is a ReportError, not an OverflowError."""
        payload = b'{"obstacles": [{"type": "point", "p": [1' + b"0" * 400 + b", 0]}]}"
        with pytest.raises(ReportError) as info:
            decode_report(payload, JSON, None, NOW, LIMITS)
        assert info.value.path == "obstacles[0].p[0]"

    @pytest.mark.parametrize("literal", [b"NaN", b"Infinity", b"-Infinity"])
    def test_non_finite_literals_rejected(self, literal: bytes) -> None:
        """Python's json would accept NaN/Infinity; the decoder refuses them."""
        payload = b'{"obstacles": [{"type": "point", "p": [' + literal + b", 0]}]}"
        with pytest.raises(ReportError, match=r"NaN|Infinity"):
            decode_report(payload, JSON, None, NOW, LIMITS)

    def test_bad_utf8_rejected(self) -> None:
        """Bytes that are not UTF-8 are named as such."""
        with pytest.raises(ReportError, match="UTF-8"):
            decode_report(b'{"obstacles": ["\xff"]}', JSON, None, NOW, LIMITS)

    def test_bad_json_rejected(self) -> None:
        """Truncated JSON is a ReportError saying bad JSON."""
        with pytest.raises(ReportError, match="bad JSON"):
            decode_report(b'{"obstacles": [', JSON, None, NOW, LIMITS)

    def test_deep_nesting_rejected(self) -> None:
        """Pathologically nested JSON is rejected, never a RecursionError."""
        with pytest.raises(ReportError):
            decode_report(b"[" * 100_000 + b"]" * 100_000, JSON, None, NOW, LIMITS)

    def test_too_many_primitives(self) -> None:
        """More primitives than max_primitives is rejected."""
        obj = {"obstacles": [{"type": "point", "p": [0, 0]}] * 4}
        assert "too many primitives" in error_of(obj, ReportLimits(max_primitives=3)).reason

    def test_too_many_points_in_one_cloud(self) -> None:
        """A cloud over max_points is rejected."""
        obj = {"obstacles": [{"type": "cloud", "points": [[0, 0]] * 11}]}
        assert "too many points" in error_of(obj, ReportLimits(max_points=10)).reason

    def test_too_many_points_over_the_report(self) -> None:
        """The points limit is over the whole report, not per primitive."""
        cloud = {"type": "cloud", "points": [[0, 0]] * 6}
        err = error_of({"obstacles": [cloud, cloud]}, ReportLimits(max_points=10))
        assert err.path == "obstacles[1]" and "too many points" in err.reason

    def test_oversize_payload_rejected_before_decoding(self) -> None:
        """A payload over max_payload_bytes is rejected even though it is not even JSON."""
        with pytest.raises(ReportError, match="too large"):
            decode_report(b"x" * 101, JSON, None, NOW, ReportLimits(max_payload_bytes=100))

    def test_unknown_encoding(self) -> None:
        """An encoding that is neither JSON nor octet-stream is named."""
        with pytest.raises(ReportError) as info:
            decode_report(b"{}", "image/png", None, NOW, LIMITS)
        assert info.value.path == "encoding"


class TestCoordinateLimit:
    """Coordinates and radii beyond feeds.max_coordinate_m (1e6 m by default) are rejected whole,
    naming the coordinate: the obstacle index (and float precision) have a range."""

    @pytest.mark.parametrize(
        ("obstacle", "path"),
        [
            ({"type": "point", "p": [1.0, 2e6, -2.0]}, "obstacles[1].p[1]"),
            ({"type": "point", "p": [1, -2000000, -2]}, "obstacles[1].p[1]"),  # JSON integers
            ({"type": "sphere", "c": [0.0, 0.0], "r": 5e6}, "obstacles[1].r"),
            ({"type": "segment", "a": [0.0, 0.0], "b": [1e12, 0.0]}, "obstacles[1].b[0]"),
            (
                {"type": "polygon", "points": [[0, 0], [1, 0], [1, 3e6]]},
                "obstacles[1].points[2][1]",
            ),
            (
                {"type": "cloud", "points": [[0.0, 0, 0], [0.0, 0, 1.5e6]]},
                "obstacles[1].points[1][2]",
            ),
        ],
    )
    def test_beyond_the_limit_named(self, obstacle: dict[str, Any], path: str) -> None:
        error = error_of(with_obstacle(obstacle))
        assert error.path == path and "max_coordinate_m" in str(error)

    def test_within_the_limit_kept(self) -> None:
        """Up to the limit (either sign) a report decodes; the limit comes from the config."""
        obj = with_obstacle({"type": "cloud", "points": [[-1e6, 0.0, 0.0], [0.0, 1e6, 0.0]]})
        assert decode_obj(obj).count == 3  # the point of with_obstacle, and 2 here
        limits = ReportLimits.from_feeds(FeedsConfig(max_coordinate_m=10.0))
        assert error_of(obj, limits).path == "obstacles[1].points[0][0]"
        small = with_obstacle({"type": "sphere", "c": [9.0, -9.0, 0.0], "r": 10.0})
        assert decode_obj(small, limits).count == 2


class TestBinaryCloud:
    def test_round_trip(self) -> None:
        """encode_cloud then decode_report gives the float32 points and the metadata."""
        pts = np.random.default_rng(1).normal(size=(10_000, 3))
        payload, attachment = encode_cloud(pts, "body_frd", NOW - 1, 2.0)
        report = decode_report(payload, BIN, attachment, NOW, LIMITS)
        assert (report.frame, report.stamp, report.ttl, report.count) == (
            "body_frd",
            NOW - 1,
            2.0,
            10_000,
        )
        np.testing.assert_array_equal(report.obstacles[0].points, pts.astype(np.float32))

    def test_without_attachment_uses_defaults(self) -> None:
        """No attachment: local_ned, stamped at receipt, source-default ttl."""
        report = decode_report(np.zeros(6, "<f4").tobytes(), BIN, None, NOW, LIMITS)
        assert (report.frame, report.stamp, report.ttl, report.count) == ("local_ned", NOW, None, 2)

    def test_empty_payload_clears(self) -> None:
        """A zero-length cloud is a report with no obstacles (it clears the source)."""
        assert decode_report(b"", BIN, None, NOW, LIMITS).obstacles == ()

    @pytest.mark.parametrize("length", [1, 11, 13, 25])
    def test_length_not_multiple_of_12(self, length: int) -> None:
        """A payload that is not whole float32 triples is rejected."""
        with pytest.raises(ReportError, match="multiple of 12"):
            decode_report(b"\0" * length, BIN, None, NOW, LIMITS)

    @pytest.mark.parametrize("bad", [np.nan, np.inf, -np.inf])
    def test_non_finite_point_named(self, bad: float) -> None:
        """A NaN/inf float32 is rejected, naming the first bad point."""
        pts = np.zeros((5, 3), "<f4")
        pts[3, 1] = bad
        with pytest.raises(ReportError) as info:
            decode_report(pts.tobytes(), BIN, None, NOW, LIMITS)
        assert info.value.path == "points[3]"

    def test_point_beyond_the_coordinate_limit_named(self) -> None:
        """A float32 point farther out than feeds.max_coordinate_m is rejected, naming it."""
        pts = np.zeros((5, 3), "<f4")
        pts[2, 2] = -3e7
        with pytest.raises(ReportError, match="max_coordinate_m") as info:
            decode_report(pts.tobytes(), BIN, None, NOW, ReportLimits(max_coordinate_m=1e7))
        assert info.value.path == "points[2]" and "-3e+07" in str(info.value)
        pts[2, 2] = -9e6
        assert decode_report(pts.tobytes(), BIN, None, NOW, ReportLimits(max_coordinate_m=1e7))

    def test_too_many_points(self) -> None:
        """More float32 triples than max_points is rejected."""
        with pytest.raises(ReportError, match="too many points"):
            decode_report(b"\0" * 12 * 11, BIN, None, NOW, ReportLimits(max_points=10))

    def test_encoded_with_the_payloads_crc32(self) -> None:
        """encode_cloud's attachment holds the payload's CRC-32, as zlib computes it."""
        payload, attachment = encode_cloud(np.ones((4, 3)), stamp=NOW, ttl=1.0)
        assert json.loads(attachment)["crc32"] == zlib.crc32(payload)

    @given(
        st.lists(st.tuples(*[st.floats(-1e3, 1e3, width=32)] * 3), min_size=1, max_size=50),
        st.data(),
    )
    def test_a_payload_that_does_not_match_its_crc32_is_rejected(
        self, points: list[tuple[float, float, float]], data: st.DataObject
    ) -> None:
        """The cloud as sent decodes; the same cloud with any bit flipped, cut short by whole
        points, or run on into other bytes (a splice keeps a valid length) is rejected whole,
        naming attachment.crc32."""
        payload, attachment = encode_cloud(np.array(points), stamp=NOW, ttl=1.0)
        assert decode_report(payload, BIN, attachment, NOW, LIMITS).count == len(points)
        bit = data.draw(st.integers(0, 8 * len(payload) - 1))
        flipped = bytearray(payload)
        flipped[bit // 8] ^= 1 << (bit % 8)
        cut = data.draw(st.integers(0, len(points) - 1))
        extra = data.draw(st.binary(min_size=12, max_size=120).filter(lambda b: len(b) % 12 == 0))
        for damaged in (bytes(flipped), payload[: 12 * cut], payload[:-12] + extra):
            if zlib.crc32(damaged) == zlib.crc32(payload):
                continue  # a collision: 2**-32 for bytes not of the kinds CRC-32 always finds
            with pytest.raises(ReportError, match="does not match") as info:
                decode_report(damaged, BIN, attachment, NOW, LIMITS)
            assert info.value.path == "attachment.crc32"

    def test_without_crc32_is_accepted(self) -> None:
        """crc32 is optional: metadata without it is checked as before."""
        report = decode_report(b"\0" * 24, BIN, b'{"ttl": 1.0}', NOW, LIMITS)
        assert report.count == 2 and report.ttl == 1.0

    @pytest.mark.parametrize(
        ("attachment", "path"),
        [
            (b'{"crc32": -1}', "attachment.crc32"),
            (b'{"crc32": 4294967296}', "attachment.crc32"),
            (b'{"crc32": 1.5}', "attachment.crc32"),
            (b'{"crc32": true}', "attachment.crc32"),
            (b'{"crc32": "0"}', "attachment.crc32"),
            (b'{"frame": "enu"}', "attachment.frame"),
            (b'{"ttl": -1}', "attachment.ttl"),
            (b'{"colour": 1}', "attachment.colour"),
            (b"[1]", "attachment"),
            (b"{", "attachment"),
        ],
    )
    def test_bad_metadata(self, attachment: bytes, path: str) -> None:
        """Bad attachment metadata is rejected naming the attachment's field."""
        with pytest.raises(ReportError) as info:
            decode_report(b"\0" * 12, BIN, attachment, NOW, LIMITS)
        assert info.value.path == path


def assert_valid(report: ObstacleReport, limits: ReportLimits) -> None:
    """The invariants of an accepted report."""
    assert report.frame in ("local_ned", "body_frd")
    assert math.isfinite(report.stamp) and report.stamp <= NOW + limits.max_future_s
    assert report.ttl is None or (math.isfinite(report.ttl) and report.ttl > 0)
    assert len(report.obstacles) <= limits.max_primitives
    assert sum(p.points.shape[0] for p in report.obstacles) <= limits.max_points
    for p in report.obstacles:
        assert np.isfinite(p.points).all() and p.points.shape[1] in (2, 3)
        assert p.radius >= 0


numbers = st.one_of(
    st.floats(allow_nan=True, allow_infinity=True),
    st.integers(min_value=-(10**20), max_value=10**20),
    st.booleans(),
    st.text(max_size=3),
    st.none(),
)
points = st.lists(numbers, min_size=0, max_size=4)
obstacle = st.fixed_dictionaries(
    {"type": st.sampled_from(["point", "sphere", "segment", "polyline", "polygon", "cloud", "x"])},
    optional={
        "p": points,
        "c": points,
        "r": numbers,
        "a": points,
        "b": points,
        "points": st.lists(points, max_size=6),
        "zz": numbers,
    },
)
report_obj = st.fixed_dictionaries(
    {"obstacles": st.lists(obstacle, max_size=5)},
    optional={
        "frame": st.sampled_from(["local_ned", "body_frd", "enu"]),
        "stamp": numbers,
        "ttl": numbers,
    },
)
SMALL = ReportLimits(max_primitives=4, max_points=8, max_payload_bytes=4096, max_future_s=1.0)


def json_dump(obj: Any) -> bytes:
    # allow_nan so that NaN/Infinity literals reach the decoder
    return json.dumps(obj, allow_nan=True).encode()


class TestProperties:
    @settings(max_examples=300, deadline=None)
    @given(report_obj)
    def test_random_reports_valid_or_report_error(self, obj: dict[str, Any]) -> None:
        """Random report-shaped JSON either decodes into a valid report or raises ReportError."""
        try:
            report = decode_report(json_dump(obj), JSON, None, NOW, SMALL)
        except ReportError as err:
            assert err.path or err.reason
        else:
            assert_valid(report, SMALL)

    @settings(max_examples=300, deadline=None)
    @given(st.data())
    def test_mutated_bytes_valid_or_report_error(self, data: st.DataObject) -> None:
        """The contract example with bytes flipped, cut or inserted: report or ReportError."""
        raw = bytearray(json_dump(CONTRACT_EXAMPLE))
        for _ in range(data.draw(st.integers(1, 5))):
            op = data.draw(st.sampled_from(["flip", "cut", "insert"]))
            at = data.draw(st.integers(0, len(raw) - 1))
            if op == "flip":
                raw[at] = data.draw(st.integers(0, 255))
            elif op == "cut":
                del raw[at:]
                if not raw:
                    break
            else:
                raw[at:at] = data.draw(st.binary(min_size=1, max_size=4))
        try:
            report = decode_report(bytes(raw), JSON, None, NOW, LIMITS)
        except ReportError:
            return
        assert_valid(report, LIMITS)

    @settings(max_examples=200, deadline=None)
    @given(st.binary(max_size=200), st.one_of(st.none(), st.binary(max_size=40)))
    def test_random_binary_valid_or_report_error(
        self, payload: bytes, attachment: bytes | None
    ) -> None:
        """Any bytes as a binary cloud (with any attachment): report or ReportError."""
        try:
            report = decode_report(payload, BIN, attachment, NOW, SMALL)
        except ReportError:
            return
        assert_valid(report, SMALL)

    @settings(max_examples=100, deadline=None)
    @given(
        st.lists(st.tuples(*[st.floats(-1e6, 1e6, width=32)] * 3), min_size=1, max_size=50).map(
            np.array
        )
    )
    def test_json_cloud_fast_path_equals_encoded_points(self, pts: np.ndarray) -> None:
        """JSON clouds (vectorised path) decode to exactly the points encoded."""
        payload = encode_report([Primitive("cloud", pts)])
        report = decode_report(payload, JSON, None, NOW, LIMITS)
        np.testing.assert_array_equal(report.obstacles[0].points, pts)


coordinate = st.floats(-100.0, 100.0, allow_nan=False)
vertex2 = st.lists(coordinate, min_size=2, max_size=2)
vertex3 = st.lists(coordinate, min_size=3, max_size=3)


@st.composite
def primitives(draw: st.DrawFn) -> Primitive:
    """A valid primitive of any kind, 2-D or 3-D (a polygon 2-D), radius where allowed."""
    kind = draw(st.sampled_from(["point", "sphere", "segment", "polyline", "polygon", "cloud"]))
    vertex = vertex2 if kind == "polygon" else draw(st.sampled_from([vertex2, vertex3]))
    count = {"point": 1, "sphere": 1, "segment": 2}.get(kind)
    if count is None:
        count = draw(st.integers(3 if kind == "polygon" else 2 if kind == "polyline" else 1, 8))
    pts = np.array(draw(st.lists(vertex, min_size=count, max_size=count)))
    radius = 0.0
    if kind == "sphere":
        radius = draw(st.floats(0.01, 5.0))
    elif kind in ("point", "segment", "polyline"):
        radius = draw(st.sampled_from([0.0, 0.5, 2.0]))
    return Primitive(kind, pts, radius)


class TestNearestBound:
    """`nearest_bound`: never above the exact distance of what the report decodes to."""

    @settings(max_examples=300, deadline=None)
    @given(st.lists(primitives(), max_size=5), vertex3)
    def test_bound_is_below_the_exact_distance(
        self, prims: list[Primitive], position: list[float]
    ) -> None:
        """For every valid local report, the bound is at most the exact signed distance."""
        payload = encode_report(prims, stamp=NOW)
        exact = distance_to(
            decode_report(payload, JSON, None, NOW, LIMITS).obstacles, np.array(position)
        )
        bound = nearest_bound(payload, position)
        assert bound <= exact
        if not prims:
            assert bound == math.inf

    @settings(max_examples=300, deadline=None)
    @given(report_obj, vertex3)
    def test_random_report_shapes_never_raise(
        self, obj: dict[str, Any], position: list[float]
    ) -> None:
        """Random report-shaped JSON gives a bound, never an exception; a decodable local one
        a bound at most its exact distance."""
        payload = json_dump(obj)
        bound = nearest_bound(payload, position)
        try:
            report = decode_report(payload, JSON, None, NOW, LIMITS)
        except ReportError:
            return
        if report.frame == "local_ned":
            assert bound <= distance_to(report.obstacles, np.array(position))

    def test_a_sphere_is_bounded_tightly(self) -> None:
        """A sphere's bound is its exact distance (less the rounding slack)."""
        payload = json.dumps({"obstacles": [{"type": "sphere", "c": [3, 4, 0], "r": 1}]}).encode()
        assert nearest_bound(payload, [0.0, 0.0, 0.0]) == pytest.approx(4.0, abs=1e-5)

    @pytest.mark.parametrize(
        "payload",
        [
            b"not json",
            b"[]",
            json.dumps({"frame": "body_frd", "obstacles": [{"type": "point", "p": [9, 9]}]}),
            json.dumps({"obstacles": [{"type": "point", "p": [1, "x"]}]}),
            json.dumps({"obstacles": [{"type": "point", "p": [1, 2], "r": -1}]}),
            json.dumps({"obstacles": [{"type": "polygon", "points": [[-1, -1], [1, -1], [0, 1]]}]}),
            json.dumps({"obstacles": [{"type": "cloud", "points": [[50.0, 0.0]] * 300}]}),
            # integers too large for a float (OverflowError, not a ValueError)
            b'{"obstacles": [{"type": "point", "p": [1' + b"0" * 400 + b", 0, 0]}]}",
            b'{"obstacles": [{"type": "sphere", "c": [1, 0, 0], "r": 1' + b"0" * 400 + b"}]}",
        ],
    )
    def test_cannot_tell(self, payload: bytes | str) -> None:
        """Not a report, body frame, malformed, inside a polygon's box, too many vertices:
        -inf, so the loop is woken and the full decoder judges it."""
        data = payload.encode() if isinstance(payload, str) else payload
        assert nearest_bound(data, [0.0, 0.0, 0.0]) == -math.inf


class TestBoundCache:
    """`BoundCache.nearest`: what `nearest_bound` answers, a repeat with a new stamp read from
    the boxes kept for its bytes."""

    @settings(max_examples=200, deadline=None)
    @given(
        st.lists(
            st.tuples(
                st.lists(primitives(), max_size=4),
                st.floats(NOW - 100.0, NOW + 100.0),
                vertex3,
                st.booleans(),
            ),
            min_size=1,
            max_size=12,
        ),
        st.integers(1, 4),
    )
    def test_same_answers_as_nearest_bound(
        self, stream: list[tuple[list[Primitive], float, list[float], bool]], size: int
    ) -> None:
        """Over a stream of reports, each either new obstacles or the last ones again with
        another stamp, at moving positions, through one small cache (so it fills and is
        forgotten): every answer is `nearest_bound`'s."""
        cache = BoundCache(size)
        last: list[Primitive] = []
        for prims, stamp, position, repeat in stream:
            chosen = last if repeat and last else prims
            last = chosen
            payload = encode_report(chosen, stamp=stamp)
            assert cache.nearest(payload, position) == nearest_bound(payload, position)

    @settings(max_examples=200, deadline=None)
    @given(st.lists(report_obj, min_size=1, max_size=6), vertex3)
    def test_random_report_shapes_same_answers(
        self, objs: list[dict[str, Any]], position: list[float]
    ) -> None:
        """Random report-shaped JSON, each twice (the second time from the cache)."""
        cache = BoundCache()
        for obj in objs:
            payload = json_dump(obj)
            for _ in range(2):
                assert cache.nearest(payload, position) == nearest_bound(payload, position)

    @settings(max_examples=200, deadline=None)
    @given(
        st.lists(st.tuples(st.lists(primitives(), max_size=3), st.booleans()), max_size=8),
        st.lists(vertex3.map(tuple), min_size=1, max_size=3),
    )
    def test_one_position_tuple_a_tick_same_answers(
        self, stream: list[tuple[list[Primitive], bool]], ticks: list[tuple[float, ...]]
    ) -> None:
        """As the daemon asks: one position tuple a tick, every report of the tick (new
        obstacles or the last again) measured from it, the answer kept for that tuple; then
        the next tick's. Every answer is `nearest_bound`'s."""
        cache = BoundCache()
        for position in ticks:
            last: list[Primitive] = []
            for k, (prims, repeat) in enumerate(stream):
                chosen = last if repeat and last else prims
                last = chosen
                payload = encode_report(chosen, stamp=NOW + k)
                for _ in range(2):
                    assert cache.nearest(payload, position) == nearest_bound(payload, position)

    def test_moved_obstacles_are_measured_anew(self) -> None:
        """A report whose obstacles moved, with the same stamp bytes or another, is not taken
        for the one kept: the bound follows the new sphere."""
        cache = BoundCache()
        here = [0.0, 0.0, 0.0]

        def report(x: float, stamp: float) -> bytes:
            body = {"stamp": stamp, "obstacles": [{"type": "sphere", "c": [x, 0, 0], "r": 1}]}
            return json.dumps(body).encode()

        assert cache.nearest(report(10.0, NOW), here) == pytest.approx(9.0, abs=1e-5)
        assert cache.nearest(report(10.0, NOW + 1.0), here) == pytest.approx(9.0, abs=1e-5)
        assert cache.nearest(report(3.0, NOW + 1.0), here) == pytest.approx(2.0, abs=1e-5)
        assert cache.nearest(report(3.0, NOW + 2.5), [1.0, 0.0, 0.0]) == pytest.approx(
            1.0, abs=1e-5
        )

    def test_a_repeat_is_not_parsed_again(self) -> None:
        """The second report of the same obstacles with a new stamp is answered from the boxes
        kept: one entry for both (the stamp's number is all that differs)."""
        cache = BoundCache()
        for stamp in (NOW, NOW + 0.1, NOW + 12.25):
            body = {"ttl": 5.0, "obstacles": [{"type": "point", "p": [4, 3, 0]}], "stamp": stamp}
            assert cache.nearest(json.dumps(body).encode(), [0.0, 0.0, 0.0]) == pytest.approx(
                5.0, abs=1e-5
            )
        assert len(cache._boxes) == 1


def outcome(decode: Any, *args: Any) -> tuple[Any, ...]:
    """``decode(*args)``'s answer as a comparable value: the error's text, or the report's
    frame, stamp, ttl and its primitives bit for bit."""
    try:
        report = decode(*args)
    except ReportError as err:
        return ("error", str(err))
    prims = tuple((p.kind, p.radius, p.points.shape, p.points.tobytes()) for p in report.obstacles)
    return ("report", report.frame, report.stamp, report.ttl, prims)


# Stamp texts: JSON numbers of every form, near and far from NOW (a future one refused), and
# texts that are not JSON numbers (the full decode says what is wrong with each).
STAMP_TEXTS = st.one_of(
    st.floats(NOW - 50.0, NOW + 5.0).map(lambda v: repr(v).encode()),
    st.integers(int(NOW) - 50, int(NOW) + 5).map(lambda v: str(v).encode()),
    st.sampled_from(
        [
            b"1.7655e9",
            b"1765500000.5E0",
            b"-0",
            b"0.0",
            b"1e400",
            b"9" * 5000,
            b"01",
            b"1.",
            b"+5",
            b"--1",
            b"1e",
            b".5",
            b"1.2.3",
            b"1765500000-1",
            b"NaN",
            b"null",
            b'"1"',
        ]
    ),
)


def with_stamp(obj: dict[str, Any], text: bytes, spaced: bool) -> bytes:
    """``obj`` without its stamp, as JSON, with ``"stamp": text`` first."""
    rest = json_dump({k: v for k, v in obj.items() if k != "stamp"})
    return b'{"stamp"' + (b" :  " if spaced else b":") + text + b", " + rest[1:]


class TestRepeatDecoder:
    """`RepeatDecoder.decode`: exactly `decode_report`'s answer, a repeat with a new stamp
    taken from the report kept."""

    @settings(max_examples=300, deadline=None)
    @given(
        st.lists(
            st.tuples(st.one_of(report_obj, st.just(CONTRACT_EXAMPLE)), st.booleans()),
            min_size=1,
            max_size=4,
        ),
        st.lists(STAMP_TEXTS, min_size=1, max_size=6),
        st.sampled_from([LIMITS, SMALL]),
    )
    def test_same_answers_as_decode_report(
        self,
        objs: list[tuple[dict[str, Any], bool]],
        stamps: list[bytes],
        limits: ReportLimits,
    ) -> None:
        """Random reports (valid or not), each sent with a run of stamp texts, the sources
        interleaved: every answer, report or error, is decode_report's."""
        decoder = RepeatDecoder(size=2)
        for i, (obj, spaced) in enumerate(objs):
            for text in stamps:
                payload = with_stamp(obj, text, spaced)
                source = f"s{i % 3}"
                got = outcome(decoder.decode, source, payload, JSON, None, NOW, limits)
                assert got == outcome(decode_report, payload, JSON, None, NOW, limits)

    def test_a_repeat_keeps_the_decoded_obstacles(self) -> None:
        """The same obstacles with a new stamp: the report kept, with that stamp (the same
        primitives, not decoded again); other obstacles, or another source: decoded."""
        decoder = RepeatDecoder()
        body = {"obstacles": [{"type": "sphere", "c": [4.0, 3.0, 0.0], "r": 1.0}]}
        first = decoder.decode(
            "a", with_stamp(body, b"1765500000.0", False), JSON, None, NOW, LIMITS
        )
        again = decoder.decode(
            "a", with_stamp(body, b"1765500000.1", False), JSON, None, NOW, LIMITS
        )
        assert again.obstacles is first.obstacles and again.stamp == 1765500000.1
        other = decoder.decode(
            "b", with_stamp(body, b"1765500000.2", False), JSON, None, NOW, LIMITS
        )
        assert other.obstacles is not first.obstacles
        moved = {"obstacles": [{"type": "sphere", "c": [5.0, 3.0, 0.0], "r": 1.0}]}
        shifted = decoder.decode(
            "a", with_stamp(moved, b"1765500000.3", False), JSON, None, NOW, LIMITS
        )
        assert shifted.obstacles is not first.obstacles
        assert shifted.obstacles[0].points.tolist() == [[5.0, 3.0, 0.0]]

    def test_a_stamp_in_an_obstacle_is_never_taken_for_the_report_s(self) -> None:
        """Two "stamp" keys (one in an obstacle: unknown there): refused every time, as
        decode_report refuses it, whatever the numbers."""
        decoder = RepeatDecoder()
        for stamp in (b"1765500000.0", b"1765500000.5"):
            payload = (
                b'{"stamp": ' + stamp + b', "obstacles": [{"type": "point", "p": [1.0, 2.0], '
                b'"stamp": ' + stamp + b"}]}"
            )
            got = outcome(decoder.decode, "a", payload, JSON, None, NOW, LIMITS)
            assert got[0] == "error"
            assert got == outcome(decode_report, payload, JSON, None, NOW, LIMITS)


class TestSimpleFastPath:
    @settings(max_examples=200, deadline=None)
    @given(
        st.lists(
            primitives().filter(lambda p: p.kind in ("point", "sphere", "segment")), max_size=4
        )
    )
    def test_points_spheres_segments_decode_as_the_general_parser_reads_them(
        self, prims: list[Primitive]
    ) -> None:
        """Float points, spheres and segments (`_fast_simple`) decode to exactly what
        `parse_obstacle` makes of the same dicts."""
        payload = encode_report(prims, stamp=NOW)
        report = decode_report(payload, JSON, None, NOW, LIMITS)
        items = json.loads(payload)["obstacles"]
        assert len(report.obstacles) == len(items)
        for got, item in zip(report.obstacles, items, strict=True):
            want = parse_obstacle(item, "x", ReportError, None, LIMITS.max_coordinate_m)
            assert (got.kind, got.radius) == (want.kind, want.radius)
            np.testing.assert_array_equal(got.points, want.points)

    @pytest.mark.parametrize(
        ("obstacle", "path"),
        [
            ({"type": "sphere", "c": [1.0, 2.0], "r": 0.0}, "obstacles[1].r"),
            ({"type": "sphere", "c": [1.0, 2.0]}, "obstacles[1].r"),
            ({"type": "point", "p": [1.0, 2.0], "q": 1.0}, "obstacles[1].q"),
            ({"type": "segment", "a": [1.0, 2.0], "b": [1.0, 2.0, 3.0]}, "obstacles[1].b"),
            ({"type": "point", "p": [1.0, 2e7]}, "obstacles[1].p[1]"),
        ],
    )
    def test_what_the_fast_path_refuses_is_named_by_the_general_one(
        self, obstacle: dict[str, Any], path: str
    ) -> None:
        """A malformed simple primitive still gets the general parser's error and path."""
        assert error_of(with_obstacle(obstacle)).path == path
