"""The hold campaign: stub missions past a wall across the way, with spheres beyond (issue 10).

A seeded generator draws layouts of the kind where the daemon used to hold for good with "no
safe step" in free space: start (0, 0), a wall across the way at x in [5, 7] reaching y0 in
[-4, -2] to y1 in [2, 4], three to five spheres (radius 0.5 to 1.0 m) beyond it, and a goal at
x = 18 with y in [-2, 2]. Only layouts the planner solves offline are kept (`simulate.run` with
the daemon's planner, as `apf-companion simulate` would fly them): the campaign asks whether
the service in the loop gets where the planner alone gets, not whether every layout has a way.

Each layout is flown on the SITL stub (PX4 and ArduPilot flavour, its range sensor at 8 m on
Zenoh, ``--speedup`` times real time) with the daemon at its defaults (radius 0.5 m, margin
0.5 m, g0 1 m, step 0.1 m, 2 m/s, 2 m/s^2, take-off to 3 m), in the e2e rig of
`tests/e2e/rig.py`. A run is judged by the stub's log: reached (the vehicle's last logged
position within the goal tolerance plus REACHED_SLACK_M of the goal, after the daemon said
reached) and no collision. A run that holds for good, or keeps re-planning without getting
there within its time budget, is a failure. Exit status 1 when any run fails.

    .venv/bin/python benchmarks/hold_campaign.py [--runs N] [--seed S] [--speedup K]
        [--flavor px4|ardupilot|both]
"""

from __future__ import annotations

import argparse
import sys
import tempfile
import time
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import yaml

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from apf_companion.config import parse_config
from apf_companion.daemon import settings_from_config
from apf_companion.geometry import FloatArray, Primitive
from apf_companion.scenario import Scenario
from apf_companion.simulate import run

SENSOR_RANGE_M = 8.0
TAKEOFF_ALTITUDE_M = 3.0
REACHED_SLACK_M = 0.3  # the vehicle may settle this far past the daemon's tolerance
SETTLE_S = 8.0  # simulated seconds a vehicle gets to stop after the daemon said reached
SETTLED_M_S = 0.1  # slower than this, the vehicle has stopped
SIM_BUDGET_S = 150.0  # simulated seconds a run may take (a straight flight takes about 12)
FLAVORS = ("px4", "ardupilot")
# The daemon's defaults, spelled out over the rig's own test settings.
DEFAULTS: dict[str, Any] = {
    "vehicle": {"radius_m": 0.5, "link_timeout_s": 3.0},
    "planner": {"g0": 1.0, "step": 0.1, "goal_tolerance": None},
    "control": {
        "max_speed_m_s": 2.0,
        "max_accel_m_s2": 2.0,
        "safety_margin_m": 0.5,
        "position_timeout_s": 0.5,
    },
    "mission": {"takeoff_altitude_m": TAKEOFF_ALTITUDE_M},
    "status": {"rate_hz": 5},
}


@dataclass(frozen=True, eq=False)
class Layout:
    """One world: start (0, 0), the wall and spheres, the goal."""

    seed: int
    obstacles: tuple[Primitive, ...]
    goal: FloatArray  # (2,)

    def scenario_yaml(self, body_radius_m: float) -> dict[str, Any]:
        """The stub's ``--world`` file: the vehicle's body radius judges collisions."""
        obstacles: list[dict[str, Any]] = []
        for prim in self.obstacles:
            pts = prim.points.tolist()
            if prim.kind == "sphere":
                obstacles.append({"type": "sphere", "c": pts[0], "r": prim.radius})
            else:
                obstacles.append({"type": "segment", "a": pts[0], "b": pts[1], "r": prim.radius})
        return {
            "name": f"hold-{self.seed}",
            "start": [0.0, 0.0],
            "goal": self.goal.tolist(),
            "robot_radius": body_radius_m,
            "obstacles": obstacles,
        }


