"""``apf-sitl``: the command line of the SITL stub (docs/interfaces.md), a thin wrapper of `Sitl`.

``main(argv) -> int``: 0 after SIGTERM/SIGINT, 2 on bad arguments or an unusable file, 1 if the
simulation loop failed.
"""

from __future__ import annotations

import argparse
import logging
import signal
import sys
import threading
from collections.abc import Sequence
from pathlib import Path
from types import FrameType

from apf_companion.errors import InputError
from sitl.autopilot.mission import MISSION_FAULTS
from sitl.endpoint import LinkError, parse_mavlink_url
from sitl.runner import Sitl, SitlOptions
from sitl.sensor import SENSOR_FORMATS, SENSOR_FRAMES, SensorError


def _home(text: str) -> tuple[float, float, float]:
    parts = text.split(",")
    if len(parts) != 3:
        raise argparse.ArgumentTypeError(f"expected LAT,LON,ALT, got {text!r}")
    try:
        lat, lon, alt = (float(p) for p in parts)
    except ValueError:
        raise argparse.ArgumentTypeError(
            f"expected three numbers LAT,LON,ALT, got {text!r}"
        ) from None
    return lat, lon, alt


def _url(text: str) -> str:
    try:
        parse_mavlink_url(text)
    except LinkError as exc:
        # "--mavlink 'URL': reason" -> "argument --mavlink: 'URL': reason" (which of several)
        raise argparse.ArgumentTypeError(str(exc).removeprefix("--mavlink ")) from None
    return text


