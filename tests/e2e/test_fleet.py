"""A fleet of three crossing through one Zenoh router (issue 26), judged from the stubs' logs.

Three stubs and three `apf-companion run` daemons, the daemons Zenoh clients of a router, on a
10 m circle, each sent to the opposite point at the same moment: every path crosses the centre.
The stubs' own logs (one wall clock) say whether each arrived and how close any two came.
"""

from __future__ import annotations

import math
from pathlib import Path

from tests.e2e.fleet import ALTITUDE_M, RADIUS_M, fly


def test_three_cross_the_centre_apart(tmp_path: Path) -> None:
    """Every vehicle reaches the opposite point, no two ever closer than both radii (0.8 m),
    no collision in any stub's log. A vehicle that is no fleet member stands at the centre
    (its state on the router all along): each daemon ignores it and counts it, and knows the
    two others."""
    flight = fly(
        tmp_path, 3, start_rad=math.radians(10.0), seed=3, intruder=(0.0, 0.0, -ALTITUDE_M)
    )
    assert flight.all_arrived, (flight.arrival_s, flight.statuses)
    assert flight.closest_m >= 2 * RADIUS_M, (flight.closest_m, flight.closest_pair)
    assert all(t.collisions == 0 for t in flight.tracks.values())
    for vid, status in flight.statuses.items():
        fleet = status["fleet"]
        assert fleet["vehicles"] == sorted({"v1", "v2", "v3"} - {vid}), status
        assert fleet["ignored_states"] > 0 and fleet["last_ignored"] == "intruder", status