def draw_layout(seed: int) -> Layout:
    """The layout of ``seed`` (see the module docstring); not yet checked for a way through."""
    rng = np.random.default_rng(seed)
    x = float(rng.uniform(5.0, 7.0))
    y0, y1 = -float(rng.uniform(2.0, 4.0)), float(rng.uniform(2.0, 4.0))
    prims = [Primitive("segment", np.array([[x, y0], [x, y1]]), 0.0)]
    for _ in range(int(rng.integers(3, 6))):
        centre = [float(rng.uniform(x + 2.5, 16.0)), float(rng.uniform(-4.0, 4.0))]
        prims.append(Primitive("sphere", np.array([centre]), float(rng.uniform(0.5, 1.0))))
    return Layout(seed, tuple(prims), np.array([18.0, float(rng.uniform(-2.0, 2.0))]))


def solvable(layout: Layout) -> bool:
    """The planner, offline with the daemon's parameters, reaches the goal without a collision."""
    settings = settings_from_config(parse_config({}))
    scenario = Scenario(
        f"hold-{layout.seed}",
        np.zeros(2),
        layout.goal,
        settings.robot_radius_m,
        settings.planner,
        layout.obstacles,
    )
    result = run(scenario)
    return bool(result.reached and not result.collided)


def layouts(count: int, seed: int) -> list[Layout]:
    """The first ``count`` solvable layouts from seeds ``seed``, ``seed + 1``, ..."""
    out: list[Layout] = []
    s = seed
    while len(out) < count:
        layout = draw_layout(s)
        if solvable(layout):
            out.append(layout)
        s += 1
    return out


@dataclass(frozen=True)
class Outcome:
    """One flight as the stub logged it."""

    seed: int
    flavor: str
    reached: bool
    collided: bool
    replans: int  # statuses that said the service was re-planning after "no safe step"
    sim_s: float  # simulated seconds from the start to the end of the run
    detail: str


def fly(layout: Layout, flavor: str, speedup: float, tmp: Path) -> Outcome:
    """One mission on the stub (see the module docstring)."""
    from tests.e2e.rig import rig  # zenoh and pymavlink: only for the flights

    body_radius_m = DEFAULTS["vehicle"]["radius_m"]
    tmp.mkdir(parents=True, exist_ok=True)
    path = tmp / "world.yaml"
    path.write_text(yaml.safe_dump(layout.scenario_yaml(body_radius_m)), encoding="utf-8")
    extra = {"speedup": speedup, "seed": layout.seed, "sensor_range_m": SENSOR_RANGE_M}
    detail = ""
    said_reached = False
    tolerance = settings_from_config(parse_config({})).goal_tolerance_m
    with rig(tmp, path, flavor=flavor, sitl_extra=extra) as r:
        r.start_daemon_thread(
            {
                **DEFAULTS,
                "mission": {
                    **DEFAULTS["mission"],
                    "goal": [float(layout.goal[0]), float(layout.goal[1])],
                },
            }
        )
        deadline = time.monotonic() + SIM_BUDGET_S / speedup + 10.0
        while time.monotonic() < deadline:
            latest = r.status.latest() or {}
            if latest.get("state") == "reached":
                said_reached = True
                break
            if latest.get("state") == "holding" and "every way tried" in str(latest.get("reason")):
                detail = f"held for good: {latest.get('reason')}"
                break
            time.sleep(0.1)
        else:
            latest = r.status.latest() or {}
            detail = (
                f"not there in {SIM_BUDGET_S:.0f} s: {latest.get('state')}: {latest.get('reason')}"
            )
        if said_reached:
            # The vehicle settles: PX4's position controller (and the PX4-flavour stub that
            # models its lag) overshoots a goal it meets at speed, then comes back. Judged once
            # the stub's own vehicle has stopped at the goal, or after SETTLE_S simulated seconds
            # (its velocity is zero at the far end of the overshoot too: stopped alone is not it).
            settle_until = time.monotonic() + SETTLE_S / speedup
            time.sleep(1.0 / speedup)
            while time.monotonic() < settle_until:
                truth = r.sitl.truth()
                off = float(np.linalg.norm(np.array(truth.position[:2]) - layout.goal))
                stopped = float(np.linalg.norm(truth.velocity)) < SETTLED_M_S
                if stopped and off <= tolerance + REACHED_SLACK_M:
                    break
                time.sleep(0.1 / speedup)
            time.sleep(0.5 / speedup)  # the stub logs where it stopped
        statuses = r.status.all()
    log = r.sitl_log()  # once the stub has stopped: complete and flushed
    ticks = [line for line in log if "position" in line and "event" not in line]
    collided = any(line.get("event") == "collision" for line in log) or any(
        line.get("collision") for line in ticks
    )
    last = np.array(ticks[-1]["position"][:2]) if ticks else np.full(2, np.inf)
    off_m = float(np.linalg.norm(last - layout.goal))
    reached = said_reached and off_m <= tolerance + REACHED_SLACK_M
    if said_reached and not reached:
        detail = f"said reached, but the stub is {off_m:.2f} m from the goal"
    replans = sum("re-planning" in str(s.get("reason")) for s in statuses)
    sim_s = float(ticks[-1]["t"]) if ticks else 0.0
    return Outcome(
        layout.seed, flavor, reached, collided, replans, sim_s, detail or f"{off_m:.2f} m off"
    )


