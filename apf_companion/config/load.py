"""The whole document: :class:`Config`, ``parse_config`` (every section, and the rules across
sections: the planner's robot radius, the stopping distance) and ``load_config`` (the YAML file).

Owns the list of sections and the only file read of the package (the config itself). Imports
every module of the package and the planner's parameters; nothing above (links, daemon).
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import yaml

from apf_companion.config.control import (
    ControlConfig,
    MissionConfig,
    StatusConfig,
    _control,
    _mission,
    _status,
)
from apf_companion.config.feeds import FeedsConfig, FleetConfig, _feeds, _fleet
from apf_companion.config.links import VehicleConfig, ZenohConfig, _vehicle, _zenoh
from apf_companion.config.proximity import ProximityConfig, _proximity
from apf_companion.config.reader import ConfigErrors, _kind, _Reader
from apf_companion.config.record import RecordConfig, _record
from apf_companion.config.ros2 import Ros2Config, _ros2
from apf_companion.errors import ConfigError, InputError
from apf_companion.planner import PlannerParams


@dataclass(frozen=True)
class Config:
    """The whole daemon config. ``planner.robot_radius_m`` is ``vehicle.radius_m`` plus
    ``control.safety_margin_m``: the clearance every planner step keeps from obstacle surfaces."""

    vehicle: VehicleConfig = field(default_factory=VehicleConfig)
    zenoh: ZenohConfig = field(default_factory=ZenohConfig)
    # The default vehicle.radius_m + control.safety_margin_m, as parse_config sets it.
    planner: PlannerParams = field(default_factory=lambda: PlannerParams(robot_radius_m=1.0))
    control: ControlConfig = field(default_factory=ControlConfig)
    mission: MissionConfig = field(default_factory=MissionConfig)
    status: StatusConfig = field(default_factory=StatusConfig)
    feeds: FeedsConfig = field(default_factory=FeedsConfig)
    proximity: ProximityConfig = field(default_factory=ProximityConfig)
    ros2: Ros2Config = field(default_factory=Ros2Config)
    fleet: FleetConfig = field(default_factory=FleetConfig)
    record: RecordConfig = field(default_factory=RecordConfig)


# libyaml's parser under PyYAML's safe constructor where the wheel has it, as for scenarios
# (apf_companion.scenario.SAFE_LOADER): the same data in a sixth of the time
SAFE_LOADER = getattr(yaml, "CSafeLoader", yaml.SafeLoader)
_SECTIONS = (
    "vehicle", "zenoh", "planner", "control", "mission", "status", "feeds", "proximity", "ros2",
    "fleet", "record",
)  # fmt: skip


# The keys of the stopping-distance rule, and the rounding below which g0 still meets it.
_STOPPING_KEYS = ("planner.g0", "control.max_speed_m_s", "control.max_accel_m_s2")
_STOPPING_RTOL = 1e-9


def _given(data: Mapping[str, Any], path: str) -> bool:
    section, key = path.split(".")
    body = data.get(section)
    return isinstance(body, Mapping) and key in body


def _check_stopping_distance(
    r: _Reader, data: Mapping[str, Any], planner: PlannerParams, control: ControlConfig
) -> None:
    """g0 >= max_speed^2 / (2 max_accel) (the paper's section-2 rule, corrected: docs/algorithm.md;
    it prints G0 >= V_max / 2A_max, not a length). The field acts within g0 beyond the keep-out;
    a vehicle entering it at full speed must be able to brake to rest before the keep-out, or
    the repulsion starts too late to turn it and only the service's braking keeps it out.

    The error's path is the first of the three keys the document gives (a default stands for the
    others; the defaults alone meet the rule). Not judged when one of them is itself wrong."""
    if any(e.path in _STOPPING_KEYS for e in r.errors):
        return
    speed, accel = control.max_speed_m_s, control.max_accel_m_s2
    stopping_m = speed * speed / (2.0 * accel)
    if planner.g0 >= stopping_m * (1.0 - _STOPPING_RTOL):
        return
    given = [path for path in _STOPPING_KEYS if _given(data, path)] or ["planner.g0"]
    g0_m = f"{planner.g0:g} m"
    what = g0_m if given[0] == "planner.g0" else f"the default planner.g0 ({g0_m})"
    r.fail(
        given[0],
        f"{what} is below the stopping distance control.max_speed_m_s^2 / "
        f"(2 control.max_accel_m_s2) = {speed:g}^2 / (2 x {accel:g}) = {stopping_m:g} m: "
        "raise planner.g0, lower control.max_speed_m_s or raise control.max_accel_m_s2",
    )


def parse_config(data: Any, base_dir: str | Path | None = None) -> Config:
    """A decoded YAML document -> Config. Relative file names in it (``zenoh.config_file``,
    ``vehicle.signing.key_file``, ``record.dir``) are taken relative to ``base_dir`` when
    given. Raises :class:`ConfigErrors` with every problem found."""
    if data is None:
        raise ConfigErrors(
            [ConfigError("", "the config is empty (expected a mapping of sections)")]
        )
    if not isinstance(data, Mapping):
        raise ConfigErrors([ConfigError("", f"the top level must be a mapping, got {_kind(data)}")])
    base = None if base_dir is None else Path(base_dir)
    r = _Reader()
    for key in data:
        if key not in _SECTIONS:
            r.fail(str(key), f"unknown section (one of {', '.join(_SECTIONS)})")
    vehicle = _vehicle(r, data.get("vehicle"), base)
    control = _control(r, data.get("control"))
    planner = PlannerParams(robot_radius_m=vehicle.radius_m + control.safety_margin_m)
    planner_data = data.get("planner")
    if planner_data is not None and not isinstance(planner_data, Mapping):
        r.fail("planner", f"expected a mapping, got {_kind(planner_data)}")
    elif planner_data is not None:
        # PlannerParams.from_mapping stops at the first problem; give it one key at a time so
        # that every bad planner key is reported, then build from the good ones.
        good: dict[str, Any] = {}
        for key, value in planner_data.items():
            try:
                PlannerParams.from_mapping({key: value}, "planner", ConfigError)
            except InputError as error:
                r.errors.append(ConfigError(error.path, error.reason))
            else:
                good[key] = value
        planner = PlannerParams.from_mapping(
            good, "planner", ConfigError, robot_radius_m=planner.robot_radius_m
        )
    _check_stopping_distance(r, data, planner, control)
    zenoh = _zenoh(r, data.get("zenoh"), base)
    mission = _mission(r, data.get("mission"))
    status = _status(r, data.get("status"))
    ros2, feeds = _ros2(r, data.get("ros2"), _feeds(r, data.get("feeds")))
    config = Config(
        vehicle=vehicle,
        zenoh=zenoh,
        planner=planner,
        control=control,
        mission=mission,
        status=status,
        feeds=feeds,
        proximity=_proximity(r, data.get("proximity")),
        ros2=ros2,
        fleet=_fleet(r, data.get("fleet")),
        record=_record(r, data.get("record"), base),
    )
    if r.errors:
        raise ConfigErrors(r.errors)
    return config


def load_config(path: str | Path) -> Config:
    """Read and parse a YAML config file; YAML syntax errors name the line and column."""
    file = Path(path)
    # The messages do not name the file: the caller prints each as "<file>: <message>".
    try:
        text = file.read_text(encoding="utf-8")
    except OSError as error:
        raise ConfigErrors([ConfigError("", f"cannot read it: {error.strerror}")]) from error
    except UnicodeDecodeError as error:
        raise ConfigErrors([ConfigError("", "not UTF-8 text")]) from error
    try:
        data = yaml.load(text, Loader=SAFE_LOADER)
    except yaml.MarkedYAMLError as error:
        raise ConfigErrors([ConfigError("", yaml_problem(error, text))]) from error
    except yaml.YAMLError as error:
        raise ConfigErrors([ConfigError("", f"YAML error: {error}")]) from error
    return parse_config(data, base_dir=file.parent)


def yaml_problem(error: yaml.MarkedYAMLError, text: str) -> str:
    """A YAML syntax error in a user's words, with its line and column: a tab is said to be
    one (YAML indents with spaces only; libyaml says "found character that cannot start any
    token")."""
    mark = error.problem_mark or error.context_mark
    problem = error.problem or error.context or "invalid YAML"
    if mark is None:
        return f"YAML syntax error: {problem}"
    where = f"line {mark.line + 1}, column {mark.column + 1}"
    lines = text.splitlines()
    line = lines[mark.line] if mark.line < len(lines) else ""
    at_tab = line[mark.column : mark.column + 1] == "\t"
    if at_tab or ("tab" in problem and "\t" in line):
        column = mark.column + 1 if at_tab else line.index("\t") + 1
        return (
            f"YAML syntax error at line {mark.line + 1}, column {column}: a tab character; "
            "YAML indents with spaces only (replace the tab with spaces)"
        )
    return f"YAML syntax error at {where}: {problem}"
