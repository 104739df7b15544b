"""Rules of the suite itself: a missing test dependency fails the run. No test module may turn
an import error into a skip (``pytest.importorskip``): the dev extra in pyproject.toml is what
`make test` installs, and a module without it must fail at collection, not pass green."""

from __future__ import annotations

import ast
from pathlib import Path

TESTS = Path(__file__).resolve().parents[1]


def test_no_test_module_skips_on_a_missing_import() -> None:
    found = []
    for path in sorted(TESTS.rglob("*.py")):
        for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"), str(path))):
            if isinstance(node, ast.Attribute) and node.attr == "importorskip":
                found.append(f"{path.relative_to(TESTS)}:{node.lineno}")
    assert found == [], found
