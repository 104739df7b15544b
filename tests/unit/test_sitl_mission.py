"""The stub's mission store: the MAVLink mission protocol as ArduPilot and PX4 serve it (pure)."""

from __future__ import annotations

import pytest
from hypothesis import given
from hypothesis import strategies as st

from sitl.autopilot.mission import (
    MAV_MISSION_ACCEPTED,
    MAV_MISSION_DENIED,
    MAV_MISSION_ERROR,
    MAV_MISSION_INVALID_SEQUENCE,
    MAV_MISSION_OPERATION_CANCELLED,
    MAV_MISSION_UNSUPPORTED_FRAME,
    MissionItem,
    MissionReply,
    MissionStore,
)

HOME = (47.0, 8.0, 500.0)
GCS = (255, 190)
OTHER = (254, 1)


def _item(seq: int, frame: int = 6, command: int = 16) -> MissionItem:
    return MissionItem(seq, frame, command, x=470000000 + seq, y=80000000, z=10.0 + seq)


def _upload(store: MissionStore, items: list[MissionItem], sender=GCS) -> list[MissionReply]:
    out = store.on_count(0.0, sender, len(items), 0)
    for item in items:
        out += store.on_item(0.1, sender, item)
    return out


def _acks(replies: list[MissionReply]) -> list[int]:
    return [r.fields["type"] for r in replies if r.kind == "MISSION_ACK"]


class TestUpload:
    @pytest.mark.parametrize("flavor", ["ardupilot", "px4"])
    def test_each_item_requested_in_order_then_accepted(self, flavor: str) -> None:
        """MISSION_COUNT -> MISSION_REQUEST_INT 0..n-1 -> MISSION_ACK ACCEPTED."""
        store = MissionStore(flavor, HOME)  # type: ignore[arg-type]
        replies = _upload(store, [_item(i) for i in range(4)])
        requests = [r.fields["seq"] for r in replies if r.kind == "MISSION_REQUEST_INT"]
        assert requests == [0, 1, 2, 3]
        assert _acks(replies) == [MAV_MISSION_ACCEPTED]
        assert all(r.to == GCS for r in replies if r.kind != "STATUSTEXT")

    def test_ardupilot_keeps_item_0_as_home(self) -> None:
        """ArduPilot's item 0 is its home on download whatever was uploaded there."""
        store = MissionStore("ardupilot", HOME)
        _upload(store, [_item(i) for i in range(3)])
        assert store.count() == 3
        home = store.item(0)
        assert home is not None and (home.x, home.y, home.z) == (470000000, 80000000, 500.0)
        one = store.item(1)
        assert one is not None and one.z == 11.0

    def test_px4_stores_item_0(self) -> None:
        """PX4 has no home item: item 0 is the ground station's first."""
        store = MissionStore("px4", HOME)
        _upload(store, [_item(i) for i in range(3)])
        first = store.item(0)
        assert store.count() == 3 and first is not None and first.z == 10.0

    def test_out_of_sequence_item(self) -> None:
        """ArduPilot answers INVALID_SEQUENCE and goes on; PX4 drops it silently."""
        for flavor, expected in (("ardupilot", [MAV_MISSION_INVALID_SEQUENCE]), ("px4", [])):
            store = MissionStore(flavor, HOME)  # type: ignore[arg-type]
            store.on_count(0.0, GCS, 2, 0)
            assert _acks(store.on_item(0.1, GCS, _item(1))) == expected
            assert store.on_item(0.2, GCS, _item(0))[0].fields["seq"] == 1

    def test_another_sender_is_refused_during_an_upload(self) -> None:
        """ArduPilot DENIED, PX4 ERROR; the first upload goes on."""
        for flavor, result in (("ardupilot", MAV_MISSION_DENIED), ("px4", MAV_MISSION_ERROR)):
            store = MissionStore(flavor, HOME)  # type: ignore[arg-type]
            store.on_count(0.0, GCS, 1, 0)
            assert _acks(store.on_count(0.1, OTHER, 1, 0)) == [result]
            assert _acks(store.on_item(0.2, GCS, _item(0))) == [MAV_MISSION_ACCEPTED]

    def test_unknown_frame_ends_the_upload(self) -> None:
        """A frame no autopilot stores: MAV_MISSION_UNSUPPORTED_FRAME, the old mission kept."""
        store = MissionStore("px4", HOME)
        _upload(store, [_item(0)])
        store.on_count(1.0, GCS, 1, 0)
        assert _acks(store.on_item(1.1, GCS, _item(0, frame=1))) == [MAV_MISSION_UNSUPPORTED_FRAME]
        assert store.count() == 1

    def test_resend_and_give_up(self) -> None:
        """Re-requested after ArduPilot's 1 s (PX4 0.25 s), given up after 8 s (PX4 5 s)."""
        store = MissionStore("ardupilot", HOME)
        store.on_count(0.0, GCS, 2, 0, partner="gcs-link")
        assert store.update(0.5) == []
        again = store.update(1.1)
        assert [r.fields["seq"] for r in again] == [0] and again[0].partner == "gcs-link"
        gone = store.update(8.5)
        assert _acks(gone) == [MAV_MISSION_OPERATION_CANCELLED]
        assert store.update(20.0) == []
        px4 = MissionStore("px4", HOME)
        px4.on_count(0.0, GCS, 2, 0)
        assert [r.kind for r in px4.update(0.3)] == ["MISSION_REQUEST_INT"]
        assert [r.kind for r in px4.update(5.5)] == ["STATUSTEXT"]

    def test_count_zero_clears(self) -> None:
        """MISSION_COUNT 0 is an empty mission, acknowledged at once."""
        store = MissionStore("px4", HOME)
        _upload(store, [_item(0)])
        assert _acks(store.on_count(1.0, GCS, 0, 0)) == [MAV_MISSION_ACCEPTED]
        assert store.count() == 0


