"""The stub's mission store and the MAVLink mission protocol as each autopilot serves it: upload
(MISSION_COUNT -> MISSION_REQUEST_INT ... -> MISSION_ACK), download (MISSION_REQUEST_LIST ->
MISSION_COUNT, MISSION_REQUEST_INT -> MISSION_ITEM_INT), MISSION_CLEAR_ALL, the current item
(MISSION_SET_CURRENT, MAV_CMD_DO_SET_MISSION_CURRENT) and MISSION_CURRENT. Pure: messages in
as small records, replies out as :class:`MissionReply`; time is a parameter.

Sources, rule by rule (the cited function beside each):

- ArduPilot: libraries/GCS_MAVLink/MissionItemProtocol.cpp (``handle_mission_count``,
  ``handle_mission_item``, ``handle_mission_request_int``, ``handle_mission_request_list``,
  ``handle_mission_clear_all``, ``update``: re-request after 1 s, upload given up after
  ``upload_timeout_ms`` 8000 with MAV_MISSION_OPERATION_CANCELLED), MissionItemProtocol_Waypoints
  .cpp (``get_item``: item 0, home, can always be read; a seq beyond the list answers
  MISSION_COUNT then MAV_MISSION_ERROR), AP_Mission (``read_cmd_from_storage``: command 0 is
  the current home; ``set_current_cmd``), GCS_Common.cpp
  (``handle_command_do_set_mission_current``, ``handle_mission_set_current``).
- PX4: src/modules/mavlink/mavlink_mission.cpp (``handle_mission_count``: count 0 clears and
  acks; ``handle_mission_item_both``: an out-of-sequence item is dropped silently, the request
  re-sent after MAVLINK_MISSION_RETRY_TIMEOUT_DEFAULT 250 ms, the transfer given up after
  MAVLINK_MISSION_PROTOCOL_TIMEOUT_DEFAULT 5 s of silence; ``handle_mission_request_both``: a
  request for the expected item or the one before it is answered, any other ends the transfer
  with MAV_MISSION_ERROR; ``handle_mission_set_current``: a seq not in the list is a STATUSTEXT
  "WP CURR CMD: Not in list"); PX4 has no home item: item 0 is the first the GCS sent.
- MAVLink's mission protocol (mavlink.io/en/services/mission.html): the order of the messages.

Only plans of MAV_MISSION_TYPE_MISSION are stored; fence and rally plans are listed as empty
(so a ground station's connection sequence completes) and their upload answered
MAV_MISSION_UNSUPPORTED. Faults (``--mission-fault``) make the download misbehave on purpose,
for the companion's tests: ``lose-item`` never answers the request for item 1, ``reorder``
answers a request with the next item, ``empty`` lists 0 items, ``lose-item-once`` loses item 1
only the first time.

Imports ``protocol`` only.
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace
from typing import Any, Literal

from sitl.autopilot.protocol import Flavor

MAV_MISSION_TYPE_MISSION = 0
MAV_MISSION_TYPE_ALL = 255
MAV_MISSION_ACCEPTED = 0
MAV_MISSION_ERROR = 1
MAV_MISSION_UNSUPPORTED_FRAME = 2
MAV_MISSION_UNSUPPORTED = 3
MAV_MISSION_NO_SPACE = 4
MAV_MISSION_INVALID_SEQUENCE = 13
MAV_MISSION_DENIED = 14
MAV_MISSION_OPERATION_CANCELLED = 15
MAV_CMD_NAV_WAYPOINT = 16
MAV_CMD_DO_SET_MISSION_CURRENT = 224
MAV_FRAME_GLOBAL = 0
# The frames a mission item may be stored in (AP_Mission::mavlink_int_to_mission_cmd refuses
# others with MAV_MISSION_UNSUPPORTED_FRAME; PX4's parse_mavlink_mission_item likewise):
# GLOBAL, MISSION, GLOBAL_RELATIVE_ALT, GLOBAL_INT, GLOBAL_RELATIVE_ALT_INT, GLOBAL_TERRAIN_ALT,
# GLOBAL_TERRAIN_ALT_INT.
STORABLE_FRAMES = frozenset({0, 2, 3, 5, 6, 10, 11})

ARDUPILOT_RESEND_S = 1.0  # MissionItemProtocol::update: wp_recv_timeout_ms 1000
ARDUPILOT_UPLOAD_TIMEOUT_S = 8.0  # MissionItemProtocol::upload_timeout_ms
PX4_RETRY_S = 0.25  # MAVLINK_MISSION_RETRY_TIMEOUT_DEFAULT
PX4_PROTOCOL_TIMEOUT_S = 5.0  # MAVLINK_MISSION_PROTOCOL_TIMEOUT_DEFAULT
MAX_ITEMS = {"ardupilot": 724, "px4": 2000}  # 15-byte items in 15 kB on SITL; PX4 DM_KEY max

MissionFault = Literal["lose-item", "lose-item-once", "reorder", "empty"]
MISSION_FAULTS: tuple[MissionFault, ...] = ("lose-item", "lose-item-once", "reorder", "empty")
Sender = tuple[int, int]  # (system id, component id)


@dataclass(frozen=True)
class MissionItem:
    """MISSION_ITEM_INT's fields (x, y: lat/lon in degrees * 1e7; z: altitude, m)."""

    seq: int
    frame: int
    command: int
    current: int = 0
    autocontinue: int = 1
    param1: float = 0.0
    param2: float = 0.0
    param3: float = 0.0
    param4: float = 0.0
    x: int = 0
    y: int = 0
    z: float = 0.0
    mission_type: int = MAV_MISSION_TYPE_MISSION


