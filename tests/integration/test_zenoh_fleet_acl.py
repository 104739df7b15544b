"""The fleet router's access control (config/zenoh/acl-fleet-router.json5), on a real router:
a vehicle may publish only its own apf/<vid>/state (issue 26)."""

from __future__ import annotations

import json
import threading
import time
from pathlib import Path

import zenoh

from tests.helpers import free_tcp_port

EXAMPLE = Path(__file__).parents[2] / "config" / "zenoh" / "acl-fleet-router.json5"
VEHICLE1, VEHICLE2, GCS = "a1a1a1a1a1a1a1a1", "a2a2a2a2a2a2a2a2", "c3c3c3c3c3c3c3c3"
TIMEOUT_S = 10.0


def client(endpoint: str, zid: str) -> zenoh.Config:
    conf = zenoh.Config()
    conf.insert_json5("id", json.dumps(zid))
    conf.insert_json5("mode", json.dumps("client"))
    conf.insert_json5("connect/endpoints", json.dumps([endpoint]))
    conf.insert_json5("scouting/multicast/enabled", "false")
    return conf


def test_a_vehicle_publishes_only_its_own_state() -> None:
    """Through the example router: vehicle2's own state reaches the ground station's
    subscriber, vehicle1's too; vehicle2's put on apf/vehicle1/state (a forged state) never
    does."""
    endpoint = f"tcp/127.0.0.1:{free_tcp_port()}"
    conf = zenoh.Config.from_file(str(EXAMPLE))
    conf.insert_json5("listen/endpoints", json.dumps([endpoint]))
    got: list[tuple[str, bytes]] = []
    lock = threading.Lock()

    def on_state(sample: zenoh.Sample) -> None:
        with lock:
            got.append((str(sample.key_expr), sample.payload.to_bytes()))

    def seen(key: str, payload: bytes) -> bool:
        with lock:
            return (key, payload) in got

    with (
        zenoh.open(conf),
        zenoh.open(client(endpoint, GCS)) as gcs,
        zenoh.open(client(endpoint, VEHICLE1)) as v1,
        zenoh.open(client(endpoint, VEHICLE2)) as v2,
    ):
        sub = gcs.declare_subscriber("apf/*/state", on_state)
        deadline = time.monotonic() + TIMEOUT_S
        while not (seen("apf/vehicle2/state", b"own") and seen("apf/vehicle1/state", b"v1")):
            assert time.monotonic() < deadline, f"own states never arrived: {got}"
            v2.put("apf/vehicle1/state", b"forged")
            v2.put("apf/vehicle2/state", b"own")
            v1.put("apf/vehicle1/state", b"v1")
            time.sleep(0.05)
        for _ in range(20):  # more forgeries once every route is up
            v2.put("apf/vehicle1/state", b"forged")
            time.sleep(0.01)
        v1.put("apf/vehicle1/state", b"last")
        deadline = time.monotonic() + TIMEOUT_S
        while not seen("apf/vehicle1/state", b"last"):
            assert time.monotonic() < deadline
            time.sleep(0.01)
        sub.undeclare()
    assert not any(payload == b"forged" for _, payload in got)
