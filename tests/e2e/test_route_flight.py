"""The global route through the full stack (issue 23): the stub with a world and its 8 m
sensor on Zenoh, and the daemon, which knows the map only from the feed. Judged by the stub's
log (its positions and collision flags), not by the daemon's status alone."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from benchmarks.route_campaign import STUB_WORST_TARGET, fly_stub
from tests.e2e.rig import rig

WORLDS = Path(__file__).resolve().parent / "worlds"


# The daemon's control period (20 Hz) and the longest silence between two setpoints the stub
# may see while the route is replanned: a tick that waited for a replan of the office (tens of
# ms, more under load) would show as a gap; five periods leave room for a loaded machine.
PERIOD_S = 0.05
LONGEST_GAP_S = 5 * PERIOD_S


@pytest.mark.slow
@pytest.mark.parametrize("flavor", ["ardupilot", "px4"])
def test_the_large_office_is_flown_through_its_doors_within_1_6_of_the_shortest(
    tmp_path: Path, flavor: str
) -> None:
    """The 30 x 18 m office, doors of 3 m, a vehicle of 0.3 m with a 0.3 m margin, on either
    autopilot's flavour: the goal is reached, the stub saw no collision, and the logged path is
    within 1.6x the independent grid search's shortest (the APF alone walks the walls for 5.8x
    offline). The route is replanned on the route thread as the map is learnt (several plans
    in flight), and the stub's log shows the setpoints coming at the tick rate throughout: no
    silence of more than a few periods, a setpoint a period on the whole."""
    flight = fly_stub("route-office-large", tmp_path, flavor=flavor)
    assert flight.reached, flight.detail
    assert not flight.collided
    assert flight.path_m <= STUB_WORST_TARGET * flight.shortest_m, flight
    assert flight.route_plans is not None and flight.route_plans >= 5, flight.route_plans
    assert flight.setpoint_t is not None and flight.setpoint_t.shape[0] > 200
    gaps = np.diff(flight.setpoint_t)
    assert float(gaps.max()) <= LONGEST_GAP_S, (float(gaps.max()), flight.route_plans)
    # The rate held: as many setpoints as periods at least, within a fifth (an extra tick for a
    # report that brought an obstacle closer only adds to them).
    assert float(gaps.mean()) <= 1.2 * PERIOD_S, float(gaps.mean())


@pytest.mark.slow
def test_an_enclosed_goal_is_said_so_and_the_vehicle_holds(tmp_path: Path) -> None:
    """A goal inside a closed room: within a second of the goal coming into force (after the
    take-off) with the room in view, the status says the goal is unreachable and the vehicle
    holds; it never circles the room (the stub's
    log shows it stay where it stopped)."""
    with rig(tmp_path, WORLDS / "closed-room.yaml") as r:
        r.start_daemon_thread(
            {
                "vehicle": {"radius_m": 0.3},
                "control": {"safety_margin_m": 0.3, "max_speed_m_s": 2.0},
                "planner": {"g0": 1.5},
                "mission": {"goal": [6.0, 0.0]},
            }
        )
        # The take-off first (to the config's altitude); then the goal is in force, the room in
        # view, and the verdict must come within a second.
        seen = r.wait_status(
            lambda s: s["obstacle_count"] > 0 and s["goal"] is not None,
            "the room in view with the goal in force",
            60.0,
        )
        held = r.wait_status(
            lambda s: s["state"] == "holding" and "goal unreachable" in str(s["reason"]),
            "the unreachable hold",
            1.0 + 0.5,  # a second, and a status period of slack
        )
        assert held["stamp"] - seen["stamp"] <= 1.0 + 0.5
        assert held["route"] is not None and held["route"]["waypoints"] == []
        assert "enclosed" in held["route"]["note"]
        # Held for good: the next 4 s of status stay in the hold.
        for _ in range(8):
            later = r.wait_status(lambda s, t=held["stamp"]: s["stamp"] > t, "a later status", 2.0)
            assert later["state"] == "holding", later
            held = later
    ticks = [line for line in r.sitl_log() if "position" in line]
    assert not any(line.get("collision") for line in ticks)
    track = np.array([line["position"][:2] for line in ticks])
    # From the hold on (its last 3 s), the vehicle stays within half a metre of one point.
    tail = track[-int(3.0 * len(track) / max(ticks[-1]["t"] - ticks[0]["t"], 1e-9)) :]
    assert float(np.linalg.norm(tail - tail[0], axis=1).max()) < 0.5
    assert float(np.linalg.norm(track, axis=1).max()) < 4.0  # never went round to the far side
