"""The daemon flies a real ArduCopter SITL (APF_ARDUCOPTER_SITL), judged by the autopilot's own
LOCAL_POSITION_NED on a second link (tests/sitl_real/flight.py).

Speed-up: these flights run ArduCopter at ``--speedup 1``. The daemon's control loop, its
timeouts and the relay run on the wall clock, so a speed-up K would stretch every delay of the
loop (a 50 ms tick, the link) K times in the vehicle's time: the closed loop flown would not be
the one a real vehicle flies. Only the boot could go faster, and it is a fixed 10-20 s.
"""

from __future__ import annotations

import math
import time
from pathlib import Path

import numpy as np

from tests.sitl_real.flight import Flight, flight_metrics, real_flight

WORLD = Path(__file__).parent / "worlds" / "posts.yaml"
GOAL = (12.0, 0.0)
ALTITUDE_M = 3.0
FLIGHT_S = 120.0  # the take-off and 12 m at up to 2 m/s take about 30 s; loaded CI is slower
MAV_CMD_NAV_TAKEOFF = 22
MAV_CMD_COMPONENT_ARM_DISARM = 400
GUIDED = 4
CLIMB_TOLERANCE_M = 0.3  # the daemon's goal tolerance in this config
# The daemon's carrot runs at most the braking distance at full speed (2 m/s, 2 m/s^2: 1 m) plus
# one planner step (0.2 m) ahead of the vehicle: the farthest a last target can be.
CARROT_REACH_M = 1.0 + 0.2
OVERSHOOT_M = 0.3  # ArduCopter's position controller settling on a target, measured < 0.1 m
BRAKE_OVERSHOOT_M = 0.6  # ... and braking hard onto one close ahead


def mid_flight(flight: Flight) -> None:
    """Until the autopilot reports the vehicle at the take-off altitude, moving, 3 m out."""
    flight.observer.wait_for(
        lambda s: s.position[0] > 3.0 and s.speed_m_s > 0.5 and -s.position[2] > 2.5,
        FLIGHT_S,
        "the vehicle 3 m out on its way",
    )


def test_takes_off_then_flies_round_the_posts(tmp_path: Path) -> None:
    """Armed once, one NAV_TAKEOFF, no position target until ArduCopter has climbed to the
    take-off altitude (it would end the climb), then to the goal round the posts learnt from
    the feed: reached, no collision, never more than 0.1 m inside the keep-out."""
    with real_flight(tmp_path, "arducopter", WORLD, ALTITUDE_M, relay=True) as flight:
        flight.start_daemon_process()
        reached = flight.wait_goal(FLIGHT_S)
        sent = flight.relay.messages()
        samples = flight.observer.since(flight.started_m)
        diagnostics = flight.diagnostics()
        assert flight.sigterm_daemon() == 0, diagnostics
    commands = [m for m in sent if m.name == "COMMAND_LONG"]
    takeoffs = [m for m in commands if m.command == MAV_CMD_NAV_TAKEOFF]
    arms = [m for m in commands if m.command == MAV_CMD_COMPONENT_ARM_DISARM]
    assert len(takeoffs) == 1 and len(arms) == 1, (commands, diagnostics)
    targets = [m for m in sent if m.name == "SET_POSITION_TARGET_LOCAL_NED"]
    after = [m for m in targets if m.t > takeoffs[0].t]
    assert after, diagnostics
    # What the autopilot reported last before the first target after NAV_TAKEOFF: the climb done.
    before = [s for s in samples if s.t <= after[0].t]
    altitude_then = -before[-1].position[2]
    assert altitude_then >= ALTITUDE_M - CLIMB_TOLERANCE_M - 0.1, (altitude_then, diagnostics)
    flown = [s for s in samples if s.t >= after[0].t]
    positions = np.array([s.position for s in flown])
    keep_out = flight.keep_out_m
    metrics = flight_metrics(
        flown, flight.world, GOAL, ALTITUDE_M, flight.world.robot_radius_m, keep_out
    )
    assert metrics.reached and reached is not None
    assert not metrics.collided, metrics
    assert metrics.min_clearance_m >= keep_out - 0.1, metrics
    # It went round the first post (on the line), not through it.
    assert float(np.max(np.abs(positions[:, 1]))) > 0.5


