"""`apf-companion check-link`: is the wiring to the flight controller right? Opens the config's
MAVLink link as the daemon would, waits for the autopilot's heartbeat, asks for its version
(AUTOPILOT_VERSION) and for the telemetry the daemon needs at the daemon's rates, counts what
arrives for a few seconds, and says what it found, or what is missing.

The verdict is pure (`verdict`, from what was heard); `check_link` does the I/O. Imports the
MAVLink link and the daemon's own rate table; nothing imports it but the CLI.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field

from apf_companion.config import Config
from apf_companion.daemon.core import TELEMETRY_RATES_HZ
from apf_companion.links.mavlink import MavlinkLink, VehicleState

AUTOPILOT_VERSION_ID = 148
# What check-link measures, by message id: what the daemon asks for, and the heartbeat.
MEASURED = {
    0: "HEARTBEAT",
    32: "LOCAL_POSITION_NED",
    30: "ATTITUDE",
    245: "EXTENDED_SYS_STATE",
    242: "HOME_POSITION",
    49: "GPS_GLOBAL_ORIGIN",
}
# Without these the daemon cannot fly (it holds, or waits): each missing one fails the check.
REQUIRED = {
    "LOCAL_POSITION_NED": "the autopilot has no position estimate yet (ArduPilot: 'EKF3 IMU0 is "
    "using GPS'; PX4: 'Ready for takeoff!'), or it does not stream it on this port",
    "ATTITUDE": "the autopilot does not stream ATTITUDE on this port",
}
# Below this share of the asked rate a stream is reported as slow (not a failure): a serial
# link at a low baud rate, or an autopilot that caps the port's rate.
SLOW_SHARE = 0.5
_NAMES = {"ardupilot": "ArduPilot", "px4": "PX4"}
_VEHICLE_TYPES = {  # MAV_TYPE
    1: "fixed wing",
    2: "quadrotor",
    3: "coaxial",
    4: "helicopter",
    10: "rover",
    13: "hexarotor",
    14: "octorotor",
    15: "tricopter",
    20: "VTOL quadrotor",
}


@dataclass(frozen=True)
class LinkReport:
    """What check-link heard: the vehicle's state, its version and each stream's rate."""

    url: str
    system_id: int  # the autopilot's ids (vehicle.target_system / target_component)
    component_id: int
    vehicle: VehicleState | None  # None: no heartbeat at all
    version: str | None
    rates_hz: dict[str, float] = field(default_factory=dict)  # measured, by message name
    asked_hz: dict[str, float] = field(default_factory=dict)  # what the daemon asks for
    no_vehicle: str = ""  # the link's own words when nothing was heard


def verdict(report: LinkReport) -> tuple[list[str], list[str]]:
    """The lines to print and the problems (empty: the link is fit for the daemon)."""
    vs = report.vehicle
    if vs is None or vs.flavor is None:
        problem = report.no_vehicle or f"no vehicle: no HEARTBEAT on {report.url}"
        if vs is not None and vs.flavor is None:
            problem = "a HEARTBEAT came, but not from an ArduPilot or PX4 autopilot"
        return [], [problem]
    kind = _VEHICLE_TYPES.get(vs.vehicle_type or 0, f"MAV_TYPE {vs.vehicle_type}")
    lines = [
        f"autopilot: {_NAMES[vs.flavor]} ({kind}), version {report.version or 'not reported'}",
        f"system id: {report.system_id}, component {report.component_id}",
        f"mode: {vs.mode}, {'armed' if vs.armed else 'disarmed'}",
        "telemetry (measured / asked):",
    ]
    problems: list[str] = []
    for name in MEASURED.values():
        rate = report.rates_hz.get(name, 0.0)
        asked = report.asked_hz.get(name)
        wanted = "" if asked is None else f" / {asked:g} Hz"
        note = ""
        if rate == 0.0 and name in REQUIRED:
            note = "  MISSING"
            problems.append(f"no {name}: {REQUIRED[name]}")
        elif asked is not None and rate < SLOW_SHARE * asked:
            note = "  slow" if rate > 0 else "  none"
        lines.append(f"  {name:<20} {rate:6.1f} Hz{wanted}{note}")
    if report.version is None:
        lines.append("AUTOPILOT_VERSION: not answered (the version is unknown; not required)")
    return lines, problems


def check_link(config: Config, wait_s: float = 10.0, measure_s: float = 3.0) -> LinkReport:
    """Open the link, wait up to ``wait_s`` for a heartbeat, ask for the version and the
    telemetry at the daemon's rates, then count for ``measure_s``."""
    url = config.vehicle.mavlink_url
    ids = (config.vehicle.target_system, config.vehicle.target_component)
    with MavlinkLink(config.vehicle) as mav:
        mav.send_heartbeat()
        deadline = time.monotonic() + wait_s
        while not mav.wait_heartbeat(0.5):
            mav.send_heartbeat()  # a udpout or serial autopilot may wait to hear us first
            if time.monotonic() >= deadline:
                return LinkReport(url, *ids, None, None, no_vehicle=mav.no_vehicle_reason())
        mav.send_heartbeat()
        version = mav.request_message(AUTOPILOT_VERSION_ID)
        mav.request_intervals(TELEMETRY_RATES_HZ)
        version.wait(3.0)
        time.sleep(0.5)  # the new rates take effect
        before = mav.message_counts()
        start = time.monotonic()
        while time.monotonic() - start < measure_s:
            time.sleep(min(1.0, measure_s))
            mav.send_heartbeat()
        elapsed = time.monotonic() - start
        after = mav.message_counts()
        rates = {
            name: (after.get(name, 0) - before.get(name, 0)) / elapsed for name in MEASURED.values()
        }
        asked = {MEASURED[i]: hz for i, hz in TELEMETRY_RATES_HZ.items() if i in MEASURED}
        return LinkReport(url, *ids, mav.state(), mav.autopilot_version(), rates, asked)
