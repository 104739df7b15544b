"""Does a Zenoh sample of a flood arrive with its bytes as they were sent? (No code of ours.)

A publisher process puts distinct ASCII payloads (a sequence number and its check digits in a
fixed 73-byte template) on loopback TCP at full speed with CongestionControl.DROP, for
``--seconds``, keeps its session open ``--linger`` seconds more and closes it. This process
receives them in a subscriber peer (shared memory off, as the daemon's session) and checks
every payload it reads: on arrival in the callback, and later on another thread, which also
reads a kept Sample (``--mode``: ``store`` keeps the Sample and reads it later, ``read`` reads
it in the callback and keeps both, ``copy`` keeps only the bytes, ``link`` is our own
`ZenohLink` with an urgent hook calling `nearest_bound`). ``--topology``: ``router`` is the e2e
rig's (a router, the subscriber a peer that listens; the publisher reaches it directly once
gossip tells it where), ``direct`` has no router, ``client`` makes the subscriber a client of
the router (all of it through the router).

What it showed, and why: docs/experiments.md.

    .venv/bin/python experiments/zenoh_payload_check.py --mode copy --topology direct --runs 3
"""

from __future__ import annotations

import argparse
import json
import re
import socket
import subprocess
import sys
import threading
import time
from typing import Any

import zenoh

TEMPLATE = b'{"obstacles":[{"type":"point","p":[30.0,30.0,-2.0]}],"ttl":1.%09d%02d}'
PATTERN = re.compile(
    rb'\{"obstacles":\[\{"type":"point","p":\[30\.0,30\.0,-2\.0\]\}\],"ttl":1\.(\d{9})(\d{2})\}\Z'
)

# The publisher (zenoh's defaults but for the endpoints, as the e2e rig's flood): floods for
# `seconds`, prints how many it sent, keeps its session open for `linger` seconds, closes it.
PUBLISHER = """
import json, sys, time, zenoh
endpoint, key, seconds = sys.argv[1], sys.argv[2], float(sys.argv[3])
linger, template = float(sys.argv[4]), sys.argv[5].encode()
conf = zenoh.Config()
conf.insert_json5("mode", '"peer"')
conf.insert_json5("connect/endpoints", json.dumps([endpoint]))
conf.insert_json5("scouting/multicast/enabled", "false")
with zenoh.open(conf) as session:
    pub = session.declare_publisher(key, congestion_control=zenoh.CongestionControl.DROP)
    time.sleep(0.5)
    print("flooding", flush=True)
    sent, start = 0, time.monotonic()
    while time.monotonic() - start < seconds:
        for _ in range(100):
            pub.put(template % (sent, sent % 97))
            sent += 1
    print(sent, time.monotonic() - start, flush=True)
    time.sleep(linger)
"""


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def config(mode: str, listen: list[str], connect: list[str], shm: bool) -> zenoh.Config:
    conf = zenoh.Config()
    conf.insert_json5("mode", json.dumps(mode))
    conf.insert_json5("listen/endpoints", json.dumps(listen))
    conf.insert_json5("connect/endpoints", json.dumps(connect))
    conf.insert_json5("scouting/multicast/enabled", "false")
    if not shm:
        conf.insert_json5("transport/shared_memory/enabled", "false")
    return conf


def intact(payload: bytes) -> bool:
    m = PATTERN.match(payload)
    return m is not None and int(m.group(1)) % 97 == int(m.group(2))


class Counts:
    def __init__(self) -> None:
        self.lock = threading.Lock()
        self.n: dict[str, int] = {}
        self.examples: list[str] = []
        self.t0 = 0.0  # when the publisher printed its last line (times are relative to it)

    def add(self, what: str, payload: bytes | None = None) -> None:
        with self.lock:
            self.n[what] = self.n.get(what, 0) + 1
            if payload is not None and len(self.examples) < 5:
                self.examples.append(f"{what} at {time.monotonic() - self.t0:+.3f} s: {payload!r}")


