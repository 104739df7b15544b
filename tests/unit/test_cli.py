"""The `apf-companion` command line: check-config, help and bad arguments (CONTRACT section 1)."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest

from apf_companion.cli import main

REPO = Path(__file__).resolve().parents[2]


class TestCheckConfig:
    def test_documented_example_is_valid(self, capsys: pytest.CaptureFixture[str]) -> None:
        """config/companion.yaml passes: exit 0 and a one-line summary naming the vehicle."""
        assert main(["check-config", str(REPO / "config" / "companion.yaml")]) == 0
        out = capsys.readouterr().out.strip().splitlines()
        assert len(out) == 1 and ": ok: vehicle vehicle1 on udpin:127.0.0.1:14540" in out[0]

    def test_every_error_is_reported_with_its_key_path(
        self, tmp_path: Path, capsys: pytest.CaptureFixture[str]
    ) -> None:
        """Two wrong keys in one file: exit 2 and both key paths on stderr."""
        bad = tmp_path / "bad.yaml"
        bad.write_text("vehicle:\n  colour: red\ncontrol:\n  rate_hz: -1\n", encoding="utf-8")
        assert main(["check-config", str(bad)]) == 2
        err = capsys.readouterr().err
        assert "vehicle.colour: unknown key" in err
        assert "control.rate_hz: must be > 0" in err

    def test_g0_below_the_stopping_distance_is_exit_2_with_the_keys(
        self, tmp_path: Path, capsys: pytest.CaptureFixture[str]
    ) -> None:
        """g0 shorter than the distance to stop from full speed: exit 2, the key paths named."""
        bad = tmp_path / "short-g0.yaml"
        bad.write_text(
            "planner:\n  g0: 1.0\ncontrol:\n  max_speed_m_s: 4.0\n  max_accel_m_s2: 2.0\n",
            encoding="utf-8",
        )
        assert main(["check-config", str(bad)]) == 2
        err = capsys.readouterr().err
        assert f"{bad}: planner.g0: 1 m is below the stopping distance" in err
        assert "control.max_speed_m_s" in err and "control.max_accel_m_s2" in err
        assert "= 4 m" in err

    def test_yaml_syntax_error_names_the_line(
        self, tmp_path: Path, capsys: pytest.CaptureFixture[str]
    ) -> None:
        """Broken YAML: exit 2 and a message that says where."""
        bad = tmp_path / "broken.yaml"
        bad.write_text("vehicle: [unclosed\n", encoding="utf-8")
        assert main(["check-config", str(bad)]) == 2
        assert "line" in capsys.readouterr().err

    def test_missing_file_is_exit_2(self, tmp_path: Path) -> None:
        """A file that does not exist is bad input, not a traceback."""
        assert main(["check-config", str(tmp_path / "nope.yaml")]) == 2


class TestArguments:
    @pytest.mark.parametrize("command", ["run", "check-config", "simulate", "demo"])
    def test_every_command_has_help(self, command: str) -> None:
        """`--help` on each subcommand prints its usage and exits 0."""
        with pytest.raises(SystemExit) as exc:
            main([command, "--help"])
        assert exc.value.code == 0

    def test_unknown_command_is_exit_2(self) -> None:
        """A bad subcommand exits 2 (argparse's usage error)."""
        with pytest.raises(SystemExit) as exc:
            main(["fly-to-the-moon"])
        assert exc.value.code == 2

    def test_python_dash_m_is_the_same_program(self) -> None:
        """`python -m apf_companion --help` lists the subcommands."""
        done = subprocess.run(
            [sys.executable, "-m", "apf_companion", "--help"],
            capture_output=True,
            text=True,
            timeout=60,
            check=False,
        )
        assert done.returncode == 0
        for command in ("run", "check-config", "simulate", "demo"):
            assert command in done.stdout
