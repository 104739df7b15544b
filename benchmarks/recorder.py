"""The flight recorder's CPU (issue 24): what recording costs a daemon flying at the defaults,
and the two libraries the recorder could be built on, on the same records.

1. The recorder as the daemon runs it (`Recorder`, its queue and writer thread, a real file):
   a loop paced at control.rate_hz (20 Hz) hands it each tick as `Daemon._tick` does, with the
   status at status.rate_hz (5 Hz), an INFO log line a second, and a fused picture that a
   sensor replaces at 10 Hz, in one of two shapes: ``posts`` (12 spheres within the stub's 8 m
   sensor range, as in the demo's forest) or ``cloud`` (a 1,000-point cloud, a lidar's). The
   same loop runs with the recorder off, and the difference of this process's CPU time (every
   thread's) over the wall time is the recorder's share of a core; so is, directly, the CPU of
   the recorder's own threads (its writer's, and the loop's inside `Recorder.tick`). Also: the
   loop thread's time inside `Recorder.tick` (what a tick pays), records dropped, the file's
   size.
2. ``--compare``: the records of a 100 s flight built once, then written as fast as possible
   by foxglove-sdk (Foxglove's messages, protobuf, its Rust MCAP writer: what the recorder
   uses) and by the `mcap` package's Python writer with the same messages as JSON under JSON
   schemas (the alternative: "the mcap package with the schemas written out"), each with zstd
   chunks of each writer's default size (neither flushed every second, as the recorder
   flushes: the mcap writer has no call for it): the CPU per tick, the share of a core at
   20 Hz, and the file's size.

3. ``--daemon``: the whole daemon, `apf-companion run` as a process (benchmarks/loop.py's
   DaemonBench: a router in this process, the stub with loop.py's world of posts beside the
   route and its 8 m range sensor at 10 Hz), flying north at the defaults (20 Hz, status at
   5 Hz) with ``record.dir`` set and without, alternately: the daemon's own CPU over a window
   of the flight (/proc/<pid>/stat), and the recorder's own threads' CPU over the same window
   (the status's ``recorder.cpu_s``: its writer thread's CLOCK_THREAD_CPUTIME_ID and the
   loop's inside `Recorder.tick`), which the machine's other load does not blur as it does the
   difference of two runs.

    .venv/bin/python benchmarks/recorder.py [--seconds 30] [--shape posts|cloud|both] [--compare]
    .venv/bin/python benchmarks/recorder.py --daemon [--seconds 20] [--repeats 2]
"""

from __future__ import annotations

import argparse
import base64
import json
import logging
import statistics
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))  # benchmarks.loop, tests, sitl

from apf_companion.config import FeedsConfig, RecordConfig
from apf_companion.fusion import Fusion
from apf_companion.links.mavlink import VehicleState
from apf_companion.planner import PlannerParams
from apf_companion.record import scene
from apf_companion.record.recorder import Recorder
from apf_companion.service import Decision, ServiceState

RATE_HZ = 20.0  # control.rate_hz default
STATUS_HZ = 5.0  # status.rate_hz default
SENSOR_HZ = 10.0  # the stub's sensor rate
T0 = 1_800_000_000.0
PARAMS = PlannerParams(robot_radius_m=0.8, g0=2.0)
log = logging.getLogger("apf_companion.bench")


def report_at(shape: str, x: float, rng: np.random.Generator) -> bytes:
    """A sensor's report around the vehicle at north ``x``."""
    if shape == "posts":
        obstacles = [
            {"type": "sphere", "c": [x + 6.0 * np.cos(a), 6.0 * np.sin(a)], "r": 0.3}
            for a in np.linspace(0, 2 * np.pi, 12, endpoint=False)
        ]
    else:
        pts = rng.uniform(-8, 8, size=(1000, 3)) + np.array([x, 0.0, 0.0])
        obstacles = [{"type": "cloud", "points": pts.round(2).tolist()}]
    return json.dumps({"obstacles": obstacles}).encode()


