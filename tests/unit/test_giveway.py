"""The fleet term of a tick (apf_companion.service.giveway): the APF's decision given way."""

from __future__ import annotations

import numpy as np

from apf_companion.config import FleetConfig
from apf_companion.fleet import Neighbour
from apf_companion.geometry import ObstacleSet, Primitive
from apf_companion.service import Decision, fleet_params, give_way, tick
from tests.unit.test_service import ALT, EMPTY, SETTINGS, make_settings, vec, vehicle, with_goal

PARAMS = fleet_params("v1", SETTINGS, FleetConfig(), 0.05, 1.0)


def head_on(distance_m: float = 6.0) -> Neighbour:
    return Neighbour("v2", vec(distance_m, 0.0, ALT), vec(-2.0, 0.0, 0.0), 0.0, 0.5)


def flying_north(world: ObstacleSet = EMPTY) -> tuple[Decision, np.ndarray]:
    vin = vehicle(velocity=(2.0, 0.0, 0.0))
    decision, _ = tick(vin, world, None, with_goal((20.0, 0.0, ALT), world=world), SETTINGS)
    assert decision.state == "navigating" and decision.velocity is not None
    return decision, vin.position  # type: ignore[return-value]


class TestGiveWay:
    def test_alone_the_decision_is_the_apf_s(self) -> None:
        """No other vehicle, or none in conflict: the decision itself, untouched."""
        decision, _ = flying_north()
        vin = vehicle(velocity=(2.0, 0.0, 0.0))
        assert give_way(decision, vin, (), EMPTY, SETTINGS, PARAMS, 0.0) is decision
        behind = Neighbour("v2", vec(-8.0, 0.0, ALT), vec(-2.0, 0.0, 0.0), 0.0, 0.5)
        assert give_way(decision, vin, (behind,), EMPTY, SETTINGS, PARAMS, 0.0) is decision

    def test_head_on_turns_right_and_says_so(self) -> None:
        """Head-on: the velocity and the target turn right (east, in NED), the reason names
        the vehicle given way to."""
        decision, position = flying_north()
        vin = vehicle(velocity=(2.0, 0.0, 0.0))
        out = give_way(decision, vin, (head_on(),), EMPTY, SETTINGS, PARAMS, 0.0)
        assert out.velocity is not None and out.setpoint is not None
        assert out.velocity[1] > 0.2 and out.setpoint[1] - position[1] > 0.1
        assert out.reason == "giving way to v2"
        offset = out.setpoint - position
        assert abs(offset[0] * out.velocity[1] - offset[1] * out.velocity[0]) < 1e-9  # along it

    def test_a_hold_stays_a_hold(self) -> None:
        """Only a navigating decision is touched."""
        hold = Decision("holding", "told to", vec(0, 0, ALT), None, 0.0, None, 1.0, None)
        vin = vehicle(velocity=(0.0, 0.0, 0.0))
        assert give_way(hold, vin, (head_on(1.0),), EMPTY, SETTINGS, PARAMS, 0.0) is hold

    def test_static_keep_out_kept(self) -> None:
        """A wall on the right, where the fleet term would turn: the target is shortened or
        the vehicle stops, never a straight line into the wall's keep-out."""
        wall = ObstacleSet.build(
            [Primitive("segment", np.array([[-5.0, 0.8, ALT], [10.0, 0.8, ALT]]), 0.0)],
            cell_size_m=SETTINGS.planner.g0,
        )
        cfg = make_settings(safety_margin_m=0.2)
        decision, _ = flying_north(EMPTY)
        vin = vehicle(velocity=(2.0, 0.0, 0.0))
        params = fleet_params("v1", cfg, FleetConfig(), 0.05, 1.0)
        out = give_way(decision, vin, (head_on(3.0),), wall, cfg, params, 0.0)
        assert out.setpoint is not None and out.reason == "giving way to v2"
        assert wall.segment_clearance(vin.position, out.setpoint) >= cfg.keep_out_m  # type: ignore[arg-type]

    def test_px4_turn_allowance_kept_on_the_line(self) -> None:
        """On PX4 the fleet's target keeps the carrot's line rule: the keep-out plus the turn
        allowance (ServiceSettings.line_clearance_m), not the keep-out alone."""
        wall = ObstacleSet.build(
            [Primitive("segment", np.array([[-5.0, 1.0, ALT], [10.0, 1.0, ALT]]), 0.0)],
            cell_size_m=SETTINGS.planner.g0,
        )
        cfg = make_settings(safety_margin_m=0.2, turn_allowance_m=0.15)
        decision, _ = flying_north(EMPTY)
        vin = vehicle(velocity=(2.0, 0.0, 0.0))
        params = fleet_params("v1", cfg, FleetConfig(), 0.05, 1.0)
        out = give_way(decision, vin, (head_on(3.0),), wall, cfg, params, 0.0)
        assert out.setpoint is not None and out.reason == "giving way to v2"
        assert cfg.line_clearance_m > cfg.keep_out_m
        clearance = wall.segment_clearance(vin.position, out.setpoint)  # type: ignore[arg-type]
        assert clearance >= cfg.line_clearance_m
        assert out.setpoint[1] > 0.05  # type: ignore[index]  # still turned right, shortened
