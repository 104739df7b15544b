"""`simulate.run` and `apf-companion simulate` (CONTRACT sections 1-2): figures, files, exits."""

from __future__ import annotations

import csv
import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import yaml

from apf_companion.cli import build_parser, main
from apf_companion.config import parse_config
from apf_companion.daemon import settings_from_config
from apf_companion.planner import PlannerKind
from apf_companion.scenario import SCENARIO_DIR, load_scenario, resolve_scenario
from apf_companion.simulate import build_obstacles, run

JSON_KEYS = {
    "scenario",
    "planner",
    "reached",
    "steps",
    "path_length",
    "min_clearance",
    "collided",
    "stuck_events",
    "final_distance",
}


def small_scenario(tmp_path: Path, **extra: object) -> Path:
    data = {
        "name": "small",
        "start": [0.0, 0.0],
        "goal": [3.0, 0.2],
        "robot_radius": 0.1,
        "planner": {"g0": 0.5, "step": 0.1},
        "obstacles": [{"type": "sphere", "c": [1.5, 0.0], "r": 0.3}],
        **extra,
    }
    path = tmp_path / "small.yaml"
    path.write_text(yaml.safe_dump(data), encoding="utf-8")
    return path


class TestRun:
    def test_figures_match_the_path(self, tmp_path: Path) -> None:
        """steps, path_length and final_distance are those of the returned positions."""
        result = run(load_scenario(small_scenario(tmp_path)))
        steps = np.diff(result.positions, axis=0)
        assert result.steps == len(steps)
        assert result.path_length == pytest.approx(float(np.linalg.norm(steps, axis=1).sum()))
        assert result.final_distance == pytest.approx(
            float(np.linalg.norm(result.positions[-1] - np.array([3.0, 0.2])))
        )
        assert len(result.u_att) == len(result.positions) == len(result.statuses)

    def test_min_clearance_is_measured_on_the_obstacles(self, tmp_path: Path) -> None:
        """min_clearance is the smallest surface distance over every step, checked here."""
        scenario = load_scenario(small_scenario(tmp_path))
        result = run(scenario)
        world = build_obstacles(scenario)
        samples = [
            world.distance(a + t * (b - a))
            for a, b in zip(result.positions[:-1], result.positions[1:], strict=True)
            for t in np.linspace(0, 1, 11)
        ]
        assert result.min_clearance <= min(samples) + 1e-9
        assert result.min_clearance > scenario.robot_radius
        assert not result.collided

    @pytest.mark.parametrize("kind", ["apf", "modified"])
    @pytest.mark.parametrize("name", sorted(p.stem for p in SCENARIO_DIR.glob("*.yaml")))
    def test_min_clearance_is_the_least_over_every_step(self, name: str, kind: PlannerKind) -> None:
        """min_clearance is exactly the least segment_clearance over every step taken (and the
        start's distance), although run does not measure the steps that cannot lower it."""
        scenario = load_scenario(resolve_scenario(name))
        result = run(scenario, kind)
        world = build_obstacles(scenario)
        legs = zip(result.positions[:-1], result.positions[1:], strict=True)
        least = min(
            [world.distance(result.positions[0])]
            + [world.segment_clearance(a, b) for a, b in legs if not np.array_equal(a, b)]
        )
        assert result.min_clearance == least

    def test_collided_when_the_start_is_within_robot_radius(self, tmp_path: Path) -> None:
        """A start closer than robot_radius to a surface counts as a collision."""
        path = small_scenario(tmp_path, robot_radius=0.5, start=[1.0, 0.0])
        result = run(load_scenario(path))
        assert result.collided
        assert not result.reached

    def test_kind_overrides_the_scenario_planner(self, tmp_path: Path) -> None:
        """run(kind='apf') flies the classic planner whatever the file says."""
        result = run(load_scenario(small_scenario(tmp_path)), kind="apf")
        assert result.planner == "apf"

    def test_max_steps_ends_the_run(self, tmp_path: Path) -> None:
        """max_steps bounds the run: not reached, exactly max_steps steps."""
        path = small_scenario(tmp_path, planner={"g0": 0.5, "step": 0.1, "max_steps": 7})
        result = run(load_scenario(path))
        assert result.steps == 7
        assert not result.reached


