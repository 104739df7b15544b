"""The service flying PX4's cascade (sitl/px4_control.py) in closed loop, in simulated time: the
daemon's decisions (service.tick, feed_forward_target) at 20 Hz on the stub's PX4 airframe at
100 Hz, with perfect fresh telemetry and no link. Deterministic, so it shows what the lag alone
does to the margin: the lag-free kinematic model keeps the keep-out with the old speed limits,
the PX4 cascade does not, and PX4's reaction time in the speed limits restores it (real PX4:
0.54 m from the wall before, 1.00 m after; docs/stub-fidelity.md, section PX4)."""

from __future__ import annotations

import math
from dataclasses import replace
from pathlib import Path

import numpy as np

from apf_companion import service
from apf_companion.config import parse_config
from apf_companion.daemon import PX4_REACTION_TIME_S, settings_from_config
from apf_companion.service import ServiceSettings, ServiceState, VehicleInput
from sitl.kinematics import Command, Limits, VehicleState
from sitl.kinematics import step as kinematic_step
from sitl.px4_control import Px4ControlState, Px4Gains
from sitl.px4_control import step as px4_step
from sitl.world import load_world

WALL = load_world(Path(__file__).resolve().parents[1] / "sitl_real" / "worlds" / "wall.yaml")
GOAL = np.array([14.0, 0.0, -3.0])
CONTROL_EVERY = 5  # physics steps per control tick: 20 Hz control on 100 Hz physics
DT = 0.01


def _settings(reaction_time_s: float) -> ServiceSettings:
    """The config file's defaults (radius 0.5 m + margin 0.5 m, 2 m/s, 2 m/s^2, its planner,
    the route off)."""
    config = parse_config(
        {
            "vehicle": {"radius_m": 0.5},
            # The route off (issue 23): this is the APF's approach into the wall, where the
            # lag shows; the route would go round the wall's end at its eased clearance.
            "planner": {"g0": 1.0, "step": 0.1, "goal_tolerance": 0.3, "route": False},
            "control": {"safety_margin_m": 0.5, "max_speed_m_s": 2.0, "max_accel_m_s2": 2.0},
        }
    )
    return replace(settings_from_config(config), reaction_time_s=reaction_time_s)


def _closest(reaction_time_s: float, px4: bool) -> float:
    """The closest the vehicle came to the wall on its way to the goal (it must get there)."""
    settings = _settings(reaction_time_s)
    state, error = service.set_waypoints(
        ServiceState(), (GOAL,), WALL.obstacles, settings.keep_out_m
    )
    assert error is None
    vehicle = VehicleState(position=(0.0, 0.0, -3.0), on_ground=False)
    control = Px4ControlState()
    limits = Limits(max_speed_m_s=12.0 if px4 else 5.0)
    command = Command(position=vehicle.position)
    closest = math.inf
    decision_state = ""
    for k in range(round(60.0 / DT)):
        if k % CONTROL_EVERY == 0:
            position = np.array(vehicle.position)
            vin = VehicleInput(0.1, position, np.array(vehicle.velocity), 0.02, 0.0, True, True)
            decision, state = service.tick(vin, WALL.obstacles, None, state, settings)
            decision_state = decision.state
            if decision_state == "reached":
                break
            if decision.setpoint is not None:
                target = service.feed_forward_target(decision, position, CONTROL_EVERY * DT)
                assert target is not None
                velocity = None if decision.velocity is None else tuple(decision.velocity)
                command = Command(position=tuple(target), velocity=velocity)
        if px4:
            vehicle, control = px4_step(vehicle, control, command, limits, Px4Gains(), DT)
        else:
            vehicle = kinematic_step(vehicle, command, limits, DT)
        closest = min(closest, WALL.clearance(vehicle.position))
    assert decision_state == "reached"
    return closest


KEEP_OUT_M = 1.0


def test_the_lag_free_model_keeps_the_keep_out_without_a_reaction_time() -> None:
    """What the stub showed before: no reaction time needed, no intrusion."""
    assert _closest(0.0, px4=False) >= KEEP_OUT_M


def test_px4s_cascade_eats_the_margin_without_a_reaction_time() -> None:
    """The stub's PX4 now shows issue 12's problem: into the keep-out with the old limits."""
    assert _closest(0.0, px4=True) < KEEP_OUT_M


def test_px4s_reaction_time_keeps_the_keep_out() -> None:
    """With the daemon's PX4 reaction time the keep-out holds, with room to spare."""
    assert _closest(PX4_REACTION_TIME_S, px4=True) >= KEEP_OUT_M


