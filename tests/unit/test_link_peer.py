"""The link's sender pinning (links/mavlink/peer.py `_UdpPeer.admit`), fast, under a clock given
as a parameter: the first believed vehicle HEARTBEAT sets the one address believed; another
address is refused while the peer is heard, however loud; a vehicle HEARTBEAT from elsewhere
moves the peer only once the old address has been silent for the link timeout."""

from __future__ import annotations

import socket
from collections.abc import Iterator

import pytest
from hypothesis import given
from hypothesis import strategies as st

from apf_companion.links.mavlink.peer import _UdpPeer

TIMEOUT_S = 3.0
VEHICLE = ("127.0.0.1", 14555)
ROGUE = ("127.0.0.1", 40000)


@pytest.fixture
def peer() -> Iterator[_UdpPeer]:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as sock:
        yield _UdpPeer(sock, TIMEOUT_S)


def test_nothing_is_believed_before_a_vehicle_heartbeat(peer: _UdpPeer) -> None:
    assert peer.admit(VEHICLE, 10.0, vehicle_heartbeat=False) == "refused"
    assert peer.admit(None, 10.0, vehicle_heartbeat=True) == "refused"
    assert peer.address is None
    assert peer.admit(VEHICLE, 10.0, vehicle_heartbeat=True) == "adopted"
    assert peer.address == VEHICLE


def test_another_address_is_refused_while_the_peer_is_heard(peer: _UdpPeer) -> None:
    peer.admit(VEHICLE, 10.0, vehicle_heartbeat=True)
    for i in range(100):
        now = 10.0 + 0.1 * i
        assert peer.admit(ROGUE, now, vehicle_heartbeat=True) == "refused"
        assert peer.admit(ROGUE, now, vehicle_heartbeat=False) == "refused"
        if i % 10 == 0:
            assert peer.admit(VEHICLE, now, vehicle_heartbeat=False) == "peer"
    assert peer.address == VEHICLE


@given(st.floats(0.0, TIMEOUT_S), st.floats(1e-3, 100.0))
def test_the_peer_moves_only_after_the_link_timeout(silent_s: float, beyond_s: float) -> None:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as sock:
        peer = _UdpPeer(sock, TIMEOUT_S)
        peer.admit(VEHICLE, 100.0, vehicle_heartbeat=True)
        assert peer.admit(ROGUE, 100.0 + silent_s, vehicle_heartbeat=True) == "refused"
        # not a heartbeat: never moves it, however long the silence
        assert peer.admit(ROGUE, 100.0 + TIMEOUT_S + beyond_s, vehicle_heartbeat=False) == (
            "refused"
        )
        assert peer.address == VEHICLE
        assert peer.admit(ROGUE, 100.0 + TIMEOUT_S + beyond_s, vehicle_heartbeat=True) == "moved"
        assert peer.address == ROGUE
        # and now the old address is the stranger
        assert peer.admit(VEHICLE, 100.0 + TIMEOUT_S + beyond_s, vehicle_heartbeat=True) == (
            "refused"
        )