@dataclass(frozen=True)
class MissionReply:
    """A message the autopilot sends: ``kind`` (the MAVLink name, or STATUSTEXT), its
    ``fields``, and ``to``: the sender it answers (None: broadcast), ``partner`` the opaque tag
    of the uploading link that ``update`` replies go to."""

    kind: str
    fields: dict[str, Any]
    to: Sender | None = None
    partner: Any = None


@dataclass
class _Upload:
    sender: Sender
    partner: Any
    count: int
    items: list[MissionItem] = field(default_factory=list)
    last_receive: float = 0.0
    last_request: float = 0.0


class MissionStore:
    """One autopilot's stored mission and its transfers (one upload at a time)."""

    def __init__(
        self,
        flavor: Flavor,
        home: tuple[float, float, float],
        fault: MissionFault | None = None,
    ) -> None:
        self.flavor: Flavor = flavor
        self.home = home  # lat deg, lon deg, alt m AMSL
        self.fault = fault
        self._lost_once = False
        self.items: list[MissionItem] = []  # PX4: the GCS's items; ArduPilot: from item 1 on
        self.current = 0
        self._upload: _Upload | None = None
        self._download: Sender | None = None  # PX4's SENDLIST partner
        self._download_seq = 0
        self.uploads = 0  # completed uploads, for the log

    # -- what is stored ------------------------------------------------------------------------

    def count(self) -> int:
        """Items as MISSION_COUNT lists them (ArduPilot counts its home, item 0)."""
        return len(self.items) + (1 if self.flavor == "ardupilot" else 0)

    def item(self, seq: int) -> MissionItem | None:
        """Item ``seq`` as downloaded, None if there is none."""
        if self.flavor == "ardupilot":
            if seq == 0:
                # AP_Mission::read_cmd_from_storage: command 0 is the home location, always
                lat, lon, alt = self.home
                return MissionItem(
                    0, MAV_FRAME_GLOBAL, MAV_CMD_NAV_WAYPOINT, 0, 1, x=_e7(lat), y=_e7(lon), z=alt
                )
            index = seq - 1
        else:
            index = seq
        if not 0 <= index < len(self.items):
            return None
        stored = self.items[index]
        return replace(stored, seq=seq, current=1 if seq == self.current else 0)

    # -- upload --------------------------------------------------------------------------------

    def on_count(
        self, now: float, sender: Sender, count: int, mission_type: int, partner: Any = None
    ) -> list[MissionReply]:
        """MISSION_COUNT: an upload starts (or, with 0, the mission is cleared)."""
        if mission_type != MAV_MISSION_TYPE_MISSION:
            return [self._ack(sender, MAV_MISSION_UNSUPPORTED, mission_type)]
        busy = self._upload
        if busy is not None and busy.sender != sender:
            # ArduPilot: another's upload in progress is DENIED; PX4: MAV_MISSION_ERROR
            result = MAV_MISSION_DENIED if self.flavor == "ardupilot" else MAV_MISSION_ERROR
            return [self._ack(sender, result)]
        if count > MAX_ITEMS[self.flavor]:
            return [self._ack(sender, MAV_MISSION_NO_SPACE)]
        if count == 0:
            # both: nothing to request, the (empty) mission is complete and acknowledged
            self._upload = None
            self._store([])
            return [self._ack(sender, MAV_MISSION_ACCEPTED)]
        self._upload = _Upload(sender, partner, count, last_receive=now, last_request=now)
        return [self._request(self._upload)]

    def on_item(self, now: float, sender: Sender, item: MissionItem) -> list[MissionReply]:
        """MISSION_ITEM_INT during an upload."""
        up = self._upload
        if up is None:
            # PX4: no transfer, MAV_MISSION_ERROR; ArduPilot's handle_mission_item has no
            # link then and ignores it (an internal error)
            return [self._ack(sender, MAV_MISSION_ERROR)] if self.flavor == "px4" else []
        if sender != up.sender:
            result = MAV_MISSION_DENIED if self.flavor == "ardupilot" else MAV_MISSION_ERROR
            return [self._ack(sender, result)]
        expected = len(up.items)
        if item.seq != expected:
            if self.flavor == "ardupilot":
                return [self._ack(sender, MAV_MISSION_INVALID_SEQUENCE)]
            return []  # PX4: dropped; the retry timer asks again
        if item.frame not in STORABLE_FRAMES:
            self._upload = None
            return [self._ack(sender, MAV_MISSION_UNSUPPORTED_FRAME)]
        up.items.append(item)
        up.last_receive = now
        if len(up.items) < up.count:
            up.last_request = now
            return [self._request(up)]
        self._upload = None
        items = up.items[1:] if self.flavor == "ardupilot" else up.items
        self._store(items)
        replies = [self._ack(sender, MAV_MISSION_ACCEPTED)]
        if self.flavor == "ardupilot":
            # MissionItemProtocol_Waypoints::complete
            replies.append(_text(6, "Flight plan received"))
        return replies

    def _store(self, items: list[MissionItem]) -> None:
        self.items = list(items)
        self.uploads += 1
        # PX4: the uploaded current item (none: 0); ArduPilot: a new mission restarts at 1
        first = 1 if self.flavor == "ardupilot" else 0
        marked = [i.seq for i in items if i.current]
        self.current = marked[0] if marked and self.flavor == "px4" else first

    def _request(self, up: _Upload) -> MissionReply:
        seq = len(up.items)
        return MissionReply(
            "MISSION_REQUEST_INT",
            {"seq": seq, "mission_type": MAV_MISSION_TYPE_MISSION},
            to=up.sender,
            partner=up.partner,
        )

    def update(self, now: float) -> list[MissionReply]:
        """The upload's timers: the request re-sent, or the upload given up."""
        up = self._upload
        if up is None:
            return []
        if self.flavor == "ardupilot":
            resend, give_up = ARDUPILOT_RESEND_S, ARDUPILOT_UPLOAD_TIMEOUT_S
        else:
            resend, give_up = PX4_RETRY_S, PX4_PROTOCOL_TIMEOUT_S
        if now - up.last_receive > give_up:
            self._upload = None
            if self.flavor == "ardupilot":
                ack = self._ack(up.sender, MAV_MISSION_OPERATION_CANCELLED)
                return [replace(ack, partner=up.partner), _text(4, "Mission upload timeout")]
            return [_text(2, "Operation timeout")]
        if now - up.last_request > resend:
            up.last_request = now
            return [self._request(up)]
        return []

    # -- download ------------------------------------------------------------------------------

    def on_request_list(self, sender: Sender, mission_type: int) -> list[MissionReply]:
        """MISSION_REQUEST_LIST: MISSION_COUNT (fence and rally plans: 0)."""
        if self._upload is not None and self.flavor == "ardupilot":
            return [self._ack(sender, MAV_MISSION_DENIED, mission_type)]
        if mission_type != MAV_MISSION_TYPE_MISSION:
            return [
                MissionReply("MISSION_COUNT", {"count": 0, "mission_type": mission_type}, sender)
            ]
        count = 0 if self.fault == "empty" else self.count()
        self._download, self._download_seq = sender, 0
        return [
            MissionReply(
                "MISSION_COUNT",
                {"count": count, "mission_type": MAV_MISSION_TYPE_MISSION},
                sender,
            )
        ]

    def on_request_int(self, sender: Sender, seq: int, mission_type: int) -> list[MissionReply]:
        """MISSION_REQUEST_INT: the item, or MISSION_ACK with the error."""
        if mission_type != MAV_MISSION_TYPE_MISSION:
            return [self._ack(sender, MAV_MISSION_ERROR, mission_type)]
        if self.flavor == "ardupilot":
            if self._upload is not None:
                return [self._ack(sender, MAV_MISSION_DENIED)]
        else:
            if self._download != sender:
                return []  # PX4: no transfer with this partner, silently ignored
            if seq == self._download_seq:
                self._download_seq += 1
            elif seq != self._download_seq - 1:
                # PX4: neither the expected item nor the one before it: the transfer ends
                self._download = None
                return [
                    self._ack(sender, MAV_MISSION_ERROR),
                    _text(2, "WPM: REJ. CMD: Req. WP was unexpected"),
                ]
        if seq == 1 and self.fault == "lose-item":
            return []
        if seq == 1 and self.fault == "lose-item-once" and not self._lost_once:
            self._lost_once = True
            return []
        served = seq + 1 if self.fault == "reorder" and seq + 1 < self.count() else seq
        item = self.item(served)
        if item is None:
            replies = []
            if self.flavor == "ardupilot":
                # get_item: "try to educate the GCS on the actual size of the mission"
                replies.append(
                    MissionReply(
                        "MISSION_COUNT",
                        {"count": self.count(), "mission_type": MAV_MISSION_TYPE_MISSION},
                        sender,
                    )
                )
            return [*replies, self._ack(sender, MAV_MISSION_ERROR)]
        return [MissionReply("MISSION_ITEM_INT", _item_fields(item), sender)]

    def on_ack(self, sender: Sender) -> None:
        """The GCS's MISSION_ACK at the end of a download (PX4 goes back to idle)."""
        if self._download == sender:
            self._download = None

    # -- clear and the current item ------------------------------------------------------------

    def on_clear_all(self, sender: Sender, mission_type: int) -> list[MissionReply]:
        """MISSION_CLEAR_ALL: refused during an upload (ArduPilot ERROR, PX4 ignores it)."""
        if self._upload is not None:
            if self.flavor == "ardupilot":
                return [self._ack(sender, MAV_MISSION_ERROR, mission_type)]
            return [_text(2, "WPM: IGN CLEAR CMD: Busy")]
        if mission_type in (MAV_MISSION_TYPE_MISSION, MAV_MISSION_TYPE_ALL):
            self._store([])
            self.uploads -= 1  # a clear is not an upload
        return [self._ack(sender, MAV_MISSION_ACCEPTED, mission_type)]

    def set_current(self, seq: int) -> bool:
        """MISSION_SET_CURRENT / MAV_CMD_DO_SET_MISSION_CURRENT: False if ``seq`` is not an item
        (ArduPilot: set_current_cmd refuses home, item 0, and beyond the list)."""
        low = 1 if self.flavor == "ardupilot" else 0
        if not low <= seq < self.count():
            return False
        self.current = seq
        return True

    def on_set_current(self, seq: int) -> list[MissionReply]:
        """MISSION_SET_CURRENT: MISSION_CURRENT broadcast, or a STATUSTEXT naming the problem."""
        if self.set_current(seq):
            return [self.mission_current()]
        if self.flavor == "px4":
            return [_text(2, "WPM: WP CURR CMD: Not in list")]
        return [_text(4, "Mission set current failed")]

    def mission_current(self) -> MissionReply:
        """MISSION_CURRENT (seq; total: PX4 sends UINT16_MAX with no mission)."""
        total = self.count()
        if self.flavor == "px4" and total == 0:
            total = 0xFFFF
        return MissionReply("MISSION_CURRENT", {"seq": self.current, "total": total})

    def _ack(
        self, sender: Sender, result: int, mission_type: int = MAV_MISSION_TYPE_MISSION
    ) -> MissionReply:
        return MissionReply("MISSION_ACK", {"type": result, "mission_type": mission_type}, sender)


def _text(severity: int, text: str) -> MissionReply:
    return MissionReply("STATUSTEXT", {"severity": severity, "text": text})


def _e7(degrees: float) -> int:
    return round(degrees * 1e7)


def _item_fields(item: MissionItem) -> dict[str, Any]:
    return {
        "seq": item.seq,
        "frame": item.frame,
        "command": item.command,
        "current": item.current,
        "autocontinue": item.autocontinue,
        "param1": item.param1,
        "param2": item.param2,
        "param3": item.param3,
        "param4": item.param4,
        "x": item.x,
        "y": item.y,
        "z": item.z,
        "mission_type": item.mission_type,
    }
