"""The companion process: the fixed-rate control loop between the links and the service.

Owns the links' life cycle (MAVLink, Zenoh, systemd), the loop's timing (a fixed rate, with an
immediate replan when a report brings an obstacle closer), the ingest of what Zenoh and the
autopilot's proximity deliver, the setpoints and OBSTACLE_DISTANCE out, and the orderly stop:
SIGTERM/SIGINT set the stop event, the loop sends one last hold setpoint, stops streaming, closes
the sessions and `run` returns 0. Every decision about what to send is `service.tick`'s; the
bring-up (mode, arming, take-off) is `daemon.bringup`'s, the status message `daemon.status`'s.
The one module of the package that opens links; nothing of ours imports it but the CLI, the
demo and the package's `__init__`. MAVLink proximity in and out is `proximity.bridge`'s.

Why it is over 500 lines: the loop, its tick, the ingest of what Zenoh delivered and the goals
all read and write the same few things (the links, the fusion, the service's state, the last
tick's picture and position), in an order that is the loop's contract (ingest, decide, send,
publish); split further, each piece would take the whole daemon as an argument and the order
would be spread over files. What could stand alone (bring-up, inputs, status, proximity) does.
"""

from __future__ import annotations

import logging
import math
import threading
import time
from collections.abc import Callable
from dataclasses import replace
from typing import TYPE_CHECKING, Any, NamedTuple, Protocol

import numpy as np

from apf_companion import service
from apf_companion.codec.messages import decode_goal, decode_state, encode_state, encode_status
from apf_companion.codec.reports import JSON_ENCODINGS, BoundCache, ObstacleReport
from apf_companion.config import Config, Ros2TopicConfig
from apf_companion.daemon.bringup import SEVERITY_WARNING, BringUp
from apf_companion.daemon.inputs import (
    control_mode_of,
    on_ground,
    settings_for,
    settings_from_config,
    vehicle_input,
)
from apf_companion.daemon.mission import AutopilotMission, Goals
from apf_companion.daemon.route_process import ProcessPlanner
from apf_companion.daemon.route_thread import RouteThread
from apf_companion.daemon.status import Counters, status_message
from apf_companion.errors import ReportError
from apf_companion.fleet import FleetParams
from apf_companion.fusion import Fusion, Snapshot
from apf_companion.geo import global_to_ned, ned_to_global
from apf_companion.geometry import FloatArray, ObstacleSet
from apf_companion.links.mavlink import MavlinkLink, VehicleState
from apf_companion.links.systemd import SystemdNotifier
from apf_companion.links.zenoh import Inbound, RawRos2, ZenohLink
from apf_companion.proximity.bridge import PROXIMITY_RATES_HZ, ProximityBridge
from apf_companion.route import RouteRequest
from apf_companion.service import Decision, ServiceSettings, ServiceState, VehicleInput
from apf_companion.service.plan import global_point

if TYPE_CHECKING:
    from apf_companion.record.recorder import Recorder

log = logging.getLogger("apf_companion.daemon")

HEARTBEAT_PERIOD_S = 1.0  # MAVLink heartbeat, as every component sends it
SEVERITY_INFO = 6  # MAV_SEVERITY_INFO, for STATUSTEXT (warnings: SEVERITY_WARNING)
STATUSTEXT_BYTES = 50  # STATUSTEXT.text
# Telemetry asked of the autopilot (MAVLink message id -> Hz).
TELEMETRY_RATES_HZ = {
    32: 30.0,  # LOCAL_POSITION_NED: the planner's input
    30: 20.0,  # ATTITUDE: the heading, for yaw hold and body-frame reports
    245: 2.0,  # EXTENDED_SYS_STATE: landed state, for takeoff
    242: 0.5,  # HOME_POSITION: origin for other vehicles' global positions
    49: 0.5,  # GPS_GLOBAL_ORIGIN
}
# Idle on the ground (disarmed, no mission), the position and the heading are asked at lower
# rates: still fresh for the hold and the status (position_timeout_s 0.5 s: 10 Hz loses four
# in a row before it is stale), at a third less of the daemon's idle CPU (the reader wakes per
# datagram; docs/benchmarks.md). TELEMETRY_RATES_HZ again from the moment a goal comes or the
# vehicle is armed or off the ground, before any bring-up command is asked.
GROUND_IDLE_RATES_HZ = {
    32: 10.0,  # LOCAL_POSITION_NED
    30: 5.0,  # ATTITUDE
}
# After a look at a ROS 2 message (Fusion.ros2_reach) that could not tell it brings nothing
# closer, the next this many of its topic are taken without one: where the vehicle flies at
# what the sensor sees, the nearest range less the sensor's travel since the last tick clears
# no message, and the look (a quarter of a decode, cold: docs/benchmarks.md) would be paid on
# every one for nothing; one look in four then.
ROS2_UNLOOKED = 3
_HOLD_STATES = ("holding", "idle", "reached")
NO_VEHICLE_WARNING_S = 5.0  # no HEARTBEAT this long after start: say there is no vehicle
_FLAVOR_NAMES = {"ardupilot": "ArduPilot", "px4": "PX4"}


def proximity_rates(flavor: str) -> dict[int, float]:
    """The autopilot's proximity messages to ask for: ArduPilot streams DISTANCE_SENSOR but has
    no ap_message for OBSTACLE_DISTANCE (GCS_Common.cpp set_message_interval answers
    MAV_RESULT_DENIED, measured on the real ArduCopter SITL: sitl/endpoint/responder.py), so it
    is asked of PX4 only, which streams its CollisionPrevention map as OBSTACLE_DISTANCE."""
    if flavor == "ardupilot":
        return {msg_id: hz for msg_id, hz in PROXIMITY_RATES_HZ.items() if msg_id != 330}
    return dict(PROXIMITY_RATES_HZ)


