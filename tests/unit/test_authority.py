"""The pilot's authority (service/authority.py) through the pure tick: paused when anyone else
has the vehicle in the air, handed back, the mission ended by a landing or a disarm, a start in
the air. Time is only the ages the inputs carry.
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from apf_companion.service import (
    ServiceState,
    VehicleInput,
    end_mission,
    has_mission,
    observe,
    set_waypoints,
    tick,
)
from tests.unit.test_service import ALT, EMPTY, SETTINGS, make_settings, vec

PX4 = make_settings(stream_while_paused=True)
GOAL = (20.0, 0.0, ALT)


def flying(
    position: tuple[float, float, float] = (0.0, 0.0, ALT),
    mode: str = "GUIDED",
    ours: bool | None = None,
    armed: bool = True,
    airborne: bool | None = None,
    position_age_s: float = 0.05,
) -> VehicleInput:
    return VehicleInput(
        heartbeat_age_s=0.1,
        position=vec(*position),
        velocity=vec(0.0, 0.0, 0.0),
        position_age_s=position_age_s,
        yaw_rad=0.3,
        armed=armed,
        in_control_mode=mode in ("GUIDED", "OFFBOARD") if ours is None else ours,
        airborne=armed if airborne is None else airborne,
        mode=mode,
    )


def mission(*points: tuple[float, float, float], at_start: bool = False) -> ServiceState:
    state, error = set_waypoints(
        ServiceState(), tuple(vec(*p) for p in points), EMPTY, SETTINGS.keep_out_m, at_start
    )
    assert error is None
    return state


def fly(state: ServiceState, vin: VehicleInput, cfg=SETTINGS, ticks: int = 1):
    decision = None
    for _ in range(ticks):
        decision, state = tick(vin, EMPTY, None, state, cfg)
    assert decision is not None
    return decision, state


class TestTakeover:
    def test_a_mode_switch_in_the_air_pauses_and_keeps_the_place(self) -> None:
        state = mission((5.0, 0.0, ALT), GOAL)
        d, state = fly(state, flying((5.0, 0.0, ALT)))  # reaches the first waypoint
        assert state.index == 1 and d.state == "navigating"
        d, state = fly(state, flying((6.0, 0.0, ALT), mode="LOITER"))
        assert (d.state, d.reason) == ("paused", "pilot took over: mode LOITER")
        assert d.setpoint is None and d.velocity is None  # ArduPilot: nothing at all
        assert state.index == 1 and len(state.waypoints) == 2
        assert d.goal is not None and list(d.goal) == list(GOAL)  # the status shows what is kept
        # the pilot flies on in another mode: still paused, named by the current mode
        d, state = fly(state, flying((7.0, 3.0, ALT), mode="BRAKE"), ticks=5)
        assert (d.state, d.reason, d.setpoint) == ("paused", "pilot took over: mode BRAKE", None)
        assert state.index == 1

    def test_px4_streams_the_vehicles_own_fresh_position_while_paused(self) -> None:
        state = mission(GOAL)
        _, state = fly(state, flying(mode="OFFBOARD"), PX4)
        here = (3.0, -2.0, ALT - 1.0)
        d, state = fly(state, flying(here, mode="AUTO.LOITER"), PX4)
        assert (d.state, d.reason) == ("paused", "pilot took over: mode AUTO.LOITER")
        assert d.setpoint is not None and d.velocity is None
        np.testing.assert_array_equal(d.setpoint, vec(*here))
        assert d.yaw_rad == 0.3
        # stale: nothing motion-like at all
        d, _ = fly(state, flying(here, mode="AUTO.LOITER", position_age_s=5.0), PX4)
        assert (d.state, d.setpoint) == ("paused", None)

    def test_hand_back_replans_from_where_the_vehicle_is(self) -> None:
        state = mission(GOAL)
        _, state = fly(state, flying(), ticks=3)
        _, state = fly(state, flying((0.0, 8.0, ALT), mode="LOITER"), ticks=3)
        d, state = fly(state, flying((0.0, 8.0, ALT)))
        assert d.state == "navigating" and state.paused_mode is None
        assert d.setpoint is not None
        # the first step goes from the new place towards the goal, not back to the old path
        step = d.setpoint - vec(0.0, 8.0, ALT)
        to_goal = vec(*GOAL) - vec(0.0, 8.0, ALT)
        assert float(np.dot(step, to_goal)) > 0.0
        assert abs(float(d.setpoint[1]) - 8.0) < 1.0

    def test_a_new_goal_while_paused_waits_for_the_hand_back(self) -> None:
        state = mission(GOAL)
        _, state = fly(state, flying())
        _, state = fly(state, flying(mode="LOITER"))
        state, error = set_waypoints(state, (vec(0.0, 10.0, ALT),), EMPTY, SETTINGS.keep_out_m)
        assert error is None
        d, state = fly(state, flying(mode="LOITER"))
        assert d.state == "paused" and d.setpoint is None
        d, _ = fly(state, flying())
        assert d.state == "navigating" and d.goal is not None and d.goal[1] == 10.0

    def test_on_the_ground_a_mode_is_not_a_takeover(self) -> None:
        """Before take-off (the bring-up switches the mode there) nothing is paused."""
        state = mission(GOAL)
        d, _ = fly(state, flying((0.0, 0.0, 0.0), mode="STABILIZE", armed=False))
        assert d.state != "paused"

    def test_a_climb_interrupted_by_the_pilot_is_over_at_the_hand_back(self) -> None:
        state = replace(mission(GOAL), takeoff_point=vec(0.0, 0.0, ALT))
        _, state = fly(state, flying((0.0, 0.0, -1.0), mode="LOITER"))
        d, state = fly(state, flying((0.0, 0.0, -1.5)))
        assert state.takeoff_point is None and d.goal is not None and d.goal[0] == GOAL[0]


class TestEnd:
    def test_landing_after_a_takeover_ends_the_mission(self) -> None:
        state = mission(GOAL)
        _, state = fly(state, flying(), ticks=2)
        _, state = fly(state, flying(mode="LOITER"))
        d, state = fly(state, flying((1.0, 0.0, -0.1), mode="LOITER", airborne=False))
        assert not has_mission(state)
        assert (d.state, d.reason) == ("idle", "mission ended: landed in mode LOITER")
        # disarmed next: the mission stays ended, nothing to arm for
        d, state = fly(state, flying((1.0, 0.0, 0.0), mode="LOITER", armed=False))
        assert d.state == "idle" and not has_mission(state)

    def test_a_disarm_after_flying_ends_the_mission(self) -> None:
        state = mission(GOAL)
        _, state = fly(state, flying(), ticks=2)
        d, state = fly(state, flying((2.0, 0.0, 0.0), armed=False))
        assert (d.state, d.reason) == ("idle", "mission ended: disarmed in mode GUIDED")
        assert not has_mission(state) and not state.flown

    def test_a_disarm_before_lift_off_keeps_the_mission(self) -> None:
        """ArduCopter's auto-disarm on the ground before the climb: the bring-up tries again."""
        state = mission(GOAL)
        ground = (0.0, 0.0, 0.0)
        _, state = fly(state, flying(ground, armed=True, airborne=False))
        _, state = fly(state, flying(ground, armed=False))
        assert has_mission(state)

    def test_the_missions_own_land_is_not_a_takeover(self) -> None:
        """A mission that hands the vehicle to the autopilot's LAND (service.end_mission with
        to_autopilot) sees the mode change that follows as its own: paused, saying the landing,
        never "pilot took over"; a pilot's switch after a goal is reached still is one."""
        state = mission(GOAL)
        _, state = fly(state, flying(GOAL))  # in charge, at the goal
        landing = end_mission(state, "mission item 4: landing", to_autopilot=True)
        d, after = fly(landing, flying(GOAL, mode="LAND"))
        assert (d.state, d.reason) == ("paused", "mission item 4: landing: mode LAND")
        assert not after.taken_over and d.setpoint is None
        d, _ = fly(state, flying(GOAL, mode="LOITER"))
        assert (d.state, d.reason) == ("paused", "pilot took over: mode LOITER")
        # landed and disarmed: the hand-over to the autopilot is over with it
        _, down = fly(after, flying(GOAL, mode="LAND", armed=False, airborne=False))
        assert not down.handed_to_autopilot

    def test_a_new_goal_after_the_end_is_a_mission_again(self) -> None:
        state = mission(GOAL)
        _, state = fly(state, flying(), ticks=2)
        _, state = fly(state, flying(armed=False))
        assert not has_mission(state) and state.ended is not None
        state, _ = set_waypoints(state, (vec(*GOAL),), EMPTY, SETTINGS.keep_out_m)
        assert has_mission(state) and state.ended is None