def run_once(mode: str, seconds: float, linger: float, topology: str) -> Counts:
    router_ep = f"tcp/127.0.0.1:{free_port()}"
    counts = Counts()
    key = "apf/v1/obstacles/flood"
    router = zenoh.open(config("router", [router_ep], [], True))  # zenoh's defaults, as the rig
    if topology == "router":  # the rig's: a peer that listens and connects to the router
        sub_mode, sub_listen, sub_connect = "peer", ["tcp/127.0.0.1:0"], [router_ep]
    elif topology == "client":  # a client of the router: everything goes through the router
        sub_mode, sub_listen, sub_connect = "client", [], [router_ep]
    else:  # "direct": the publisher connects to the subscriber, the router is not on the way
        router_ep = f"tcp/127.0.0.1:{free_port()}"
        sub_mode, sub_listen, sub_connect = "peer", [router_ep], []
    lock = threading.Lock()
    latest: dict[str, Any] = {}
    stop = threading.Event()
    link = None
    sub_session = subscriber = None

    def check(what: str, payload: bytes) -> None:
        good = intact(payload)
        counts.add(f"{what} ok" if good else f"{what} CORRUPT", None if good else payload)

    if mode == "link":
        sys.path.insert(0, ".")
        from apf_companion.codec.reports import nearest_bound
        from apf_companion.config import ZenohConfig
        from apf_companion.links.zenoh import ZenohLink

        link = ZenohLink(
            ZenohConfig(
                prefix="apf",
                mode="client" if topology == "client" else "peer",
                listen=tuple(sub_listen),
                connect=tuple(sub_connect),
            ),
            "v1",
        )

        def urgent(encoding: str, payload: bytes) -> bool:
            check("hook", payload)
            return nearest_bound(payload, (0.0, 0.0, -2.0)) < 1.0

        link.urgent = urgent
    else:

        def callback(sample: zenoh.Sample) -> None:
            if mode == "store":
                entry: Any = sample
            elif mode == "read":
                payload = sample.payload.to_bytes()
                check("callback", payload)
                entry = (sample, payload)
            elif mode == "copy":
                payload = sample.payload.to_bytes()
                check("callback", payload)
                entry = payload
            else:
                raise SystemExit(mode)
            with lock:
                if "k" in latest:
                    counts.add("superseded")
                latest["k"] = entry

        sub_session = zenoh.open(config(sub_mode, sub_listen, sub_connect, False))
        subscriber = sub_session.declare_subscriber(key, callback)

    def drainer() -> None:
        while True:
            done = stop.is_set()
            if link is not None:
                for raw in link.drain().reports:
                    check("drain", raw.payload)
            else:
                with lock:
                    entry = latest.pop("k", None)
                if entry is not None:
                    if mode == "store":
                        check("drain", entry.payload.to_bytes())
                    elif mode == "read":
                        check("drain kept", entry[1])
                        check("drain again", entry[0].payload.to_bytes())
                    else:
                        check("drain", entry)
            if done:
                return
            time.sleep(0.05)

    thread = threading.Thread(target=drainer)
    thread.start()
    time.sleep(0.5)
    pub = subprocess.Popen(
        [
            sys.executable,
            "-c",
            PUBLISHER,
            router_ep,
            key,
            str(seconds),
            str(linger),
            TEMPLATE.decode(),
        ],
        stdout=subprocess.PIPE,
        text=True,
    )
    assert pub.stdout is not None
    first = pub.stdout.readline()
    counts.t0 = time.monotonic() + 1e9
    last = pub.stdout.readline()
    counts.t0 = time.monotonic()
    out = first + last + pub.communicate(timeout=30)[0]
    time.sleep(1.0)
    stop.set()
    thread.join()
    print("  publisher:", " ".join(out.split()))
    if link is not None:
        link.close()
    else:
        assert subscriber is not None and sub_session is not None
        subscriber.undeclare()
        sub_session.close()
    router.close()
    return counts


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--mode", choices=["store", "read", "copy", "link"], default="copy")
    parser.add_argument("--runs", type=int, default=3)
    parser.add_argument("--seconds", type=float, default=3.0)
    parser.add_argument("--log", action="store_true", help="zenoh's own log at warn")
    parser.add_argument("--linger", type=float, default=0.0, help="publisher open after, s")
    parser.add_argument("--topology", choices=["router", "client", "direct"], default="direct")
    args = parser.parse_args()
    if args.log:
        zenoh.init_log_from_env_or("warn")
    total: dict[str, int] = {}
    for i in range(args.runs):
        counts = run_once(args.mode, args.seconds, args.linger, args.topology)
        print(f"run {i + 1}: {dict(sorted(counts.n.items()))}")
        for example in counts.examples:
            print("   ", example)
        for k, v in counts.n.items():
            total[k] = total.get(k, 0) + v
    print("total:", dict(sorted(total.items())))


if __name__ == "__main__":
    main()
