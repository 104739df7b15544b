"""Goal commands, status and state messages: exact decoding, JSON a consumer can always parse."""

from __future__ import annotations

import json
import math
from typing import Any

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from apf_companion.codec.messages import (
    GoalCommand,
    decode_goal,
    decode_state,
    encode_goal,
    encode_state,
    encode_status,
)
from apf_companion.errors import ReportError


def goal_error(obj: Any) -> ReportError:
    with pytest.raises(ReportError) as info:
        decode_goal(json.dumps(obj).encode())
    return info.value


class TestGoal:
    def test_position(self) -> None:
        """{"position": p} is a position goal with p as its only waypoint."""
        assert decode_goal(b'{"position": [1, 2, -3]}') == GoalCommand("position", ((1, 2, -3),))

    def test_waypoints_in_order(self) -> None:
        """{"waypoints": [...]} keeps the order."""
        goal = decode_goal(b'{"waypoints": [[0, 0], [1, 0], [1, 1]]}')
        assert goal.kind == "waypoints" and goal.waypoints == ((0, 0), (1, 0), (1, 1))

    def test_cancel(self) -> None:
        """{"cancel": true} is a cancel with no waypoints."""
        assert decode_goal(b'{"cancel": true}') == GoalCommand("cancel", ())

    @pytest.mark.parametrize(
        ("obj", "path"),
        [
            ({"cancel": False}, "cancel"),
            ({"cancel": 1}, "cancel"),
            ({"waypoints": []}, "waypoints"),
            ({"waypoints": [[0, 0], [1, 1, 1]]}, "waypoints[1]"),
            ({"waypoints": [[0, 0], [1, "a"]]}, "waypoints[1][1]"),
            ({"position": [1, 2], "speed": 3}, "payload"),  # the key is named in the reason
            ({"position": [1, 2], "cancel": True}, "payload"),
            ({}, "payload"),
            ({"position": [1]}, "position"),
            ({"position": [1, float("nan")]}, "payload"),
        ],
    )
    def test_rejected(self, obj: Any, path: str) -> None:
        """Each wrong goal names its field."""
        assert goal_error(obj).path == path

    def test_beyond_the_coordinate_limit(self) -> None:
        """A goal coordinate past feeds.max_coordinate_m is refused, naming it; within, taken."""
        far = json.dumps({"waypoints": [[1.0, 2.0, -3.0], [1.0, 2e6, -3.0]]}).encode()
        with pytest.raises(ReportError, match="max_coordinate_m") as info:
            decode_goal(far, 1e6)
        assert info.value.path == "waypoints[1][1]"
        assert decode_goal(far, 3e6).waypoints[1] == (1.0, 2e6, -3.0)

    def test_not_json(self) -> None:
        """Bytes that are no JSON object are rejected."""
        with pytest.raises(ReportError, match="bad JSON"):
            decode_goal(b"go north")

    @settings(max_examples=100, deadline=None)
    @given(
        st.one_of(
            st.builds(
                lambda p: GoalCommand("position", (p,)), st.tuples(*[st.floats(-1e9, 1e9)] * 3)
            ),
            st.lists(st.tuples(*[st.floats(-1e9, 1e9)] * 2), min_size=1, max_size=20).map(
                lambda ps: GoalCommand("waypoints", tuple(ps))
            ),
            st.just(GoalCommand("cancel", ())),
        )
    )
    def test_round_trip(self, goal: GoalCommand) -> None:
        """decode_goal(encode_goal(g)) == g."""
        assert decode_goal(encode_goal(goal)) == goal

    @settings(max_examples=200, deadline=None)
    @given(st.binary(max_size=80))
    def test_random_bytes_goal_or_report_error(self, payload: bytes) -> None:
        """Any bytes: a well-formed GoalCommand or ReportError, nothing else."""
        try:
            goal = decode_goal(payload)
        except ReportError:
            return
        assert goal.kind in ("position", "waypoints", "cancel")


