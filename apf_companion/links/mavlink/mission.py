"""The companion's side of a mission download (the MAVLink mission protocol, as a ground station
does it: mavlink.io/en/services/mission.html). MISSION_REQUEST_LIST -> MISSION_COUNT, then
MISSION_REQUEST_INT for each item in order -> MISSION_ITEM_INT, and our MISSION_ACK at the end.

Timeouts and retries as the protocol recommends them: 1500 ms for the count, 250 ms for a plan
item, at most 5 re-sends of one request. An item that comes out of sequence is dropped and the
expected one asked again (a recoverable error: it counts as a retry). A download that fails (no
answer, the autopilot's MISSION_ACK with an error, items still out of order after the retries,
or a count of 0, which leaves nothing to fly) is tried again whole, DOWNLOAD_ATTEMPTS times in
all, and then refused whole: ``error`` says why, and no item is handed over.

Owns one download's state; run only on the link's reader thread (``on_message`` as the
autopilot's messages come, ``service`` on its poll), sending through the callbacks it is given;
the daemon reads ``done``, ``items`` and ``error``, each set once, at the end. Imports nothing of
the package (it never touches pymavlink's objects beyond the fields it reads).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

TIMEOUT_S = 1.5  # the protocol's default timeout (MISSION_REQUEST_LIST -> MISSION_COUNT)
ITEM_TIMEOUT_S = 0.25  # its timeout for plan items
RETRIES = 5  # re-sends of one request before the attempt fails
DOWNLOAD_ATTEMPTS = 3  # whole downloads tried before the mission is refused
MISSION_MESSAGES = frozenset({"MISSION_COUNT", "MISSION_ITEM_INT", "MISSION_ACK"})
MAV_MISSION_ACCEPTED = 0
MAV_MISSION_TYPE_MISSION = 0


@dataclass(frozen=True)
class DownloadedItem:
    """MISSION_ITEM_INT's fields as received (x, y: degrees * 1e7)."""

    seq: int
    frame: int
    command: int
    current: int
    param1: float
    param2: float
    param3: float
    param4: float
    x: int
    y: int
    z: float


@dataclass(frozen=True)
class MissionSender:
    """How the download speaks: each callback sends one message to the autopilot."""

    request_list: Callable[[], None]
    request_item: Callable[[int], None]
    ack: Callable[[int], None]


class MissionDownload:
    """One download of the autopilot's mission, attempted up to DOWNLOAD_ATTEMPTS times."""

    def __init__(self, sender: MissionSender) -> None:
        self._send = sender
        self.done = False
        self.items: tuple[DownloadedItem, ...] | None = None  # set when the download succeeded
        self.error: str | None = None  # set when it was refused
        self.attempts = 0
        self.retries = 0  # re-sent requests, in all attempts
        self._started = False
        self._count: int | None = None
        self._received: list[DownloadedItem] = []
        self._tries = 0
        self._deadline = 0.0
        self._failures: list[str] = []

    @property
    def active(self) -> bool:
        return not self.done

    def service(self, now: float) -> None:
        """Start, or re-send on a timeout, or give the attempt up (reader thread)."""
        if self.done:
            return
        if not self._started:
            self._started = True
            self._attempt(now)
            return
        if now < self._deadline:
            return
        self._tries += 1
        if self._tries > RETRIES:
            what = "MISSION_COUNT" if self._count is None else f"item {len(self._received)}"
            self._fail(now, f"no {what} after {RETRIES} re-sends")
            return
        self.retries += 1
        self._ask(now)

    def on_message(self, kind: str, msg: Any, now: float) -> None:
        """MISSION_COUNT, MISSION_ITEM_INT or MISSION_ACK from the autopilot (reader thread)."""
        if self.done or not self._started:
            return
        if getattr(msg, "mission_type", MAV_MISSION_TYPE_MISSION) != MAV_MISSION_TYPE_MISSION:
            return
        if kind == "MISSION_ACK":
            if int(msg.type) != MAV_MISSION_ACCEPTED:
                self._fail(
                    now, f"the autopilot refused the download (MAV_MISSION_RESULT {msg.type})"
                )
            return
        if kind == "MISSION_COUNT":
            if self._count is not None:
                return  # a repeat (ArduPilot re-sends the count on a request beyond the list)
            count = int(msg.count)
            if count == 0:
                self._fail(now, "the autopilot's mission is empty (MISSION_COUNT 0)")
                return
            self._count = count
            self._tries = 0
            self._ask(now)
            return
        if kind != "MISSION_ITEM_INT" or self._count is None:
            return
        expected = len(self._received)
        if int(msg.seq) != expected:
            # out of sequence: dropped, the expected item asked again (a retry)
            self._tries += 1
            if self._tries > RETRIES:
                self._fail(now, f"item {msg.seq} came when item {expected} was asked for")
                return
            self.retries += 1
            self._ask(now)
            return
        self._received.append(_item(msg))
        self._tries = 0
        if len(self._received) < self._count:
            self._ask(now)
            return
        self._send.ack(MAV_MISSION_ACCEPTED)
        self.items = tuple(self._received)
        self.done = True

    def _attempt(self, now: float) -> None:
        self.attempts += 1
        self._count = None
        self._received = []
        self._tries = 0
        self._ask(now)

    def _ask(self, now: float) -> None:
        if self._count is None:
            self._send.request_list()
            self._deadline = now + TIMEOUT_S
        else:
            self._send.request_item(len(self._received))
            self._deadline = now + ITEM_TIMEOUT_S

    def _fail(self, now: float, why: str) -> None:
        self._failures.append(why)
        if self.attempts < DOWNLOAD_ATTEMPTS:
            self._attempt(now)
            return
        self.error = f"mission download failed {self.attempts} times: " + "; ".join(
            dict.fromkeys(self._failures)
        )
        self.done = True


def _item(msg: Any) -> DownloadedItem:
    return DownloadedItem(
        int(msg.seq), int(msg.frame), int(msg.command), int(msg.current),
        float(msg.param1), float(msg.param2), float(msg.param3), float(msg.param4),
        int(msg.x), int(msg.y), float(msg.z),
    )  # fmt: skip
