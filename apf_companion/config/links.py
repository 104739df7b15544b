"""The sections of the two links: ``vehicle`` (the autopilot and its MAVLink link, with signing)
and ``zenoh`` (the session), their records and their parsers.

Owns the MAVLink URL check. Imports ``reader`` of the package; no other section, no I/O (the key
file and the Zenoh JSON5 file are opened by the links that use them).
"""

from __future__ import annotations

import re
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Literal

from apf_companion.config.reader import _Reader, _resolve


@dataclass(frozen=True)
class SigningConfig:
    """MAVLink 2 message signing (``vehicle.signing.*``); off while ``key_file`` is None."""

    key_file: str | None = None  # 64 hex digits (32-byte secret key); never the key itself
    link_id: int = 0  # our signing link id, 0..255 (the MAVLink signing spec's link ID)

    @property
    def enabled(self) -> bool:
        return self.key_file is not None


@dataclass(frozen=True)
class VehicleConfig:
    """The vehicle and its MAVLink link (``vehicle.*``)."""

    id: str = "vehicle1"  # <vid> in Zenoh keys
    mavlink_url: str = (
        "udpin:127.0.0.1:14540"  # udpin:, udpout:, udp:, tcp: HOST:PORT, or a device path
    )
    baud: int = 921600  # serial URLs only, bit/s (a URL's ",BAUD" is copied here)
    system_id: int = 1  # our MAVLink system id (a companion shares its vehicle's system)
    component_id: int = 191  # our component id: MAV_COMP_ID_ONBOARD_COMPUTER
    target_system: int = 1  # the autopilot's system id: only it is believed
    target_component: int = 1  # the autopilot's component id: MAV_COMP_ID_AUTOPILOT1
    link_timeout_s: float = 3.0  # no heartbeat for this long means the link is lost, s
    radius_m: float = 0.5  # the vehicle's own radius (a sphere around it), m
    auto_mode: bool = False  # switch to GUIDED (ArduPilot) / OFFBOARD (PX4) by itself
    auto_arm: bool = False  # arm and take off by itself
    signing: SigningConfig = field(default_factory=SigningConfig)


@dataclass(frozen=True)
class ZenohConfig:
    """The Zenoh session (``zenoh.*``). ``config_file`` (a Zenoh JSON5 file) is loaded first and
    ``mode``/``listen``/``connect`` override it when given; multicast scouting stays off unless the
    file turns it on."""

    prefix: str = "apf"  # first chunk of every key expression
    mode: Literal["peer", "client", "router"] = "peer"
    listen: tuple[str, ...] = ("tcp/127.0.0.1:0",)  # endpoints to listen on
    connect: tuple[str, ...] = ()  # endpoints to connect to (routers or peers)
    config_file: str | None = None  # a full Zenoh JSON5 config: TLS, access control, routers


def _vehicle(r: _Reader, data: Any, base_dir: Path | None) -> VehicleConfig:
    path = "vehicle"
    keys = (
        "id", "mavlink_url", "baud", "system_id", "component_id", "target_system",
        "target_component", "link_timeout_s", "radius_m", "auto_mode", "auto_arm", "signing",
    )  # fmt: skip
    d = r.section(data, path, keys)
    base = VehicleConfig()
    url = r.string(d, "mavlink_url", path, base.mavlink_url)
    url_baud = None
    if "mavlink_url" in d and url != base.mavlink_url:
        url_baud = _check_url(r, url, f"{path}.mavlink_url")
    baud = r.integer(d, "baud", path, base.baud, 50, 20_000_000)
    if url_baud is not None:
        if "baud" in d and baud != url_baud:
            r.fail(
                f"{path}.baud",
                f"{baud} differs from the baud rate in vehicle.mavlink_url ({url_baud}): "
                "give it once",
            )
        baud = url_baud
    signing_data = r.section(d.get("signing"), f"{path}.signing", ("key_file", "link_id"))
    key_file: str | None = None
    if signing_data.get("key_file") is not None:
        key_file = r.text(signing_data["key_file"], f"{path}.signing.key_file")
    return VehicleConfig(
        id=r.string(d, "id", path, base.id, chunk=True),
        mavlink_url=url,
        baud=baud,
        system_id=r.integer(d, "system_id", path, base.system_id, 1, 255),
        component_id=r.integer(d, "component_id", path, base.component_id, 1, 255),
        target_system=r.integer(d, "target_system", path, base.target_system, 1, 255),
        target_component=r.integer(d, "target_component", path, base.target_component, 1, 255),
        link_timeout_s=r.number(
            d, "link_timeout_s", path, base.link_timeout_s, minimum=0.0, exclusive=True
        ),
        radius_m=r.number(d, "radius_m", path, base.radius_m, minimum=0.0),
        auto_mode=r.boolean(d, "auto_mode", path, base.auto_mode),
        auto_arm=r.boolean(d, "auto_arm", path, base.auto_arm),
        signing=SigningConfig(
            key_file=_resolve(key_file, base_dir),
            link_id=r.integer(signing_data, "link_id", f"{path}.signing", 0, 0, 255),
        ),
    )


