"""`reached` means the vehicle is there: within the goal tolerance and slow enough to stop
inside it, not passing through it. PX4 lags its setpoints (sitl/px4_control.py, as the real one
does) and, arriving at speed, overshot the goal by ~0.5 m after the daemon had said `reached`.
Judged by the stub's log: from the first `reached` on, the vehicle stays within the tolerance."""

from __future__ import annotations

import time
from pathlib import Path

import numpy as np
import pytest

from tests.e2e.rig import rig

GOAL = (8.0, 0.0, -2.0)
TOLERANCE_M = 0.3  # the rig's planner.goal_tolerance
SLACK_M = 0.05  # the stub's position a tick after the status was read


@pytest.mark.parametrize("flavor", ["px4", "ardupilot"])
def test_reached_only_once_the_vehicle_stays_at_the_goal(tmp_path: Path, flavor: str) -> None:
    with rig(tmp_path, flavor=flavor) as r:
        r.start_daemon_thread({"mission": {"goal": list(GOAL[:2])}})
        r.wait_state("reached")
        at = r.sitl.truth()
        time.sleep(3.0)
        log = r.sitl_log()
    after = [t for t in log if "position" in t and "event" not in t and t["t"] >= at.t]
    assert after
    off = [float(np.linalg.norm(np.subtract(t["position"], GOAL))) for t in after]
    print(f"{flavor}: {max(off):.3f} m off the goal at most after `reached`")
    assert max(off) <= TOLERANCE_M + SLACK_M, max(off)
