"""The stub's MAVLink side: MAVLink 2 over UDP (pymavlink's codec), fault injection, telemetry.

The modules, bottom to top (each imports only those before it; ``tests/unit/test_layers.py``):

- ``udp``: :class:`UdpLink`, the socket, the codec (with signing), packet loss and latency
  (both directions, seeded) and the counters of what it dropped; ``poll_links``, one wait on
  several links; the URL and key-file parsers;
- ``responder``: :class:`MavlinkEndpoint` (one per link, all sharing one ``Autopilot``), which
  turns messages into ``Autopilot`` calls,
  answers them as the autopilots do and sends the telemetry streams at their rates (simulated
  time, so they scale with ``--speedup``; the link latency is wall-clock, a network's).

Every public name is importable from here, as from the single module this package replaces.
Imports the autopilot, kinematics and the proximity model of the stub; never the runner or cli.
"""

from sitl.endpoint.responder import DEFAULT_RATES_HZ, Home, MavlinkEndpoint
from sitl.endpoint.udp import (
    LinkCounters,
    LinkError,
    UdpAddress,
    UdpLink,
    parse_mavlink_url,
    poll_links,
    read_signing_key,
)

__all__ = [
    "DEFAULT_RATES_HZ",
    "Home",
    "LinkCounters",
    "LinkError",
    "MavlinkEndpoint",
    "UdpAddress",
    "UdpLink",
    "parse_mavlink_url",
    "poll_links",
    "read_signing_key",
]
