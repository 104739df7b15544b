"""End-to-end security: signed MAVLink between the daemon and the stub, forged packets from a
process without the key, a key file open to others, and rogue Zenoh peers against the daemon's
own mutual-TLS and access-control config."""

from __future__ import annotations

import json
import os
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np
import zenoh
from pymavlink.dialects.v20 import ardupilotmega as mavlink2

from apf_companion.codec.reports import encode_report
from apf_companion.config import ZenohConfig
from apf_companion.geometry import Primitive
from apf_companion.links.zenoh import session_config
from tests.certs import Authority, peer_config, tls_section
from tests.e2e.rig import REPO, VID, Rig, rig, send_udp
from tests.helpers import free_tcp_port

GOAL = [4.0, 0.0]
SIGNING_EPOCH_UNIX_S = 1420070400
FORGED_ROUNDS = 25  # each round: one message of each kind, unsigned and signed with another key
ROGUE_S = 1.0  # how long the rogue peers keep trying while the trusted feed gets through


def write_key(path: Path, key: bytes, mode: int = 0o600) -> Path:
    path.write_text(key.hex() + "\n", encoding="ascii")
    path.chmod(mode)
    return path


class Forger:
    """A process without the key: MAVLink 2 frames with a chosen sender id, unsigned or signed
    with a key of its own."""

    def __init__(self, src_system: int, src_component: int, wrong_key: bytes | None) -> None:
        self.mav = mavlink2.MAVLink(None, srcSystem=src_system, srcComponent=src_component)
        if wrong_key is not None:
            self.mav.signing.secret_key = wrong_key
            self.mav.signing.sign_outgoing = True
            self.mav.signing.link_id = 0
            self.mav.signing.timestamp = int((time.time() - SIGNING_EPOCH_UNIX_S) * 100_000)

    def frame(self, msg: Any) -> bytes:
        return bytes(msg.pack(self.mav))


def forged_to_vehicle(forger: Forger) -> list[bytes]:
    """What a forger would send the autopilot: LAND by SET_MODE and by COMMAND_LONG, a forced
    disarm, and a position target 10 m away."""
    mav = forger.mav
    return [
        forger.frame(mav.set_mode_encode(1, 1, 9)),  # ArduCopter LAND
        forger.frame(mav.command_long_encode(1, 1, 176, 0, 1, 9, 0, 0, 0, 0, 0)),  # DO_SET_MODE
        forger.frame(mav.command_long_encode(1, 1, 400, 0, 0, 21196, 0, 0, 0, 0, 0)),  # disarm
        forger.frame(
            mav.set_position_target_local_ned_encode(
                0, 1, 1, 1, 0x0DF8, 0.0, 10.0, -2.0, 0, 0, 0, 0, 0, 0, 0, 0
            )
        ),
    ]


def forged_to_daemon(forger: Forger) -> list[bytes]:
    """What a forger would send the companion as the autopilot: a position 20 m away."""
    mav = forger.mav
    return [forger.frame(mav.local_position_ned_encode(0, 20.0, 20.0, -2.0, 0, 0, 0))]


def test_signed_link_flies_and_ignores_forged_packets(tmp_path: Path) -> None:
    """With one key on both sides the flight reaches its goal; forged SET_MODE, COMMAND_LONG and
    position targets to the stub and forged positions to the daemon, unsigned or signed with
    another key, change neither the mode, nor the believed position, nor the vehicle's truth,
    and each side counts exactly what it dropped."""
    key_file = write_key(tmp_path / "signing.key", os.urandom(32))
    sitl_extra = {"signing_key_file": key_file}
    with rig(tmp_path, sitl_extra=sitl_extra) as r:
        r.start_daemon_thread(
            {"vehicle": {"signing": {"key_file": str(key_file)}}, "mission": {"goal": GOAL}}
        )
        reached = r.wait_state("reached")
        assert reached["link"]["unsigned_dropped"] == 0
        truth_before = r.sitl.truth()
        stub_before = truth_before.counters
        daemon_before = reached["link"]
        forgers = [Forger(1, 191, None), Forger(1, 191, os.urandom(32))]
        impostors = [Forger(1, 1, None), Forger(1, 1, os.urandom(32))]
        start = len(r.status.all())
        for _ in range(FORGED_ROUNDS):
            for forger in forgers:
                send_udp(r.sitl.local_port, forged_to_vehicle(forger))
            for impostor in impostors:
                send_udp(r.mavlink_port, forged_to_daemon(impostor))
            time.sleep(0.04)
        time.sleep(1.0)  # long enough for a forged LAND or position target to show
        truth = r.sitl.truth()
        after = r.next_status()
        during = r.status.all()[start:]
        window = [t for t in r.sitl_log() if "position" in t and t["t"] >= truth_before.t]
    # The forged target is 10 m east and the forged commands land or disarm: none of that shows.
    assert window and all(t["mode"] == "GUIDED" and t["armed"] for t in window)
    assert max(abs(t["position"][1]) for t in window) < 0.1
    assert np.linalg.norm(np.subtract(truth.position, [*GOAL, -2.0])) < 0.3
    assert during and all(s["state"] == "reached" for s in during)
    assert all(np.linalg.norm(np.subtract(s["position"][:2], GOAL)) < 0.6 for s in during)
    per_side = FORGED_ROUNDS * len(forged_to_vehicle(forgers[0]))
    stub = truth.counters
    assert stub["unsigned_rejected"] - stub_before["unsigned_rejected"] == per_side
    assert stub["bad_signature"] - stub_before["bad_signature"] == per_side
    link = after["link"]
    assert link["unsigned_dropped"] - daemon_before["unsigned_dropped"] == FORGED_ROUNDS
    assert link["bad_signature"] - daemon_before["bad_signature"] == FORGED_ROUNDS


