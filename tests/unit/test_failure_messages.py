"""Messages a user reads when something is wrong (issue 21, item 3): the file named once, a tab
said as a tab with its line and column, and a goal's unknown key named once."""

from __future__ import annotations

from pathlib import Path

import pytest

from apf_companion.cli import main
from apf_companion.codec.messages import decode_goal
from apf_companion.errors import ReportError


def check(tmp_path: Path, text: str, capsys: pytest.CaptureFixture[str]) -> tuple[Path, str]:
    file = tmp_path / "c.yaml"
    file.write_text(text, encoding="utf-8")
    assert main(["check-config", str(file)]) == 2
    return file, capsys.readouterr().err.strip()


@pytest.mark.parametrize(
    ("text", "line", "column"),
    [
        ("vehicle:\n\tid: x\n", 2, 1),  # a tab where a key would start
        ("vehicle:\n  id: x\n\tradius_m: 1\n", 3, 1),  # a tab in the indentation
        ("vehicle:\n  id: x\n  \tradius_m: 1\n", 3, 3),
    ],
)
def test_a_tab_is_said_to_be_a_tab(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], text: str, line: int, column: int
) -> None:
    file, err = check(tmp_path, text, capsys)
    assert err == (
        f"{file}: YAML syntax error at line {line}, column {column}: a tab character; YAML "
        "indents with spaces only (replace the tab with spaces)"
    )


def test_a_syntax_error_names_the_file_once(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    file, err = check(tmp_path, "vehicle: [unclosed\n", capsys)
    assert err.count(str(file)) == 1
    assert err.startswith(f"{file}: YAML syntax error at line 2, column 1: ")


def test_an_unreadable_file_names_it_once(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    missing = tmp_path / "absent.yaml"
    assert main(["check-config", str(missing)]) == 2
    err = capsys.readouterr().err.strip()
    assert err == f"{missing}: cannot read it: No such file or directory"


@pytest.mark.parametrize("key", ["goal", "gaol"])
def test_a_goals_unknown_key_is_named_once(key: str) -> None:
    with pytest.raises(ReportError) as caught:
        decode_goal(f'{{"{key}": [1, 2, -3]}}'.encode())
    message = f"goal: {caught.value}"  # as the daemon says it
    assert (
        message
        == f"goal: payload: unknown key '{key}' "
        + "(position, waypoints, cancel, global, waypoints_global, mission)"
    )