class TestDownload:
    @pytest.mark.parametrize("flavor", ["ardupilot", "px4"])
    def test_count_then_items(self, flavor: str) -> None:
        """MISSION_REQUEST_LIST -> MISSION_COUNT; each MISSION_REQUEST_INT -> its item."""
        store = MissionStore(flavor, HOME)  # type: ignore[arg-type]
        _upload(store, [_item(i) for i in range(3)])
        count = store.on_request_list(GCS, 0)[0]
        assert count.kind == "MISSION_COUNT" and count.fields["count"] == 3
        for seq in range(3):
            (reply,) = store.on_request_int(GCS, seq, 0)
            assert reply.kind == "MISSION_ITEM_INT" and reply.fields["seq"] == seq

    def test_beyond_the_list(self) -> None:
        """ArduPilot re-sends the count then MAV_MISSION_ERROR; PX4 ends the transfer."""
        store = MissionStore("ardupilot", HOME)
        store.on_request_list(GCS, 0)
        kinds = [r.kind for r in store.on_request_int(GCS, 5, 0)]
        assert kinds == ["MISSION_COUNT", "MISSION_ACK"]
        px4 = MissionStore("px4", HOME)
        _upload(px4, [_item(0)])
        px4.on_request_list(GCS, 0)
        assert _acks(px4.on_request_int(GCS, 3, 0)) == [MAV_MISSION_ERROR]

    def test_px4_answers_a_repeated_request(self) -> None:
        """PX4 answers the expected item or the one before it (a lost answer asked again)."""
        store = MissionStore("px4", HOME)
        _upload(store, [_item(i) for i in range(3)])
        store.on_request_list(GCS, 0)
        store.on_request_int(GCS, 0, 0)
        assert store.on_request_int(GCS, 0, 0)[0].kind == "MISSION_ITEM_INT"

    def test_fence_and_rally_are_empty(self) -> None:
        """Fence (1) and rally (2) plans list 0 items, as a ground station's connection needs."""
        store = MissionStore("ardupilot", HOME)
        for mission_type in (1, 2):
            assert store.on_request_list(GCS, mission_type)[0].fields["count"] == 0

    @pytest.mark.parametrize(
        ("fault", "check"),
        [
            (
                "lose-item",
                lambda s: s.on_request_int(GCS, 0, 0) and s.on_request_int(GCS, 1, 0) == [],
            ),
            ("reorder", lambda s: s.on_request_int(GCS, 0, 0)[0].fields["seq"] == 1),
            ("empty", lambda s: True),
        ],
    )
    def test_faults(self, fault: str, check) -> None:  # type: ignore[no-untyped-def]
        """Each injected fault does what it says (and only for downloads)."""
        store = MissionStore("px4", HOME, fault)  # type: ignore[arg-type]
        _upload(store, [_item(i) for i in range(3)])
        listed = store.on_request_list(GCS, 0)[0].fields["count"]
        assert listed == (0 if fault == "empty" else 3)
        assert check(store)

    def test_lose_item_once(self) -> None:
        """lose-item-once: the first request for item 1 is lost, the retry answered."""
        store = MissionStore("ardupilot", HOME, "lose-item-once")
        _upload(store, [_item(i) for i in range(3)])
        store.on_request_list(GCS, 0)
        store.on_request_int(GCS, 0, 0)
        assert store.on_request_int(GCS, 1, 0) == []
        assert store.on_request_int(GCS, 1, 0)[0].kind == "MISSION_ITEM_INT"


class TestCurrent:
    def test_set_current_within_the_list(self) -> None:
        """MISSION_SET_CURRENT: MISSION_CURRENT on success, a STATUSTEXT otherwise."""
        store = MissionStore("px4", HOME)
        _upload(store, [_item(i) for i in range(3)])
        (ok,) = store.on_set_current(2)
        assert ok.kind == "MISSION_CURRENT" and ok.fields == {"seq": 2, "total": 3}
        (bad,) = store.on_set_current(3)
        assert bad.kind == "STATUSTEXT" and "Not in list" in bad.fields["text"]
        assert store.current == 2

    def test_ardupilot_refuses_home(self) -> None:
        """ArduPilot's set_current_cmd refuses item 0 (home)."""
        store = MissionStore("ardupilot", HOME)
        _upload(store, [_item(i) for i in range(3)])
        assert not store.set_current(0)
        assert store.set_current(2)

    @given(st.lists(st.integers(0, 2), min_size=1, max_size=30))
    def test_upload_survives_any_order_of_items(self, order: list[int]) -> None:
        """Whatever order items come in, the store keeps exactly items 0, 1, 2 in order, or
        still asks for the next one."""
        store = MissionStore("px4", HOME)
        store.on_count(0.0, GCS, 3, 0)
        for seq in order:
            store.on_item(0.1, GCS, _item(seq))
        if store.count() == 3:
            assert [store.item(i).z for i in range(3)] == [10.0, 11.0, 12.0]  # type: ignore[union-attr]
        else:
            assert store.count() == 0