class TestCli:
    def test_json_has_the_contract_keys(
        self, tmp_path: Path, capsys: pytest.CaptureFixture[str]
    ) -> None:
        """--json prints one object with every CONTRACT key, exit 0 when reached."""
        code = main(["simulate", str(small_scenario(tmp_path)), "--json"])
        summary = json.loads(capsys.readouterr().out)
        assert code == 0
        assert set(summary) >= JSON_KEYS
        assert summary["reached"] is True
        assert summary["planner"] == "modified"

    def test_planner_option_selects_the_classic_planner(
        self, tmp_path: Path, capsys: pytest.CaptureFixture[str]
    ) -> None:
        """--planner apf is reflected in the JSON's planner."""
        main(["simulate", str(small_scenario(tmp_path)), "--json", "--planner", "apf"])
        assert json.loads(capsys.readouterr().out)["planner"] == "apf"

    def test_trace_has_the_contract_columns(
        self, tmp_path: Path, capsys: pytest.CaptureFixture[str]
    ) -> None:
        """--trace writes a header step,x,y,f_att,f_rep,u_att,u_rep and one row per position."""
        trace = tmp_path / "t.csv"
        main(["simulate", str(small_scenario(tmp_path)), "--json", "--trace", str(trace)])
        summary = json.loads(capsys.readouterr().out)
        with trace.open(encoding="utf-8") as handle:
            rows = list(csv.DictReader(handle))
        assert list(rows[0])[:7] == ["step", "x", "y", "f_att", "f_rep", "u_att", "u_rep"]
        assert len(rows) == summary["steps"] + 1
        assert [float(rows[-1]["x"]), float(rows[-1]["y"])] == [3.0, 0.2]

    @pytest.mark.parametrize("radius", [None, 1.0, 2.0])
    def test_trace_past_a_wall_shows_the_field_acting_at_default_gains(
        self, tmp_path: Path, radius: float | None, capsys: pytest.CaptureFixture[str]
    ) -> None:
        """Default planner keys, a robot radius at or above g0 (None: the daemon's own at the
        default config, 0.5 + 1.5 x 0.5 = 1.25 m): the trace past a wall shows f_rep and u_rep
        non-zero on some steps, and the goal is reached without touching the keep-out."""
        if radius is None:
            radius = settings_from_config(parse_config({"vehicle": {}})).planner.robot_radius_m
        path = small_scenario(
            tmp_path,
            goal=[10.0, 0.0],
            robot_radius=radius,
            planner={},
            obstacles=[{"type": "segment", "a": [5.0, -2.0], "b": [5.0, 4.5]}],
        )
        trace = tmp_path / "wall.csv"
        assert main(["simulate", str(path), "--json", "--trace", str(trace)]) == 0
        summary = json.loads(capsys.readouterr().out)
        with trace.open(encoding="utf-8") as handle:
            rows = list(csv.DictReader(handle))
        acting = [row for row in rows if float(row["f_rep"]) > 0.0 and float(row["u_rep"]) > 0.0]
        assert len(acting) >= 10, f"{len(acting)} of {len(rows)} steps felt the wall"
        assert summary["reached"] and not summary["collided"]
        assert summary["min_clearance"] > radius

    def test_trace_of_a_3d_scenario_has_z(self, tmp_path: Path) -> None:
        """In 3-D the trace carries a z column after y."""
        trace = tmp_path / "t.csv"
        assert main(["simulate", "city-3d", "--trace", str(trace)]) == 0
        header = trace.read_text(encoding="utf-8").splitlines()[0].split(",")
        assert header[:4] == ["step", "x", "y", "z"]

    def test_bad_scenario_exits_2_naming_the_key(
        self, tmp_path: Path, capsys: pytest.CaptureFixture[str]
    ) -> None:
        """A bad key: exit 2 and stderr names the key path."""
        path = small_scenario(tmp_path, obstacles=[{"type": "sphere", "c": [1, 1], "r": -2}])
        assert main(["simulate", str(path)]) == 2
        assert "obstacles[0].r" in capsys.readouterr().err

    def test_missing_scenario_exits_2(self, capsys: pytest.CaptureFixture[str]) -> None:
        """An unknown scenario name: exit 2 with the name in the message."""
        assert main(["simulate", "no-such-scenario"]) == 2
        assert "no-such-scenario" in capsys.readouterr().err

    def test_not_reached_exits_1(self, tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
        """A run that ends short of the goal (a wall across the line, escape and route off)
        exits 1."""
        path = small_scenario(
            tmp_path,
            planner={"g0": 0.5, "step": 0.1, "escape": False, "route": False},
            obstacles=[{"type": "segment", "a": [1.5, -2.0], "b": [1.5, 2.4]}],
        )
        assert main(["simulate", str(path), "--json"]) == 1
        summary = json.loads(capsys.readouterr().out)
        assert summary["reached"] is False
        assert summary["stuck_events"] == 1

    def test_bad_arguments_exit_2(self, capsys: pytest.CaptureFixture[str]) -> None:
        """An unknown planner is refused by argparse with exit 2."""
        with pytest.raises(SystemExit) as caught:
            main(["simulate", "s2-arena", "--planner", "rrt"])
        assert caught.value.code == 2

    def test_plot_writes_a_png(self, tmp_path: Path) -> None:
        """--plot writes a PNG file (the three views)."""
        image = tmp_path / "run.png"
        assert main(["simulate", str(small_scenario(tmp_path)), "--plot", str(image)]) == 0
        assert image.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"

    def test_plot_without_matplotlib_is_a_clear_error(self, tmp_path: Path) -> None:
        """Without the optional matplotlib, --plot exits 2 naming the 'plot' extra."""
        code = (
            "import sys; sys.modules['matplotlib'] = None\n"
            "from apf_companion.cli import main\n"
            f"sys.exit(main(['simulate', {str(small_scenario(tmp_path))!r}, '--plot', 'x.png']))\n"
        )
        done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
        assert done.returncode == 2
        assert "apf-companion[plot]" in done.stderr

    def test_every_command_has_help_and_log_level(self) -> None:
        """The parser accepts --log-level before or after the subcommand."""
        parser = build_parser()
        assert parser.parse_args(["--log-level", "debug", "simulate", "x"]).log_level == "debug"
        assert parser.parse_args(["simulate", "x", "--log-level", "error"]).log_level == "error"
        assert parser.parse_args(["simulate", "x"]).log_level == "warning"

    def test_python_dash_m_is_the_same_command(self) -> None:
        """`python -m apf_companion simulate --help` works and documents the options."""
        out = subprocess.run(
            [sys.executable, "-m", "apf_companion", "simulate", "--help"],
            check=True,
            capture_output=True,
            text=True,
        ).stdout
        for option in ("--planner", "--json", "--trace", "--plot", "--log-level"):
            assert option in out

    def test_resolve_scenario_by_name(self) -> None:
        """A bundled name is found in config/scenarios/."""
        assert resolve_scenario("s2-arena").name == "s2-arena.yaml"
