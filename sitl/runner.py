"""The stub as a library: `SitlOptions` (every CLI option) and `Sitl`, the running vehicle.

`Sitl.start()` opens the MAVLink sockets, one per link (and the Zenoh sensor, the log), and runs
one thread: the fixed-rate simulated loop (receive and answer MAVLink on every link until the
tick's wall time, run the autopilot and the kinematics, check collisions, log, send the due
telemetry on every link, publish the scan).
`truth()` is a thread-safe copy of the state for tests and the demo. `stop()` ends the loop
through its normal path and closes everything; `Sitl` is also a context manager.
"""

from __future__ import annotations

import json
import logging
import math
import struct
import threading
import time
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import IO, Any

import numpy as np
from pymavlink.dialects.v20 import ardupilotmega as mavlink2

from sitl.autopilot import Autopilot, Flavor
from sitl.autopilot.mission import MISSION_FAULTS, MissionFault, MissionStore
from sitl.endpoint import (
    Home,
    LinkCounters,
    MavlinkEndpoint,
    UdpLink,
    poll_links,
    read_signing_key,
)
from sitl.kinematics import Limits, VehicleState, step
from sitl.proximity import PROXIMITY_KINDS, ProximityKind, ProximityModel
from sitl.px4_control import Px4ControlState, Px4Gains
from sitl.px4_control import step as px4_step
from sitl.sensor import SensorFormat, SensorFrame, SensorParams, ZenohSensor, sense, sensor_key
from sitl.world import World, empty_world, load_world

log = logging.getLogger("sitl")


@dataclass(frozen=True)
class SitlOptions:
    """Every option of ``apf-sitl`` (docs/interfaces.md), with units in the names."""

    mavlink_url: str = "udpout:127.0.0.1:14540"
    # More links after the first, one per URL (``--mavlink`` repeated), as an autopilot has
    # several serial ports: each streams the telemetry and answers whoever talks on it, and a
    # command is obeyed from any of them. The fault injection acts on the first link only.
    extra_mavlink_urls: tuple[str, ...] = ()
    flavor: Flavor = "ardupilot"
    world: Path | None = None
    home: tuple[float, float, float] = (47.397742, 8.545594, 488.0)  # lat deg, lon deg, alt m
    speedup: float = 1.0
    seed: int = 0
    vehicle_id: str = "vehicle1"
    zenoh_prefix: str = "apf"
    sensor_range_m: float | None = None
    sensor_rate_hz: float = 10.0
    sensor_frame: SensorFrame = "local_ned"
    sensor_format: SensorFormat = "primitives"
    sensor_noise_m: float = 0.0
    zenoh_connect: tuple[str, ...] = ()
    zenoh_listen: tuple[str, ...] = ()
    log_path: Path | None = None
    max_speed_m_s: float = 5.0
    max_climb_m_s: float = 2.5
    max_descent_m_s: float = 1.5
    max_accel_m_s2: float = 3.0
    max_yaw_rate_deg_s: float = 90.0
    ekf_delay_s: float = 2.0
    packet_loss: float = 0.0
    latency_ms: float = 0.0
    mission_fault: MissionFault | None = None  # sitl/autopilot/mission.py
    position_noise_m: float = 0.0
    signing_key_file: Path | None = None
    rate_hz: float = 50.0  # simulated physics and log rate
    # auto: the PX4 flavour flies PX4's position-controller cascade (sitl.px4_control), the
    # ArduPilot flavour the kinematic model; kinematic: the kinematic model for both
    tracking: str = "auto"
    system_id: int = 1
    # the vehicle's own sensors wired to the autopilot (sitl/proximity.py), streamed at
    # proximity_rate_hz; the autopilot always reads the companion's OBSTACLE_DISTANCE
    proximity: tuple[ProximityKind, ...] = ()
    proximity_range_m: float = 20.0
    proximity_rate_hz: float = 10.0

    @property
    def mavlink_urls(self) -> tuple[str, ...]:
        """Every link's URL, the first (the companion's, with the fault injection) first."""
        return (self.mavlink_url, *self.extra_mavlink_urls)

    def validate(self) -> None:
        """Raise ValueError naming the option when a value cannot be used."""
        checks: list[tuple[bool, str]] = [
            (self.flavor in ("ardupilot", "px4"), "--flavor: one of ardupilot, px4"),
            (math.isfinite(self.speedup) and self.speedup > 0, "--speedup: must be > 0"),
            (0.0 <= self.packet_loss < 1.0, "--packet-loss: must be in [0, 1)"),
            (math.isfinite(self.latency_ms) and self.latency_ms >= 0, "--latency-ms: >= 0"),
            (
                self.mission_fault is None or self.mission_fault in MISSION_FAULTS,
                "--mission-fault: " + ", ".join(MISSION_FAULTS),
            ),
            (math.isfinite(self.ekf_delay_s) and self.ekf_delay_s >= 0, "--ekf-delay-s: >= 0"),
            (
                math.isfinite(self.position_noise_m) and self.position_noise_m >= 0,
                "--position-noise: must be >= 0",
            ),
            (
                math.isfinite(self.sensor_noise_m) and self.sensor_noise_m >= 0,
                "--sensor-noise: must be >= 0",
            ),
            (
                math.isfinite(self.sensor_rate_hz) and self.sensor_rate_hz > 0,
                "--sensor-rate-hz: must be > 0",
            ),
            (
                self.sensor_range_m is None
                or (math.isfinite(self.sensor_range_m) and self.sensor_range_m > 0),
                "--sensor-range: must be > 0",
            ),
            (math.isfinite(self.rate_hz) and 1 <= self.rate_hz <= 1000, "--rate-hz: 1..1000"),
            (1 <= self.system_id <= 255, "--system-id: 1..255"),
            (
                all(k in PROXIMITY_KINDS for k in self.proximity),
                "--proximity: rangefinder or ring",
            ),
            (
                math.isfinite(self.proximity_range_m) and 0.3 < self.proximity_range_m <= 650,
                "--proximity-range: in (0.3, 650] m",
            ),
            (
                math.isfinite(self.proximity_rate_hz) and self.proximity_rate_hz > 0,
                "--proximity-rate-hz: must be > 0",
            ),
            (self.tracking in ("auto", "kinematic", "px4"), "--tracking: auto, kinematic or px4"),
            (
                -90 <= self.home[0] <= 90
                and -180 <= self.home[1] <= 180
                and all(math.isfinite(v) for v in self.home),
                "--home: LAT in [-90, 90], LON in [-180, 180]",
            ),
            (
                bool(self.vehicle_id) and "/" not in self.vehicle_id and "*" not in self.vehicle_id,
                "--vehicle-id: a non-empty name without / or *",
            ),
        ]
        for option, value in (
            ("--max-speed", self.max_speed_m_s),
            ("--max-climb", self.max_climb_m_s),
            ("--max-descent", self.max_descent_m_s),
            ("--max-accel", self.max_accel_m_s2),
            ("--max-yaw-rate", self.max_yaw_rate_deg_s),
        ):
            checks.append((math.isfinite(value) and value > 0, f"{option}: must be > 0"))
        for ok, message in checks:
            if not ok:
                raise ValueError(message)
        Limits(
            self.max_speed_m_s,
            self.max_climb_m_s,
            self.max_descent_m_s,
            self.max_accel_m_s2,
            math.radians(self.max_yaw_rate_deg_s),
        )