def table(outcomes: Sequence[Outcome]) -> str:
    """Per flavour: runs, reached, held or lost, collisions, runs that re-planned, sim time."""
    lines = [
        f"{'flavour':10} {'runs':>5} {'reached':>8} {'failed':>7} {'collisions':>10} "
        f"{'replanned':>9} {'median s':>9} {'max s':>7}"
    ]
    for flavor in FLAVORS:
        mine = [o for o in outcomes if o.flavor == flavor]
        if not mine:
            continue
        times = np.array([o.sim_s for o in mine if o.reached])
        median = float(np.median(times)) if times.size else float("nan")
        longest = float(times.max()) if times.size else float("nan")
        lines.append(
            f"{flavor:10} {len(mine):>5} {sum(o.reached for o in mine):>8} "
            f"{sum(not o.reached for o in mine):>7} {sum(o.collided for o in mine):>10} "
            f"{sum(o.replans > 0 for o in mine):>9} {median:>9.1f} {longest:>7.1f}"
        )
    return "\n".join(lines)


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--runs", type=int, default=50, help="layouts per flavour (default 50)")
    parser.add_argument("--seed", type=int, default=0, help="first layout seed (default 0)")
    parser.add_argument("--speedup", type=float, default=3.0, help="stub speed-up (default 3)")
    parser.add_argument("--flavor", choices=(*FLAVORS, "both"), default="both")
    args = parser.parse_args(argv)
    flavors = FLAVORS if args.flavor == "both" else (args.flavor,)
    chosen = layouts(args.runs, args.seed)
    outcomes: list[Outcome] = []
    with tempfile.TemporaryDirectory(prefix="hold-campaign-") as tmp:
        for flavor in flavors:
            for layout in chosen:
                outcome = fly(layout, flavor, args.speedup, Path(tmp) / f"{flavor}-{layout.seed}")
                outcomes.append(outcome)
                mark = "ok  " if outcome.reached and not outcome.collided else "FAIL"
                print(
                    f"{mark} {flavor:9} seed {layout.seed:4} {outcome.sim_s:6.1f} s "
                    f"replans {outcome.replans:3}  {outcome.detail}",
                    flush=True,
                )
    print()
    print(
        f"hold campaign: {args.runs} layouts per flavour from seed {args.seed}, "
        f"stub speed-up {args.speedup:g}"
    )
    print(table(outcomes))
    failed = [o for o in outcomes if not o.reached or o.collided]
    return 1 if failed else 0


if __name__ == "__main__":
    raise SystemExit(main())
