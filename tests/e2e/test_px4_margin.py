"""PX4's lag on the stub (sitl/px4_control.py) and what the daemon does about it, end to end: the
daemon's reaction time for PX4 keeps the keep-out on the lagging PX4-flavour stub. Judged by the
stub's log (its truth), not by the daemon. (Without the reaction time the margin is eaten by an
amount that depends on the loop's latency on a loaded machine, 0.04-0.23 m here: the
deterministic closed-loop test is tests/unit/test_px4_closed_loop.py.)"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

from sitl.world import load_world
from tests.e2e.rig import rig

WALL = Path(__file__).resolve().parents[1] / "sitl_real" / "worlds" / "wall.yaml"
# The config file's defaults: radius 0.5 m + margin 0.5 m, 2 m/s, 2 m/s^2, its planner.
CONFIG: dict[str, Any] = {
    "vehicle": {"radius_m": 0.5},
    "planner": {"g0": 1.0, "step": 0.1, "goal_tolerance": 0.3},
    "control": {"safety_margin_m": 0.5, "max_speed_m_s": 2.0, "max_accel_m_s2": 2.0},
    "mission": {"goal": [14.0, 0.0], "takeoff_altitude_m": 3.0},
}
KEEP_OUT_M = 1.0


def _closest(tmp_path: Path) -> float:
    world = load_world(WALL)
    with rig(tmp_path, WALL, flavor="px4", sitl_extra={"max_speed_m_s": 12.0}) as r:
        r.start_daemon_thread(CONFIG)
        r.wait_state("reached", timeout_s=90.0)
        truth = r.sitl.truth()
        log = r.sitl_log()
    ticks = [line for line in log if "position" in line and "event" not in line]
    assert not any(line["collision"] for line in ticks)
    # "reached" by the vehicle, not by the daemon's word: the stub is at the goal, beyond the
    # wall, so the whole way round it was flown (and judged) before the clearance is taken.
    goal = CONFIG["mission"]["goal"]
    assert math.hypot(truth.position[0] - goal[0], truth.position[1] - goal[1]) < 0.6, truth
    return min(world.clearance(tuple(line["position"])) for line in ticks)


def test_the_daemon_keeps_the_keep_out_on_the_lagging_px4_stub(tmp_path: Path) -> None:
    """Round the wall on the PX4 stub: no tick of the stub's log comes more than 0.1 m inside
    radius + margin."""
    assert _closest(tmp_path) >= KEEP_OUT_M - 0.1
