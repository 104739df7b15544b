"""`apf-companion demo`: the whole stack in one process flies a scenario and writes its outputs."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
from mcap.reader import make_reader
from mcap_protobuf.decoder import DecoderFactory

REPO = Path(__file__).resolve().parents[2]
WORLD = Path(__file__).parent / "worlds" / "post.yaml"
GOAL_XY = (8.0, 0.0)  # post.yaml's goal, flown at the demo's take-off altitude
ALTITUDE_M = 3.0  # apf_companion.demo.TAKEOFF_ALTITUDE_M


def test_demo_flies_to_the_goal_and_writes_its_outputs(tmp_path: Path) -> None:
    """Exit 0, the plot, summary and stub log in --out; by the stub's log the vehicle ended at the
    goal at the take-off altitude, flew at least the straight line to it round the post, and
    touched nothing; the summary agrees."""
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
    assert (out / "flight.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    # The vehicle's own record: where it ended, how far it flew, and that it touched nothing.
    log = [json.loads(line) for line in (out / "sitl.jsonl").read_text().splitlines()]
    ticks = [t for t in log if "collision" in t and "event" not in t]
    assert ticks and not any(t["collision"] for t in ticks)
    assert not any(t.get("event") == "collision" for t in log)
    track = np.array([t["position"] for t in ticks])
    last = track[-1]
    assert np.hypot(last[0] - GOAL_XY[0], last[1] - GOAL_XY[1]) < 0.6, last
    assert abs(-last[2] - ALTITUDE_M) < 0.4, last
    assert ticks[-1]["armed"]
    horizontal_m = float(np.linalg.norm(np.diff(track[:, :2], axis=0), axis=1).sum())
    assert horizontal_m >= float(np.hypot(*GOAL_XY))  # at least the straight line
    assert np.max(np.abs(track[:, 1])) > 0.5  # round the post, not through it
    # The summary's path is the stub's track, sampled: the same length within sampling.
    assert (
        abs(summary["path_length_m"] - float(np.linalg.norm(np.diff(track, axis=0), axis=1).sum()))
        < 1.0
    )
    # The daemon's recording, read with mcap's own reader: finished (its summary written),
    # the poses ending at the goal as the stub's log does; the report reads it as reached.
    with (out / "flight.mcap").open("rb") as f:
        reader = make_reader(f)
        assert reader.get_summary() is not None
        topics = {c.topic for c in reader.get_summary().channels.values()}
        assert {"/vehicle/pose", "/obstacles", "/status", "/state", "/log", "/tf"} <= topics
        f.seek(0)
        decoded = make_reader(f, decoder_factories=[DecoderFactory()])
        poses = [m for *_, m in decoded.iter_decoded_messages(topics=["/vehicle/pose"])]
    end = poses[-1].pose.position
    assert np.hypot(end.x - last[0], end.y - last[1]) < 0.3, (end, last)
    report = subprocess.run(
        [sys.executable, "-m", "apf_companion", "report", str(out / "flight.mcap"), "--json"],
        cwd=REPO, capture_output=True, text=True, timeout=60, check=True,
    )  # fmt: skip
    assert json.loads(report.stdout)["final_state"] == "reached"


def test_demo_mission_flies_the_bundled_lat_lon_mission(tmp_path: Path) -> None:
    """`demo --mission`: the bundled demo-forest mission (lat/lon, as Mission Planner saves it)
    uploaded over MAVLink, flown through the forest and landed at its NAV_LAND by the stub's
    log: each waypoint passed within its radius in order, no collision, disarmed on the ground."""
    out = tmp_path / "out"
    done = subprocess.run(
        [sys.executable, "-m", "apf_companion", "demo", "--mission", "--out", str(out)],
        cwd=REPO,
        capture_output=True,
        text=True,
        timeout=240,
        check=False,
    )
    assert done.returncode == 0, done.stdout + done.stderr
    assert "uploaded over MAVLink" in done.stdout
    log = [json.loads(line) for line in (out / "sitl.jsonl").read_text().splitlines()]
    ticks = [t for t in log if "collision" in t and "event" not in t]
    assert not any(t["collision"] for t in ticks)
    waypoints = [(14.0, 0.0), (22.0, 8.0)]  # config/missions/demo-forest.waypoints, radius 1 m
    index = 0
    for t in ticks:
        if (
            index < len(waypoints)
            and np.hypot(*np.subtract(t["position"][:2], waypoints[index])) <= 1.0
        ):
            index += 1
    assert index == len(waypoints), index
    last = ticks[-1]
    assert np.hypot(last["position"][0] - 30.0, last["position"][1] - 2.0) < 1.0, last
    assert -last["position"][2] < 0.2 and not last["armed"] and last["mode"] == "LAND", last
