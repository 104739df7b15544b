"""The flight recorder, end to end: a stub flight recorded by the daemon and read back with the
`mcap` package's own reader (not the writer that wrote it, foxglove-sdk)."""

from __future__ import annotations

import json
import logging
import threading
import time
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import zenoh
from mcap.reader import make_reader
from mcap_protobuf.decoder import DecoderFactory

from tests.e2e.rig import VID, rig

WORLDS = Path(__file__).parent / "worlds"


def read_mcap(path: Path) -> dict[str, list[tuple[int, Any]]]:
    """topic -> [(log_time ns, message)] in log-time order: protobuf decoded by the
    `mcap_protobuf` decoder from the schema in the file, JSON parsed."""
    out: dict[str, list[tuple[int, Any]]] = {}
    factory = DecoderFactory()
    decoders: dict[int, Any] = {}
    with path.open("rb") as f:
        reader = make_reader(f)
        for schema, channel, message in reader.iter_messages(log_time_order=True):
            if channel.message_encoding == "json":
                value: Any = json.loads(message.data)
            else:
                if channel.id not in decoders:
                    decoders[channel.id] = factory.decoder_for(channel.message_encoding, schema)
                value = decoders[channel.id](message.data)
            out.setdefault(channel.topic, []).append((message.log_time, value))
    return out


def seconds(ts: Any) -> float:
    return float(ts.seconds) + float(ts.nanos) * 1e-9


def test_a_stub_flight_recorded_reads_back_as_the_stub_flew_it(
    tmp_path: Path, caplog: pytest.LogCaptureFixture
) -> None:
    """The recorded poses are where the stub's own log has the vehicle at their timestamps,
    from the start to the goal; the recorded obstacles are what the stub's sensor published;
    every state change is there, with the log lines and the status."""
    caplog.set_level(logging.INFO)  # as `run` has it (logs.configure)
    reports: list[dict[str, Any]] = []
    lock = threading.Lock()

    def keep(sample: zenoh.Sample) -> None:
        with lock:
            reports.append(json.loads(sample.payload.to_bytes()))

    record_dir = tmp_path / "rec"
    with rig(tmp_path, WORLDS / "post.yaml") as r:
        sub = r.session.declare_subscriber(f"apf/{VID}/obstacles/sitl", keep)
        r.start_daemon_thread({"mission": {"goal": [8.0, 0.0]}, "record": {"dir": str(record_dir)}})
        r.wait_state("reached")
        r.stop_daemon()
        sub.undeclare()
        log = r.sitl_log()
    files = sorted(record_dir.glob("flight-*.mcap"))
    assert len(files) == 1, files
    data = read_mcap(files[0])

    # Poses: each where the stub was (its log's nearest line in wall time), the flight whole.
    ticks = [line for line in log if "position" in line and "wall" in line]
    walls = np.array([line["wall"] for line in ticks])
    truth = np.array([line["position"] for line in ticks])
    poses = [msg for _, msg in data["/vehicle/pose"]]
    assert len(poses) > 100
    errors = []
    for pose in poses:
        assert pose.frame_id == "local_ned"
        i = int(np.argmin(np.abs(walls - seconds(pose.timestamp))))
        p = pose.pose.position
        errors.append(float(np.linalg.norm(np.array([p.x, p.y, p.z]) - truth[i])))
    assert max(errors) < 0.25, max(errors)
    first, last = poses[0].pose.position, poses[-1].pose.position
    assert np.hypot(first.x, first.y) < 0.5
    assert np.hypot(last.x - 8.0, last.y) < 0.6

    # Obstacles: the entities recorded are the primitives the sensor published (one post).
    published = {
        (o["type"], round(o["c"][0], 3), round(o["c"][1], 3), round(o["r"], 3))
        for report in reports
        for o in report["obstacles"]
    }
    assert published == {("sphere", 4.0, 0.2, 0.6)}
    recorded = set()
    for _, update in data["/obstacles"]:
        for entity in update.entities:
            meta = {kv.key: kv.value for kv in entity.metadata}
            assert meta["source"] == "sitl"
            (cylinder,) = entity.cylinders
            pos = cylinder.pose.position
            recorded.add(
                (meta["kind"], round(pos.x, 3), round(pos.y, 3), round(cylinder.size.x / 2, 3))
            )
    assert recorded == published

    # States, in order, ending reached; the status at its rate; the log at INFO and above.
    changes = [msg for _, msg in data["/state"]]
    assert changes[-1]["to"] == "reached"
    assert [c["from"] for c in changes[1:]] == [c["to"] for c in changes[:-1]]
    statuses = [msg for _, msg in data["/status"]]
    assert statuses[-1]["state"] == "reached" and statuses[-1]["recorder"]["dropped"] == 0
    lines = [msg for _, msg in data["/log"]]
    assert any("new goal from config" in line.message for line in lines)
    assert all(line.level >= 2 for line in lines)  # INFO (2) and above
    # The frames: map -> local_ned fixed, local_ned -> body_frd at the pose.
    pairs = [
        [(f.parent_frame_id, f.child_frame_id) for f in tf.transforms] for _, tf in data["/tf"]
    ]
    assert ("local_ned", "body_frd") in pairs[-1]
    display = [t for (t, _), p in zip(data["/tf"], pairs, strict=True) if ("map", "local_ned") in p]
    assert len(display) > 5 and float(np.max(np.diff(display))) < 1.5e9  # about once a second

    assert data["/planner/field_vectors"] and data["/vehicle/setpoint"]


