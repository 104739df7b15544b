"""The stub's UDP link: URL and key parsing, and hostile datagrams (property tests, loopback)."""

from __future__ import annotations

import socket
from collections.abc import Iterator
from pathlib import Path

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from sitl.endpoint import Home, LinkError, UdpLink, parse_mavlink_url, read_signing_key
from tests.helpers import free_udp_port

# The module's tests share a module fixture: pytest-xdist keeps them on one worker.
pytestmark = pytest.mark.xdist_group("sitl-endpoint")


class TestUrl:
    @pytest.mark.parametrize(
        ("url", "mode", "host", "port"),
        [
            ("udpout:127.0.0.1:14540", "out", "127.0.0.1", 14540),
            ("udpin:0.0.0.0:14550", "in", "0.0.0.0", 14550),
            ("udp:127.0.0.1:9000", "in", "127.0.0.1", 9000),
            ("udpin::9000", "in", "0.0.0.0", 9000),
        ],
    )
    def test_accepted_urls(self, url: str, mode: str, host: str, port: int) -> None:
        """udpout, udpin and udp (= udpin, as pymavlink) parse to mode, host and port."""
        parsed = parse_mavlink_url(url)
        assert (parsed.mode, parsed.host, parsed.port) == (mode, host, port)

    @pytest.mark.parametrize(
        "url", ["tcp:127.0.0.1:5760", "udpout:127.0.0.1", "udpin:h:x", "udpout:h:0", "/dev/tty"]
    )
    def test_rejected_urls(self, url: str) -> None:
        """Other schemes, missing or bad ports are a LinkError naming --mavlink."""
        with pytest.raises(LinkError, match="--mavlink"):
            parse_mavlink_url(url)


class TestSigningKey:
    def test_hex_key_read(self, tmp_path: Path) -> None:
        """64 hex digits (with a newline) are the 32-byte key."""
        path = tmp_path / "k"
        path.write_text("ab" * 32 + "\n")
        assert read_signing_key(path) == bytes([0xAB]) * 32

    @pytest.mark.parametrize("text", ["ab" * 31, "zz" * 32, "ab" * 33])
    def test_bad_keys_rejected(self, tmp_path: Path, text: str) -> None:
        """Wrong length or non-hex text is refused with the file named."""
        path = tmp_path / "k"
        path.write_text(text)
        with pytest.raises(LinkError, match="signing-key-file"):
            read_signing_key(path)


def test_home_origin_maps_to_itself() -> None:
    """The local origin is the home point; 1 m north adds about 9e-6 degrees of latitude."""
    home = Home(47.0, 8.0, 500.0)
    assert home.to_global((0.0, 0.0, 0.0)) == (47.0, 8.0, 500.0)
    lat, lon, alt = home.to_global((1.0, 0.0, -2.0))
    assert abs(lat - 47.0 - 8.983e-6) < 1e-8 and lon == 8.0 and alt == 502.0


@pytest.fixture(scope="module")
def link() -> Iterator[tuple[UdpLink, socket.socket]]:
    port = free_udp_port()
    udp = UdpLink(f"udpin:127.0.0.1:{port}")
    sender = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    sender.connect(("127.0.0.1", port))
    yield udp, sender
    sender.close()
    udp.close()


def _heartbeat(udp: UdpLink) -> bytes:
    return bytes(udp.mav.heartbeat_encode(6, 8, 0, 0, 0).pack(udp.mav))


@settings(
    max_examples=60, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture]
)
@given(junk=st.binary(min_size=1, max_size=300))
def test_random_datagrams_never_raise(link, junk: bytes) -> None:
    """Random bytes yield no exception; a valid packet after them still decodes."""
    udp, sender = link
    sender.send(junk)
    sender.send(_heartbeat(udp))
    got = []
    for _ in range(20):
        got += [m.get_type() for m, _ in udp.poll(0.05)]
        if "HEARTBEAT" in got:
            break
    assert "HEARTBEAT" in got


@settings(
    max_examples=60, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture]
)
@given(data=st.data())
def test_mutated_packets_counted_not_raised(link, data: st.DataObject) -> None:
    """A valid packet with a flipped byte is dropped and counted, or (rarely) still valid."""
    udp, sender = link
    packet = bytearray(_heartbeat(udp))
    index = data.draw(st.integers(0, len(packet) - 1))
    packet[index] ^= data.draw(st.integers(1, 255))
    before = udp.counters.as_dict()
    sender.send(bytes(packet))
    msgs = []
    for _ in range(10):
        msgs += udp.poll(0.02)
        after = udp.counters.as_dict()
        if msgs or any(after[k] != before[k] for k in ("garbage", "truncated", "unknown")):
            break
    counted = any(after[k] != before[k] for k in ("garbage", "truncated", "unknown"))
    assert counted or msgs
