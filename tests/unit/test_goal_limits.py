"""Goal limits (issue 21, item 2): no goal or waypoint below ``mission.min_altitude_m`` above home
or farther than ``mission.max_distance_m`` from it, whatever brought it (the config, a Zenoh
goal, a waypoint list): one pure check, ``GoalLimits.violation``, used by the config parser and by
``service.set_waypoints``.
"""

from __future__ import annotations

import math

import numpy as np
from hypothesis import given
from hypothesis import strategies as st

from apf_companion.config import GoalLimits, parse_config
from apf_companion.geometry import ObstacleSet
from apf_companion.service import ServiceState, set_waypoints
from tests.unit.test_config import errors_of

EMPTY = ObstacleSet.empty()
LIMITS = GoalLimits(min_altitude_m=1.0, max_distance_m=1000.0)
coordinate = st.floats(-5000.0, 5000.0, allow_nan=False)


def vec(*values: float) -> np.ndarray:
    return np.array(values, dtype=np.float64)


class TestViolation:
    def test_a_sign_slip_in_ned_is_refused(self) -> None:
        """z = +2 is 2 m *below* home in NED: refused, and the message says why."""
        why = LIMITS.violation((5.0, 0.0, 2.0))
        assert why is not None and "below mission.min_altitude_m" in why and "z = -h" in why

    def test_a_goal_900_km_away_is_refused(self) -> None:
        why = LIMITS.violation((900_000.0, 0.0, -5.0))
        assert why is not None and "beyond mission.max_distance_m" in why

    def test_a_sensible_goal_passes(self) -> None:
        assert LIMITS.violation((30.0, -40.0, -5.0)) is None

    def test_measured_from_home_not_the_origin(self) -> None:
        """Home 3 m above the origin (z = -3): 2.5 m up from the origin is below 1 m above home;
        home 990 m north: a goal 20 m south of the origin is 1010 m from home."""
        assert LIMITS.violation((0.0, 0.0, -2.5), home=(0.0, 0.0, -3.0)) is not None
        assert LIMITS.violation((0.0, 0.0, -4.5), home=(0.0, 0.0, -3.0)) is None
        assert LIMITS.violation((-20.0, 0.0, -5.0), home=(990.0, 0.0, 0.0)) is not None
        assert LIMITS.violation((-20.0, 0.0, -5.0)) is None

    def test_a_2d_point_is_judged_at_its_flight_altitude(self) -> None:
        assert LIMITS.violation((5.0, 5.0), flat_altitude_m=0.5) is not None
        assert LIMITS.violation((5.0, 5.0), flat_altitude_m=5.0) is None
        assert LIMITS.violation((5.0, 5.0)) is None  # flown at the vehicle's own altitude

    def test_nan_is_refused(self) -> None:
        assert LIMITS.violation((math.nan, 0.0, -5.0)) is not None
        assert LIMITS.violation((0.0, 0.0, math.nan)) is not None

    @given(coordinate, coordinate, coordinate, coordinate, coordinate, coordinate)
    def test_property_refused_exactly_outside_the_limits(
        self, x: float, y: float, z: float, hx: float, hy: float, hz: float
    ) -> None:
        """Refused if and only if below the minimum above home or beyond the maximum from it."""
        why = LIMITS.violation((x, y, z), home=(hx, hy, hz))
        outside = hz - z < LIMITS.min_altitude_m or math.hypot(x - hx, y - hy) > 1000.0
        assert (why is not None) == outside


class TestSetWaypoints:
    def test_a_goal_below_the_minimum_is_refused_and_nothing_changes(self) -> None:
        state = ServiceState()
        after, error = set_waypoints(state, (vec(5.0, 0.0, 2.0),), EMPTY, 1.0, limits=LIMITS)
        assert after is state
        assert error is not None and error.startswith("waypoint 0 [5.00, 0.00, 2.00]")
        assert "refused" in error

    def test_one_bad_waypoint_refuses_the_whole_list(self) -> None:
        good = (vec(5.0, 0.0, -5.0), vec(10.0, 0.0, -5.0))
        state, error = set_waypoints(ServiceState(), good, EMPTY, 1.0, limits=LIMITS)
        assert error is None and len(state.waypoints) == 2
        bad = (vec(1.0, 0.0, -5.0), vec(2000.0, 0.0, -5.0))
        after, error = set_waypoints(state, bad, EMPTY, 1.0, limits=LIMITS)
        assert after is state and error is not None and error.startswith("waypoint 1 ")

    def test_the_default_limits_apply_without_being_asked(self) -> None:
        """A caller that passes no limits still gets the documented defaults."""
        _, error = set_waypoints(ServiceState(), (vec(0.0, 0.0, 0.0),), EMPTY, 1.0)
        assert error is not None and "min_altitude_m" in error

    def test_home_moves_the_check(self) -> None:
        goal = (vec(0.0, 0.0, -5.0),)
        _, error = set_waypoints(ServiceState(), goal, EMPTY, 1.0, home=vec(0.0, 0.0, -4.5))
        assert error is not None
        _, error = set_waypoints(ServiceState(), goal, EMPTY, 1.0, home=vec(0.0, 0.0, 0.0))
        assert error is None


class TestConfig:
    def test_defaults(self) -> None:
        mission = parse_config({"mission": {}}).mission
        assert (mission.min_altitude_m, mission.max_distance_m) == (1.0, 1000.0)
        assert mission.limits == GoalLimits(1.0, 1000.0)

    def test_the_configs_own_goal_is_checked_with_its_key_path(self) -> None:
        errors = errors_of({"mission": {"goal": [5, 0, 2]}})
        assert len(errors) == 1 and errors[0].startswith("mission.goal: [5, 0, 2] z 2 is -2.00")

    def test_each_waypoint_is_named(self) -> None:
        errors = errors_of({"mission": {"waypoints": [[1, 0, -5], [1, 2, "x"], [3000, 0, -5]]}})
        assert any(e.startswith("mission.waypoints[2]: [3000, 0, -5] is 3000.0 m") for e in errors)
        assert not any(e.startswith("mission.waypoints[0]") for e in errors)

    def test_2d_goals_fly_at_the_takeoff_altitude(self) -> None:
        errors = errors_of({"mission": {"goal": [5, 5], "takeoff_altitude_m": 0.5}})
        assert errors and errors[0].startswith("mission.goal: [5, 5] flown at")

    def test_limits_are_validated(self) -> None:
        errors = errors_of({"mission": {"min_altitude_m": -1, "max_distance_m": 0}})
        assert any(e.startswith("mission.min_altitude_m: ") for e in errors)
        assert any(e.startswith("mission.max_distance_m: ") for e in errors)

    def test_the_limits_are_the_users(self) -> None:
        data = {"mission": {"goal": [1500, 0, -0.5], "min_altitude_m": 0.2, "max_distance_m": 2000}}
        assert parse_config(data).mission.goal == (1500.0, 0.0, -0.5)
