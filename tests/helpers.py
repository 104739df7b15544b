"""Shared test helpers: free loopback ports and Zenoh configs on explicit loopback endpoints.

Tests never bind the conventional ports (14550, 14540, 5760, 7447). Each pytest-xdist worker
(`make test` runs the suite on several) takes its ports from a range of its own below the
kernel's ephemeral range (32768-60999 on Linux), so that two workers never pick the same port
between one's check and its bind, and nothing that binds port 0 (Zenoh's ``tcp/...:0``
listeners, client sockets) is ever handed one of them.
"""

from __future__ import annotations

import itertools
import json
import os
import socket
import zlib
from typing import Any

CONVENTIONAL_PORTS = frozenset({14550, 14540, 5760, 7447})
PORT_BASE = 20000  # the first worker's first port
PORTS_PER_WORKER = 1000  # 12 workers fit below 32768


def _worker_index() -> int:
    """This process's pytest-xdist worker number (``gw3`` -> 3), 0 outside xdist."""
    name = os.environ.get("PYTEST_XDIST_WORKER", "")
    return int(name[2:]) if name.startswith("gw") and name[2:].isdigit() else 0


_FIRST = PORT_BASE + (_worker_index() % 12) * PORTS_PER_WORKER
# Two pytest sessions on one machine (two clones, two developers) would otherwise walk the same
# ports in step, and one's check could pass just before the other's bind: each session starts
# at its own place in the range (xdist's run id is one per session, shared by its workers).
_SESSION = os.environ.get("PYTEST_XDIST_TESTRUNUID") or str(os.getpid())
_NEXT = itertools.count(zlib.crc32(_SESSION.encode()) % PORTS_PER_WORKER)


def free_port(kind: int = socket.SOCK_DGRAM) -> int:
    """A port on 127.0.0.1 that is free now (UDP by default), from this worker's range, taken
    in turn (so a port just given out is not given again soon); never a conventional one."""
    for _ in range(PORTS_PER_WORKER):
        port = _FIRST + next(_NEXT) % PORTS_PER_WORKER
        if port in CONVENTIONAL_PORTS:
            continue
        with socket.socket(socket.AF_INET, kind) as sock:
            try:
                sock.bind(("127.0.0.1", port))
            except OSError:
                continue  # in use (or a TCP port still in TIME_WAIT): the next one
            return port
    raise RuntimeError(f"no free port in {_FIRST}..{_FIRST + PORTS_PER_WORKER - 1}")


def free_udp_port() -> int:
    return free_port(socket.SOCK_DGRAM)


def free_tcp_port() -> int:
    return free_port(socket.SOCK_STREAM)


def zenoh_config(
    listen: list[str] | None = None, connect: list[str] | None = None, mode: str = "peer"
) -> Any:
    """A zenoh.Config for a peer on explicit loopback endpoints, multicast scouting off."""
    import zenoh

    conf = zenoh.Config()
    conf.insert_json5("mode", json.dumps(mode))
    conf.insert_json5("listen/endpoints", json.dumps(listen or []))
    conf.insert_json5("connect/endpoints", json.dumps(connect or []))
    conf.insert_json5("scouting/multicast/enabled", "false")
    return conf