def test_key_file_open_to_others_stops_the_daemon(tmp_path: Path) -> None:
    """`apf-companion run` with a signing key readable by others exits 2 and says how to fix it."""
    key_file = write_key(tmp_path / "signing.key", os.urandom(32), mode=0o644)
    config = tmp_path / "companion.yaml"
    config.write_text(
        "vehicle:\n"
        f"  mavlink_url: udpin:127.0.0.1:{free_tcp_port()}\n"
        f"  signing: {{key_file: {key_file}}}\n"
        "zenoh:\n  listen: []\n  connect: []\n",
        encoding="utf-8",
    )
    done = subprocess.run(
        [sys.executable, "-m", "apf_companion", "run", "--config", str(config)],
        cwd=REPO,
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert done.returncode == 2, done.stderr
    assert "vehicle.signing.key_file" in done.stderr
    assert "chmod 600" in done.stderr
    assert "Traceback" not in done.stderr


def test_mavlink_url_naming_a_program_is_refused(tmp_path: Path) -> None:
    """A ``vehicle.mavlink_url`` under /dev/ that resolves to a program is refused (exit 2): given
    a regular file whose path holds /bin/, pymavlink would execute it as the vehicle link, so a
    config path could make the daemon run anything and write where that program writes."""
    program = tmp_path / "bin" / "vehicle"
    program.parent.mkdir()
    marker = tmp_path / "ran"
    program.write_text(f"#!/bin/sh\ntouch {marker}\n", encoding="utf-8")
    program.chmod(0o700)
    config = tmp_path / "companion.yaml"
    config.write_text(
        f"vehicle:\n  mavlink_url: /dev/..{program}\nzenoh:\n  listen: []\n  connect: []\n",
        encoding="utf-8",
    )
    done = subprocess.run(
        [sys.executable, "-m", "apf_companion", "run", "--config", str(config)],
        cwd=REPO,
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert done.returncode == 2, done.stderr
    assert "vehicle.mavlink_url" in done.stderr and "not a serial device" in done.stderr
    assert not marker.exists()


def test_zenoh_session_writes_no_shared_memory_files(tmp_path: Path) -> None:
    """The daemon's Zenoh session, with or without a config file that is silent about it, has
    shared memory off: zenoh's shared memory is the one thing that made the daemon create (and
    unlink) files, in /dev/shm (seen with strace). A file that asks for it gets it."""
    silent = tmp_path / "silent.json5"
    silent.write_text('{mode: "peer"}', encoding="utf-8")
    asking = tmp_path / "asking.json5"
    asking.write_text("{transport: {shared_memory: {enabled: true}}}", encoding="utf-8")
    for config, expected in (
        (ZenohConfig(), False),
        (ZenohConfig(config_file=str(silent)), False),
        (ZenohConfig(config_file=str(asking)), True),
    ):
        conf = session_config(config)
        assert json.loads(conf.get_json("transport/shared_memory/enabled")) is expected


# --- rogue Zenoh -----------------------------------------------------------------------------


def daemon_zenoh_file(tmp_path: Path, ca: Path, me: Any) -> Path:
    """The daemon's `zenoh.config_file`: mutual TLS (our CA only) and an access-control list
    that lets the certificate CN ``lidar`` publish obstacles and CN ``operator`` send goals;
    everyone authenticated on loopback may subscribe to what the daemon publishes."""
    body = {
        "mode": "peer",
        "scouting": {"multicast": {"enabled": False}},
        "transport": tls_section(ca, me),
        "access_control": {
            "enabled": True,
            "default_permission": "deny",
            "rules": [
                {
                    "id": "feeds",
                    "permission": "allow",
                    "flows": ["ingress"],
                    "messages": ["put", "liveliness_token"],
                    "key_exprs": ["apf/*/obstacles/**", "apf/shared/obstacles/**"],
                },
                {
                    "id": "goals",
                    "permission": "allow",
                    "flows": ["ingress"],
                    "messages": ["put"],
                    "key_exprs": ["apf/*/goal"],
                },
                {
                    "id": "watch",
                    "permission": "allow",
                    "flows": ["ingress"],
                    "messages": ["declare_subscriber"],
                    "key_exprs": ["apf/*/status", "apf/*/state"],
                },
                {
                    "id": "out",
                    "permission": "allow",
                    "flows": ["egress"],
                    "messages": [
                        "put",
                        "declare_subscriber",
                        "declare_liveliness_subscriber",
                        "liveliness_token",
                    ],
                    "key_exprs": ["apf/**"],
                },
            ],
            "subjects": [
                {"id": "lidar", "cert_common_names": ["lidar"]},
                {"id": "operator", "cert_common_names": ["operator"]},
                {"id": "loopback", "interfaces": ["lo"]},
            ],
            "policies": [
                {"rules": ["feeds"], "subjects": ["lidar"]},
                {"rules": ["goals"], "subjects": ["operator"]},
                {"rules": ["watch", "out"], "subjects": ["loopback"]},
            ],
        },
    }
    path = tmp_path / "zenoh.json5"
    path.write_text(json.dumps(body, indent=2), encoding="utf-8")
    return path


def keep_injecting(sessions: list[zenoh.Session], seconds: float) -> None:
    """Every session publishes an obstacle on the vehicle's path and a goal, for ``seconds``."""
    obstacle = Primitive("sphere", np.array([[2.0, 0.0, -2.0]]), radius=0.5)
    end = time.monotonic() + seconds
    while time.monotonic() < end:
        for i, session in enumerate(sessions):
            session.put(
                f"apf/{VID}/obstacles/rogue{i}", encode_report([obstacle], stamp=time.time())
            )
            session.put(f"apf/{VID}/goal", json.dumps({"position": [3.0, 3.0, -2.0]}))
        time.sleep(0.05)


def watch_status(r: Rig, session: zenoh.Session) -> None:
    """The trusted session's view of the status (the rig's router is not on the TLS network)."""
    session.declare_subscriber(f"apf/{VID}/status", r.status.add)


def test_rogue_zenoh_peers_inject_nothing(tmp_path: Path) -> None:
    """Daemon on mTLS + ACL: a peer with a certificate from another CA cannot connect, a peer
    with a valid certificate that the ACL does not name is denied; neither's obstacles nor goals
    show in the status (no goal, idle, no rogue source) while the trusted feed's obstacles do,
    and the stub was sent no rogue goal's setpoint and stayed on the ground."""
    ca = Authority(tmp_path, "fleet CA")
    rogue_ca = Authority(tmp_path, "rogue CA")
    endpoint = f"tls/127.0.0.1:{free_tcp_port()}"
    zenoh_file = daemon_zenoh_file(tmp_path, ca.path, ca.issue("vehicle1"))
    with rig(tmp_path) as r:
        r.start_daemon_thread(
            {"zenoh": {"config_file": str(zenoh_file), "listen": [endpoint], "connect": []}}
        )
        lidar = zenoh.open(
            peer_config(endpoint, {"transport": tls_section(ca.path, ca.issue("lidar"))})
        )
        outsider = zenoh.open(
            peer_config(
                endpoint, {"transport": tls_section(rogue_ca.path, rogue_ca.issue("lidar"))}
            )
        )
        camera = zenoh.open(
            peer_config(endpoint, {"transport": tls_section(ca.path, ca.issue("camera"))})
        )
        try:
            watch_status(r, lidar)
            r.wait_state("idle")
            assert outsider.info.peers_zid() == []  # refused by mutual TLS
            assert camera.info.peers_zid() != []  # authenticated, but the ACL names it not
            keep_injecting([outsider, camera], ROGUE_S)
            point = Primitive("point", np.array([[6.0, 6.0, -2.0]]))
            deadline = time.monotonic() + 10.0
            while "lidar" not in (r.status.latest() or {}).get("sources", {}):
                assert time.monotonic() < deadline, f"lidar never arrived: {r.status.latest()}"
                lidar.put(f"apf/{VID}/obstacles/lidar", encode_report([point], stamp=time.time()))
                keep_injecting([outsider, camera], 0.1)
            last = r.wait_status(lambda s: "lidar" in s["sources"], "the trusted source")
            seen = r.status.all()
            log = r.sitl_log()
        finally:
            for session in (lidar, outsider, camera):
                session.close()
    # The vehicle's side: no rogue goal reached it, it never left the ground.
    ticks = [t for t in log if "position" in t and "event" not in t]
    assert ticks and all(t["position"][2] > -0.05 for t in ticks)
    targets = [e["target"] for e in log if e.get("event") == "setpoint"]
    assert not any(np.linalg.norm(np.subtract(t[:2], [3.0, 3.0])) < 1.0 for t in targets)
    assert set(last["sources"]) == {"lidar"}
    assert last["obstacle_count"] == 1
    assert all(
        s["goal"] is None and s["state"] in ("waiting_for_vehicle", "waiting_for_position", "idle")
        for s in seen
    )
    assert all(not any(name.startswith("rogue") for name in s["sources"]) for s in seen)
    assert last["rejected_reports"] == 0 and last["rejected_goals"] == 0