# A report brings an obstacle closer when it is nearer than the picture's nearest by this much
# more than its source's sampling resolution (`Fusion.resolution_m`: a lidar's next scan of the
# same surfaces samples them elsewhere, up to a voxel nearer with nothing coming closer; else a
# moving lidar earns a tick of its own every period, twice the planning for nothing new).
CLOSER_M = 0.01


class _WaitingRos2(NamedTuple):
    """A ROS 2 message let wait (`Daemon._ros2_message`): the next tick takes it if it may
    bring an obstacle closer (``closer``), else the first tick its topic's ``max_rate_hz``
    allows; ``report``: what it makes, when it was decoded to tell (else None)."""

    raw: RawRos2
    closer: bool
    report: ObstacleReport | None = None


class Clock(Protocol):
    """Two clocks: a monotonic one for ages and deadlines, the wall clock for report stamps."""

    def monotonic(self) -> float: ...

    def wall(self) -> float: ...


class SystemClock:
    """The real clocks."""

    def monotonic(self) -> float:
        return time.monotonic()

    def wall(self) -> float:
        return time.time()


class Daemon:
    """`apf-companion run`: open the links, run the loop until ``stop`` is set, close them."""

    def __init__(
        self,
        config: Config,
        *,
        clock: Clock | None = None,
        notifier: SystemdNotifier | None = None,
        stop: threading.Event | None = None,
        on_tick: Callable[[Daemon, Decision], None] | None = None,
        record_name: str | None = None,
    ) -> None:
        self.config = config
        self.clock: Clock = clock or SystemClock()
        self.notifier = notifier or SystemdNotifier()
        self.stop_event = stop or threading.Event()
        self.settings = settings_from_config(config)
        # The route is planned on a thread of its own (daemon/route_thread.py): a tick never
        # waits for a replan.
        # ... and its plans are made in a child process (daemon/route_process.py): scipy's search
        # holds the GIL for tens of ms, which would hold up the loop's threads.
        self._route_planner = ProcessPlanner()
        self.route_thread = RouteThread(plan=self._route_planner)
        self._route_submitted: RouteRequest | None = None
        if config.planner.route:
            self.settings = replace(self.settings, route_thread=True)
        self.fusion = Fusion(config.feeds, cell_size_m=config.planner.g0)
        self._ros2_topics = {entry.source: entry.topic for entry in config.ros2.topics}
        self.state = ServiceState()
        self.counters = Counters()
        self.last_decision: Decision | None = None
        self.last_input: VehicleInput | None = None  # what last_decision was made from
        self._last_error: str | None = None
        self._rejected_at_error = 0  # the fusion's rejected_reports when last_error was set
        self._last_error_at_w: float | None = None  # wall clock when last_error was set
        # the fusion's rejected_reports as last seen by the status, and when it last grew
        self._rejected_seen = 0
        self._fusion_error_at_w: float | None = None
        self._on_tick = on_tick
        self._goal_origin = "config"  # where the goal in force came from (the status's mission)
        self._mav: MavlinkLink | None = None
        self._zenoh: ZenohLink | None = None
        self._started_m = 0.0
        self._last_heartbeat_m = -math.inf
        self._last_status_m = -math.inf
        self._last_state_m = -math.inf
        self._last_watchdog_m = -math.inf
        self.proximity = ProximityBridge(config, self.fusion, self._drop_inbound)
        self._last_pose_time: float | None = None
        self._ground_idle = False  # asked for GROUND_IDLE_RATES_HZ (else the full ones)
        self._rates_flavor: str | None = None  # the flavour the telemetry was asked of
        self._no_vehicle_said = False
        self._streaming_since_m: float | None = None
        self.bring_up = BringUp(config, self.settings, self._set_error)
        self.mission = AutopilotMission(
            config,
            Goals(
                set=lambda points, origin: self._set_waypoints(points, origin, announce=False),
                cancel=self._cancel_goal,
                end=self._end_mission,
                speed=self._mission_speed,
                refuse=self._refuse_goal,
                takeoff_altitude=self._mission_takeoff_altitude,
            ),
        )
        self._snapshot: Snapshot | None = None  # the picture the last tick planned on
        # (obstacles, position) -> their nearest there: reports come faster than positions
        self._nearest_cache: tuple[ObstacleSet, tuple[float, ...], float] | None = None
        # (position, nearest) of the last tick, for `_urgent` on Zenoh's threads (replaced whole,
        # never changed in place); None: no position yet, every report wakes the loop
        self._screen: tuple[tuple[float, ...], float] | None = None
        # nearest_bound of each report for `_urgent`, a repeat with a new stamp without a parse
        self._bounds = BoundCache()
        self._fleet_cache: tuple[ServiceSettings, FleetParams] | None = None  # _fleet_params
        # ROS 2 messages let wait (`_ros2_message`), the last of each topic
        self._waiting_ros2: dict[int, _WaitingRos2] = {}
        # when each topic with a max_rate_hz last had a message fused (monotonic s)
        self._ros2_fused_m: dict[int, float] = {}
        # messages of each topic still to take without a look (`_ros2_message`)
        self._ros2_unlooked: dict[int, int] = {}
        self.ready = threading.Event()  # set once the links are up (READY=1)
        # the flight recorder (record.*; off by default); ``record_name``: its files' base name
        self.recorder: Recorder | None = None
        if config.record.enabled:
            # foxglove-sdk (35 ms to import) only for a daemon that records
            from apf_companion.record.recorder import Recorder

            self.recorder = Recorder(
                config.record,
                vehicle_id=config.vehicle.id,
                fusion=self.fusion,
                params=self.settings.planner,
                name=record_name,
            )

    @property
    def last_error(self) -> str | None:
        """The daemon's own last error (a refused goal or command), None before the first."""
        return self._last_error

    @last_error.setter
    def last_error(self, message: str | None) -> None:
        self._last_error = message
        self._rejected_at_error = self.fusion.rejected_reports
        self._last_error_at_w = self.clock.wall()

    def _set_error(self, message: str) -> None:
        self.last_error = message

    # --- life cycle ---------------------------------------------------------------------------

    def run(self) -> int:
        """Open the links and loop until the stop event; 0 after an orderly stop."""
        with (
            MavlinkLink(self.config.vehicle, clock=self.clock.monotonic) as mav,
            ZenohLink(
                self.config.zenoh,
                self.config.vehicle.id,
                max_sources=self.config.feeds.max_sources,
                clock=self.clock.wall,
                ros2=self.config.ros2,
            ) as zenoh_link,
        ):
            self._mav, self._zenoh = mav, zenoh_link
            zenoh_link.urgent = self._urgent
            if self.recorder is not None:
                self.recorder.start()
            self._started_m = self.clock.monotonic()
            self._load_mission()
            if self.config.planner.route:
                self._route_planner.start()  # its imports, before the first route is asked
                self.route_thread.start()
            self.notifier.ready(status="waiting_for_vehicle")
            self.ready.set()
            log.info(
                "running: vehicle %s on %s, control %.0f Hz",
                self.config.vehicle.id,
                self.config.vehicle.mavlink_url,
                self.config.control.rate_hz,
            )
            try:
                self._loop()
            finally:
                self._final_hold()  # first: a plan in hand is not waited for before the hold
                self.route_thread.stop()  # no more requests; then the plan in hand abandoned
                self._route_planner.close()
                self.route_thread.close()
                self.notifier.stopping()
                log.info("stopped after %d ticks", self.counters.ticks)
                if self.recorder is not None:
                    self.recorder.close()
        self._mav = self._zenoh = None
        return 0

    def _loop(self) -> None:
        """Ticks at the control rate; between two, the loop wakes only for what may need an
        answer at once (a report that `_urgent` cannot clear, a goal, a ROS 2 message, a
        liveliness change; other vehicles' states wait for the tick): what Zenoh delivered is
        then fused (decoded, no snapshot: the next tick builds one, once however many reports
        came), and the first
        report of the period that brings an obstacle closer is answered at once by an extra
        tick. Reports `_urgent` clears wait in the link for the next tick. So a period costs at
        most two snapshot builds and two planner runs whatever the report rate; later closer
        reports of the period wait for its tick."""
        assert self._zenoh is not None
        period_s = 1.0 / self.config.control.rate_hz
        deadline = self.clock.monotonic()
        while not self.stop_event.is_set():
            self._tick()
            replanned = False
            deadline += period_s
            now = self.clock.monotonic()
            if now - deadline > period_s:
                missed = int((now - deadline) / period_s)
                self.counters.dropped_ticks += missed
                deadline += missed * period_s
            while not self.stop_event.is_set():
                remaining = deadline - self.clock.monotonic()
                if remaining <= 0:
                    break
                if not self._zenoh.wakeup.wait(remaining):
                    continue
                self.counters.wakes += 1
                if self._ingest(judge=not replanned, wake=True):
                    # A report brought an obstacle closer: answer it now, not at the next tick.
                    replanned = True
                    self.counters.replans += 1
                    self._tick(ingest=False)

    def _final_hold(self) -> None:
        """On stop: one last position-only setpoint where the vehicle can stop, then silence."""
        mav = self._mav
        if mav is None or (self.last_decision is not None and self.last_decision.state == "paused"):
            return  # the pilot has the vehicle: nothing of ours, not even a last hold
        vs = mav.state()
        vin = vehicle_input(vs, control_mode_of(vs))
        point = None
        last = self.last_decision
        if last is not None and last.state in _HOLD_STATES and self.state.hold_point is not None:
            point = self.state.hold_point
        elif (
            vin.position is not None
            and vin.heartbeat_age_s <= self.settings.link_timeout_s
            and vin.position_age_s <= self.settings.position_timeout_s
        ):
            point = service.stop_point(vin.position, vin.velocity, self.settings.max_accel_m_s2)
        elif self.state.hold_point is not None:
            point = self.state.hold_point
        if point is not None:
            mav.send_position_target(point, None, self.state.hold_yaw_rad)
            self.counters.setpoints_sent += 1
            log.info("final hold at %s", _fmt(point))

    # --- one tick -----------------------------------------------------------------------------

    def _tick(self, ingest: bool = True) -> None:
        mav, zenoh_link = self._mav, self._zenoh
        assert mav is not None and zenoh_link is not None
        now_m, now_w = self.clock.monotonic(), self.clock.wall()
        if ingest:
            self._ingest()
        vs = mav.state()
        self._watch_vehicle(mav, vs, now_m)
        self._ask_rates(mav, vs)
        self._record_pose(vs, now_m, now_w)
        self.proximity.ingest(mav, vs, now_m, now_w)
        snapshot = self.fusion.snapshot(now_w)
        self._snapshot = snapshot
        mode = control_mode_of(vs)
        vin = vehicle_input(vs, mode)
        self.settings = settings_for(self.settings, vs)
        if vin.position is not None and vin.heartbeat_age_s <= self.settings.link_timeout_s:
            # Who has the vehicle, before the bring-up may ask anything (service/authority.py:
            # idempotent, service.tick applies it again)
            self.state = service.observe(self.state, vin)
        self.state = self.bring_up.step(mav, vs, vin, self.state, self._streaming_since_m, now_m)
        vin = self.bring_up.climb_input(vs, vin)
        self.last_input = vin
        previous = self.state.state
        arrived = self.route_thread.take()
        if arrived is not None:
            self.state = service.route_arrived(self.state, arrived)
        decision, self.state = service.tick(
            vin,
            snapshot.obstacles,
            snapshot.hold_reason if snapshot.held else None,
            self.state,
            self.settings,
            now_m,
        )
        asked = self.state.route_request
        if asked is not None and asked is not self._route_submitted:
            self.route_thread.submit(asked)
            self._route_submitted = asked
        # The fleet term after the static world's decision (DESIGN.md, "The fleet term").
        decision = service.give_way(
            decision,
            vin,
            snapshot.vehicles,
            snapshot.obstacles,
            self.settings,
            self._fleet_params(),
            now_w,
        )
        if decision.setpoint is not None:
            # ArduCopter moves a position+velocity target on by its velocity until GUID_TIMEOUT
            # (3 s) after the last message (ModeGuided::posvel_control_run feeds it through
            # AC_PosControl::input_pos_vel_accel_xy, which integrates it), so a companion that
            # dies mid-stream would leave the vehicle flying on at the feed-forward speed. A
            # position-only target is held where it is: ArduPilot gets no feed-forward. PX4 drops
            # out of OFFBOARD after COM_OF_LOSS_T without setpoints; it gets the feed-forward with
            # the position it leads to (see service.feed_forward_target).
            target: FloatArray | None = decision.setpoint
            velocity: FloatArray | None = None
            if vs.flavor != "ardupilot" and vin.position is not None:
                target = service.feed_forward_target(
                    decision, vin.position, 1.0 / self.config.control.rate_hz
                )
                velocity = decision.velocity
            assert target is not None
            mav.send_position_target(target, velocity, decision.yaw_rad)
            self.counters.setpoints_sent += 1
            if self._streaming_since_m is None:
                self._streaming_since_m = now_m
        else:
            self._streaming_since_m = None
        self.bring_up.after_tick(self.state, decision.state)
        has_goal = self.state.index < len(self.state.waypoints) and not self.state.cancelled
        ended = self.state.ended if not self.state.waypoints else None
        self.mission.step(mav, vs, vin, self.settings, not has_goal, decision.state, ended, now_m)
        self.last_decision = decision
        self.counters.ticks += 1
        if decision.state != previous:
            self._announce(previous, decision)
        if now_m - self._last_heartbeat_m >= HEARTBEAT_PERIOD_S:
            mav.send_heartbeat()
            self._last_heartbeat_m = now_m
        if self.proximity.send(mav, vs, self.settings.position_timeout_s, now_m, now_w):
            self.counters.obstacle_distance_sent += 1
        status = self._publish(vs, vin, decision, snapshot, now_m, now_w)
        if self.recorder is not None:
            # the recorder's one hook: references handed over, encoded on its own thread
            self.recorder.tick(now_w, vs, decision, previous, snapshot, self.state, status)
        self._kick_watchdog(now_m)
        self._update_screen(decision)
        if self._on_tick is not None:
            self._on_tick(self, decision)

    def _fleet_params(self) -> FleetParams:
        """The fleet term's parameters, built again only when the settings change (a mission's
        speed, the autopilot's flavour)."""
        cached = self._fleet_cache
        if cached is None or cached[0] is not self.settings:
            params = service.fleet_params(
                self.config.vehicle.id,
                self.settings,
                self.config.fleet,
                1.0 / self.config.control.rate_hz,
                self.config.feeds.default_ttl_s,
            )
            cached = self._fleet_cache = (self.settings, params)
        return cached[1]

    def _update_screen(self, decision: Decision) -> None:
        """Where the vehicle was at this tick and the nearest obstacle of the picture it planned
        on there: what `_urgent` measures arriving reports against until the next tick."""
        here = None if self.last_input is None else self.last_input.position
        if here is None:
            self._screen = None
            return
        key = tuple(here.tolist())
        if self._snapshot is not None and math.isfinite(decision.nearest_obstacle_m):
            # service.tick measured it at this position in this picture (inf: not measured, or
            # nothing there, which _nearest_at answers at no cost): not measured twice a tick
            self._nearest_cache = (self._snapshot.obstacles, key, decision.nearest_obstacle_m)
        self._screen = (key, self._nearest_at(here))

    def _urgent(self, encoding: str, payload: bytes) -> bool:
        """On Zenoh's threads, for a small report as it arrives: False when it surely brings no
        obstacle closer than the last tick's nearest (`nearest_bound` of it, through the
        `BoundCache`, is no nearer), so it can wait for the next tick without waking the loop;
        True otherwise (the loop then judges it exactly, in `_ingest`). Reads only `_screen`,
        which the loop replaces whole."""
        screen = self._screen
        if screen is None or encoding.split(";", 1)[0].strip().lower() not in JSON_ENCODINGS:
            return True
        position, nearest = screen
        return self._bounds.nearest(payload, position) < nearest - CLOSER_M

    def _drop_inbound(self, reason: str) -> None:
        dropped = self.counters.inbound_dropped
        dropped[reason] = dropped.get(reason, 0) + 1

    def _ingest(self, judge: bool = False, wake: bool = False) -> bool:
        """Hand what Zenoh delivered to the fusion and the mission. With ``judge``: True when a
        report brought an obstacle closer to the vehicle than the nearest
        of the picture the last tick planned on (worth an immediate replan). On a ``wake``
        (between ticks) a ROS 2 message that surely brings nothing closer waits for the tick
        (`_ros2_waits`), which decodes the last of each topic.

        Builds no snapshot: each new report is measured from its own primitives, at the vehicle's
        position of the last tick, against that picture's nearest at the same position (the
        vehicle moving on is not an obstacle coming closer). A report that only moves or removes
        obstacles waits for the next tick, which builds the snapshot once for every report of
        the period."""
        assert self._zenoh is not None and self._mav is not None
        inbound: Inbound = self._zenoh.drain()
        now_w = self.clock.wall()
        for reason, count in inbound.dropped.items():
            dropped = self.counters.inbound_dropped
            dropped[reason] = dropped.get(reason, 0) + count
        for change in inbound.liveliness:
            name = ("shared/" if change.shared else "") + change.source
            self.fusion.source_alive(name, change.alive, change.at)
            log.log(
                logging.INFO if change.alive else logging.WARNING,
                "feed %s %s",
                name,
                "alive" if change.alive else "lost its liveliness token",
            )
        changed: list[str] = []  # sources whose obstacles changed (a repeat changes none)
        for raw in inbound.reports:
            rejected_before = self.fusion.rejected_reports
            version = self.fusion.version
            topic = None if raw.shared else self._ros2_topics.get(raw.source)
            if topic is not None:
                # one source, one feed: a report under a ROS 2 source's name would replace
                # the topic's returns (and its would replace the report's)
                why = f"is fed by the ROS 2 topic {topic}, not by reports"
                self.fusion.reject(raw.source, ReportError("source", why), now_w)
            else:
                self.fusion.ingest(
                    raw.source, raw.payload, raw.encoding, raw.attachment, now_w, raw.shared
                )
            if self.fusion.version != version:
                changed.append(("shared/" if raw.shared else "") + raw.source)
            if self.fusion.rejected_reports != rejected_before:
                log.warning("rejected report: %s", self.fusion.last_error)
        now_m = self.clock.monotonic()
        for raw_ros2, held in self._ros2_in_turn(inbound.ros2, wake, now_m):
            rejected_before = self.fusion.rejected_reports
            entry = self.config.ros2.topics[raw_ros2.index]
            version = self.fusion.version
            if raw_ros2.camera_info:
                self.fusion.ros2_camera_info(entry, raw_ros2.payload, now_w)
            elif held is not None:
                self._fuse_ros2(entry, raw_ros2, held.report, now_w, now_m)
            else:
                self._ros2_message(entry, raw_ros2, judge, wake, now_w, now_m)
            if self.fusion.version != version:
                changed.append(entry.source)
            if self.fusion.rejected_reports != rejected_before:
                log.warning("rejected ROS 2 message: %s", self.fusion.last_error)
        origin = self._mav.state().global_origin if inbound.states else None
        for raw_state in inbound.states:
            self._other_vehicle(raw_state.vehicle_id, raw_state.payload, now_w, origin)
        for goal in inbound.goals:
            self._goal(goal.payload)
        # Other vehicles' states never replan at once: the fleet term of the next tick takes them
        # (extrapolated by their age), at the rate they come.
        if not judge or not changed or self.last_input is None:
            return False
        # Where the vehicle was at the last tick, the position that picture was planned from:
        # both sides are measured there, and it stays put for the period, so the picture's
        # nearest is computed once a period rather than once a report.
        here = self.last_input.position
        if here is None:
            return False
        new = min(
            [self.fusion.nearest_report(n, here) + self.fusion.resolution_m(n) for n in changed]
            + [math.inf]
        )
        return new < self._nearest_at(here) - CLOSER_M

    def _ros2_in_turn(
        self, fresh: tuple[RawRos2, ...], wake: bool, now_m: float
    ) -> list[tuple[RawRos2, _WaitingRos2 | None]]:
        """The ROS 2 messages to take now, each with its wait if it waited (then it is fused;
        a fresh one is judged): on a wake those just delivered; on a tick those and the ones
        waiting that may bring an obstacle closer or whose topic's rate allows one now
        (`_ros2_due`), a topic's CameraInfo before its data. A waiting message whose topic
        delivered a newer one is superseded (counted, as the link counts its own)."""
        for raw in fresh:
            if not raw.camera_info and self._waiting_ros2.pop(raw.index, None) is not None:
                self._drop_inbound("ros2_superseded")
        taken: list[tuple[RawRos2, _WaitingRos2 | None]] = [(raw, None) for raw in fresh]
        if wake or not self._waiting_ros2:
            return taken
        topics = self.config.ros2.topics
        for index, waiting in list(self._waiting_ros2.items()):
            if waiting.closer or self._ros2_due(topics[index], index, now_m):
                del self._waiting_ros2[index]
                taken.append((waiting.raw, waiting))
        return sorted(taken, key=lambda t: (t[0].index, not t[0].camera_info))

    def _ros2_due(self, entry: Ros2TopicConfig, index: int, now_m: float) -> bool:
        """Whether ``entry``'s ``max_rate_hz`` lets a message of it be fused now: a period of
        that rate since its last, less half a control period (the ticks that fall due are
        whole control periods apart, give or take their jitter)."""
        if entry.max_rate_hz is None:
            return True
        since = now_m - self._ros2_fused_m.get(index, -math.inf)
        return since >= 1.0 / entry.max_rate_hz - 0.5 / self.config.control.rate_hz

    def _ros2_message(
        self,
        entry: Ros2TopicConfig,
        raw: RawRos2,
        judge: bool,
        wake: bool,
        now_w: float,
        now_m: float,
    ) -> None:
        """A ROS 2 message as it comes: fused now, or let wait (`_waiting_ros2`, a newer one
        of its topic replacing it), by whether it may bring an obstacle closer than the last
        tick's picture at the last tick's position (the judge of `_ingest`).

        It is first looked at (`Fusion.ros2_reach`: a LaserScan's nearest range or a depth
        image's least depth, less the sensor's distance from that position), which tells
        "not closer" for the price of reading its ranges, but for the ROS2_UNLOOKED messages of
        its topic after a look that could not tell. On a wake such a message waits for
        the next tick (so a 40 Hz scan is decoded once a period, not twice); one that may be
        closer is fused now when this wake judges, else it waits for the next tick. Under its
        topic's ``max_rate_hz`` (`_ros2_due` says not yet), one that the look cannot clear is
        decoded and measured exactly (`Fusion.nearest_ros2`): closer, it is fused now (or on
        the next tick, as above); not, it waits decoded for its topic's turn. A message of a
        topic that is not `Ros2TopicConfig.reach_readable` (a cloud, a Range, a memory), and
        one the look cannot tell (malformed, no pose), is otherwise decoded now, so that an
        error is counted when it comes."""
        held_back = entry.max_rate_hz is not None and not self._ros2_due(entry, raw.index, now_m)
        here = None if self.last_input is None else self.last_input.position
        if not entry.reach_readable or (not wake and not held_back) or here is None:
            self._fuse_ros2(entry, raw, None, now_w, now_m)
            return
        nearest = self._nearest_at(here) - CLOSER_M
        unlooked = self._ros2_unlooked.get(raw.index, 0)
        if unlooked:
            self._ros2_unlooked[raw.index] = unlooked - 1
            reach = -math.inf
        else:
            reach = self.fusion.ros2_reach(entry, raw.payload, now_w, here)
            if reach >= nearest:
                self._waiting_ros2[raw.index] = _WaitingRos2(raw, False)
                return
            self._ros2_unlooked[raw.index] = ROS2_UNLOOKED
        report = None
        if held_back:
            report = self.fusion.ros2_report(entry, raw.payload, now_w)
            if report is None:
                return  # rejected: counted and named
            closer = self.fusion.nearest_ros2(report, here) < nearest
            if not closer:
                self._waiting_ros2[raw.index] = _WaitingRos2(raw, False, report)
                return
        elif reach == -math.inf:
            self._fuse_ros2(entry, raw, None, now_w, now_m)
            return
        if judge or not wake:
            self._fuse_ros2(entry, raw, report, now_w, now_m)
        else:
            self._waiting_ros2[raw.index] = _WaitingRos2(raw, True, report)

    def _fuse_ros2(
        self,
        entry: Ros2TopicConfig,
        raw: RawRos2,
        report: ObstacleReport | None,
        now_w: float,
        now_m: float,
    ) -> None:
        """Make a ROS 2 message its source's report in force (``report``: what it makes,
        decoded already; else decoded here), or reject it (counted)."""
        if report is None:
            accepted = self.fusion.ingest_ros2(entry, raw.payload, now_w)
        else:
            accepted = self.fusion.accept_ros2(entry, report, now_w)
        if accepted:
            self._ros2_fused_m[raw.index] = now_m

    def _nearest_at(self, position: np.ndarray) -> float:
        """The nearest obstacle surface to ``position`` in the picture the last tick planned on
        (inf if none yet), remembered while neither changes."""
        if self._snapshot is None:
            return math.inf
        obstacles = self._snapshot.obstacles
        key = tuple(position.tolist())
        cached = self._nearest_cache
        if cached is not None and cached[0] is obstacles and cached[1] == key:
            return cached[2]
        nearest = float(obstacles.distance(position))
        self._nearest_cache = (obstacles, key, nearest)
        return nearest

    def _watch_vehicle(self, mav: MavlinkLink, vs: VehicleState, now_m: float) -> None:
        """Say once when no vehicle has been heard NO_VEHICLE_WARNING_S after start (and why,
        as far as the link can tell), and when one is; ask for the telemetry once its flavour
        is known, since which messages an autopilot streams depends on it."""
        if vs.flavor is not None and self._rates_flavor != vs.flavor:
            self._rates_flavor = vs.flavor
            rates = dict(TELEMETRY_RATES_HZ)
            if self.config.proximity.from_autopilot:
                rates.update(proximity_rates(vs.flavor))
            mav.request_intervals(rates)
            self._ground_idle = False  # the full rates were just asked
            log.info(
                "vehicle heard: %s, system %d; telemetry asked",
                _FLAVOR_NAMES.get(vs.flavor, vs.flavor),
                self.config.vehicle.target_system,
            )
        waited_s = now_m - self._started_m
        silent = vs.heartbeat_time is None and waited_s >= NO_VEHICLE_WARNING_S
        if silent and not self._no_vehicle_said:
            self._no_vehicle_said = True
            log.warning(
                "%s after %.0f s (README, Troubleshooting: waiting_for_vehicle)",
                mav.no_vehicle_reason(),
                waited_s,
            )

    def _ask_rates(self, mav: MavlinkLink, vs: VehicleState) -> None:
        """GROUND_IDLE_RATES_HZ while disarmed on the ground with no mission, else the full
        TELEMETRY_RATES_HZ; asked on each change (the link asks again after a restart), from
        the moment the vehicle's flavour is known (`_watch_vehicle` asks the first rates)."""
        if self._rates_flavor is None:
            return
        state = self.state
        has_mission = state.index < len(state.waypoints) and not state.cancelled
        idle = not vs.armed and not has_mission and on_ground(vs)
        if idle == self._ground_idle:
            return
        self._ground_idle = idle
        rates = GROUND_IDLE_RATES_HZ if idle else TELEMETRY_RATES_HZ
        mav.request_intervals({msg_id: rates[msg_id] for msg_id in GROUND_IDLE_RATES_HZ})
        log.info("telemetry at the %s rates", "ground-idle" if idle else "full")

    def _record_pose(self, vs: VehicleState, now_m: float, now_w: float) -> None:
        """Feed the fusion's pose history (for body-frame reports) with each new position."""
        if vs.position_ned is None or vs.position_time is None:
            return
        if vs.position_time == self._last_pose_time:
            return
        self._last_pose_time = vs.position_time
        measured_w = now_w - (now_m - vs.position_time)
        yaw = vs.yaw_rad if vs.yaw_rad is not None else 0.0
        # roll and pitch place a tilted sensor's ROS 2 returns (level until ATTITUDE is heard)
        roll = vs.roll_rad if vs.roll_rad is not None else 0.0
        pitch = vs.pitch_rad if vs.pitch_rad is not None else 0.0
        self.fusion.record_pose(measured_w, np.asarray(vs.position_ned), yaw, roll, pitch)

    def _other_vehicle(
        self,
        vid: str,
        payload: bytes,
        now_w: float,
        origin: tuple[float, float, float] | None = None,
    ) -> None:
        """Another vehicle's state into the fusion; a vehicle that ``fleet.members`` does not
        list is ignored and counted (before decoding: its bytes are not ours to judge).
        ``origin``: our autopilot's GPS_GLOBAL_ORIGIN, read once per drain (None: the
        message's local position is taken)."""
        members = self.config.fleet.members
        if members and vid not in members:
            self.counters.ignored_states += 1
            if self.counters.last_ignored_vehicle != vid:
                log.warning("state of %s ignored: not a fleet member (fleet.members)", vid)
            self.counters.last_ignored_vehicle = vid
            return
        try:
            msg = decode_state(payload)
        except ReportError as exc:
            self.fusion.reject(f"state/{vid}", exc, now_w)
            return
        if msg.global_position is not None and origin is not None:
            position = np.asarray(global_to_ned(origin, msg.global_position))
        else:
            position = np.asarray(msg.position, dtype=np.float64)
        self.fusion.other_vehicle(
            vid, position, msg.stamp, np.asarray(msg.velocity, dtype=np.float64)
        )

    # --- goals --------------------------------------------------------------------------------

    def _load_mission(self) -> None:
        mission = self.config.mission
        points = mission.waypoints or ((mission.goal,) if mission.goal is not None else ())
        if points:
            points_ned = tuple(np.asarray(p, dtype=np.float64) for p in points)
            # flown only if the first look finds the vehicle on the ground
            self._set_waypoints(points_ned, "config", at_start=True)

    def _goal(self, payload: bytes) -> None:
        assert self._mav is not None
        try:
            command = decode_goal(payload, self.config.feeds.max_coordinate_m)
        except ReportError as exc:
            self._refuse_goal(f"goal: {exc}")
            return
        if command.kind == "mission":
            if not self.mission.enabled:
                self._refuse_goal("goal: mission: the stored mission is flown only with "
                                  "mission.source: autopilot")  # fmt: skip
                return
            self.mission.start(self._mav, "goal command")
            return
        self.mission.cancel()  # the operator's own goal or cancel replaces the mission
        self._mission_speed(None)
        if command.kind == "cancel":
            self._cancel_goal()
            log.info("goal cancelled by the operator")
            return
        if command.kind in ("global", "waypoints_global"):
            points = self._global_goal(command.kind, command.waypoints)
            if points is not None:
                self._set_waypoints(points, "zenoh")
            return
        self._set_waypoints(
            tuple(np.asarray(p, dtype=np.float64) for p in command.waypoints), "zenoh"
        )

    def _global_goal(
        self, key: str, geodetic: tuple[tuple[float, ...], ...]
    ) -> tuple[np.ndarray, ...] | None:
        """Global goals (lat, lon, altitude above home) in the local NED frame, placed about
        the autopilot's EKF origin as mission items are; refused before the origin and home
        are known, or beyond feeds.max_coordinate_m from home."""
        assert self._mav is not None
        vs = self._mav.state()
        origin, home = vs.global_origin, vs.home
        if origin is None or home is None:
            self._refuse_goal(f"goal: {key}: the autopilot's origin and home are not known yet "
                              "(GPS_GLOBAL_ORIGIN, HOME_POSITION): refused")  # fmt: skip
            return None
        home_ned = global_point(origin, home, home[0], home[1], 0.0, relative=True)
        limit = self.config.feeds.max_coordinate_m
        points = []
        for i, (lat, lon, alt) in enumerate(geodetic):
            where = key if key == "global" else f"{key}[{i}]"
            point = global_point(origin, home, lat, lon, alt, relative=True)
            far = math.dist(point[:2], home_ned[:2])
            if far > limit:
                self._refuse_goal(f"goal: {where}: {far:.0f} m from home "
                                  f"(> feeds.max_coordinate_m {limit:g}): refused")  # fmt: skip
                return None
            points.append(np.asarray(point, dtype=np.float64))
        return tuple(points)

    def _cancel_goal(self) -> None:
        self.state = service.cancel(self.state)

    def _end_mission(self, why: str) -> None:
        """The autopilot's mission handed to the autopilot's own LAND (daemon/mission.py)."""
        self.state = service.end_mission(self.state, why, to_autopilot=True)

    def _mission_speed(self, speed_m_s: float | None) -> None:
        """A mission's DO_CHANGE_SPEED: the leg's speed limit (None: the configured one)."""
        limit = self.config.control.max_speed_m_s if speed_m_s is None else speed_m_s
        if limit != self.settings.max_speed_m_s:
            self.settings = replace(self.settings, max_speed_m_s=limit)
            log.info("speed limit %.1f m/s", limit)

    def _mission_takeoff_altitude(self, altitude_m: float) -> None:
        self.bring_up.takeoff_altitude_m = altitude_m

    def _set_waypoints(
        self,
        waypoints: tuple[np.ndarray, ...],
        origin: str,
        at_start: bool = False,
        announce: bool = True,
    ) -> str | None:
        """The one goal acceptance (Zenoh, the config, each leg of the autopilot's mission):
        None when accepted, else the reason (refused, counted and announced if ``announce``)."""
        obstacles = self.fusion.snapshot(self.clock.wall()).obstacles
        # Home: HOME_POSITION once the autopilot has said it, else the local origin (where the
        # EKF started, normally where the vehicle was switched on; README "Goal limits").
        home = None if self._mav is None else self._mav.state().home_ned
        new_state, error = service.set_waypoints(
            self.state,
            waypoints,
            obstacles,
            self.settings.keep_out_m,
            limits=self.settings.goal_limits,
            home=None if home is None else np.asarray(home, dtype=np.float64),
            flat_altitude_m=self.settings.takeoff_altitude_m,
            at_start=at_start,
        )
        if error is not None:
            if announce:
                self._refuse_goal(f"goal from {origin}: {error}")
            return error
        self.state = new_state
        self._goal_origin = origin
        self.bring_up.new_goal()
        log.info("new goal from %s: %s", origin, ", ".join(_fmt(w) for w in waypoints))
        return None

    def _refuse_goal(self, message: str) -> None:
        self.counters.rejected_goals += 1
        self.last_error = message
        log.warning("%s", message)
        if self.recorder is not None:
            self.recorder.rejected(self.clock.wall(), message)
        if self._mav is not None:
            self._mav.statustext(SEVERITY_WARNING, f"APF: {message}")

    # --- outputs ------------------------------------------------------------------------------

    def _announce(self, previous: str, decision: Decision) -> None:
        """A state change goes to the log, the ground station and systemd's STATUS=."""
        text = decision.state + (f": {decision.reason}" if decision.reason else "")
        level = (
            logging.WARNING if decision.state in ("holding", "failsafe", "paused") else logging.INFO
        )
        log.log(level, "state %s -> %s", previous, text)
        self.notifier.status(text)
        if self._mav is not None and decision.state != "failsafe":
            severity = SEVERITY_WARNING if level == logging.WARNING else SEVERITY_INFO
            line = f"APF {text}"
            if len(line.encode()) > STATUSTEXT_BYTES and decision.reason:
                # the reason whole rather than cut ("APF: pilot took over: mode AUTO.LOITER")
                line = f"APF: {decision.reason}"
            self._mav.statustext(severity, line)

    def _publish(
        self,
        vs: VehicleState,
        vin: VehicleInput,
        decision: Decision,
        snapshot: Snapshot,
        now_m: float,
        now_w: float,
    ) -> dict[str, Any] | None:
        """The state at every tick, the status at its rate (returned when built, else None)."""
        assert self._zenoh is not None
        fresh = vin.position is not None and vin.position_age_s <= self.settings.position_timeout_s
        # at fleet.state_rate_hz (a tick's jitter early is on time: the control rate divides it)
        state_due = now_m - self._last_state_m >= 0.9 / self.config.fleet.state_rate_hz
        if fresh and state_due:
            self._last_state_m = now_m
            assert vin.position is not None
            velocity = vin.velocity if vin.velocity is not None else np.zeros(3)
            origin = vs.global_origin
            global_position = None
            if origin is not None:
                position = (float(vin.position[0]), float(vin.position[1]), float(vin.position[2]))
                global_position = ned_to_global(origin, position)
            self._zenoh.publish_state(encode_state(vin.position, velocity, global_position, now_w))
        if now_m - self._last_status_m >= 1.0 / self.config.status.rate_hz:
            self._last_status_m = now_m
            message = self.status(vs, decision, snapshot, now_w)
            self._zenoh.publish_status(encode_status(message))
            return message
        return None

    def status(
        self, vs: VehicleState, decision: Decision, snapshot: Snapshot, now_w: float
    ) -> dict[str, Any]:
        """The status message of CONTRACT section 4 (plus a few more keys)."""
        # The most recent error, ours or the fusion's (a report rejected since ours was set).
        last_error = self.last_error
        error_at = self._last_error_at_w
        if snapshot.rejected_reports > self._rejected_seen:
            # a report was rejected since the last status: its error is at most a status old
            self._rejected_seen = snapshot.rejected_reports
            self._fusion_error_at_w = now_w
        if snapshot.last_error is not None and (
            last_error is None or snapshot.rejected_reports > self._rejected_at_error
        ):
            last_error = snapshot.last_error
            error_at = self._fusion_error_at_w
        age = None if last_error is None or error_at is None else max(0.0, now_w - error_at)
        message = status_message(
            last_error_age_s=age,
            vehicle_id=self.config.vehicle.id,
            vs=vs,
            decision=decision,
            state=self.state,
            snapshot=snapshot,
            last_error=last_error,
            counters=self.counters,
            uptime_s=self.clock.monotonic() - self._started_m,
            now_w=now_w,
            now_m=self.clock.monotonic(),
        )
        mission = self.mission.status()
        if mission is None and service.has_mission(self.state) and self.state.waypoints:
            # the config's or Zenoh's waypoints: the item flown to (0-based) of how many
            source = "zenoh" if self._goal_origin == "zenoh" else "config"
            count = len(self.state.waypoints)
            mission = {"source": source, "item": min(self.state.index, count - 1), "count": count}
        if mission is not None:
            message["mission"] = mission
        if self.recorder is not None:
            message["recorder"] = self.recorder.status()
        return message

    def _kick_watchdog(self, now_m: float) -> None:
        """WATCHDOG=1 from the control loop only, so a stuck loop is restarted by systemd."""
        interval = self.notifier.watchdog_interval_s()
        if interval is None:
            return
        if now_m - self._last_watchdog_m >= interval / 4.0:
            self.notifier.watchdog()
            self._last_watchdog_m = now_m


def _fmt(point: Any) -> str:
    return "[" + ", ".join(f"{float(v):.2f}" for v in point) + "]"
