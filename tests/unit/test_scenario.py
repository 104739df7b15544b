"""Scenario files: the loader rejects bad files naming the key; the bundled files behave as
docs/algorithm.md says (the paper's traps with the escape off, every goal reached with it on)."""

from __future__ import annotations

import contextlib
import math
from dataclasses import replace
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import yaml
from hypothesis import given, settings
from hypothesis import strategies as st

from apf_companion.config.load import SAFE_LOADER as CONFIG_LOADER
from apf_companion.errors import ScenarioError
from apf_companion.planner import PlannerKind
from apf_companion.scenario import (
    SAFE_LOADER,
    SCENARIO_DIR,
    Scenario,
    load_scenario,
    parse_scenario,
    resolve_scenario,
)
from apf_companion.simulate import run
from benchmarks.scenarios import s1_phase

BUNDLED = sorted(SCENARIO_DIR.glob("*.yaml"))
MINIMAL: dict[str, Any] = {"start": [0, 0], "goal": [1, 1]}


def write(tmp_path: Path, data: Any, name: str = "s.yaml") -> Path:
    path = tmp_path / name
    path.write_text(yaml.safe_dump(data), encoding="utf-8")
    return path


def error_path(data: Any, tmp_path: Path) -> str:
    with pytest.raises(ScenarioError) as caught:
        load_scenario(write(tmp_path, data))
    return caught.value.path


def with_escape(scenario: Scenario, escape: bool) -> Scenario:
    return replace(scenario, planner=replace(scenario.planner, escape=escape))


def s1_with_phase(phase_rad: float) -> Scenario:
    """S1 with its ring of 10 points turned by ``phase_rad``."""
    return s1_phase(load_scenario(resolve_scenario("s1-ring")), phase_rad)


