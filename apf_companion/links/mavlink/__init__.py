"""The MAVLink link to the autopilot: a pymavlink connection, its reader thread, the vehicle state
stamped on arrival with our clock, setpoints, commands with acks, and MAVLink 2 signing.

Owns everything that touches the MAVLink connection; nothing above it sees pymavlink. The
modules, bottom to top (each imports only those before it; ``tests/unit/test_layers.py``):

- ``wire``: pymavlink loaded as MAVLink 2 (the only module that imports it), the type masks;
- ``signing``: the key file, the signing timestamp, our check of signed frames;
- ``peer``: the one address a ``udpin:`` link sends to and believes;
- ``commands``: command handles, retransmission and acks (the MAVLink command protocol);
- ``mission``: a download of the autopilot's mission (the MAVLink mission protocol);
- ``outbound``: setpoints, heartbeat, OBSTACLE_DISTANCE and STATUSTEXT, checked and encoded;
- ``state``: the vehicle's telemetry decoded into the state, the counters, the snapshots;
- ``link``: :class:`MavlinkLink`, the connection and the reader thread that drive the rest.

Every public name is importable from here, as from the single module this package replaces.
Of ours it imports config, errors and geometry's array type; never fusion, service or daemon.
"""

# wire first: it sets the MAVLINK20 switch before pymavlink is loaded.
from apf_companion.links.mavlink.wire import (  # isort: skip
    DIALECT,
    MASK_IGNORE_YAW,
    MASK_IGNORE_YAW_RATE,
    MASK_POSITION,
    MASK_POSITION_VELOCITY,
    MAV_RESULT_ACCEPTED,
    MAV_RESULT_IN_PROGRESS,
    Address,
    Flavor,
    LinkError,
    Vec3,
    mavlink,
    mavutil,
)
from apf_companion.links.mavlink.commands import (
    COMMAND_ATTEMPT_TIMEOUT_S,
    COMMAND_ATTEMPTS,
    COMMAND_IN_PROGRESS_TIMEOUT_S,
    CommandHandle,
)
from apf_companion.links.mavlink.link import PROXIMITY_BACKLOG, PROXIMITY_MESSAGES, MavlinkLink
from apf_companion.links.mavlink.mission import DownloadedItem, MissionDownload
from apf_companion.links.mavlink.peer import PeerVerdict
from apf_companion.links.mavlink.signing import SigningKeyError, load_signing_key
from apf_companion.links.mavlink.state import LinkCounters, VehicleState

__all__ = [
    "COMMAND_ATTEMPTS",
    "COMMAND_ATTEMPT_TIMEOUT_S",
    "COMMAND_IN_PROGRESS_TIMEOUT_S",
    "DIALECT",
    "MASK_IGNORE_YAW",
    "MASK_IGNORE_YAW_RATE",
    "MASK_POSITION",
    "MASK_POSITION_VELOCITY",
    "MAV_RESULT_ACCEPTED",
    "MAV_RESULT_IN_PROGRESS",
    "PROXIMITY_BACKLOG",
    "PROXIMITY_MESSAGES",
    "Address",
    "CommandHandle",
    "DownloadedItem",
    "Flavor",
    "LinkCounters",
    "LinkError",
    "MavlinkLink",
    "MissionDownload",
    "PeerVerdict",
    "SigningKeyError",
    "Vec3",
    "VehicleState",
    "load_signing_key",
    "mavlink",
    "mavutil",
]
