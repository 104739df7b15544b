"""The companion's mission download (links/mavlink/mission.py) against scripted autopilots: the
protocol's timeouts, retries and out-of-sequence rule, and refusal whole (an injected clock)."""

from __future__ import annotations

from types import SimpleNamespace

from apf_companion.links.mavlink.mission import (
    DOWNLOAD_ATTEMPTS,
    ITEM_TIMEOUT_S,
    RETRIES,
    TIMEOUT_S,
    MissionDownload,
    MissionSender,
)


class Script:
    """Records what the download sends; the test answers as the autopilot would."""

    def __init__(self) -> None:
        self.sent: list[tuple[str, int]] = []
        self.download = MissionDownload(
            MissionSender(
                request_list=lambda: self.sent.append(("list", -1)),
                request_item=lambda seq: self.sent.append(("item", seq)),
                ack=lambda result: self.sent.append(("ack", result)),
            )
        )

    def count(self, n: int, now: float) -> None:
        self.download.on_message("MISSION_COUNT", SimpleNamespace(count=n, mission_type=0), now)

    def item(self, seq: int, now: float) -> None:
        msg = SimpleNamespace(
            seq=seq, frame=6, command=16, current=0, param1=0.0, param2=0.0, param3=0.0,
            param4=0.0, x=470000000 + seq, y=80000000, z=5.0, mission_type=0,
        )  # fmt: skip
        self.download.on_message("MISSION_ITEM_INT", msg, now)


def test_a_clean_download() -> None:
    """REQUEST_LIST, COUNT, each item requested in order, our ACK at the end."""
    s = Script()
    s.download.service(0.0)
    s.count(3, 0.1)
    for seq in range(3):
        assert s.sent[-1] == ("item", seq)
        s.item(seq, 0.2)
    assert s.sent[-1] == ("ack", 0)
    assert s.download.done and s.download.error is None
    assert [i.seq for i in s.download.items or ()] == [0, 1, 2]


def test_out_of_sequence_item_is_dropped_and_asked_again() -> None:
    """An item that is not the one asked for is dropped, the expected one asked again."""
    s = Script()
    s.download.service(0.0)
    s.count(2, 0.1)
    s.item(1, 0.2)
    assert s.sent[-1] == ("item", 0) and s.download.retries == 1
    s.item(0, 0.3)
    s.item(1, 0.4)
    assert [i.seq for i in s.download.items or ()] == [0, 1]


def test_a_lost_item_is_re_requested_after_its_timeout() -> None:
    """No answer within the item timeout: the same request again."""
    s = Script()
    s.download.service(0.0)
    s.count(2, 0.0)
    s.item(0, 0.0)
    s.download.service(ITEM_TIMEOUT_S / 2)
    assert s.sent.count(("item", 1)) == 1
    s.download.service(ITEM_TIMEOUT_S + 0.01)
    assert s.sent.count(("item", 1)) == 2
    s.item(1, 0.3)
    assert s.download.done and s.download.error is None


def test_an_item_never_answered_is_refused_whole_after_every_attempt() -> None:
    """Item 1 never comes: RETRIES re-sends per attempt, DOWNLOAD_ATTEMPTS attempts, then an
    error naming it and no items."""
    s = Script()
    now = 0.0
    s.download.service(now)
    for _ in range(DOWNLOAD_ATTEMPTS):
        s.count(3, now)
        s.item(0, now)
        for _ in range(RETRIES + 1):
            now += ITEM_TIMEOUT_S + 0.01
            s.download.service(now)
    assert s.download.done and s.download.items is None
    assert s.download.error is not None and "no item 1 after 5 re-sends" in s.download.error
    assert s.download.attempts == DOWNLOAD_ATTEMPTS
    assert s.sent.count(("list", -1)) == DOWNLOAD_ATTEMPTS
    assert ("ack", 0) not in s.sent


def test_count_zero_is_refused() -> None:
    """An empty mission has nothing to fly: tried again, then refused."""
    s = Script()
    s.download.service(0.0)
    for _ in range(DOWNLOAD_ATTEMPTS):
        s.count(0, 0.1)
    assert s.download.done and s.download.error is not None
    assert "MISSION_COUNT 0" in s.download.error


def test_no_count_at_all() -> None:
    """REQUEST_LIST re-sent at the default timeout, then the attempt fails."""
    s = Script()
    now = 0.0
    s.download.service(now)
    for _ in range(DOWNLOAD_ATTEMPTS * (RETRIES + 1)):
        now += TIMEOUT_S + 0.01
        s.download.service(now)
    assert s.download.done and "no MISSION_COUNT" in (s.download.error or "")


def test_the_autopilots_error_ack_fails_the_attempt() -> None:
    """A MISSION_ACK with an error from the autopilot ends the attempt."""
    s = Script()
    s.download.service(0.0)
    for _ in range(DOWNLOAD_ATTEMPTS):
        s.count(2, 0.1)
        s.download.on_message("MISSION_ACK", SimpleNamespace(type=1, mission_type=0), 0.2)
    assert "MAV_MISSION_RESULT 1" in (s.download.error or "")
