"""The stub's world: a scenario file's obstacles in the local NED frame, and collision checks.

Pure (after loading the file): the runner asks `World.clearance` every simulated tick.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from apf_companion.geometry import ObstacleSet, Primitive
from apf_companion.scenario import load_scenario
from sitl.kinematics import Vec3


@dataclass(frozen=True, eq=False)
class World:
    """Obstacles (as given and indexed), where the vehicle starts, and its radius.

    The ground is ``z = 0``: the vehicle starts on it at the scenario's ``start`` x, y (a 3-D
    start's altitude is where the companion takes it, not where the stub boots).
    """

    name: str
    start: Vec3
    robot_radius_m: float
    primitives: tuple[Primitive, ...]
    obstacles: ObstacleSet

    def clearance(self, position: Vec3) -> float:
        """Signed distance from the vehicle centre to the nearest obstacle surface (inf if none)."""
        return float(self.obstacles.distance(np.asarray(position, dtype=np.float64)))

    def collides(self, clearance_m: float) -> bool:
        """A collision: the vehicle's body (radius ``robot_radius_m``) reaches a surface."""
        return clearance_m < self.robot_radius_m

    def within(self, position: Vec3, range_m: float) -> tuple[Primitive, ...]:
        """The obstacles whose surface is within ``range_m`` of ``position``."""
        return self.obstacles.within(np.asarray(position, dtype=np.float64), range_m)


def empty_world() -> World:
    """No obstacles, start at the origin."""
    return World("empty", (0.0, 0.0, 0.0), 0.0, (), ObstacleSet.empty())


def load_world(path: str | Path) -> World:
    """The world of a scenario file; `apf_companion.errors.ScenarioError` names what is wrong."""
    scenario = load_scenario(path)
    start = (float(scenario.start[0]), float(scenario.start[1]), 0.0)
    return World(
        scenario.name,
        start,
        float(scenario.robot_radius),
        tuple(scenario.obstacles),
        ObstacleSet.build(scenario.obstacles, cell_size_m=max(scenario.planner.g0, 0.1)),
    )
