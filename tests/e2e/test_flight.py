"""End-to-end flights: the SITL stub, its sensor feed on Zenoh and the daemon, on loopback."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from tests.e2e.rig import rig

WORLDS = Path(__file__).parent / "worlds"


@pytest.mark.parametrize("flavor", ["ardupilot", "px4"])
def test_flies_around_an_obstacle_known_only_from_the_feed(tmp_path: Path, flavor: str) -> None:
    """Armed, taken off and flown to the goal by the daemon; the stub's world saw no collision."""
    with rig(tmp_path, WORLDS / "post.yaml", flavor=flavor) as r:
        daemon = r.start_daemon_thread({"mission": {"goal": [8.0, 0.0]}})
        reached = r.wait_state("reached")
        truth = r.sitl.truth()
        # Mode, arming and take-off were each asked once the autopilot could accept them.
        assert daemon.last_error is None, daemon.last_error
        assert np.linalg.norm(np.array(truth.position[:2]) - [8.0, 0.0]) < 0.6
        statuses = r.status.all()
        log = r.sitl_log()
    # Known only from the feed: the stub's sensor is the daemon's one source, and it reported the
    # post (obstacles counted, a nearest obstacle within the sensor's range) on the way.
    assert all(set(s["sources"]) <= {"sitl"} for s in statuses)
    seen = [s for s in statuses if s["sources"].get("sitl", {}).get("count", 0) >= 1]
    assert seen and min(s["nearest_obstacle"] or np.inf for s in seen) < 8.0
    assert reached["state"] == "reached"
    ticks = [line for line in log if "collision" in line]
    assert ticks, "the stub logged no ticks"
    assert not any(line["collision"] for line in ticks)
    assert truth.collisions == 0
    # It did go round the post: some tick saw it within the sensor's range and off the line.
    ys = np.array([line["position"][1] for line in ticks])
    assert np.max(np.abs(ys)) > 0.5