def status_of(t: float, x: float) -> dict[str, Any]:
    """A status of the size the daemon publishes (docs/interfaces.md)."""
    return {
        "vehicle": "vehicle1", "state": "navigating", "reason": None, "stamp": t,
        "position": [x, 0.0, -3.0], "velocity": [2.0, 0.0, 0.0], "goal": [200.0, 0.0, -3.0],
        "setpoint": [x + 0.2, 0.0, -3.0], "nearest_obstacle": 5.7, "obstacle_count": 12,
        "sources": {"sitl": {"age": 0.05, "count": 12, "policy": "required"}},
        "rejected_reports": 0, "rejected_goals": 0, "last_error": None, "last_error_age": None,
        "stuck_events": 0, "setpoints_sent": int(t), "uptime": t - T0, "mode": "GUIDED",
        "armed": True,
    }  # fmt: skip


def decision_at(x: float) -> Decision:
    return Decision(
        state="navigating",
        reason=None,
        setpoint=np.array([x + 0.2, 0.0, -3.0]),
        velocity=np.array([2.0, 0.0, 0.0]),
        yaw_rad=0.0,
        planner_status="moving",
        nearest_obstacle_m=5.7,
        goal=np.array([200.0, 0.0, -3.0]),
    )


def paced(shape: str, seconds: float, record: bool, directory: Path) -> dict[str, Any]:
    """The paced loop for ``seconds``, the recorder on or off: CPU over wall, tick costs."""
    rng = np.random.default_rng(0)
    fusion = Fusion(FeedsConfig(default_ttl_s=1.0), cell_size_m=PARAMS.g0)
    recorder = None
    if record:
        config = RecordConfig(dir=directory)
        recorder = Recorder(config, vehicle_id="vehicle1", fusion=fusion, params=PARAMS,
                            name=f"bench-{shape}")  # fmt: skip
        recorder.start()
    costs: list[float] = []
    period = 1.0 / RATE_HZ
    ticks = int(seconds * RATE_HZ)
    wall0, cpu0 = time.monotonic(), time.process_time()
    deadline = wall0
    for i in range(ticks):
        t = T0 + i * period
        x = 2.0 * i * period  # 2 m/s north
        if i % int(RATE_HZ / SENSOR_HZ) == 0:
            fusion.ingest("sitl", report_at(shape, x, rng), "application/json", None, t)
        if i % int(RATE_HZ) == 0:
            log.info("a log line a second at %.1f", x)
        snapshot = fusion.snapshot(t)
        vs = VehicleState(now=float(i), position_ned=(x, 0.0, -3.0), position_time=float(i),
                          yaw_rad=0.0, roll_rad=0.0, pitch_rad=0.0)  # fmt: skip
        status = status_of(t, x) if i % int(RATE_HZ / STATUS_HZ) == 0 else None
        if recorder is not None:
            c0 = time.perf_counter()
            recorder.tick(t, vs, decision_at(x), "navigating", snapshot, ServiceState(), status)
            costs.append(time.perf_counter() - c0)
        deadline += period
        time.sleep(max(0.0, deadline - time.monotonic()))
    wall = time.monotonic() - wall0
    result: dict[str, Any] = {"wall_s": wall}
    if recorder is not None:
        recorder.close()
        # the recorder's own threads' CPU (its writer, the loop inside tick): what the load of
        # other processes cannot blur, unlike the difference of two runs
        result["own_pct"] = (recorder.writer_cpu_s + recorder.tick_cpu_s) / wall * 100.0
        size = sum(p.stat().st_size for p in recorder.files)
        result.update(
            dropped=recorder.dropped,
            written=recorder.written,
            mb_per_min=size / 1e6 / wall * 60.0,
            tick_median_us=statistics.median(costs) * 1e6,
            tick_p99_us=float(np.percentile(costs, 99)) * 1e6,
        )
    # the writer's last flush and close are part of its cost: CPU counted after close
    result["cpu_s"] = time.process_time() - cpu0
    return result


def run_paced(shape: str, seconds: float) -> None:
    logging.getLogger().setLevel(logging.INFO)
    logging.getLogger().handlers[:] = [logging.NullHandler()]
    with tempfile.TemporaryDirectory() as tmp:
        off = paced(shape, seconds, False, Path(tmp))
        on = paced(shape, seconds, True, Path(tmp))
    share = (on["cpu_s"] - off["cpu_s"]) / on["wall_s"] * 100.0
    alone = off["cpu_s"] / off["wall_s"] * 100
    both = on["cpu_s"] / on["wall_s"] * 100
    print(
        f"{shape}: recorder {on['own_pct']:.2f} % of a core by its own threads' CPU "
        f"(difference of the runs {share:.2f} %: loop alone {alone:.2f} %, "
        f"with the recorder {both:.2f} %, {seconds:.0f} s at 20 Hz); "
        f"Recorder.tick median {on['tick_median_us']:.0f} us, p99 {on['tick_p99_us']:.0f} us; "
        f"dropped {on['dropped']} of {on['written'] + on['dropped']}; "
        f"file {on['mb_per_min']:.2f} MB/min"
    )


