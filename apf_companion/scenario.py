"""Scenario files (docs/interfaces.md): start, goal, robot radius, planner block and obstacles.

Owns reading and validating one YAML scenario file into a frozen `Scenario`; every mistake raises
`ScenarioError` naming the key (``obstacles[2].points[1][0]: ...``). Reads files, nothing else.
"""

from __future__ import annotations

import sys
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import yaml

from apf_companion.codec.obstacles import parse_number, parse_obstacle, parse_point
from apf_companion.errors import ScenarioError
from apf_companion.geometry import FloatArray, Primitive
from apf_companion.planner import PlannerParams

_KEYS = ("name", "start", "goal", "robot_radius", "planner", "obstacles")
_REQUIRED = ("start", "goal")
# The bundled scenarios, for `resolve_scenario` by name (a source checkout or an editable install).
# libyaml's parser under PyYAML's safe constructor, where the wheel has it: the same data in a sixth
# of the time (about 3 ms of simulate's start-up). The two differ only on YAML 1.1's extra line
# breaks (NEL, LS, PS) inside a plain scalar, which libyaml folds (tests/unit/test_scenario.py).
SAFE_LOADER = getattr(yaml, "CSafeLoader", yaml.SafeLoader)
SCENARIO_DIR = Path(__file__).resolve().parent.parent / "config" / "scenarios"
# Where `pip install .` puts the bundled scenarios (pyproject's data-files), for installs that
# are not a source checkout.
INSTALLED_SCENARIO_DIR = Path(sys.prefix) / "share" / "apf-companion" / "scenarios"


@dataclass(frozen=True, eq=False)
class Scenario:
    """One scenario: where from, where to, how big the robot is, which planner, which obstacles."""

    name: str
    start: FloatArray
    goal: FloatArray
    robot_radius: float
    planner: PlannerParams
    obstacles: tuple[Primitive, ...]
    path: Path | None = None

    @property
    def dim(self) -> int:
        """2 or 3: the dimension of start and goal."""
        return int(self.start.shape[0])


def resolve_scenario(name_or_path: str | Path) -> Path:
    """A scenario file: ``name_or_path`` if it is a file, else ``config/scenarios/<name>.yaml``."""
    candidate = Path(name_or_path)
    if candidate.is_file():
        return candidate
    folders = [d for d in (SCENARIO_DIR, INSTALLED_SCENARIO_DIR) if d.is_dir()]
    for folder in folders:
        bundled = folder / f"{name_or_path}.yaml"
        if bundled.is_file():
            return bundled
    known = ", ".join(sorted({p.stem for d in folders for p in d.glob("*.yaml")}))
    raise ScenarioError(str(name_or_path), f"no such file or bundled scenario (bundled: {known})")


def load_scenario(path: str | Path) -> Scenario:
    """Read and validate the scenario file at ``path``; `ScenarioError` names what is wrong."""
    file = Path(path)
    try:
        text = file.read_text(encoding="utf-8")
    except OSError as exc:
        raise ScenarioError(str(file), f"cannot read: {exc.strerror or exc}") from exc
    try:
        data = yaml.load(text, Loader=SAFE_LOADER)
    except yaml.YAMLError as exc:
        raise ScenarioError(str(file), f"not valid YAML: {exc}") from exc
    return parse_scenario(data, base_dir=file.parent, source=file)


def parse_scenario(data: Any, base_dir: Path, source: Path | None = None) -> Scenario:
    """A scenario from its parsed YAML document; ``base_dir`` anchors cloud ``file`` names."""
    if not isinstance(data, Mapping):
        raise ScenarioError("", f"a scenario is a mapping of keys, got {type(data).__name__}")
    for key in data:
        if key not in _KEYS:
            raise ScenarioError(str(key), f"unknown key (one of {', '.join(_KEYS)})")
    for key in _REQUIRED:
        if key not in data:
            raise ScenarioError(key, "missing")
    name = data.get("name", source.stem if source is not None else "scenario")
    if not isinstance(name, str):
        raise ScenarioError("name", f"expected text, got {type(name).__name__}")
    start = np.asarray(parse_point(data["start"], "start", ScenarioError), dtype=np.float64)
    goal = np.asarray(parse_point(data["goal"], "goal", ScenarioError), dtype=np.float64)
    if start.shape != goal.shape:
        raise ScenarioError("goal", f"has {goal.shape[0]} coordinates, start has {start.shape[0]}")
    robot_radius = 0.0
    if "robot_radius" in data:
        robot_radius = parse_number(data["robot_radius"], "robot_radius", ScenarioError)
        if robot_radius < 0:
            raise ScenarioError("robot_radius", "must be >= 0")
    planner = PlannerParams.from_mapping(
        data.get("planner"), "planner", ScenarioError, robot_radius
    )
    raw = data.get("obstacles", [])
    if raw is None:
        raw = []
    if not isinstance(raw, list):
        raise ScenarioError("obstacles", f"expected a list, got {type(raw).__name__}")
    obstacles = tuple(_obstacle(obj, f"obstacles[{i}]", base_dir) for i, obj in enumerate(raw))
    start.setflags(write=False)
    goal.setflags(write=False)
    return Scenario(name, start, goal, robot_radius, planner, obstacles, source)


def _obstacle(obj: Any, where: str, base_dir: Path) -> Primitive:
    """One obstacle; a cloud may name an .npy file (relative to the scenario file) instead."""
    if isinstance(obj, Mapping) and obj.get("type") == "cloud" and "file" in obj:
        for key in obj:
            if key not in ("type", "file"):
                raise ScenarioError(f"{where}.{key}", "a cloud with a file takes no other key")
        return Primitive("cloud", _cloud_file(obj["file"], f"{where}.file", base_dir))
    return parse_obstacle(obj, where, ScenarioError)


def _cloud_file(value: Any, where: str, base_dir: Path) -> FloatArray:
    if not isinstance(value, str) or not value:
        raise ScenarioError(where, "expected a file name")
    file = base_dir / value
    try:
        points = np.load(file, allow_pickle=False)
    except (OSError, ValueError) as exc:
        raise ScenarioError(where, f"cannot read {file} as a numpy array: {exc}") from exc
    if not isinstance(points, np.ndarray) or points.ndim != 2 or points.shape[1] not in (2, 3):
        shape = getattr(points, "shape", None)
        raise ScenarioError(where, f"{file}: expected an (N, 2) or (N, 3) array, got {shape}")
    if points.shape[0] < 1:
        raise ScenarioError(where, f"{file}: no points")
    if not np.issubdtype(points.dtype, np.number) or np.issubdtype(
        points.dtype, np.complexfloating
    ):
        raise ScenarioError(where, f"{file}: expected real numbers, got {points.dtype}")
    cloud = points.astype(np.float64)
    if not np.isfinite(cloud).all():
        row = int(np.argwhere(~np.isfinite(cloud))[0][0])
        raise ScenarioError(where, f"{file}: row {row} is not finite (NaN and inf are rejected)")
    return cloud
