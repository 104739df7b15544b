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