# --- the library comparison ---------------------------------------------------------------


def build_records(shape: str, seconds: float) -> list[dict[str, Any]]:
    """The flight's records as the writer thread sees them: per tick the pose, the frames and
    the setpoint; the status at 5 Hz; the obstacles (the scene and the cloud) at 2 Hz."""
    rng = np.random.default_rng(0)
    records = []
    for i in range(int(seconds * RATE_HZ)):
        t = T0 + i / RATE_HZ
        x = 2.0 * i / RATE_HZ
        rec: dict[str, Any] = {"t": t, "x": x}
        if i % int(RATE_HZ / STATUS_HZ) == 0:
            rec["status"] = status_of(t, x)
        if i % int(RATE_HZ / 2) == 0:
            fusion = Fusion(FeedsConfig(), cell_size_m=PARAMS.g0)
            fusion.ingest("sitl", report_at(shape, x, rng), "application/json", None, t)
            fusion.snapshot(t)
            rec["obstacles"] = fusion.named_groups()
        records.append(rec)
    return records


def write_foxglove(records: list[dict[str, Any]], path: Path) -> float:
    import foxglove
    from foxglove import channels as fc
    from foxglove.mcap import MCAPWriteOptions

    ctx = foxglove.Context()
    tf = fc.FrameTransformsChannel("/tf", context=ctx)
    pose = fc.PoseInFrameChannel("/vehicle/pose", context=ctx)
    setpoint = fc.PoseInFrameChannel("/vehicle/setpoint", context=ctx)
    obstacles = fc.SceneUpdateChannel("/obstacles", context=ctx)
    cloud = fc.PointCloudChannel("/obstacles/cloud", context=ctx)
    status = foxglove.Channel("/status", message_encoding="json", context=ctx,
                              schema=foxglove.Schema(name="apf.Status", encoding="jsonschema",
                                                     data=b'{"type":"object"}'))  # fmt: skip
    cpu0 = time.process_time()
    writer = foxglove.open_mcap(path, allow_overwrite=True, context=ctx,
                                writer_options=MCAPWriteOptions(compression_threads=0))  # fmt: skip
    for rec in records:
        t, x = rec["t"], rec["x"]
        ns = int(t * 1e9)
        q = scene.quaternion_ned(0.0, 0.0, 0.0)
        tf.log(scene.transforms(t, (x, 0.0, -3.0), q, True), log_time=ns)
        pose.log(scene.pose(t, (x, 0.0, -3.0), q), log_time=ns)
        setpoint.log(scene.pose(t, (x + 0.2, 0.0, -3.0), q), log_time=ns)
        if "status" in rec:
            status.log(json.dumps(rec["status"]).encode(), log_time=ns)
        if "obstacles" in rec:
            update, points = scene.obstacles_scene(t, rec["obstacles"])
            obstacles.log(update, log_time=ns)
            cloud.log(scene.point_cloud(t, points), log_time=ns)
    writer.close()
    return time.process_time() - cpu0


def _json_pose(t: float, p: tuple[float, float, float]) -> dict[str, Any]:
    ts = {"sec": int(t), "nsec": int((t % 1) * 1e9)}
    return {"timestamp": ts, "frame_id": "local_ned",
            "pose": {"position": {"x": p[0], "y": p[1], "z": p[2]},
                     "orientation": {"x": 0.0, "y": 0.0, "z": 0.0, "w": 1.0}}}  # fmt: skip