class TestLoader:
    def test_minimal_file_takes_the_defaults(self, tmp_path: Path) -> None:
        """start and goal alone: no obstacles, robot radius 0, the default planner."""
        scenario = load_scenario(write(tmp_path, MINIMAL))
        assert scenario.obstacles == ()
        assert scenario.robot_radius == 0.0
        assert scenario.planner.kind == "modified"
        assert scenario.name == "s"

    def test_robot_radius_reaches_the_planner(self, tmp_path: Path) -> None:
        """robot_radius sets the planner's robot_radius_m."""
        scenario = load_scenario(write(tmp_path, {**MINIMAL, "robot_radius": 0.4}))
        assert scenario.planner.robot_radius_m == 0.4

    @pytest.mark.parametrize(
        ("data", "path"),
        [
            ({**MINIMAL, "goall": [1, 1]}, "goall"),
            ({"start": [0, 0]}, "goal"),
            ({**MINIMAL, "goal": [1, 1, 1]}, "goal"),
            ({**MINIMAL, "start": [0, "x"]}, "start[1]"),
            ({**MINIMAL, "robot_radius": -1}, "robot_radius"),
            ({**MINIMAL, "planner": {"g0": 0}}, "planner.g0"),
            ({**MINIMAL, "planner": {"kind": "rrt"}}, "planner.kind"),
            ({**MINIMAL, "planner": {"speed": 1}}, "planner.speed"),
            ({**MINIMAL, "obstacles": {"type": "point"}}, "obstacles"),
            (
                {**MINIMAL, "obstacles": [{"type": "point", "p": [1, 2]}, {"type": "cube"}]},
                "obstacles[1].type",
            ),
            (
                {**MINIMAL, "obstacles": [{"type": "sphere", "c": [1, 2], "r": -0.5}]},
                "obstacles[0].r",
            ),
            (
                {**MINIMAL, "obstacles": [{"type": "cloud", "file": "x.npy", "r": 1}]},
                "obstacles[0].r",
            ),
            (
                {**MINIMAL, "obstacles": [{"type": "cloud", "file": "missing.npy"}]},
                "obstacles[0].file",
            ),
        ],
    )
    def test_bad_file_names_the_key(self, tmp_path: Path, data: Any, path: str) -> None:
        """Every kind of mistake raises ScenarioError whose path is the key at fault."""
        assert error_path(data, tmp_path) == path

    def test_not_yaml_is_a_scenario_error(self, tmp_path: Path) -> None:
        """A file that is not YAML is rejected with the file named."""
        path = tmp_path / "bad.yaml"
        path.write_text("start: [0, 0\n", encoding="utf-8")
        with pytest.raises(ScenarioError, match="not valid YAML"):
            load_scenario(path)

    def test_cloud_file_is_read_relative_to_the_scenario(self, tmp_path: Path) -> None:
        """{type: cloud, file: F} loads the (N, 2) numpy array F next to the scenario file."""
        (tmp_path / "walls").mkdir()
        points = np.array([[1.0, 2.0], [1.1, 2.0], [1.2, 2.0]])
        np.save(tmp_path / "walls" / "w.npy", points)
        data = {**MINIMAL, "obstacles": [{"type": "cloud", "file": "walls/w.npy"}]}
        scenario = load_scenario(write(tmp_path, data))
        assert scenario.obstacles[0].kind == "cloud"
        assert np.array_equal(scenario.obstacles[0].points, points)

    @pytest.mark.parametrize(
        "array", [np.zeros((3, 4)), np.zeros(5), np.array([[1.0, np.nan]]), np.zeros((0, 2))]
    )
    def test_bad_cloud_file_is_rejected(self, tmp_path: Path, array: np.ndarray) -> None:
        """Wrong shape, no points or NaN in the cloud file: rejected naming obstacles[0].file."""
        np.save(tmp_path / "c.npy", array)
        data = {**MINIMAL, "obstacles": [{"type": "cloud", "file": "c.npy"}]}
        assert error_path(data, tmp_path) == "obstacles[0].file"

    def test_resolve_by_bundled_name_or_path(self, tmp_path: Path) -> None:
        """A bundled name resolves into config/scenarios; an unknown one is a ScenarioError."""
        assert resolve_scenario("s2-arena") == SCENARIO_DIR / "s2-arena.yaml"
        own = write(tmp_path, MINIMAL)
        assert resolve_scenario(str(own)) == own
        with pytest.raises(ScenarioError, match="no such file"):
            resolve_scenario("no-such-scenario")

    @settings(max_examples=200, deadline=None)
    @given(
        data=st.recursive(
            st.none() | st.booleans() | st.integers() | st.floats() | st.text(max_size=5),
            lambda inner: (
                st.lists(inner, max_size=4)
                | st.dictionaries(
                    st.sampled_from(
                        ["start", "goal", "planner", "obstacles", "type", "p", "r", "g0"]
                    ),
                    inner,
                    max_size=4,
                )
            ),
            max_leaves=12,
        )
    )
    def test_any_document_loads_or_raises_scenario_error(self, data: Any) -> None:
        """Arbitrary YAML-like documents never crash the loader with anything else."""
        with contextlib.suppress(ScenarioError):
            parse_scenario(data, base_dir=Path("."))

    @pytest.mark.parametrize("path", BUNDLED, ids=[p.stem for p in BUNDLED])
    def test_bundled_file_loads(self, path: Path) -> None:
        """Every file in config/scenarios/ is a valid scenario with obstacles."""
        assert load_scenario(path).obstacles


class TestPaperScenarios:
    """docs/algorithm.md, "The paper's scenarios", with the escape off (the plain walker)."""

    @pytest.mark.parametrize(
        ("name", "kind"), [("s2-arena", "apf"), ("s5-segment", "apf"), ("s5-segment", "modified")]
    )
    def test_classic_traps_reproduce(self, name: str, kind: PlannerKind) -> None:
        """S2 (classic) and S5 (both, by symmetry) stall short of the goal with no collision."""
        result = run(with_escape(load_scenario(resolve_scenario(name)), False), kind)
        assert not result.reached
        assert result.status == "stalled"
        assert not result.collided

    def test_classic_stalls_short_of_the_s2_goal(self) -> None:
        """S2 classic: the stall is in front of the goal, well inside a metre of it."""
        result = run(with_escape(load_scenario(resolve_scenario("s2-arena")), False), "apf")
        assert 0.3 < result.final_distance < 1.5

    def test_modified_reaches_s2(self) -> None:
        """S2 modified: the regulative factor lets it reach the goal near the wall, straight."""
        result = run(with_escape(load_scenario(resolve_scenario("s2-arena")), False), "modified")
        assert result.reached and not result.collided
        assert result.path_length < 37.5 * 1.01

    def test_s1_as_a_rate_over_ring_phases(self) -> None:
        """S1 over 20 seeded ring phases: the outcome flips with the phase (docs/algorithm.md): the
        classic planner is trapped in some phases, the modified one reaches in most; neither
        ever collides. (The two rates are close; which is higher varies with the phase set.)"""
        phases = np.random.default_rng(1).uniform(0.0, math.pi / 5, size=20)
        reached: dict[str, int] = {"apf": 0, "modified": 0}
        for phase in phases:
            scenario = with_escape(s1_with_phase(float(phase)), False)
            for kind in ("apf", "modified"):
                result = run(scenario, kind)
                assert not result.collided
                reached[kind] += result.reached
        assert reached["apf"] < len(phases)
        assert reached["modified"] > len(phases) // 2

    def test_s1_escape_reaches_at_every_phase(self) -> None:
        """S1 with the escape on: both planners reach the goal at every phase, no collision."""
        for phase in np.random.default_rng(2).uniform(0.0, math.pi / 5, size=8):
            for kind in ("apf", "modified"):
                result = run(s1_with_phase(float(phase)), kind)
                assert result.reached and not result.collided


