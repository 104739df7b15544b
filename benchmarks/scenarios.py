"""The paper's six scenarios (and the trap files) against the shortest collision-free path.

For each scenario and planner: the outcome, steps and path length with the escape off (the
paper's plain walker) and on (the product), and the path length over the shortest collision-free
path: the visibility graph of `benchmarks/reference.py` (obstacles grown by robot_radius).
S1 is also reported as a rate over ring phases (docs/algorithm.md).

    .venv/bin/python benchmarks/scenarios.py [--traps] [--phases N]
"""

from __future__ import annotations

import argparse
import math
import sys
from dataclasses import replace
from pathlib import Path

import numpy as np

from apf_companion.geometry import Primitive
from apf_companion.planner import PlannerKind
from apf_companion.scenario import SCENARIO_DIR, Scenario, load_scenario
from apf_companion.simulate import run

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from benchmarks.reference import shortest_path

PAPER = {  # the paper's step counts (docs/algorithm.md, "The paper's scenarios")
    "s1-ring": "~200 (modified)",
    "s2-arena": "~400 (modified)",
    "s3-room": "~700 (modified)",
    "s4-curve": "~1000",
    "s5-segment": "~900",
    "s6-corner": "~700",
}


def shortest_path_m(scenario: Scenario) -> float:
    """Length of the shortest collision-free path (2-D visibility graph; inf if none found)."""
    return shortest_path(
        scenario.start, scenario.goal, scenario.obstacles, scenario.robot_radius
    ).length_m


def _with(scenario: Scenario, escape: bool) -> Scenario:
    return replace(scenario, planner=replace(scenario.planner, escape=escape))


def s1_phase(scenario: Scenario, phase_rad: float) -> Scenario:
    """S1 with its ring of 10 points (radius 0.18 m about (10, 10)) turned by ``phase_rad``."""
    ring = tuple(
        Primitive(
            "point",
            np.array(
                [
                    [
                        10 + 0.18 * math.cos(phase_rad + k * math.pi / 5),
                        10 + 0.18 * math.sin(phase_rad + k * math.pi / 5),
                    ]
                ]
            ),
        )
        for k in range(10)
    )
    return replace(scenario, obstacles=ring)


def _outcome(reached: bool, status: str, collided: bool) -> str:
    return ("reached" if reached else status) + (" COLLIDED" if collided else "")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--traps", action="store_true", help="also every other bundled file")
    parser.add_argument("--phases", type=int, default=20, help="S1 ring phases (default 20)")
    args = parser.parse_args()
    names = list(PAPER)
    if args.traps:
        names += sorted(p.stem for p in SCENARIO_DIR.glob("*.yaml") if p.stem not in PAPER)
    print(
        f"{'scenario':22} {'planner':8} {'escape off: outcome':>22} {'steps':>6} "
        f"{'escape on: outcome':>20} {'steps':>6} {'length_m':>9} {'shortest_m':>10} "
        f"{'ratio':>6} {'paper':>16}"
    )
    for name in names:
        scenario = load_scenario(SCENARIO_DIR / f"{name}.yaml")
        shortest = shortest_path_m(scenario) if scenario.dim == 2 else math.nan
        kinds: tuple[PlannerKind, ...] = ("apf", "modified")
        for kind in kinds:
            off = run(_with(scenario, False), kind)
            on = run(_with(scenario, True), kind)
            ratio = on.path_length / shortest if on.reached and shortest > 0 else math.nan
            print(
                f"{name:22} {kind:8} {_outcome(off.reached, off.status, off.collided):>22} "
                f"{off.steps:>6} {_outcome(on.reached, on.status, on.collided):>20} "
                f"{on.steps:>6} {on.path_length:>9.3f} {shortest:>10.3f} {ratio:>6.3f} "
                f"{PAPER.get(name, ''):>16}",
                flush=True,
            )
    base = load_scenario(SCENARIO_DIR / "s1-ring.yaml")
    phases = [2 * math.pi / 10 * k / args.phases for k in range(args.phases)]
    print(f"\nS1 over {args.phases} ring phases (evenly spaced over the ring's 36 degree period):")
    for escape in (False, True):
        for kind in ("apf", "modified"):
            results = [run(_with(s1_phase(base, p), escape), kind) for p in phases]
            reached = [r for r in results if r.reached]
            mean_steps = np.mean([r.steps for r in reached]) if reached else math.nan
            collided = sum(r.collided for r in results)
            print(
                f"  escape {'on ' if escape else 'off'} {kind:8}: reached {len(reached)}/"
                f"{len(results)}, mean steps when reached {mean_steps:.0f}, collisions {collided}"
            )


if __name__ == "__main__":
    main()
