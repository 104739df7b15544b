"""The autopilot's mission items -> the service's legs, and global goals (service/plan.py)."""

from __future__ import annotations

import math

import pytest
from hypothesis import given
from hypothesis import strategies as st

from apf_companion.geo import ned_to_global
from apf_companion.service.plan import (
    DO_CHANGE_SPEED,
    NAV_LAND,
    NAV_RETURN_TO_LAUNCH,
    NAV_TAKEOFF,
    NAV_WAYPOINT,
    MissionError,
    MissionItemIn,
    global_point,
    plan_from_items,
)

ORIGIN = (47.397742, 8.545594, 488.0)
HOME = (47.3978, 8.5457, 490.0)  # a home that is not the EKF origin


def _wp(seq: int, north: float, east: float, up_rel: float, **kw: float) -> MissionItemIn:
    lat, lon, _ = ned_to_global(HOME, (north, east, 0.0))
    return MissionItemIn(seq, 6, NAV_WAYPOINT, x=round(lat * 1e7), y=round(lon * 1e7),
                         z=up_rel, **kw)  # fmt: skip


def _plan(items: list[MissionItemIn], **kw: object):  # type: ignore[no-untyped-def]
    args: dict = {"skip_home": False, "max_speed_m_s": 3.0, "max_coordinate_m": 1000.0}
    args.update(kw)
    return plan_from_items(items, ORIGIN, HOME, **args)


class TestConversion:
    @given(
        st.floats(-700, 700),
        st.floats(-700, 700),
        st.floats(-50, 120),
    )
    def test_relative_waypoint_lands_where_it_was_planned(
        self, north: float, east: float, up: float
    ) -> None:
        """A waypoint planned at (north, east) of home, up m above it, is flown there in the
        EKF origin's frame: home's offset from the origin plus the planned offset (1e7 degree
        rounding, about 1 cm)."""
        plan = _plan([_wp(0, north, east, up)])
        home_ned = global_point(ORIGIN, HOME, HOME[0], HOME[1], 0.0, relative=True)
        (leg,) = plan.legs
        assert leg.position is not None
        assert leg.position[0] == pytest.approx(home_ned[0] + north, abs=0.02)
        assert leg.position[1] == pytest.approx(home_ned[1] + east, abs=0.02)
        assert leg.position[2] == pytest.approx(ORIGIN[2] - (HOME[2] + up), abs=1e-6)

    def test_amsl_frame(self) -> None:
        """GLOBAL_INT: the altitude is above mean sea level, not above home."""
        item = MissionItemIn(0, 5, NAV_WAYPOINT, x=473977420, y=85455940, z=500.0)
        (leg,) = _plan([item]).legs
        assert leg.position is not None and leg.position[2] == pytest.approx(488.0 - 500.0)

    def test_params_and_speed(self) -> None:
        """Hold (param1), acceptance radius (param2, 0 -> configured), speed capped."""
        items = [
            MissionItemIn(0, 6, NAV_TAKEOFF, z=5.0),
            _wp(1, 10, 0, 5, param1=2.0, param2=1.5),
            MissionItemIn(2, 2, DO_CHANGE_SPEED, param1=1, param2=9.0),
            _wp(3, 20, 0, 5),
            MissionItemIn(4, 6, NAV_LAND, x=0, y=0, z=0.0),
        ]
        plan = _plan(items)
        kinds = [leg.kind for leg in plan.legs]
        assert kinds == ["takeoff", "waypoint", "waypoint", "land"]
        take, one, three, land = plan.legs
        assert take.altitude_z == pytest.approx(488.0 - 495.0)
        assert (one.hold_s, one.acceptance_m, one.speed_m_s) == (2.0, 1.5, None)
        assert (three.acceptance_m, three.speed_m_s) == (None, 3.0)  # capped at the max
        assert land.position is not None and land.position[:2] == three.position[:2]  # type: ignore[index]
        assert land.lands and land.seq == 4

    def test_rtl_flies_home(self) -> None:
        """NAV_RETURN_TO_LAUNCH: home's north and east, then land."""
        plan = _plan([_wp(0, 30, 0, 5), MissionItemIn(1, 2, NAV_RETURN_TO_LAUNCH)])
        rtl = plan.legs[1]
        home_ned = global_point(ORIGIN, HOME, HOME[0], HOME[1], 0.0, relative=True)
        assert rtl.kind == "rtl" and rtl.lands
        assert rtl.position is not None and rtl.position[:2] == pytest.approx(home_ned[:2])

    def test_ardupilot_home_item_is_skipped(self) -> None:
        """skip_home: item 0 (ArduPilot's home) is not a leg."""
        home = MissionItemIn(0, 0, NAV_WAYPOINT, x=473978000, y=85457000, z=490.0)
        plan = _plan([home, _wp(1, 5, 5, 5)], skip_home=True)
        assert [leg.seq for leg in plan.legs] == [1] and plan.count == 2