def test_a_daemon_killed_with_sigkill_leaves_a_file_readable_to_its_last_chunk(
    tmp_path: Path,
) -> None:
    """`apf-companion run` recording, SIGKILL mid-flight (no summary, no footer written): the
    `mcap` reader reads the file in order up to the chunk that was being filled, which is the
    only thing lost; the poses it holds reach to within the writer's flush period (1 s, plus
    the queue) of the kill, and are where the stub was."""
    from mcap.exceptions import McapError
    from mcap.reader import NonSeekingReader

    from apf_companion.record.recorder import FLUSH_PERIOD_S

    record_dir = tmp_path / "rec"
    with rig(tmp_path, WORLDS / "post.yaml") as r:
        r.start_daemon_process(
            {"mission": {"goal": [8.0, 0.0]}, "record": {"dir": str(record_dir)}}
        )
        deadline = time.monotonic() + 60.0
        while r.sitl.truth().position[0] < 2.5:
            assert time.monotonic() < deadline, "the flight never got under way"
            time.sleep(0.05)
        killed_w = time.time()
        r.kill_daemon_process()
        log = r.sitl_log()
    (path,) = record_dir.glob("flight-*.mcap")
    poses = []
    cut = None
    factory = DecoderFactory()
    with path.open("rb") as f:
        reader = NonSeekingReader(f)
        try:
            for schema, channel, message in reader.iter_messages(log_time_order=False):
                if channel.topic == "/vehicle/pose":
                    poses.append(
                        factory.decoder_for(channel.message_encoding, schema)(message.data)
                    )
        except McapError as error:
            cut = error  # the chunk being filled: its length was never written
    size = path.stat().st_size
    with path.open("rb") as f:
        assert f.read(8) == b"\x89MCAP0\r\n"
        f.seek(size - 8)
        assert f.read(8) != b"\x89MCAP0\r\n"  # no footer: the kill came before any close
    assert cut is not None, "a killed recorder's file should end in the chunk it was filling"
    assert len(poses) > 20
    last_s = seconds(poses[-1].timestamp)
    assert killed_w - last_s < FLUSH_PERIOD_S + 1.0, killed_w - last_s
    walls = np.array([line["wall"] for line in log if "position" in line and "wall" in line])
    truth = np.array([line["position"] for line in log if "position" in line and "wall" in line])
    for pose in poses:
        i = int(np.argmin(np.abs(walls - seconds(pose.timestamp))))
        p = pose.pose.position
        assert np.linalg.norm(np.array([p.x, p.y, p.z]) - truth[i]) < 0.25