def _json_scene(t: float, groups: Any) -> tuple[dict[str, Any], bytes]:
    entities = []
    clouds = []
    for source, primitives in groups:
        for k, prim in enumerate(primitives):
            if prim.kind == "cloud":
                clouds.append(np.column_stack([prim.points, np.zeros(len(prim.points))])
                              if prim.points.shape[1] == 2 else prim.points)  # fmt: skip
                continue
            c = prim.points[0]
            entities.append({
                "timestamp": {"sec": int(t), "nsec": 0}, "frame_id": "local_ned",
                "id": f"{source}/{k}", "metadata": [{"key": "kind", "value": str(prim.kind)}],
                "cylinders": [{"pose": {"position": {"x": float(c[0]), "y": float(c[1]),
                                                     "z": -15.0},
                                        "orientation": {"x": 0, "y": 0, "z": 0, "w": 1}},
                               "size": {"x": 2 * prim.radius, "y": 2 * prim.radius, "z": 30.0},
                               "bottom_scale": 1, "top_scale": 1,
                               "color": {"r": 0.85, "g": 0.25, "b": 0.2, "a": 0.6}}],
            })  # fmt: skip
    pts = np.concatenate(clouds) if clouds else np.zeros((0, 3))
    return {"deletions": [{"type": 1}], "entities": entities}, pts.astype("<f4").tobytes()


def write_mcap_json(records: list[dict[str, Any]], path: Path) -> float:
    from mcap.writer import CompressionType, Writer

    cpu0 = time.process_time()
    with path.open("wb") as f:
        writer = Writer(f, compression=CompressionType.ZSTD)
        writer.start()

        def channel(topic: str, schema_name: str) -> int:
            sid = writer.register_schema(name=schema_name, encoding="jsonschema",
                                         data=b'{"type":"object"}')  # fmt: skip
            return writer.register_channel(topic=topic, message_encoding="json", schema_id=sid)

        tf = channel("/tf", "foxglove.FrameTransforms")
        pose = channel("/vehicle/pose", "foxglove.PoseInFrame")
        setpoint = channel("/vehicle/setpoint", "foxglove.PoseInFrame")
        obstacles = channel("/obstacles", "foxglove.SceneUpdate")
        cloud = channel("/obstacles/cloud", "foxglove.PointCloud")
        status = channel("/status", "apf.Status")

        def log_json(ch: int, body: Any, ns: int) -> None:
            writer.add_message(ch, log_time=ns, data=json.dumps(body).encode(), publish_time=ns)

        for rec in records:
            t, x = rec["t"], rec["x"]
            ns = int(t * 1e9)
            ts = {"sec": int(t), "nsec": int((t % 1) * 1e9)}
            log_json(tf, {"transforms": [
                {"timestamp": ts, "parent_frame_id": "map", "child_frame_id": "local_ned",
                 "translation": {"x": 0, "y": 0, "z": 0},
                 "rotation": {"x": 0.7071, "y": 0.7071, "z": 0, "w": 0}},
                {"timestamp": ts, "parent_frame_id": "local_ned", "child_frame_id": "body_frd",
                 "translation": {"x": x, "y": 0, "z": -3.0},
                 "rotation": {"x": 0, "y": 0, "z": 0, "w": 1}}]}, ns)  # fmt: skip
            log_json(pose, _json_pose(t, (x, 0.0, -3.0)), ns)
            log_json(setpoint, _json_pose(t, (x + 0.2, 0.0, -3.0)), ns)
            if "status" in rec:
                log_json(status, rec["status"], ns)
            if "obstacles" in rec:
                update, data = _json_scene(t, rec["obstacles"])
                log_json(obstacles, update, ns)
                log_json(cloud, {"timestamp": ts, "frame_id": "local_ned", "point_stride": 12,
                                 "fields": [{"name": n, "offset": 4 * k, "type": 7}
                                            for k, n in enumerate("xyz")],
                                 "data": base64.b64encode(data).decode()}, ns)  # fmt: skip
        writer.finish()
    return time.process_time() - cpu0


def run_compare(shape: str) -> None:
    seconds = 100.0
    records = build_records(shape, seconds)
    ticks = len(records)
    with tempfile.TemporaryDirectory() as tmp:
        results = {}
        for name, fn in (("foxglove-sdk", write_foxglove), ("mcap (JSON)", write_mcap_json)):
            best = min(fn(records, Path(tmp) / f"{name[:3]}.mcap") for _ in range(3))
            size = (Path(tmp) / f"{name[:3]}.mcap").stat().st_size
            results[name] = (best, size)
    for name, (cpu, size) in results.items():
        per_tick_us = cpu / ticks * 1e6
        print(f"{shape}, {name}: {per_tick_us:.0f} us of CPU per tick, "
              f"{per_tick_us * RATE_HZ / 1e4:.2f} % of a core at 20 Hz, "
              f"file {size / 1e6:.2f} MB for {seconds:.0f} s")  # fmt: skip


