"""The live view (record.live_port): a WebSocket client of our own, speaking Foxglove's
WebSocket protocol (ws-protocol v1: serverInfo, advertise, subscribe, binary message data)
with the `websocket-client` package, subscribes to a channel of the recorder's server and gets
the ticks the recorder is handed, decoded from the schema the server advertised."""

from __future__ import annotations

import base64
import json
import struct
import threading
import time
from typing import Any

import numpy as np
import websocket
from mcap.records import Schema
from mcap_protobuf.decoder import DecoderFactory

from apf_companion.config import FeedsConfig, RecordConfig
from apf_companion.fusion import Fusion
from apf_companion.links.mavlink import VehicleState
from apf_companion.planner import PlannerParams
from apf_companion.record.recorder import Recorder
from apf_companion.service import Decision, ServiceState
from tests.helpers import free_tcp_port

SUBPROTOCOL = "foxglove.sdk.v1"  # foxglove-sdk 0.30 speaks this name only (its ws-protocol v1)
MESSAGE_DATA = 0x01  # the server's binary opcode for a message on a subscription


def feed(recorder: Recorder, fusion: Fusion, stop: threading.Event) -> None:
    """Ticks at 20 Hz: the vehicle flies north at 1 m/s from x = 0, 2 m up."""
    i = 0
    while not stop.is_set():
        t = time.time()
        vs = VehicleState(now=float(i), position_ned=(0.05 * i, 0.0, -2.0), position_time=float(i))
        decision = Decision(
            state="navigating", reason=None, setpoint=None, velocity=None, yaw_rad=None,
            planner_status=None, nearest_obstacle_m=np.inf, goal=None,
        )  # fmt: skip
        recorder.tick(t, vs, decision, "navigating", fusion.snapshot(t), ServiceState(), None)
        i += 1
        time.sleep(0.05)


def receive_json(ws: websocket.WebSocket, op: str) -> dict[str, Any]:
    """The next text message whose op is ``op`` (others skipped)."""
    deadline = time.monotonic() + 10.0
    while time.monotonic() < deadline:
        frame = ws.recv()
        if isinstance(frame, str):
            message = json.loads(frame)
            if message.get("op") == op:
                return message
    raise AssertionError(f"no {op} from the server")


def test_a_websocket_client_subscribes_to_the_pose_and_receives_it() -> None:
    """The server answers with serverInfo (no capability that lets a client publish, set
    parameters or call services: read-only), advertises the recorder's channels with Foxglove's
    schemas, and streams /vehicle/pose to a subscriber: the poses the ticks carried."""
    port = free_tcp_port()
    fusion = Fusion(FeedsConfig(), cell_size_m=1.0)
    recorder = Recorder(
        RecordConfig(dir=None, live_port=port), vehicle_id="uav9", fusion=fusion,
        params=PlannerParams(robot_radius_m=0.5),
    )  # fmt: skip
    recorder.start()
    stop = threading.Event()
    feeder = threading.Thread(target=feed, args=(recorder, fusion, stop), daemon=True)
    feeder.start()
    ws = websocket.create_connection(
        f"ws://127.0.0.1:{port}", subprotocols=[SUBPROTOCOL], timeout=10
    )
    try:
        info = receive_json(ws, "serverInfo")
        assert "uav9" in info["name"]
        assert not {"clientPublish", "parameters", "services"} & set(info.get("capabilities", []))
        channels: dict[str, dict[str, Any]] = {}
        while "/vehicle/pose" not in channels or "/status" not in channels:
            for channel in receive_json(ws, "advertise")["channels"]:
                channels[channel["topic"]] = channel
        pose_channel = channels["/vehicle/pose"]
        assert pose_channel["schemaName"] == "foxglove.PoseInFrame"
        assert pose_channel["encoding"] == "protobuf"
        assert channels["/status"]["schemaName"] == "apf.Status"
        subscription = {"id": 7, "channelId": pose_channel["id"]}
        ws.send(json.dumps({"op": "subscribe", "subscriptions": [subscription]}))
        schema = Schema(
            id=1, name=pose_channel["schemaName"], encoding="protobuf",
            data=base64.b64decode(pose_channel["schema"]),
        )  # fmt: skip
        decode = DecoderFactory().decoder_for("protobuf", schema)
        assert decode is not None
        poses = []
        deadline = time.monotonic() + 10.0
        while len(poses) < 10 and time.monotonic() < deadline:
            frame = ws.recv()
            if isinstance(frame, bytes) and frame[0] == MESSAGE_DATA:
                subscription_id, _stamp_ns = struct.unpack_from("<IQ", frame, 1)
                assert subscription_id == 7
                poses.append(decode(frame[13:]))
    finally:
        ws.close()
        stop.set()
        feeder.join()
        recorder.close()
    assert len(poses) >= 10
    xs = [p.pose.position.x for p in poses]
    assert all(p.frame_id == "local_ned" and p.pose.position.z == -2.0 for p in poses)
    assert xs == sorted(xs) and xs[-1] > xs[0]  # the vehicle flying north, as fed
    assert all(abs(x / 0.05 - round(x / 0.05)) < 1e-6 for x in xs)  # the positions fed


def test_the_live_view_binds_to_loopback_unless_told() -> None:
    """By default only 127.0.0.1 is served: the server's address is loopback."""
    port = free_tcp_port()
    fusion = Fusion(FeedsConfig(), cell_size_m=1.0)
    recorder = Recorder(
        RecordConfig(dir=None, live_port=port), vehicle_id="v", fusion=fusion,
        params=PlannerParams(robot_radius_m=0.5),
    )  # fmt: skip
    recorder.start()
    try:
        assert recorder.live_port == port
        with open("/proc/net/tcp", encoding="ascii") as table:
            rows = [line.split() for line in table.readlines()[1:]]
        listening = [r[1] for r in rows if r[3] == "0A" and int(r[1].split(":")[1], 16) == port]
        assert listening == ["0100007F:" + f"{port:04X}"], listening  # 127.0.0.1 only
    finally:
        recorder.close()
