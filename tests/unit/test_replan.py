""" "No safe step" in free space is re-planned, not held for good (issue 10, part 2).

The cause, found with the stub and reproduced here without it: the service restarts its carrot at
the vehicle's position (after a back-away, or when the vehicle lags more than the carrot's reach)
but used to keep the planner's boundary-following state. A restart next to the follower's hit
point read as a loop round the whole obstacle; each such loop halves the standoff, the second
ends the escape as "blocked", and a blocked planner state stays blocked on every later call, so
the service held for good 1.3 m from a wall whose end was open.

The flights below are pure: `service.tick` with a fixed obstacle snapshot, and the stub's own
kinematics (`sitl.kinematics.step`) as the vehicle, following the setpoints as the PX4 flavour
(position plus velocity feed-forward) or the ArduPilot flavour (position only) does.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from apf_companion import service
from apf_companion.config import parse_config
from apf_companion.daemon import settings_from_config
from apf_companion.geometry import FloatArray, ObstacleSet, Primitive
from apf_companion.planner import (
    FOLLOW_MAX_STEPS,
    PlannerState,
    follow_from,
    plan_step,
    restarted,
)
from apf_companion.service import REPLAN_WAYS, ServiceState, VehicleInput
from benchmarks.hold_campaign import draw_layout
from sitl.kinematics import Command, Limits, VehicleState, step

# The daemon at its defaults: radius 0.5, margin 0.5, g0 1, step 0.1, 2 m/s, 2 m/s^2.
SETTINGS = settings_from_config(parse_config({"mission": {"takeoff_altitude_m": 3.0}}))
ALT = -3.0
DT_S = 0.05  # the daemon's 20 Hz
SUBSTEPS = 5
MAX_SIM_S = 120.0
# The issue's world: a wall across the way at x = 6, y in [-3, 3], spheres beyond, goal (18, 1).
ISSUE_WORLD = (
    Primitive("segment", np.array([[6.0, -3.0], [6.0, 3.0]]), 0.0),
    Primitive("sphere", np.array([[9.0, 3.0]]), 0.8),
    Primitive("sphere", np.array([[11.0, -1.0]]), 1.0),
    Primitive("sphere", np.array([[13.5, 2.5]]), 0.7),
)
ISSUE_GOAL = np.array([18.0, 1.0])
# The APF's own re-planning, the route's last resort (issue 23): the tests that build a dead-end
# planner state fly with the route off, since the route's first plan replaces that state.
NO_ROUTE = service.replace(SETTINGS, planner=service.replace(SETTINGS.planner, route=False))
# Campaign layouts (benchmarks/hold_campaign.py) that held for good before the fix, PX4 flavour.
HELD_SEEDS = (2, 5, 7)


def fly(
    prims: tuple[Primitive, ...], goal: FloatArray, flavor: str
) -> tuple[str, float, float, list[str]]:
    """The mission from (0, 0) at 3 m: (outcome, sim seconds, smallest body clearance, the
    distinct reasons shown). Outcome: reached, held (every way tried, or 20 s in one hold)."""
    world = ObstacleSet.build(list(prims), cell_size_m=SETTINGS.planner.g0)
    state, error = service.set_waypoints(ServiceState(), (goal,), world, SETTINGS.keep_out_m)
    assert error is None
    vehicle = VehicleState(position=(0.0, 0.0, ALT), on_ground=False)
    limits = Limits(max_speed_m_s=5.0)
    clearance_m = math.inf
    reasons: list[str] = []
    held_since: float | None = None
    t = 0.0
    while t < MAX_SIM_S:
        vin = VehicleInput(
            0.0, np.array(vehicle.position), np.array(vehicle.velocity), 0.0, 0.0, True, True
        )
        decision, state = service.tick(vin, world, None, state, SETTINGS)
        if decision.reason and decision.reason not in reasons:
            reasons.append(decision.reason)
        if decision.state == "reached":
            return "reached", t, clearance_m, reasons
        if decision.state == "holding":
            held_since = t if held_since is None else held_since
            if t - held_since > 20.0 or "every way tried" in str(decision.reason):
                return "held", t, clearance_m, reasons
        else:
            held_since = None
        assert decision.setpoint is not None
        if flavor == "px4":
            target = service.feed_forward_target(decision, vin.position, DT_S)
            assert target is not None
            velocity = None if decision.velocity is None else tuple(decision.velocity)
            command = Command(position=tuple(target), velocity=velocity)
        else:
            command = Command(position=tuple(decision.setpoint))
        for _ in range(SUBSTEPS):
            vehicle = step(vehicle, command, limits, DT_S / SUBSTEPS)
            clearance_m = min(clearance_m, world.distance(np.array(vehicle.position)))
        t += DT_S
    return "timeout", t, clearance_m, reasons


@pytest.mark.parametrize("flavor", ["px4", "ardupilot"])
def test_issue_world_reaches_the_goal(flavor: str) -> None:
    """The issue's mission gets round the wall's end to the goal, without touching anything
    (before the fix the PX4 flavour held for good with "no safe step" next to the wall)."""
    outcome, t, clearance_m, reasons = fly(ISSUE_WORLD, ISSUE_GOAL, flavor)
    assert outcome == "reached", (t, reasons)
    assert clearance_m > SETTINGS.robot_radius_m


@pytest.mark.parametrize("seed", HELD_SEEDS)
def test_seeded_layouts_reach_the_goal(seed: int) -> None:
    """Seeded campaign layouts that used to hold for good reach their goals."""
    layout = draw_layout(seed)
    outcome, t, clearance_m, reasons = fly(layout.obstacles, layout.goal, "px4")
    assert outcome == "reached", (seed, t, reasons)
    assert clearance_m > SETTINGS.robot_radius_m


def _follow_state_at_hit(x: FloatArray, goal: FloatArray, world: ObstacleSet) -> PlannerState:
    """A follower that has left its hit point ``x`` (as after a few steps along the wall)."""
    state = follow_from(x, goal, world, SETTINGS.planner, 1)
    assert state is not None
    return state._replace(left_hit=True, follow_steps=12)


def test_a_restart_at_the_hit_point_is_no_loop() -> None:
    """The cause: a follower moved back next to its hit point took it for a loop round the wall
    and halved its standoff; `restarted` (what the service applies when it restarts the carrot)
    keeps the standoff and the follower steps on."""
    world = ObstacleSet.build([ISSUE_WORLD[0]], cell_size_m=1.0)
    x = np.array([4.64, 1.51, ALT])
    goal = np.array([18.0, 1.0, ALT])
    state = _follow_state_at_hit(x, goal, world)
    standoff = state.follow_standoff_m
    looped = plan_step(x, goal, world, SETTINGS.planner, state)
    assert looped.state.loops == 1 and looped.state.follow_standoff_m < standoff
    fresh = plan_step(x, goal, world, SETTINGS.planner, restarted(state))
    assert fresh.status == "escaping"
    assert (fresh.state.loops, fresh.state.follow_standoff_m) == (0, standoff)


def test_follow_from_takes_the_side_asked() -> None:
    """`follow_from` on side 1 and side -1 walks along the wall in opposite directions."""
    world = ObstacleSet.build([ISSUE_WORLD[0]], cell_size_m=1.0)
    x = np.array([4.6, 0.0, ALT])
    goal = np.array([18.0, 0.0, ALT])
    moves = []
    for side in (1, -1):
        state = follow_from(x, goal, world, SETTINGS.planner, side)
        assert state is not None and state.mode == "follow"
        moves.append(plan_step(x, goal, world, SETTINGS.planner, state).setpoint[1] - x[1])
    assert moves[0] * moves[1] < 0
    assert follow_from(x, goal, ObstacleSet.empty(), SETTINGS.planner, 1) is None


def _blocked_state(x: FloatArray, goal: FloatArray, world: ObstacleSet) -> ServiceState:
    """A mission whose planner state is a dead end in free space: a follower that has used up
    its steps (as one caught in a pinch between two spheres does, seen in the campaign)."""
    state, error = service.set_waypoints(ServiceState(), (goal,), world, SETTINGS.keep_out_m)
    assert error is None
    stale = _follow_state_at_hit(x, goal, world)._replace(follow_steps=FOLLOW_MAX_STEPS)
    assert plan_step(x, goal, world, SETTINGS.planner, restarted(stale)).status == "blocked"
    return service.ServiceState(
        waypoints=state.waypoints, planner=stale, state="navigating", active_goal=goal
    )


def _at(x: FloatArray) -> VehicleInput:
    return VehicleInput(0.1, x, np.zeros(3), 0.05, 0.0, True, True)


def test_a_dead_end_planner_state_is_replanned_at_once() -> None:
    """A planner state that finds no safe step in free space is replaced by a fresh plan in the
    same tick: the vehicle moves on, and the status says it is re-planning."""
    world = ObstacleSet.build([ISSUE_WORLD[0]], cell_size_m=1.0)
    x = np.array([4.64, 1.51, ALT])
    goal = np.array([18.0, 1.0, ALT])
    decision, state = service.tick(_at(x), world, None, _blocked_state(x, goal, world), NO_ROUTE)
    assert decision.state == "navigating" and decision.velocity is not None
    assert decision.reason == f"re-planning after no safe step: {REPLAN_WAYS[0]}"
    assert state.replans == 1


def test_every_way_tried_holds_and_says_so() -> None:
    """Once every way has failed since the last progress, the hold is for good and its reason
    lists the ways; progress (g0 closer to the goal) makes them all available again."""
    world = ObstacleSet.build([ISSUE_WORLD[0]], cell_size_m=1.0)
    x = np.array([4.64, 1.51, ALT])
    goal = np.array([18.0, 1.0, ALT])
    to_goal_m = float(np.linalg.norm(goal - x))
    tried = service.replace(
        _blocked_state(x, goal, world), replans=len(REPLAN_WAYS), replan_from_m=to_goal_m
    )
    decision, _ = service.tick(_at(x), world, None, tried, NO_ROUTE)
    assert decision.state == "holding" and decision.velocity is None
    assert decision.reason == "no safe step: every way tried (" + ", ".join(REPLAN_WAYS) + ")"
    progressed = service.replace(tried, replan_from_m=to_goal_m + 2.0 * SETTINGS.planner.g0)
    decision, state = service.tick(_at(x), world, None, progressed, NO_ROUTE)
    assert decision.state == "navigating" and state.replans == 1


def test_boxed_in_every_way_fails_in_one_tick() -> None:
    """Boxed in, no way works: the hold for good comes at once, saying every way was tried."""
    half = SETTINGS.planner.robot_radius_m + 0.01
    box = [[-half, -half], [half, -half], [half, half], [-half, half], [-half, -half]]
    world = ObstacleSet.build([Primitive("polyline", np.array(box), 0.0)], cell_size_m=1.0)
    goal = np.array([10.0, 0.0, ALT])
    state, error = service.set_waypoints(ServiceState(), (goal,), world, SETTINGS.keep_out_m)
    assert error is None
    decision, _ = service.tick(_at(np.array([0.0, 0.0, ALT])), world, None, state, SETTINGS)
    assert decision.state == "holding" and "every way tried" in str(decision.reason)


def test_the_back_off_moves_away_then_plans_afresh() -> None:
    """When a fresh plan has not helped, the next way backs straight off the wall to the
    planner's clearance plus g0, then plans afresh from there."""
    world = ObstacleSet.build([ISSUE_WORLD[0]], cell_size_m=1.0)
    x = np.array([4.64, 1.51, ALT])
    goal = np.array([18.0, 1.0, ALT])
    to_goal_m = float(np.linalg.norm(goal - x))
    state = service.replace(_blocked_state(x, goal, world), replans=1, replan_from_m=to_goal_m)
    clear_to_m = SETTINGS.planner.robot_radius_m + SETTINGS.planner.g0
    backed = 0
    for _ in range(200):
        decision, state = service.tick(_at(x), world, None, state, NO_ROUTE)
        if "backing away" not in str(decision.reason):
            break
        assert decision.velocity is not None and decision.velocity[0] < 0.0
        x = x + decision.velocity * DT_S
        backed += 1
    else:
        pytest.fail("the back-off never ended")
    assert backed > 0 and world.distance(x) >= clear_to_m - 0.05
    assert decision.state == "navigating" and decision.velocity is not None
    assert state.backoff_to_m is None and state.replans == 2