# --- the daemon, flying, with and without the recorder ------------------------------------


def _wait_for_stop(stop: Any) -> None:
    """The bench's feed process: none (the stub's sensor is the feed); waits for the stop."""
    stop.wait()


def daemon_cpu(tmp: Path, record: bool, window_s: float) -> tuple[float, float | None]:
    """One daemon flying north at the defaults, the recorder on or off: its CPU % of a core
    over ``window_s`` of the flight, and the recorder's own (its status's ``cpu_s``)."""
    from benchmarks.loop import SENSOR_RANGE_M, DaemonBench, leg_world
    from sitl.runner import SitlOptions

    bench = DaemonBench()
    bench.feeder = bench.ctx.Process(target=_wait_for_stop, args=(bench.stop,))
    bench.feeder.start()
    sitl = SitlOptions(
        mavlink_url=f"udpout:127.0.0.1:{bench.relay_port}",
        world=leg_world(tmp / "leg.yaml"),
        sensor_range_m=SENSOR_RANGE_M,
        zenoh_connect=(bench.endpoint,),
        zenoh_listen=("tcp/127.0.0.1:0",),
        ekf_delay_s=0.5,
        max_speed_m_s=5.0,
    )
    config: dict[str, Any] = {"status": {"rate_hz": STATUS_HZ}, "control": {"rate_hz": RATE_HZ}}
    if record:
        config["record"] = {"dir": str(tmp / "flights")}
    try:
        bench.start(sitl, config, tmp / f"companion-{'on' if record else 'off'}.yaml")
        bench.wait(lambda s: s["state"] == "idle", "idle")
        bench.fly()
        time.sleep(2.0)  # past the take-off's transient
        before, t0 = bench.latest().get("recorder"), time.monotonic()
        cpu, _ = bench.proc.measure(window_s)
        own = None
        if record:
            status = bench.latest()
            after, t1 = status["recorder"], time.monotonic()
            assert after["file"] is not None, after
            assert after["dropped"] == 0, after
            assert before is not None
            own = (after["cpu_s"] - before["cpu_s"]) / (t1 - t0) * 100.0
    finally:
        bench.close()
    return cpu, own


def run_daemon(window_s: float, repeats: int) -> None:
    offs: list[float] = []
    ons: list[float] = []
    owns: list[float] = []
    with tempfile.TemporaryDirectory() as tmp:
        for i in range(repeats):
            for record, into in ((False, offs), (True, ons)):
                run_dir = Path(tmp) / f"{i}-{record}"
                run_dir.mkdir()
                cpu, own = daemon_cpu(run_dir, record, window_s)
                into.append(cpu)
                if own is not None:
                    owns.append(own)
    print(
        f"the recorder's own threads in the daemon: {statistics.median(owns):.2f} % of a core "
        f"({', '.join(f'{c:.2f}' for c in owns)})"
    )
    print(
        f"daemon flying at the defaults, {window_s:.0f} s windows x {repeats}: "
        f"recording off {statistics.median(offs):.2f} % of a core "
        f"({', '.join(f'{c:.2f}' for c in offs)}), on {statistics.median(ons):.2f} % "
        f"({', '.join(f'{c:.2f}' for c in ons)}): the recorder "
        f"{statistics.median(ons) - statistics.median(offs):+.2f} % (medians)"
    )


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--seconds", type=float, default=30.0)
    parser.add_argument("--shape", choices=("posts", "cloud", "both"), default="both")
    parser.add_argument("--compare", action="store_true", help="the two libraries, offline")
    parser.add_argument("--daemon", action="store_true", help="the daemon flying, on and off")
    parser.add_argument("--repeats", type=int, default=2, help="--daemon: runs of each")
    args = parser.parse_args()
    if args.daemon:
        run_daemon(args.seconds, args.repeats)
        return 0
    shapes = ("posts", "cloud") if args.shape == "both" else (args.shape,)
    for shape in shapes:
        if args.compare:
            run_compare(shape)
        else:
            run_paced(shape, args.seconds)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