def build_parser() -> argparse.ArgumentParser:
    d = SitlOptions()
    p = argparse.ArgumentParser(
        prog="apf-sitl",
        description="A simulated multicopter that speaks MAVLink 2 over UDP like ArduCopter or "
        "PX4, with an optional world (collision checks) and a simulated range sensor on Zenoh.",
    )
    a = p.add_argument
    a(
        "--mavlink",
        type=_url,
        action="append",
        metavar="URL",
        help="udpout:HOST:PORT (send there, answer whoever talks) or udpin:HOST:PORT (listen) "
        f"(default {d.mavlink_url}); repeatable: one link per URL, like an autopilot's serial "
        "ports (the companion's and a ground station's), each streaming the telemetry and "
        "obeying commands; --packet-loss and --latency-ms act on the first",
    )
    a(
        "--flavor",
        choices=("ardupilot", "px4"),
        default=d.flavor,
        help="autopilot to behave as (default %(default)s)",
    )
    a("--world", type=Path, metavar="FILE", help="scenario file: start, robot_radius, obstacles")
    a(
        "--home",
        type=_home,
        default=d.home,
        metavar="LAT,LON,ALT",
        help="geodetic origin of the local NED frame (default {},{},{})".format(*d.home),
    )
    a("--speedup", type=float, default=d.speedup, metavar="K", help="K times real time (default 1)")
    a("--seed", type=int, default=d.seed, help="seed of packet loss and noise (default 0)")
    a("--vehicle-id", default=d.vehicle_id, metavar="VID", help="default %(default)s")
    a("--zenoh-prefix", default=d.zenoh_prefix, metavar="PREFIX", help="default %(default)s")
    a(
        "--sensor-range",
        type=float,
        dest="sensor_range_m",
        metavar="M",
        help="publish the world's obstacles within M metres on PREFIX/VID/obstacles/sitl",
    )
    a(
        "--sensor-rate-hz",
        type=float,
        default=d.sensor_rate_hz,
        metavar="HZ",
        help="scans per simulated second (default %(default)s)",
    )
    a("--sensor-frame", choices=SENSOR_FRAMES, default=d.sensor_frame, help="default %(default)s")
    a(
        "--sensor-format",
        choices=SENSOR_FORMATS,
        default=d.sensor_format,
        help="default %(default)s",
    )
    a(
        "--sensor-noise",
        type=float,
        default=d.sensor_noise_m,
        dest="sensor_noise_m",
        metavar="M",
        help="Gaussian noise on reported obstacle coordinates, 1 sigma (default 0)",
    )
    a(
        "--proximity",
        action="append",
        default=[],
        choices=("rangefinder", "ring"),
        help="a sensor wired to the autopilot, streamed as its flavour does (repeatable): "
        "rangefinder (forward, DISTANCE_SENSOR id 0) or ring (360 degrees: ArduPilot "
        "DISTANCE_SENSOR ids 10-17 per 45-degree face, PX4 OBSTACLE_DISTANCE)",
    )
    a(
        "--proximity-range",
        type=float,
        default=d.proximity_range_m,
        dest="proximity_range_m",
        metavar="M",
        help="the sensors' max distance (default %(default)s)",
    )
    a(
        "--zenoh-connect",
        action="append",
        default=[],
        metavar="EP",
        help="Zenoh endpoint to connect to, e.g. tcp/127.0.0.1:7447 (repeatable; with "
        "--sensor-range only: the session is the sensor's)",
    )
    a(
        "--zenoh-listen",
        action="append",
        default=[],
        metavar="EP",
        help="Zenoh endpoint to listen on (repeatable; with --sensor-range only: the session "
        "is the sensor's)",
    )
    a(
        "--log",
        type=Path,
        dest="log_path",
        metavar="FILE.jsonl",
        help="one JSON line per tick and per event",
    )
    a(
        "--max-speed",
        type=float,
        default=d.max_speed_m_s,
        dest="max_speed_m_s",
        metavar="M/S",
        help="horizontal speed limit (default %(default)s)",
    )
    a(
        "--max-climb",
        type=float,
        default=d.max_climb_m_s,
        dest="max_climb_m_s",
        metavar="M/S",
        help="climb rate limit (default %(default)s)",
    )
    a(
        "--max-descent",
        type=float,
        default=d.max_descent_m_s,
        dest="max_descent_m_s",
        metavar="M/S",
        help="descent rate limit (default %(default)s)",
    )
    a(
        "--max-accel",
        type=float,
        default=d.max_accel_m_s2,
        dest="max_accel_m_s2",
        metavar="M/S2",
        help="acceleration limit (default %(default)s)",
    )
    a(
        "--tracking",
        choices=("auto", "kinematic", "px4"),
        default=d.tracking,
        help="how the vehicle follows its setpoints: px4 is PX4's position-controller cascade "
        "with its lag (MPC_* gains, SIH drag; --max-accel does not apply, MPC_TILTMAX_AIR "
        "does), kinematic reaches any velocity at --max-accel at once; auto (default): px4 "
        "for --flavor px4, kinematic for ardupilot",
    )
    a(
        "--max-yaw-rate",
        type=float,
        default=d.max_yaw_rate_deg_s,
        dest="max_yaw_rate_deg_s",
        metavar="DEG/S",
        help="yaw rate limit (default %(default)s)",
    )
    a(
        "--ekf-delay-s",
        type=float,
        default=d.ekf_delay_s,
        metavar="S",
        help="simulated seconds before the position estimate is ready (default %(default)s)",
    )
    a(
        "--packet-loss",
        type=float,
        default=d.packet_loss,
        metavar="P",
        help="drop each datagram with probability P, both directions (default 0)",
    )
    a(
        "--mission-fault",
        choices=MISSION_FAULTS,
        default=None,
        help="make mission downloads misbehave, for the companion's tests: lose-item (item 1 "
        "is never answered), lose-item-once, reorder (each request answered with the next "
        "item), empty (the list counts 0 items)",
    )
    a(
        "--latency-ms",
        type=float,
        default=d.latency_ms,
        metavar="T",
        help="delay each datagram T wall-clock ms, both directions (default 0)",
    )
    a(
        "--position-noise",
        type=float,
        default=d.position_noise_m,
        dest="position_noise_m",
        metavar="M",
        help="Gaussian noise on reported positions, 1 sigma (default 0)",
    )
    a(
        "--signing-key-file",
        type=Path,
        metavar="FILE",
        help="MAVLink 2 signing with the 32-byte key in FILE (64 hex digits)",
    )
    a(
        "--rate-hz",
        type=float,
        default=d.rate_hz,
        metavar="HZ",
        help="simulation and log rate, simulated (default %(default)s)",
    )
    a(
        "--system-id",
        type=int,
        default=d.system_id,
        metavar="ID",
        help="MAVLink system id (default 1)",
    )
    a(
        "--log-level",
        default="INFO",
        type=str.upper,  # debug or DEBUG, as apf-companion takes either
        choices=("DEBUG", "INFO", "WARNING", "ERROR"),
        help="default %(default)s",
    )
    return p