class TestRefusals:
    @given(
        st.integers(0, 5),
        st.sampled_from([17, 18, 31, 82, 84, 85, 93, 177, 192]),
    )
    def test_unflown_command_refuses_naming_the_item(self, where: int, command: int) -> None:
        """Any NAV_ command not flown here (or a moving DO_) refuses the whole mission, naming
        its item number."""
        items = [_wp(i, 5 * i, 0, 5) for i in range(6)]
        items[where] = MissionItemIn(where, 6, command, x=items[where].x, y=items[where].y, z=5)
        with pytest.raises(MissionError, match=rf"mission item {where} "):
            _plan(items)

    @given(st.integers(0, 3), st.sampled_from([1, 2, 4, 7, 10, 11, 99]))
    def test_unflown_frame_refuses(self, where: int, frame: int) -> None:
        """Terrain, local and unknown frames refuse, naming the item and the frame."""
        items = [_wp(i, 5 * i, 0, 5) for i in range(4)]
        old = items[where]
        items[where] = MissionItemIn(where, frame, NAV_WAYPOINT, x=old.x, y=old.y, z=5)
        with pytest.raises(MissionError, match=rf"mission item {where} .*frame"):
            _plan(items)

    def test_do_items_skipped_with_one_warning_each(self) -> None:
        """DO_SET_SERVO, CONDITION_YAW: skipped, one warning each."""
        items = [_wp(0, 5, 0, 5), MissionItemIn(1, 2, 183), MissionItemIn(2, 2, 115),
                 _wp(3, 9, 0, 5)]  # fmt: skip
        plan = _plan(items)
        assert len(plan.legs) == 2
        assert len(plan.warnings) == 2 and "mission item 1" in plan.warnings[0]

    def test_too_far_from_home(self) -> None:
        """A waypoint beyond feeds.max_coordinate_m from home is refused."""
        with pytest.raises(MissionError, match=r"mission item 1 .*from home"):
            _plan([_wp(0, 5, 0, 5), _wp(1, 1500, 0, 5)])

    @given(st.floats().filter(lambda v: not (v >= 0 and math.isfinite(v))))
    def test_bad_params_refused(self, value: float) -> None:
        """A negative or non-finite hold or radius is refused, never flown."""
        for name in ("param1", "param2"):
            with pytest.raises(MissionError, match="mission item 0"):
                _plan([_wp(0, 5, 0, 5, **{name: value})])

    def test_empty_plan_refused(self) -> None:
        """Nothing that moves the vehicle: refused."""
        with pytest.raises(MissionError, match="no item"):
            _plan([MissionItemIn(0, 2, 183)])

    @given(st.floats(91, 1e6) | st.floats(-1e6, -91))
    def test_latitude_out_of_range(self, lat: float) -> None:
        """global_point refuses a latitude beyond the poles."""
        with pytest.raises(ValueError, match="latitude"):
            global_point(ORIGIN, HOME, lat, 8.0, 5.0, relative=True)

    def test_non_finite_refused(self) -> None:
        with pytest.raises(ValueError, match="finite"):
            global_point(ORIGIN, HOME, math.nan, 8.0, 5.0, relative=True)