class TestStartInTheAir:
    def test_in_guided_it_holds_where_it_is_until_a_goal(self) -> None:
        state = mission(GOAL, at_start=True)
        here = (4.0, 4.0, ALT)
        d, state = fly(state, flying(here))
        assert (d.state, d.reason) == ("idle", "started in the air: holding until a new goal")
        assert d.setpoint is not None and d.velocity is None
        np.testing.assert_allclose(d.setpoint, vec(*here))
        state, _ = set_waypoints(state, (vec(*GOAL),), EMPTY, SETTINGS.keep_out_m)
        d, _ = fly(state, flying(here))
        assert d.state == "navigating"

    def test_in_another_mode_it_waits_paused(self) -> None:
        state = mission(GOAL, at_start=True)
        d, state = fly(state, flying(mode="POSHOLD"))
        assert (d.state, d.reason) == ("paused", "waiting for hand-over: mode POSHOLD")
        assert d.setpoint is None
        d, _ = fly(state, flying())  # handed over: still no mission of its own
        assert d.state == "idle"

    def test_on_the_ground_the_config_mission_flies(self) -> None:
        state = mission(GOAL, at_start=True)
        _, state = fly(state, flying((0.0, 0.0, ALT), armed=False, airborne=False))
        assert has_mission(state) and not state.await_first_look