def test_px4_settings_keep_the_line_to_the_carrot_beyond_the_keep_out_by_the_turn_allowance() -> (
    None
):
    """PX4 cuts inside the line to its setpoint as it rounds an obstacle's end (the real PX4,
    route off: 0.85-0.92 m of the 1.0 m keep-out without the allowance, 1.04-1.11 m with it;
    docs/experiments.md): for PX4 the line from the vehicle to its first carrot keeps the
    keep-out plus the allowance from every surface, wherever round the wall's end the vehicle
    is; for ArduPilot, which flies the line, the keep-out (and it comes closer than PX4's)."""
    from apf_companion.daemon.inputs import PX4_TURN_ALLOWANCE_M, settings_for
    from apf_companion.links.mavlink.state import VehicleState as LinkState

    base = _settings(0.0)
    px4 = settings_for(base, LinkState(0.0, flavor="px4"))
    ardupilot = settings_for(base, LinkState(0.0, flavor="ardupilot"))
    assert px4.turn_allowance_m == PX4_TURN_ALLOWANCE_M > 0.0
    assert px4.line_clearance_m == px4.keep_out_m + PX4_TURN_ALLOWANCE_M
    assert ardupilot.line_clearance_m == ardupilot.keep_out_m
    world = load_world(
        Path(__file__).resolve().parents[1] / "sitl_real" / "worlds" / "wall-post.yaml"
    )
    goal = np.array([15.0, 0.5, -5.0])
    lines = {}
    for name, settings in (("px4", px4), ("ardupilot", ardupilot)):
        closest = math.inf
        # south of the wall (x = 7, y -3..3) and beside its east end, moving east along it,
        # wherever a line could keep the flavour's clearance (the vehicle itself does)
        grid = [
            np.array([x, y, -5.0])
            for x in np.arange(5.5, 8.6, 0.25)
            for y in np.arange(3.0, 5.0, 0.1)
            if world.clearance((x, y, -5.0)) >= settings.line_clearance_m + 0.01
        ]
        for here in grid:
            state, error = service.set_waypoints(
                ServiceState(), (goal,), world.obstacles, settings.keep_out_m
            )
            assert error is None
            vin = VehicleInput(0.1, here, np.array([0.0, 0.5, 0.0]), 0.02, 0.0, True, True)
            decision, state = service.tick(vin, world.obstacles, None, state, settings)
            if decision.setpoint is not None and decision.state == "navigating":
                line = world.obstacles.segment_clearance(here, decision.setpoint)
                closest = min(closest, line)
        lines[name] = closest
    assert lines["px4"] >= px4.line_clearance_m - 1e-9, lines
    assert ardupilot.keep_out_m - 1e-9 <= lines["ardupilot"] < px4.line_clearance_m, lines


def test_px4_inside_the_turn_allowance_still_moves_on_without_coming_closer() -> None:
    """With a small margin (0.2 m: keep-out 0.7 m, the planner's clearance 0.8 m, the line's
    0.85 m) a PX4 vehicle 0.82 m from a long wall is outside the planner's clearance (no back
    -away) but inside the line's: every line starts at the vehicle, so it must not be held to
    0.85 m, or the carrot never leaves the vehicle and it hovers there for good. It moves on
    along the wall, its lines no closer than it already is, to the goal."""
    from apf_companion.daemon.inputs import settings_for
    from apf_companion.geometry import ObstacleSet, Primitive
    from apf_companion.links.mavlink.state import VehicleState as LinkState

    config = parse_config(
        {
            "vehicle": {"radius_m": 0.5},
            "planner": {"g0": 1.0, "step": 0.1, "goal_tolerance": 0.3, "route": False},
            "control": {"safety_margin_m": 0.2, "max_speed_m_s": 2.0, "max_accel_m_s2": 2.0},
        }
    )
    px4 = settings_for(settings_from_config(config), LinkState(0.0, flavor="px4"))
    assert px4.planner.robot_radius_m < 0.82 < px4.line_clearance_m
    wall = ObstacleSet.build(
        [Primitive("segment", np.array([[-20.0, 0.0], [20.0, 0.0]]), 0.1)], px4.planner.g0
    )
    here = np.array([0.0, 0.92, -3.0])  # 0.82 m from the wall's surface
    goal = np.array([10.0, 0.92, -3.0])
    state, error = service.set_waypoints(ServiceState(), (goal,), wall, px4.keep_out_m)
    assert error is None
    for _ in range(60):  # the vehicle flies 0.3 m towards each setpoint per tick
        vin = VehicleInput(0.1, here, np.zeros(3), 0.02, 0.0, True, True)
        decision, state = service.tick(vin, wall, None, state, px4)
        if decision.setpoint is None:
            continue
        line = wall.segment_clearance(here, decision.setpoint)
        assert line >= min(wall.distance(here), px4.line_clearance_m) - 1e-6
        offset = decision.setpoint - here
        here = here + offset * min(1.0, 0.3 / max(float(np.linalg.norm(offset)), 1e-9))
    assert float(np.linalg.norm(here[:2] - goal[:2])) < 1.0, here
