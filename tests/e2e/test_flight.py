"""End-to-end flights: the SITL stub, its sensor feed on Zenoh and the daemon, on loopback."""

from __future__ import annotations

import time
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


def test_idle_on_the_ground_asks_for_less_telemetry_and_a_goal_brings_it_back(
    tmp_path: Path,
) -> None:
    """Disarmed on the ground with no goal, the daemon asks the autopilot for LOCAL_POSITION_NED
    at 10 Hz and ATTITUDE at 5 Hz (its idle CPU is mostly waking for datagrams); a goal brings
    back 30 and 20 Hz, in force before the vehicle is armed, and the flight reaches it. Judged by
    what the stub was told (its log's message_interval events) and where it went. (The mode
    command is not queued behind the interval commands, so GUIDED may come between the two.)"""
    with rig(tmp_path) as r:
        r.start_daemon_thread({})
        r.wait_state("idle")
        time.sleep(1.5)
        idle = r.wait_status(lambda s: s["state"] == "idle", "still idle")
        assert idle["position"] is not None  # the position stays fresh at the lower rate
        r.publish_goal({"position": [3.0, 0.0, -2.0]})
        r.wait_state("reached")
        truth = r.sitl.truth()
        log = r.sitl_log()
    assert np.linalg.norm(np.array(truth.position) - [3.0, 0.0, -2.0]) < 0.6
    armed = next(e for e in log if e.get("event") == "armed")
    asked = [e for e in log if e.get("event") == "message_interval"]

    def rates_hz(msg_id: int) -> list[float]:
        """The rates asked, a command retransmitted (its ack late) counted once."""
        rates = [round(1.0 / e["interval_s"], 3) for e in asked if e["message_id"] == msg_id]
        return [rate for i, rate in enumerate(rates) if i == 0 or rate != rates[i - 1]]

    # Full at start-up, low while idle, full again: nothing else, and in force before arming.
    assert rates_hz(32) == [30.0, 10.0, 30.0], rates_hz(32)
    assert rates_hz(30) == [20.0, 5.0, 20.0], rates_hz(30)
    assert all(e["t"] < armed["t"] for e in asked if e["message_id"] in (30, 32))
