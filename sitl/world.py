"""The stub's world: a scenario file's obstacles in the local NED frame, and collision checks.

Pure (after loading the file): the runner asks `World.clearance` every simulated tick. The
judge's distances are the stub's own (`sitl.measure`), never the product's geometry; the
product's index is kept only for what the stub's sensor reports (`within`).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from apf_companion.geometry import ObstacleSet, Primitive
from apf_companion.scenario import load_scenario
from sitl.kinematics import Vec3
from sitl.measure import Measure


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
    obstacles: ObstacleSet  # the product's index: the sensor's view only, never the judge's
    measure: Measure = field(init=False)  # the judge's own geometry, of ``primitives``

    def __post_init__(self) -> None:
        object.__setattr__(self, "measure", Measure.of(self.primitives))

    def clearance(self, position: Vec3) -> float:
        """Signed distance from the vehicle centre to the nearest obstacle surface (inf if none),
        by the stub's own geometry."""
        return self.measure.clearance(np.asarray(position, dtype=np.float64))

    def track_clearance(self, track: np.ndarray) -> float:
        """The least clearance along a track of positions (every leg, sampled: sitl.measure)."""
        return self.measure.track_clearance(track)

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
