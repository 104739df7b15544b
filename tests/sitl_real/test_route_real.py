"""The global route (issue 23) on a real autopilot: the daemon (its own process, the route on by
default, planned on its route thread) flies the real ArduCopter and PX4 SITL from one room to
the next through a door off the straight line, the map learnt from a feed of the world within 8 m of
the position the autopilot reports. Judged by the autopilot's own LOCAL_POSITION_NED on a second
link (the path, the clearance) and by the relay between them (the setpoints' rate), not by the
daemon's status (which only shows that the route was replanned on the way)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from benchmarks.grid_reference import grid_shortest_m
from tests.sitl_real.flight import Autopilot, real_flight

WORLD = "rooms-door"
ALTITUDE_M = 3.0
FLIGHT_S = 180.0  # take-off, about 19 m at up to 2 m/s and the door; loaded CI is slower
FEED_RANGE_M = 8.0
PATH_TARGET = 1.6  # the target for flights with the map learnt on the way
PERIOD_S = 0.05  # the daemon's 20 Hz
LONGEST_GAP_S = 5 * PERIOD_S  # as the stub flights' (tests/e2e/test_route_flight.py)


@pytest.mark.parametrize("autopilot", ["arducopter", "px4"])
def test_the_route_is_flown_through_the_door(tmp_path: Path, autopilot: Autopilot) -> None:
    """Reached, no collision, never more than 0.1 m inside the keep-out, the path within 1.6x
    the independent grid search's shortest (with the keep-out of radius + margin), the route
    replanned as the rooms came into view, and the setpoints once the vehicle is at the take-off
    altitude at the tick rate (no gap over five periods)."""
    with real_flight(
        tmp_path, autopilot, WORLD, ALTITUDE_M, relay=True, feed_range_m=FEED_RANGE_M
    ) as flight:
        flight.start_daemon_process()
        reached = flight.wait_goal(FLIGHT_S)
        metrics = flight.metrics()
        sent = flight.relay.messages()
        statuses = flight.status.all()
        samples = flight.observer.since(flight.started_m)
        diagnostics = flight.diagnostics()
        assert flight.sigterm_daemon() == 0, diagnostics
    keep_out = flight.keep_out_m
    shortest = grid_shortest_m((0.0, 0.0), flight.goal, flight.world.primitives, keep_out)
    assert reached is not None and metrics.reached, diagnostics
    assert not metrics.collided, metrics
    assert metrics.max_intrusion_m <= 0.1, metrics
    assert metrics.path_length_m <= PATH_TARGET * shortest, (metrics, shortest)
    routes = [s["route"] for s in statuses if s.get("route") and s["route"]["waypoints"]]
    shapes = {tuple(map(tuple, r["waypoints"][1:])) for r in routes}
    assert any(len(r["waypoints"]) > 2 for r in routes), routes[-1:]  # a way round, not the line
    assert len(shapes) >= 2, "the route was never replanned on the way"
    # From the vehicle at the take-off altitude on (ArduCopter flies its climb itself, in
    # silence; PX4 climbs in OFFBOARD to the streamed point), to the goal.
    up = next(s.t for s in samples if -s.position[2] > ALTITUDE_M - 0.3)
    after = [
        m.t for m in sent if m.name == "SET_POSITION_TARGET_LOCAL_NED" and up <= m.t <= reached.t
    ]
    assert len(after) > 100, (len(after), diagnostics)
    gaps = np.diff(np.array(after))
    assert float(gaps.max()) <= LONGEST_GAP_S, (float(gaps.max()), diagnostics)
    assert float(gaps.mean()) <= 1.2 * PERIOD_S, float(gaps.mean())