LOOKS = st.tuples(
    st.sampled_from(["GUIDED", "LOITER", "BRAKE", "LAND"]),
    st.booleans(),  # armed
    st.booleans(),  # airborne (when armed)
    st.booleans(),  # fresh position
)


@settings(max_examples=200, deadline=None)
@given(st.lists(LOOKS, min_size=1, max_size=30), st.booleans())
def test_never_a_motion_of_ours_while_someone_else_has_it(looks, px4) -> None:
    """Whatever the sequence of modes, arming and landings: in the air out of our mode the tick
    is ``paused``, sends no velocity and at most the vehicle's own fresh position, and never
    moves the place in the mission; observe is idempotent; and once the vehicle flew, a disarm
    leaves no mission to arm for."""
    cfg = PX4 if px4 else SETTINGS
    state = mission((5.0, 0.0, ALT), GOAL)
    rng = np.random.default_rng(len(looks))
    for mode, armed, up, fresh in looks:
        here = tuple(float(v) for v in rng.uniform(-3.0, 3.0, 3))
        vin = flying(
            here,  # type: ignore[arg-type]
            mode=mode,
            armed=armed,
            airborne=armed and up,
            position_age_s=0.05 if fresh else 5.0,
        )
        once = observe(state, vin)
        assert observe(once, vin) == once
        flew_before = state.flown
        before_index = state.index
        d, state = tick(vin, EMPTY, None, state, cfg)
        if armed and up and mode != "GUIDED":
            assert d.state == "paused" and d.velocity is None
            assert state.index == before_index
            if d.setpoint is not None:
                assert px4 and fresh
                np.testing.assert_array_equal(d.setpoint, vec(*here))
        if flew_before and not armed:
            assert not has_mission(state)


def test_observe_keeps_the_state_object_when_nothing_changes() -> None:
    """A steady flight in our mode: the same object back (the tick's memory stays small)."""
    state = replace(mission(GOAL), flown=True, in_charge=True)
    vin = flying()
    assert observe(state, vin) is state
