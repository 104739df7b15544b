"""Shared test helpers: free loopback ports and Zenoh configs on explicit loopback endpoints.

Tests never bind the conventional ports (14550, 14540, 5760, 7447): the OS picks free ones.
"""

from __future__ import annotations

import json
import socket
from typing import Any

CONVENTIONAL_PORTS = frozenset({14550, 14540, 5760, 7447})


def free_port(kind: int = socket.SOCK_DGRAM) -> int:
    """A port on 127.0.0.1 that is free now (UDP by default), never a conventional one."""
    while True:
        with socket.socket(socket.AF_INET, kind) as sock:
            sock.bind(("127.0.0.1", 0))
            port = int(sock.getsockname()[1])
        if port not in CONVENTIONAL_PORTS:
            return port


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