class TestEveryBundledScenario:
    @pytest.mark.parametrize("kind", ["apf", "modified"])
    @pytest.mark.parametrize("path", BUNDLED, ids=[p.stem for p in BUNDLED])
    def test_escape_on_reaches_without_collision(self, path: Path, kind: PlannerKind) -> None:
        """With the escape on, each file's goal is reached without touching an obstacle."""
        result = run(with_escape(load_scenario(path), True), kind)
        assert result.reached, result.summary()
        assert not result.collided
        assert result.min_clearance >= load_scenario(path).robot_radius

    @pytest.mark.parametrize(
        "name",
        [
            "trap-wall-symmetric",
            "trap-wall-asymmetric",
            "trap-l-pocket",
            "trap-u-pocket",
            "trap-concave-wall",
            "trap-point-on-line",
        ],
    )
    def test_trap_files_trap_the_modified_planner_without_the_escape(self, name: str) -> None:
        """Each trap class is a real local minimum: escape off, the modified planner stalls."""
        result = run(with_escape(load_scenario(resolve_scenario(name)), False), "modified")
        assert result.status == "stalled"
        assert result.stuck_events == 1


# YAML documents as our files hold them: mappings of names to numbers, strings, lists, nulls;
# text without control characters or YAML 1.1's extra line breaks (NEL, LS, PS), which libyaml
# folds inside a plain scalar where PyYAML's pure parser keeps them.
_TEXT = st.text(
    st.characters(blacklist_categories=("Cc", "Cs"), blacklist_characters="\x85\u2028\u2029\ufeff"),
    max_size=12,
)
_SCALARS = (
    st.none()
    | st.booleans()
    | st.integers(-(10**12), 10**12)
    | st.floats(allow_nan=False, width=64)
    | _TEXT
)
_DOCUMENTS = st.recursive(
    _SCALARS,
    lambda inner: st.lists(inner, max_size=4) | st.dictionaries(_TEXT, inner, max_size=4),
    max_leaves=20,
)


class TestSafeLoader:
    """SAFE_LOADER (libyaml's parser where the wheel has it) reads every document as PyYAML's
    pure-Python safe_load does: the files, the config and the scenarios mean the same."""

    @pytest.mark.parametrize(
        "path",
        sorted(SCENARIO_DIR.parent.glob("*.yaml"))
        + BUNDLED
        + sorted((Path(__file__).parents[1] / "e2e" / "worlds").glob("*.yaml")),
        ids=lambda p: p.name,
    )
    def test_the_bundled_files_load_the_same(self, path: Path) -> None:
        text = path.read_text(encoding="utf-8")
        assert yaml.load(text, Loader=SAFE_LOADER) == yaml.safe_load(text)

    @settings(max_examples=200, deadline=None)
    @given(document=_DOCUMENTS, flow=st.booleans())
    def test_any_dumped_document_loads_the_same(self, document: Any, flow: bool) -> None:
        text = yaml.safe_dump(document, default_flow_style=flow, allow_unicode=True)
        assert yaml.load(text, Loader=SAFE_LOADER) == yaml.safe_load(text) == document

    def test_the_config_reads_with_the_same_loader(self) -> None:
        assert CONFIG_LOADER is SAFE_LOADER