_URL_PREFIXES = ("udpin:", "udpout:", "udp:", "tcp:")
_HOST = re.compile(r"^[A-Za-z0-9]([A-Za-z0-9.-]*[A-Za-z0-9])?$")


def serial_device(url: str) -> tuple[str, int | None] | None:
    """A serial URL's device path and the baud rate it names, or None for a network URL.

    The forms are pymavlink's: an absolute device path (``/dev/ttyUSB0``, ``/dev/ttyAMA0``,
    ``/dev/serial/by-id/...``), optionally followed by ``,BAUD`` (``/dev/ttyACM0,57600``), or a
    Windows ``COMn``. A baud given here overrides nothing: ``vehicle.baud`` and a ``,BAUD`` may
    not both be given (``_vehicle`` checks it). ``(path, None)`` when no baud is named; a ``,``
    followed by no number leaves the whole text as the path."""
    if not (url.startswith("/") or url.upper().startswith("COM")):
        return None
    path, sep, baud = url.rpartition(",")
    if sep and baud.isdigit():
        return path, int(baud)
    return url, None


def _check_url(r: _Reader, url: str, where: str) -> int | None:
    """Check a MAVLink URL; the baud rate a serial URL names (None if none, or a network URL)."""
    serial = serial_device(url)
    if serial is not None:
        if not 50 <= (serial[1] or 50) <= 20_000_000:
            r.fail(where, f"baud rate {serial[1]} out of range [50, 20000000]")
        return serial[1]
    scheme, colon, _ = url.partition(":")
    for prefix in _URL_PREFIXES:
        if url.startswith(prefix):
            rest = url[len(prefix) :]
            if rest.startswith("//"):
                r.fail(where, f"{url!r} is not a form pymavlink reads: write {prefix}HOST:PORT")
                return None
            host, sep, port = rest.rpartition(":")
            if not sep or not _HOST.match(host) or not port.isdigit() or not 0 < int(port) < 65536:
                r.fail(where, f"expected {prefix}HOST:PORT, got {url!r}")
            return None
    what = f"unsupported scheme {scheme + colon!r}" if colon else f"unsupported URL {url!r}"
    r.fail(
        where,
        f"{what}: expected udpin:HOST:PORT, udpout:HOST:PORT, udp:HOST:PORT, tcp:HOST:PORT, "
        "a serial device path (/dev/ttyUSB0, optionally ,BAUD) or COMn",
    )
    return None


def _zenoh(r: _Reader, data: Any, base_dir: Path | None) -> ZenohConfig:
    path = "zenoh"
    d = r.section(data, path, ("prefix", "mode", "listen", "connect", "config_file"))
    base = ZenohConfig()
    config_file: str | None = None
    if d.get("config_file") is not None:
        config_file = r.text(d["config_file"], f"{path}.config_file")
    mode = r.choice(d, "mode", path, base.mode, ("peer", "client", "router"))
    return ZenohConfig(
        prefix=r.string(d, "prefix", path, base.prefix, chunk=True),
        mode=mode,  # type: ignore[arg-type]  # checked by choice()
        listen=r.strings(d, "listen", path, base.listen),
        connect=r.strings(d, "connect", path, base.connect),
        config_file=_resolve(config_file, base_dir),
    )