class TestStatus:
    def test_non_finite_becomes_null(self) -> None:
        """nearest_obstacle = inf (no obstacle) is written as null, so strict parsers accept it."""
        body = json.loads(encode_status({"nearest_obstacle": math.inf, "x": [np.float64(1.5)]}))
        assert body == {"nearest_obstacle": None, "x": [1.5]}

    def test_numpy_and_tuples_become_json(self) -> None:
        """numpy arrays, integers and tuples are plain JSON lists and numbers."""
        status = {"position": np.array([1.0, 2.0]), "n": np.int64(3), "t": (1, 2), "ok": True}
        assert json.loads(encode_status(status)) == {
            "position": [1.0, 2.0],
            "n": 3,
            "t": [1, 2],
            "ok": True,
        }


class TestState:
    def test_round_trip(self) -> None:
        """encode_state then decode_state keeps position, velocity, global, stamp."""
        payload = encode_state(np.array([1.0, 2.0, -3.0]), [0.5, 0, 0], (47.1, 8.5, 400.0), 12.5)
        msg = decode_state(payload)
        assert msg.position == (1.0, 2.0, -3.0) and msg.velocity == (0.5, 0, 0)
        assert msg.global_position == (47.1, 8.5, 400.0) and msg.stamp == 12.5

    def test_global_optional(self) -> None:
        """Without a global position, global is null and decodes as None."""
        assert decode_state(encode_state([0, 0, 0], [0, 0, 0], None, 1.0)).global_position is None

    @pytest.mark.parametrize(
        ("obj", "path"),
        [
            ({"position": [0, 0, 0], "velocity": [0, 0], "stamp": 1}, "velocity"),
            ({"position": [0, 0, 0], "velocity": [0, 0, 0]}, "stamp"),
            (
                {"position": [0, 0, 0], "velocity": [0, 0, 0], "stamp": 1, "global": [91, 0, 0]},
                "global[0]",
            ),
            (
                {"position": [0, 0, 0], "velocity": [0, 0, 0], "stamp": 1, "global": [0, 0]},
                "global",
            ),
            ({"position": [0, 0, 0], "velocity": [0, 0, 0], "stamp": 1, "x": 0}, "x"),
        ],
    )
    def test_rejected(self, obj: Any, path: str) -> None:
        """Each wrong state message names its field."""
        with pytest.raises(ReportError) as info:
            decode_state(json.dumps(obj).encode())
        assert info.value.path == path


class TestGlobalGoals:
    def test_global_and_waypoints_global(self) -> None:
        """{"global": [lat, lon, alt]} and {"waypoints_global": [...]} decode as given."""
        one = decode_goal(b'{"global": [47.1, 8.5, 10]}')
        assert one.kind == "global" and one.waypoints == ((47.1, 8.5, 10.0),)
        many = decode_goal(b'{"waypoints_global": [[47.1, 8.5, 10], [47.2, 8.6, 12.5]]}')
        assert many.kind == "waypoints_global" and len(many.waypoints) == 2
        assert decode_goal(encode_goal(many)) == many

    def test_mission_start(self) -> None:
        """{"mission": "start"}: the autopilot's stored mission; anything else refused."""
        assert decode_goal(b'{"mission": "start"}').kind == "mission"
        with pytest.raises(ReportError, match="mission"):
            decode_goal(b'{"mission": "go"}')

    @given(
        st.floats(allow_nan=False, allow_infinity=False).filter(lambda v: abs(v) > 90),
    )
    def test_latitude_out_of_range_named(self, lat: float) -> None:
        """A latitude beyond the poles is refused, naming the field."""
        payload = json.dumps({"waypoints_global": [[47.0, 8.0, 5.0], [lat, 8.0, 5.0]]})
        with pytest.raises(ReportError, match=r"waypoints_global\[1\]\[0\]"):
            decode_goal(payload.encode())

    @pytest.mark.parametrize(
        "payload",
        [b'{"global": [47, 8]}', b'{"global": [47, 8, "x"]}', b'{"global": [47, 200, 3]}',
         b'{"waypoints_global": []}', b'{"global": 5}'],
    )  # fmt: skip
    def test_malformed_global_refused(self, payload: bytes) -> None:
        with pytest.raises(ReportError, match="global"):
            decode_goal(payload)
