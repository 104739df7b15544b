"""The recorder on real files and its real writer thread, fed ticks as the daemon's loop feeds
them (no links): rotation by record.max_file_mb, the total cap record.max_total_mb, drops when
the queue is full; the files read back with the `mcap` package's reader."""

from __future__ import annotations

import json
import os
import time
from pathlib import Path

import numpy as np
from mcap.reader import make_reader

from apf_companion.config import FeedsConfig, RecordConfig
from apf_companion.fusion import Fusion
from apf_companion.links.mavlink import VehicleState
from apf_companion.planner import PlannerParams
from apf_companion.record.recorder import MB, Recorder
from apf_companion.service import Decision, ServiceState

PARAMS = PlannerParams(robot_radius_m=0.5)


def decision(state: str = "navigating") -> Decision:
    return Decision(
        state=state,  # type: ignore[arg-type]
        reason=None,
        setpoint=np.array([1.0, 0.0, -2.0]),
        velocity=np.array([1.0, 0.0, 0.0]),
        yaw_rad=0.0,
        planner_status="moving",
        nearest_obstacle_m=3.0,
        goal=np.array([10.0, 0.0, -2.0]),
    )


def fly(recorder: Recorder, fusion: Fusion, ticks: int, rng: np.random.Generator) -> None:
    """``ticks`` ticks of 50 ms of recorder time, a new 1,000-point cloud every tenth tick
    (random points: they do not compress), as fast as the writer keeps up."""
    t0 = 1_800_000_000.0
    for i in range(ticks):
        now = t0 + 0.05 * i
        if i % 10 == 0:
            points = rng.uniform(-20, 20, size=(1000, 3)).round(3).tolist()
            report = {"obstacles": [{"type": "cloud", "points": points}], "stamp": now, "ttl": 5}
            assert fusion.ingest(
                "lidar", json.dumps(report).encode(), "application/json", None, now
            )
        vs = VehicleState(now=float(i), position_ned=(0.05 * i, 0.0, -2.0), position_time=float(i))
        snapshot = fusion.snapshot(now)
        recorder.tick(now, vs, decision(), "navigating", snapshot, ServiceState(), None)
        time.sleep(0.002)


def topics_of(path: Path) -> list[str]:
    """The topics of every message of a whole file (its summary read: a finished file)."""
    with path.open("rb") as f:
        reader = make_reader(f)
        assert reader.get_summary() is not None, f"{path.name} has no summary"
        return [channel.topic for _, channel, _ in reader.iter_messages(log_time_order=False)]


def test_files_rotate_past_max_file_mb_and_the_oldest_go_past_max_total_mb(
    tmp_path: Path,
) -> None:
    """Past record.max_file_mb the file is finished (it reads whole, with its summary) and the
    next begun, holding the obstacles in force from its start; the oldest flight*.mcap of the
    directory are deleted so that the directory stays within record.max_total_mb, other files
    are left alone, and the file being written is never deleted."""
    old = tmp_path / "flight-20200101-000000Z.mcap"  # an earlier run's, the oldest
    old.write_bytes(b"\0" * 150_000)
    os.utime(old, (1_600_000_000, 1_600_000_000))
    other = tmp_path / "notes.mcap"  # not the recorder's: never deleted
    other.write_bytes(b"\0" * 10_000)
    config = RecordConfig(dir=tmp_path, max_file_mb=0.2, max_total_mb=0.7)
    fusion = Fusion(FeedsConfig(), cell_size_m=1.0)
    recorder = Recorder(
        config, vehicle_id="v", fusion=fusion, params=PARAMS, name="flight-run",
        flush_period_s=0.05,
    )  # fmt: skip
    recorder.start()
    try:
        fly(recorder, fusion, 1500, np.random.default_rng(1))
    finally:
        recorder.close()
    assert len(recorder.files) >= 5, recorder.files
    assert recorder.files[0].name == "flight-run.mcap"
    assert recorder.files[1].name == "flight-run-001.mcap"
    assert recorder.deleted[0] == old  # the oldest first
    assert other.exists()
    kept = [p for p in recorder.files if p.exists()]
    assert recorder.files[-1] in kept
    # what was deleted is exactly the run's oldest, and the newest are kept
    assert kept == recorder.files[len(recorder.files) - len(kept) :]
    assert set(recorder.deleted) == {old} | set(recorder.files[: len(recorder.files) - len(kept)])
    flights = list(tmp_path.glob("flight*.mcap"))
    assert sum(p.stat().st_size for p in flights) <= config.max_total_mb * MB
    for path in kept[:-1]:
        # a finished file: past max_file_mb by at most one flush's records
        assert path.stat().st_size < config.max_file_mb * MB + 60_000, path
    for path in kept:
        topics = topics_of(path)
        assert "/obstacles" in topics and "/obstacles/cloud" in topics and "/vehicle/pose" in topics
        # the picture in force opens each file (latched), before the next cloud could come
        assert "/obstacles/cloud" in topics[:20], (path.name, topics[:20])


def test_a_full_queue_drops_records_and_counts_them(tmp_path: Path) -> None:
    """Offered faster than the writer takes them, records are dropped, never waited for: the
    count is in the recorder's status, and every record not dropped was written."""
    fusion = Fusion(FeedsConfig(), cell_size_m=1.0)
    recorder = Recorder(
        RecordConfig(dir=tmp_path), vehicle_id="v", fusion=fusion, params=PARAMS,
        name="flight", queue_size=4,
    )  # fmt: skip
    recorder.start()
    try:
        vs = VehicleState(now=0.0, position_ned=(0.0, 0.0, -2.0), position_time=0.0)
        snapshot = fusion.snapshot(1.0)
        started = time.monotonic()
        for i in range(2000):
            vs = VehicleState(now=float(i), position_ned=(0.0, 0.0, -2.0), position_time=float(i))
            recorder.tick(1.0 + i, vs, decision(), "navigating", snapshot, ServiceState(), None)
        offered_s = time.monotonic() - started
    finally:
        recorder.close()
    status = recorder.status()
    assert status["dropped"] > 0
    assert offered_s < 2.0  # never waited on the writer (2,000 ticks of a few microseconds)
    with (tmp_path / "flight.mcap").open("rb") as f:
        poses = sum(
            1
            for _, channel, _ in make_reader(f).iter_messages(log_time_order=False)
            if channel.topic == "/vehicle/pose"
        )
    assert poses == 2000 - status["dropped"]


def test_a_directory_that_cannot_be_written_does_not_stop_the_daemon(tmp_path: Path) -> None:
    """record.dir where a file is (or a read-only card): the recorder says why, in the log and
    the status, and takes ticks as before (a recording is not worth grounding the vehicle)."""
    blocked = tmp_path / "not-a-dir"
    blocked.write_text("")
    fusion = Fusion(FeedsConfig(), cell_size_m=1.0)
    recorder = Recorder(
        RecordConfig(dir=blocked / "flights"), vehicle_id="v", fusion=fusion, params=PARAMS
    )
    recorder.start()
    try:
        vs = VehicleState(now=0.0, position_ned=(0.0, 0.0, -2.0), position_time=0.0)
        recorder.tick(1.0, vs, decision(), "navigating", fusion.snapshot(1.0), ServiceState(), None)
    finally:
        recorder.close()
    status = recorder.status()
    assert status["file"] is None
    assert status["last_error"] is not None and "record.dir" in status["last_error"]