def test_sigterm_mid_flight_holds_where_it_is(tmp_path: Path) -> None:
    """SIGTERM on the way: the daemon exits 0 after one last position-only target; ArduCopter
    holds that target (ModeGuided::pos_control_run keeps it for ever), so the vehicle stops
    within its braking distance and stays, still in GUIDED and armed: no fly-away."""
    with real_flight(tmp_path, "arducopter", WORLD, ALTITUDE_M, relay=True) as flight:
        flight.start_daemon_process()
        mid_flight(flight)
        at_stop = flight.observer.latest()
        assert at_stop is not None
        assert flight.sigterm_daemon() == 0, flight.diagnostics()
        time.sleep(10.0)
        after = flight.observer.since(at_stop.t)
        heartbeat = flight.observer.wait_heartbeat()
    # The final hold is the stop point (service.stop_point: braking at max_accel_m_s2) from a
    # position up to a tick and a link old; ArduCopter's jerk-limited braking overshoots it
    # (measured 0.4 m from 1 m/s, AC_PosControl::input_pos_NEU_cm shapes with WPNAV_JERK).
    v = at_stop.speed_m_s
    brake_m = v**2 / (2.0 * 2.0) + 0.2 * v + BRAKE_OVERSHOOT_M
    start = np.array(at_stop.position)
    drift = [float(np.linalg.norm(np.array(s.position) - start)) for s in after]
    assert max(drift) < brake_m, (max(drift), brake_m)
    last = [s for s in after if s.t > after[-1].t - 3.0]
    spread = max(
        float(np.linalg.norm(np.array(a.position) - np.array(b.position)))
        for a in last
        for b in last
    )
    assert spread < 0.3 and last[-1].speed_m_s < 0.3
    assert heartbeat.custom_mode == GUIDED and heartbeat.armed


def test_link_blackout_holds_then_resumes(tmp_path: Path) -> None:
    """The companion's link dies for 6 s mid-flight (the relay drops everything): the daemon
    goes to failsafe and sends nothing, ArduCopter holds the last position target (never
    further ahead than the braking distance); the link comes back, the daemon resumes from a
    fresh position and reaches the goal, no collision, keep-out kept."""
    with real_flight(tmp_path, "arducopter", WORLD, ALTITUDE_M, relay=True) as flight:
        flight.start_daemon_process()
        mid_flight(flight)
        at_cut = flight.observer.latest()
        assert at_cut is not None
        flight.relay.blackout.set()
        time.sleep(6.0)
        during = flight.observer.since(at_cut.t)
        flight.relay.blackout.clear()
        flight.wait_goal(FLIGHT_S)
        samples = flight.observer.since(flight.started_m)
        statuses = flight.status.all()
        assert flight.sigterm_daemon() == 0, flight.diagnostics()
    brake_m = CARROT_REACH_M + at_cut.speed_m_s**2 / (2.0 * 2.0) + OVERSHOOT_M
    drift = max(float(np.linalg.norm(np.subtract(s.position, at_cut.position))) for s in during)
    assert drift < brake_m, (drift, brake_m)
    assert during[-1].speed_m_s < 0.3
    assert any(s["state"] == "failsafe" for s in statuses)
    flown = [s for s in samples if s.t >= at_cut.t - 5.0]
    metrics = flight_metrics(
        flown, flight.world, GOAL, ALTITUDE_M, flight.world.robot_radius_m, 1.0
    )
    assert metrics.reached and not metrics.collided
    assert metrics.min_clearance_m >= 1.0 - 0.1, metrics
    assert math.isfinite(metrics.time_to_goal_s)