@dataclass(frozen=True)
class Truth:
    """A consistent copy of the simulated vehicle at simulated time ``t``."""

    t: float
    position: tuple[float, float, float]
    velocity: tuple[float, float, float]
    yaw_rad: float
    on_ground: bool
    mode: str
    armed: bool
    collision: bool
    collisions: int  # collision events (entries into contact) so far
    clearance_m: float
    counters: dict[str, int] = field(default_factory=dict)
    setpoint_outcomes: dict[str, int] = field(default_factory=dict)


class Sitl:
    """One simulated vehicle: its world, autopilot, airframe, MAVLink endpoint and sensor."""

    def __init__(self, options: SitlOptions) -> None:
        options.validate()
        self.options = options
        self.world: World = load_world(options.world) if options.world else empty_world()
        self.limits = Limits(
            options.max_speed_m_s,
            options.max_climb_m_s,
            options.max_descent_m_s,
            options.max_accel_m_s2,
            math.radians(options.max_yaw_rate_deg_s),
        )
        self._signing_key = (
            read_signing_key(options.signing_key_file) if options.signing_key_file else None
        )
        self._lock = threading.Lock()
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self._link: UdpLink | None = None  # the first link, the companion's
        self._links: list[UdpLink] = []
        self._sensor: ZenohSensor | None = None
        self._log_file: IO[str] | None = None
        self._endpoint: MavlinkEndpoint | None = None  # the first link's
        self._endpoints: list[MavlinkEndpoint] = []
        self._state = VehicleState(position=self.world.start)
        tracking = options.tracking
        if tracking == "auto":
            tracking = "px4" if options.flavor == "px4" else "kinematic"
        self._px4_gains: Px4Gains | None = Px4Gains() if tracking == "px4" else None
        self._px4_control = Px4ControlState()
        self._autopilot = Autopilot(options.flavor, options.ekf_delay_s, options.home[2])
        # one stored mission for the autopilot, whichever link uploads or downloads it
        self.mission = MissionStore(options.flavor, options.home, options.mission_fault)
        self._t = 0.0
        self._collision = False
        self._collisions = 0
        self._clearance = self.world.clearance(self._state.position)
        self._truth = self._snapshot(LinkCounters(), {})
        self._jump: tuple[float, float, float] | None = None  # applied at the next tick
        self._proximity = ProximityModel(
            options.flavor, options.proximity, options.proximity_range_m, options.system_id
        )
        self._believed: list[float | None] | None = None  # the faces last logged
        self.error: BaseException | None = None

    # -- life cycle --------------------------------------------------------------------------

    def start(self) -> Sitl:
        """Open the links (and sensor, log) and start the loop; returns self."""
        opts = self.options
        try:
            for index, url in enumerate(opts.mavlink_urls):
                first = index == 0
                self._links.append(
                    UdpLink(
                        url,
                        opts.system_id,
                        opts.packet_loss if first else 0.0,
                        opts.latency_ms if first else 0.0,
                        opts.seed + 7919 * index,
                        self._signing_key,
                        link_id=index,
                    )
                )
            self._link = self._links[0]
            if opts.log_path is not None:
                self._log_file = opts.log_path.open("w", encoding="utf-8")
            if opts.sensor_range_m is not None:
                self._sensor = ZenohSensor(
                    sensor_key(opts.zenoh_prefix, opts.vehicle_id),
                    opts.sensor_format,
                    opts.zenoh_listen,
                    opts.zenoh_connect,
                )
        except BaseException:
            self._close()
            raise
        for index, link in enumerate(self._links):
            endpoint = MavlinkEndpoint(
                link,
                self._autopilot,
                Home(*opts.home),
                opts.position_noise_m,
                opts.seed + 7919 * index,
                link_index=index,
                mission=self.mission,
            )
            endpoint.proximity = self._proximity
            self._endpoints.append(endpoint)
        self._endpoint = self._endpoints[0]
        self._write(
            {
                "t": 0.0,
                "event": "start",
                "flavor": opts.flavor,
                "world": self.world.name,
                "mavlink": opts.mavlink_url,
                "port": self._link.local_port,
                "links": [
                    {"mavlink": link_url, "port": link.local_port}
                    for link_url, link in zip(opts.mavlink_urls, self._links, strict=True)
                ],
            }
        )
        self._thread = threading.Thread(target=self._run, name="apf-sitl", daemon=True)
        self._thread.start()
        return self

    def stop(self) -> None:
        """End the loop and close the link, the sensor and the log (idempotent)."""
        self._stop.set()
        if self._thread is not None and self._thread is not threading.current_thread():
            self._thread.join(timeout=10.0)
        self._close()

    def __enter__(self) -> Sitl:
        return self.start()

    def __exit__(self, *exc: object) -> None:
        self.stop()

    def wait(self, timeout_s: float | None = None) -> bool:
        """Block until the loop ends (stop() or an error); True if it ended."""
        return self._stop.wait(timeout_s)

    @property
    def local_port(self) -> int:
        """The UDP port the first link's socket is bound to (useful with ``udpin:127.0.0.1:0``)."""
        if self._link is None:
            raise RuntimeError("not started")
        return self._link.local_port

    @property
    def local_ports(self) -> tuple[int, ...]:
        """Every link's bound UDP port, in the order of ``mavlink_urls``."""
        if self._link is None:
            raise RuntimeError("not started")
        return tuple(link.local_port for link in self._links)

    def jump(self, offset_m: tuple[float, float, float]) -> None:
        """Shift the vehicle by ``offset_m`` (NED) at the next tick, as an EKF reset moves the
        local position the autopilot flies by; logged as a ``position_jump`` event."""
        with self._lock:
            self._jump = offset_m

    def set_link_faults(
        self, packet_loss: float, latency_ms: float, inbound_loss: float | None = None
    ) -> None:
        """Change the first MAVLink link's fault injection while running (1.0 loses everything);
        ``inbound_loss``, if given, is the loss of what the stub receives instead (e.g. 0.0 with
        a packet_loss of 1.0: the telemetry goes dark, the companion's commands still arrive)."""
        losses = [packet_loss] if inbound_loss is None else [packet_loss, inbound_loss]
        if not (
            all(0.0 <= x <= 1.0 for x in losses) and math.isfinite(latency_ms) and latency_ms >= 0
        ):
            raise ValueError("packet_loss, inbound_loss in [0, 1] and latency_ms >= 0")
        link = self._link
        if link is not None:
            link.packet_loss, link.latency_s = packet_loss, latency_ms / 1000.0
            link.inbound_loss = inbound_loss

    def inject(self, build: Any, component: int = 1) -> None:
        """Send one extra message from the vehicle's address, built by ``build(mav)`` with an
        encoder of its own (tests: hostile fields; ``component`` other than 1 for a sensor
        board of the same system). Unsigned, outside the fault injection."""
        link = self._link
        if link is None:
            raise RuntimeError("not started")
        encoder = mavlink2.MAVLink(None, srcSystem=self.options.system_id, srcComponent=component)
        data = bytes(build(encoder).pack(encoder))
        for peer in link.peers():
            link._sendto(data, peer)

    def truth(self) -> Truth:
        """The latest simulated state (thread-safe copy)."""
        with self._lock:
            return self._truth

    # -- the loop ----------------------------------------------------------------------------

    def _close(self) -> None:
        with self._lock:
            links, sensor, log_file = self._links, self._sensor, self._log_file
            self._link, self._links, self._sensor, self._log_file = None, [], None, None
        if sensor is not None:
            try:
                sensor.close()
            except Exception as exc:
                log.warning("closing the Zenoh session: %s", exc)
        for link in links:
            link.close()
        if log_file is not None:
            stop = {"t": round(self._t, 6), "wall": round(time.time(), 6), "event": "stop"}
            log_file.write(json.dumps(stop) + "\n")
            log_file.close()

    def _write(self, record: dict[str, Any]) -> None:
        if self._log_file is not None:
            # `wall` (unix seconds) beside the simulated `t`, so that several stubs' logs compare
            # on one clock (CONTRACT section 5: a fleet's flights judged together).
            stamped = {"t": record.get("t"), "wall": round(time.time(), 6), **record}
            self._log_file.write(json.dumps(stamped) + "\n")

    def _snapshot(self, counters: LinkCounters, outcomes: dict[str, int]) -> Truth:
        s = self._state
        return Truth(
            self._t,
            s.position,
            s.velocity,
            s.yaw_rad,
            s.on_ground,
            self._autopilot.mode,
            self._autopilot.armed,
            self._collision,
            self._collisions,
            self._clearance,
            counters.as_dict(),
            dict(outcomes),
        )

    def _forward(self, index: int, msg: Any) -> None:
        """A message from link ``index`` not addressed to this autopilot alone goes out on every
        other link as it came (its sender's ids and signature), as both autopilots route
        between their MAVLink ports: ArduPilot's MAVLink_routing::check_and_forward
        (libraries/GCS_MAVLink/MAVLink_routing.cpp: broadcasts to every other channel) and PX4's
        forwarding on the SITL links (ROMFS/px4fmu_common/init.d-posix/px4-rc.mavlink starts
        them with -f; src/modules/mavlink/mavlink_main.cpp forward_message). So a ground station
        sees the companion's STATUSTEXT and heartbeat."""
        if len(self._links) < 2:
            return
        target = getattr(msg, "target_system", 0)
        if target == self.options.system_id:
            return
        data = bytes(msg.get_msgbuf())
        for other, link in enumerate(self._links):
            if other != index:
                link.send_bytes(data)

    def _setpoint_outcomes(self) -> dict[str, int]:
        """What became of the setpoints, summed over the links."""
        total: dict[str, int] = {}
        for endpoint in self._endpoints:
            for outcome, count in endpoint.setpoint_outcomes.items():
                total[outcome] = total.get(outcome, 0) + count
        return total

    def _proximity_tick(self, t: float, state: VehicleState) -> None:
        """Stream the autopilot's proximity messages on every link; log its belief when it
        changes."""
        link, model = self._link, self._proximity
        assert link is not None
        believed = [None if d is None else round(d, 2) for d in model.mav.believed(t)]
        if believed != self._believed:
            self._believed = believed
            # what the autopilot believes of the companion's OBSTACLE_DISTANCE, by 45-degree
            # face (0 ahead, 2 right), m; all null once its 500 ms timeout has passed
            self._write({"t": round(t, 6), "event": "proximity", "faces_m": believed})
        if not self._autopilot.position_ready(t):
            return
        boot_ms = int(t * 1000) & 0xFFFFFFFF
        for msg in model.messages(link.mav, t, boot_ms, self.world.primitives, state):
            for each in self._links:
                each.send(msg)  # packed again by each link's codec: its own sequence numbers

    def _run(self) -> None:
        try:
            self._loop()
        except BaseException as exc:
            # The loop must not die silently: record it, log it, and let wait() return.
            self.error = exc
            log.exception("the simulation loop failed")
            self._write({"t": round(self._t, 6), "event": "error", "error": repr(exc)})
        finally:
            self._stop.set()

    def _loop(self) -> None:
        opts = self.options
        link, endpoints = self._link, self._endpoints
        assert link is not None and endpoints
        dt_s = 1.0 / opts.rate_hz
        wall_dt_s = dt_s / opts.speedup
        sensor_period_s = 1.0 / opts.sensor_rate_hz
        next_scan_t = 0.0
        next_proximity_t = 0.0
        rng = np.random.default_rng(opts.seed + 2)
        start_wall = time.monotonic()
        tick = 0
        for endpoint in endpoints:
            endpoint.send_due(0.0, self._state)
        while not self._stop.is_set():
            deadline = start_wall + (tick + 1) * wall_dt_s
            while True:
                for index, msg, addr in poll_links(self._links, deadline - time.monotonic()):
                    self._forward(index, msg)
                    try:
                        endpoints[index].handle(msg, addr, self._t, self._state)
                    except (ArithmeticError, ValueError, TypeError, struct.error) as exc:
                        # Hostile values must not stop the vehicle: count, log, go on.
                        self._links[index].counters.handler_errors += 1
                        log.warning("%s from %s not handled: %r", msg.get_type(), addr, exc)
                if time.monotonic() >= deadline or self._stop.is_set():
                    break
            tick += 1
            t = tick * dt_s
            with self._lock:
                jump, self._jump = self._jump, None
            if jump is not None:
                x, y, z = self._state.position
                self._state = replace(self._state, position=(x + jump[0], y + jump[1], z + jump[2]))
                self._write({"t": round(t, 6), "event": "position_jump", "offset": list(jump)})
            command = self._autopilot.update(t, self._state)
            if self._px4_gains is not None:
                state, self._px4_control = px4_step(
                    self._state, self._px4_control, command, self.limits, self._px4_gains, dt_s
                )
            else:
                state = step(self._state, command, self.limits, dt_s)
            clearance = self.world.clearance(state.position)
            collision = self.world.collides(clearance)
            events = self._autopilot.drain_events()
            with self._lock:
                self._t = t
                self._state = state
                self._clearance = clearance
                if collision and not self._collision:
                    self._collisions += 1
                entered, left = collision and not self._collision, self._collision and not collision
                self._collision = collision
                self._truth = self._snapshot(link.counters, self._setpoint_outcomes())
            for ev in events:
                self._write({"t": round(ev.t, 6), "event": ev.kind, **ev.details})
                log.info("t=%.2f %s %s", ev.t, ev.kind, ev.details)
            handled = []
            for endpoint in endpoints:
                handled.extend(endpoint.handled_setpoints)
                endpoint.handled_setpoints = []
            for at, sp, outcome in handled:
                self._write(
                    {
                        "t": round(at, 6),
                        "event": "setpoint",
                        "type_mask": sp.type_mask,
                        "frame": sp.frame,
                        "target": list(sp.position),
                        "target_velocity": list(sp.velocity),
                        "outcome": outcome,
                    }
                )
            if entered:
                log.warning(
                    "t=%.2f collision at %s (clearance %.3f m)", t, state.position, clearance
                )
                self._write(
                    {
                        "t": round(t, 6),
                        "event": "collision",
                        "position": list(state.position),
                        "clearance": clearance,
                        "robot_radius": self.world.robot_radius_m,
                    }
                )
            if left:
                self._write({"t": round(t, 6), "event": "collision_end", "clearance": clearance})
            self._write(
                {
                    "t": round(t, 6),
                    "position": [round(v, 4) for v in state.position],
                    "velocity": [round(v, 4) for v in state.velocity],
                    "mode": self._autopilot.mode,
                    "armed": self._autopilot.armed,
                    "collision": collision,
                }
            )
            for endpoint in endpoints:
                endpoint.send_due(t, state)
            if t >= next_proximity_t:
                next_proximity_t = t + 1.0 / opts.proximity_rate_hz
                self._proximity_tick(t, state)
            if self._sensor is not None and t >= next_scan_t:
                next_scan_t = t + sensor_period_s
                scan = sense(
                    self.world,
                    state,
                    SensorParams(
                        opts.sensor_range_m or 0.0,
                        opts.sensor_frame,
                        opts.sensor_format,
                        opts.sensor_noise_m,
                    ),
                    rng,
                )
                # Three scan periods of validity (wall seconds: receivers judge by their clock).
                self._sensor.publish(
                    scan, time.time(), max(3.0 * sensor_period_s / opts.speedup, 0.5)
                )