def options_from_args(args: argparse.Namespace) -> SitlOptions:
    return SitlOptions(
        mavlink_url=args.mavlink[0] if args.mavlink else SitlOptions().mavlink_url,
        extra_mavlink_urls=tuple(args.mavlink[1:]) if args.mavlink else (),
        flavor=args.flavor,
        world=args.world,
        home=args.home,
        speedup=args.speedup,
        seed=args.seed,
        vehicle_id=args.vehicle_id,
        zenoh_prefix=args.zenoh_prefix,
        sensor_range_m=args.sensor_range_m,
        sensor_rate_hz=args.sensor_rate_hz,
        sensor_frame=args.sensor_frame,
        sensor_format=args.sensor_format,
        sensor_noise_m=args.sensor_noise_m,
        zenoh_connect=tuple(args.zenoh_connect),
        zenoh_listen=tuple(args.zenoh_listen),
        log_path=args.log_path,
        max_speed_m_s=args.max_speed_m_s,
        max_climb_m_s=args.max_climb_m_s,
        max_descent_m_s=args.max_descent_m_s,
        max_accel_m_s2=args.max_accel_m_s2,
        tracking=args.tracking,
        max_yaw_rate_deg_s=args.max_yaw_rate_deg_s,
        ekf_delay_s=args.ekf_delay_s,
        packet_loss=args.packet_loss,
        latency_ms=args.latency_ms,
        mission_fault=args.mission_fault,
        position_noise_m=args.position_noise_m,
        signing_key_file=args.signing_key_file,
        rate_hz=args.rate_hz,
        system_id=args.system_id,
        proximity=tuple(dict.fromkeys(args.proximity)),
        proximity_range_m=args.proximity_range_m,
    )


def main(argv: Sequence[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    logging.basicConfig(
        level=args.log_level, format="%(asctime)s %(name)s %(levelname)s %(message)s"
    )
    if (args.zenoh_listen or args.zenoh_connect) and args.sensor_range_m is None:
        # the stub's Zenoh session is its sensor's: without one, the endpoints would do nothing
        parser.error(
            "--zenoh-listen / --zenoh-connect: the stub's Zenoh session is its sensor's; "
            "give --sensor-range M as well"
        )
    try:
        options = options_from_args(args)
        sitl = Sitl(options)
    except (ValueError, InputError, LinkError) as exc:
        # InputError and LinkError are ValueErrors too; all name the option or file at fault.
        parser.print_usage(sys.stderr)
        print(f"apf-sitl: error: {exc}", file=sys.stderr)
        return 2
    stop = threading.Event()

    def on_signal(signum: int, frame: FrameType | None) -> None:
        stop.set()

    signal.signal(signal.SIGTERM, on_signal)
    signal.signal(signal.SIGINT, on_signal)
    try:
        sitl.start()
    except SensorError as exc:
        print(f"apf-sitl: error: {exc}", file=sys.stderr)
        return 2
    except OSError as exc:
        urls = " ".join(options.mavlink_urls)
        print(f"apf-sitl: error: cannot open {urls}: {exc}", file=sys.stderr)
        return 2
    logging.getLogger("sitl").info(
        "apf-sitl %s on %s, world %s",
        options.flavor,
        ", ".join(
            f"{url} (local port {port})"
            for url, port in zip(options.mavlink_urls, sitl.local_ports, strict=True)
        ),
        sitl.world.name,
    )
    while not stop.is_set() and not sitl.wait(0.2):
        pass
    sitl.stop()
    return 1 if sitl.error is not None else 0
