"""MAVLink proximity both ways against the stub: obstacles known only from the autopilot's own
sensors (sitl --proximity), and the echo rule while the companion sends OBSTACLE_DISTANCE."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
import pytest

from tests.e2e.rig import rig

WORLDS = Path(__file__).parent / "worlds"


@pytest.mark.parametrize("flavor", ["ardupilot", "px4"])
def test_flies_round_a_post_known_only_from_the_autopilots_proximity_sensor(
    tmp_path: Path, flavor: str
) -> None:
    """No Zenoh feed: the post is seen only by the vehicle's 360-degree sensor on the autopilot
    (ArduPilot: DISTANCE_SENSOR ids 10-17 per face; PX4: its OBSTACLE_DISTANCE), fused as the
    source ``mavlink``; the companion sends no OBSTACLE_DISTANCE here (to_autopilot_hz 0), so
    the autopilot's merged picture is its sensor alone. Reached, round the post, no collision
    in the stub's world."""
    extra = {"sensor_range_m": None, "proximity": ("ring",), "proximity_range_m": 8.0}
    with rig(tmp_path, WORLDS / "post.yaml", flavor=flavor, sitl_extra=extra) as r:
        r.start_daemon_thread(
            {"mission": {"goal": [8.0, 0.0]}, "proximity": {"to_autopilot_hz": 0}}
        )
        reached = r.wait_state("reached")
        truth = r.sitl.truth()
        statuses = r.status.all()
        log = r.sitl_log()
    assert reached["state"] == "reached"
    assert np.linalg.norm(np.array(truth.position[:2]) - [8.0, 0.0]) < 0.6
    assert all(set(s["sources"]) <= {"mavlink"} for s in statuses)
    seen = [s for s in statuses if s["sources"].get("mavlink", {}).get("count", 0) >= 1]
    assert seen and min(s["nearest_obstacle"] or np.inf for s in seen) < 8.0
    ticks = [line for line in log if "collision" in line]
    assert ticks and not any(line["collision"] for line in ticks)
    assert truth.collisions == 0
    ys = np.array([line["position"][1] for line in ticks])
    assert np.max(np.abs(ys)) > 0.5  # round the post, not through it


def test_rangefinder_fused_while_obstacle_distance_goes_out(tmp_path: Path) -> None:
    """ArduPilot with a forward rangefinder (id 0) and a 360-degree sensor (faces, ids 10-17),
    the companion sending OBSTACLE_DISTANCE from its Zenoh feed: the faces merge ours with the
    autopilot's sensor, so they are not fused (counted as proximity_echo); the rangefinder is.
    The stub's log shows what the autopilot believed: the post ahead, from our message."""
    extra = {"proximity": ("rangefinder", "ring"), "proximity_range_m": 8.0}
    with rig(tmp_path, WORLDS / "post.yaml", sitl_extra=extra) as r:
        r.start_daemon_thread({"mission": {"goal": [8.0, 0.0]}})
        r.wait_state("reached")
        truth = r.sitl.truth()
        statuses = r.status.all()
        log = r.sitl_log()
    assert truth.collisions == 0

    # Before the first OBSTACLE_DISTANCE, the faces are the autopilot's sensor alone, and fused.
    # From the first echo dropped on, the faces are never fused again: the source holds the
    # rangefinder's one point (ArduPilot sends it with no field of view), never a face (each an
    # arc of many points), once the next rangefinder reading has replaced the report fused
    # before the echo rule applied (within a second). The echo rule starts when the first
    # OBSTACLE_DISTANCE goes out (a fresh pose and heading), not at a state: a CI run under load
    # saw the first `navigating` status before it.
    def count(s: dict[str, Any]) -> int:
        return int(s["sources"].get("mavlink", {}).get("count", 0))

    echo = next(i for i, s in enumerate(statuses) if s["dropped"].get("proximity_echo", 0) > 0)
    since = statuses[echo:]
    settled = next(i for i, s in enumerate(since) if count(s) == 1)
    assert since[settled]["stamp"] - since[0]["stamp"] <= 1.0, [count(s) for s in since[:30]]
    counts = [count(s) for s in since[settled:]]
    assert max(counts) == 1, counts
    assert any(s["state"] == "navigating" for s in since[settled:])
    assert statuses[-1]["dropped"].get("proximity_echo", 0) > 0, statuses[-1]["dropped"]
    belief = [line for line in log if line.get("event") == "proximity"]
    ahead = [line["faces_m"][0] for line in belief if line["faces_m"][0] is not None]
    # The post's surface is 3.4 m from the start (centre 4 m, radius 0.6): the autopilot held it
    # ahead, from the companion's OBSTACLE_DISTANCE (the stub's own ring does not feed belief).
    assert ahead and min(ahead) < 3.5, belief[:5]
