"""`apf-companion report` on a file the recorder wrote from a scripted flight (known positions,
states, holds, rejections and clearances), and on that file cut short as a kill leaves it."""

from __future__ import annotations

import json
import time
from pathlib import Path

import numpy as np
import pytest
from mcap.reader import make_reader

from apf_companion.cli import main
from apf_companion.config import FeedsConfig, RecordConfig
from apf_companion.fusion import Fusion
from apf_companion.links.mavlink import VehicleState
from apf_companion.planner import PlannerParams
from apf_companion.record.recorder import Recorder
from apf_companion.service import Decision, ServiceState

T0 = 1_800_000_000.0
RATE_HZ = 20
HOLD_REASON = "required feed lidar expired"


def state_at(t: float) -> str:
    if t < 4.0:
        return "navigating"
    if t < 6.0:
        return "holding"
    return "navigating" if t < 9.0 else "reached"


def scripted_flight(path_dir: Path) -> Path:
    """10 s at 20 Hz: north at 1 m/s, 2 m up; held from 4 s to 6 s; reached at 9 s; the status
    every 0.2 s with the nearest obstacle 1.25 + |t - 5| m; two bad reports and a goal refused."""
    fusion = Fusion(FeedsConfig(), cell_size_m=1.0)
    recorder = Recorder(
        RecordConfig(dir=path_dir), vehicle_id="uav3", fusion=fusion,
        params=PlannerParams(robot_radius_m=0.5), name="flight", flush_period_s=0.2,
    )  # fmt: skip
    recorder.start()
    previous = "waiting_for_position"
    try:
        for i in range(10 * RATE_HZ + 1):
            t = i / RATE_HZ
            now = T0 + t
            if i in (40, 60):
                assert not fusion.ingest("lidar", b"{not json", "application/json", None, now)
            if i == 100:
                recorder.rejected(now, "goal from zenoh: 900 m from home: refused")
            state = state_at(t)
            decision = Decision(
                state=state,  # type: ignore[arg-type]
                reason=HOLD_REASON if state == "holding" else None,
                setpoint=None,
                velocity=None,
                yaw_rad=None,
                planner_status=None,
                nearest_obstacle_m=np.inf,
                goal=None,
            )
            vs = VehicleState(now=t, position_ned=(t, 0.0, -2.0), position_time=t)
            status = None
            if i % 4 == 0:
                status = {"vehicle": "uav3", "state": state, "stamp": now,
                          "nearest_obstacle": 1.25 + abs(t - 5.0)}  # fmt: skip
            recorder.tick(now, vs, decision, previous, fusion.snapshot(now), ServiceState(), status)
            previous = state
            time.sleep(0.001)
    finally:
        recorder.close()
    return path_dir / "flight.mcap"


@pytest.fixture(scope="module")
def flight_file(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return scripted_flight(tmp_path_factory.mktemp("report"))


def test_the_summary_is_the_flight_that_was_recorded(
    flight_file: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    """Duration, path length, minimum clearance and when, time per state, the hold with its
    reason, the rejected inputs with theirs: as scripted."""
    assert main(["report", str(flight_file), "--json"]) == 0
    report = json.loads(capsys.readouterr().out)
    assert report["vehicle"] == "uav3"
    assert report["duration_s"] == pytest.approx(10.0, abs=0.06)
    assert report["path_length_m"] == pytest.approx(10.0, abs=1e-6)
    assert report["start"] == pytest.approx([0.0, 0.0, -2.0])
    assert report["end"] == pytest.approx([10.0, 0.0, -2.0])
    assert report["min_clearance_m"] == pytest.approx(1.25)
    assert report["min_clearance_at_s"] == pytest.approx(5.0, abs=1e-6)
    times = report["time_in_state_s"]
    assert set(times) == {"waiting_for_position", "navigating", "holding", "reached"}
    assert times["holding"] == pytest.approx(2.0, abs=1e-6)
    assert times["navigating"] == pytest.approx(7.0, abs=1e-6)
    assert times["reached"] == pytest.approx(1.0, abs=1e-6)
    assert report["holds"] == [
        {"at_s": pytest.approx(4.0, abs=1e-6), "duration_s": pytest.approx(2.0, abs=1e-6),
         "reason": HOLD_REASON}
    ]  # fmt: skip
    assert report["rejected"] == 3
    reasons = {r["reason"]: r["count"] for r in report["rejected_reasons"]}
    assert reasons["goal from zenoh: 900 m from home: refused"] == 1
    (bad,) = [r for r in reasons if r.startswith("lidar: ")]
    assert reasons[bad] == 2
    assert report["final_state"] == "reached"
    assert report["cut_short"] == []


def test_the_text_and_the_plot(
    flight_file: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    """The text names the hold's reason and the rejections; --plot writes a PNG."""
    png = tmp_path / "flight.png"
    assert main(["report", str(flight_file), "--plot", str(png)]) == 0
    text = capsys.readouterr().out
    assert "path length 10.00 m" in text
    assert f"at 4.0 s for 2.0 s: {HOLD_REASON}" in text
    assert "rejected inputs: 3" in text and "(x2)" in text
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_a_file_cut_short_is_read_to_its_last_whole_chunk(
    flight_file: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    """The file up to the middle of its middle chunk, as a kill may leave it (no summary, a
    chunk half written): the report reads what the whole chunks before it hold, says the file
    was cut short, and exits 0."""
    data = flight_file.read_bytes()
    with flight_file.open("rb") as f:
        summary = make_reader(f).get_summary()
    assert summary is not None
    chunks = sorted(summary.chunk_indexes, key=lambda c: c.chunk_start_offset)
    middle = chunks[len(chunks) // 2]
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(data[: middle.chunk_start_offset + middle.chunk_length // 2])
    assert main(["report", str(cut), "--json"]) == 0
    report = json.loads(capsys.readouterr().out)
    assert report["cut_short"]
    # what the whole chunks before the cut hold, and no more
    assert report["duration_s"] == pytest.approx(
        (middle.message_start_time - chunks[0].message_start_time) * 1e-9, abs=0.3
    )
    assert report["path_length_m"] == pytest.approx(report["end"][0], abs=1e-6)


def test_not_a_flight_exits_2_naming_the_file(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    """A file that is not MCAP, or missing: exit 2 with the file named."""
    junk = tmp_path / "junk.mcap"
    junk.write_text("hello")
    assert main(["report", str(junk)]) == 2
    assert f"{junk}: not an MCAP file" in capsys.readouterr().err
    assert main(["report", str(tmp_path / "missing.mcap")]) == 2
    assert "missing.mcap" in capsys.readouterr().err
