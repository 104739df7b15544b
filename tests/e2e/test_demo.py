"""`apf-companion demo`: the whole stack in one process flies a scenario and writes its outputs."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

REPO = Path(__file__).resolve().parents[2]
WORLD = Path(__file__).parent / "worlds" / "post.yaml"


def test_demo_flies_to_the_goal_and_writes_its_outputs(tmp_path: Path) -> None:
    """Exit 0, a summary with no collision, and the plot, summary and stub log in --out."""
    out = tmp_path / "out"
    done = subprocess.run(
        [
            sys.executable,
            "-m",
            "apf_companion",
            "demo",
            "--scenario",
            str(WORLD),
            "--out",
            str(out),
        ],
        cwd=REPO,
        capture_output=True,
        text=True,
        timeout=180,
        check=False,
    )
    assert done.returncode == 0, done.stdout + done.stderr
    assert "summary: reached the goal" in done.stdout
    summary = json.loads((out / "summary.json").read_text(encoding="utf-8"))
    assert summary["reached"] is True and summary["collisions"] == 0
    assert summary["path_length_m"] >= 8.0  # at least the straight line to the goal
    assert (out / "flight.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    ticks = [json.loads(line) for line in (out / "sitl.jsonl").read_text().splitlines()]
    assert any("collision" in t for t in ticks)
    assert not any(t.get("collision") for t in ticks)
