"""The vehicle bring-up: the control mode, arming and the take-off, only where the config allows
(vehicle.auto_mode, vehicle.auto_arm), one command in flight at a time, and only on the ground
before take-off: in the air the service never changes the autopilot's mode (the pilot's
authority, service/authority.py), and it never arms but for a mission left to fly (a new goal
or a mission start: a landing or a disarm after flying ends the mission).

Owns the commands' outcomes, the retries with a growing wait and the giving up, and ArduCopter's
own climb (followed by EXTENDED_SYS_STATE). It changes the service's state only through the
service's own functions (request_takeoff, bring_up_failed) and sends only through the MAVLink
link it is handed. Must not import zenoh or systemd, nor the loop (`daemon.core`).
"""

from __future__ import annotations

import logging
import math
from collections.abc import Callable
from dataclasses import replace

from apf_companion import service
from apf_companion.config import Config
from apf_companion.daemon.inputs import control_mode_of, on_ground
from apf_companion.links.mavlink import CommandHandle, MavlinkLink, VehicleState
from apf_companion.service import ServiceSettings, ServiceState, VehicleInput

log = logging.getLogger("apf_companion.daemon")

COMMAND_RETRY_S = 2.0  # a refused or unanswered mode/arm command is tried again after this
COMMAND_SETTLE_S = 1.5  # an accepted one shows in the heartbeat (1 Hz) within this
# A bring-up (mode, arming, take-off) that fails this many times (a refusal, a command left
# unanswered, a disarm before the climb is over) is given up: the service holds, saying why.
# The waits between tries double from COMMAND_RETRY_S (2, 4, 8, 16 s: ~30 s in all, longer
# than ArduCopter's pre-arm checks take to pass after its position estimate is first sent).
BRING_UP_ATTEMPTS = 5
# The autopilot's own climb (ArduCopter) is given this long, plus the altitude at 0.5 m/s
# (WPNAV_SPEED_UP is 2.5 m/s by default), before the bring-up is given up.
CLIMB_TIMEOUT_BASE_S = 20.0
CLIMB_TIMEOUT_RATE_M_S = 0.5
MAV_LANDED_STATE_IN_AIR = 2
MAV_LANDED_STATE_TAKEOFF = 3
# PX4 takes OFFBOARD once one setpoint younger than COM_OF_LOSS_T has arrived (offboardCheck.cpp);
# a few streamed first leave room for a lost datagram.
PX4_STREAM_BEFORE_OFFBOARD_S = 0.3
SEVERITY_WARNING = 4  # MAV_SEVERITY_WARNING, for STATUSTEXT


class BringUp:
    """Mode, arming and take-off for one daemon. ``step`` runs once a tick, before the service
    decides; ``on_error`` receives every failure's message (the daemon's last_error)."""

    def __init__(
        self, config: Config, settings: ServiceSettings, on_error: Callable[[str], None]
    ) -> None:
        self.config = config
        self.settings = settings
        self._on_error = on_error
        self._pending: CommandHandle | None = None
        self._pending_what = ""
        self._retry_after_m = -math.inf
        self.takeoff_requested = False  # the climb is planned (the service flies it first)
        self._takeoff_sent = False  # MAV_CMD_NAV_TAKEOFF sent (ArduPilot)
        self._takeoff_accepted_m: float | None = None  # when ArduPilot accepted it
        self._climb_seen = False  # ArduPilot reported MAV_LANDED_STATE_TAKEOFF since then
        self._failures = 0  # since the last successful bring-up or new goal
        self._was_armed = False
        # the climb's altitude, m above the take-off point: the config's, or the NAV_TAKEOFF of
        # the autopilot's mission (daemon.mission)
        self.takeoff_altitude_m = config.mission.takeoff_altitude_m

    def new_goal(self) -> None:
        """A new goal is a new try at bringing the vehicle up."""
        self._failures = 0

    def step(
        self,
        mav: MavlinkLink,
        vs: VehicleState,
        vin: VehicleInput,
        state: ServiceState,
        streaming_since_m: float | None,
        now_m: float,
    ) -> ServiceState:
        """Mode (vehicle.auto_mode), arming and takeoff (vehicle.auto_arm), one command at once;
        the service's state, with the take-off planned or the bring-up given up.

        Each refusal, unanswered command or disarm before the climb is over is reported
        (last_error, the log, a STATUSTEXT, with the autopilot's own last STATUSTEXT) and tried
        again after a growing wait, BRING_UP_ATTEMPTS times at most; then the service holds with
        ``bring-up failed: ...`` until a new goal comes."""
        cfg = self.config.vehicle
        if self._was_armed and not vs.armed:
            # A disarm before the vehicle left the ground is a failed try (tried again); one
            # after it flew has ended the mission (service.observe: no take-off point left).
            in_bring_up = self.takeoff_requested and state.takeoff_point is not None
            # Landed and disarmed: the next flight takes off again.
            self.takeoff_requested = self._takeoff_sent = False
            self._takeoff_accepted_m = None
            self._climb_seen = False
            if in_bring_up:
                state = self._failure(
                    mav, vs, state, "the vehicle disarmed before the climb was over", now_m
                )
        self._was_armed = vs.armed
        done, state = self._check_pending(mav, vs, state, now_m)
        if not done or state.bring_up_failed is not None:
            return state
        state = self._watch_climb(mav, vs, state, now_m)
        mode = control_mode_of(vs)
        flying = state.paused_mode is not None or not on_ground(vs)
        if (
            mode is None
            or not vs.link_ok
            or not service.has_mission(state)
            or flying
            or now_m < self._retry_after_m
        ):
            # Nothing to bring up, or no longer on the ground: from take-off on, the mode is the
            # pilot's to change, and the vehicle is not armed again by us.
            return state
        fresh = vin.position is not None and vin.position_age_s <= self.settings.position_timeout_s
        if cfg.auto_arm and fresh and not self.takeoff_requested and on_ground(vs):
            # The climb comes first, planned before arming: an armed vehicle on the ground never
            # gets a setpoint that would have it climb and travel at once (PX4 in OFFBOARD
            # follows whatever it is given the moment it is armed).
            assert vin.position is not None
            altitude = self.takeoff_altitude_m
            state = service.request_takeoff(state, vin.position, altitude)
            self.takeoff_requested = True
            log.info("take-off to %.1f m planned before the mission", altitude)
        if cfg.auto_mode and vs.mode != mode and not vs.armed:
            # Only before arming: a mode the pilot chose once we armed is the pilot's.
            if not fresh:
                return state  # both refuse GUIDED / OFFBOARD until their position is ready
            if mode == "OFFBOARD" and (
                streaming_since_m is None
                or now_m - streaming_since_m < PX4_STREAM_BEFORE_OFFBOARD_S
            ):
                return state  # PX4 takes OFFBOARD only once our setpoints are streaming
            self._send(mav.set_mode(mode), f"mode {mode}")
            return state
        if not cfg.auto_arm or vs.mode != mode or not fresh:
            return state
        if not vs.armed:
            self._send(mav.arm(True), "arm")
            return state
        if (
            vs.flavor == "ardupilot"
            and self.takeoff_requested
            and not self._takeoff_sent
            and on_ground(vs)
        ):
            # ArduCopter climbs only on MAV_CMD_NAV_TAKEOFF; PX4 climbs in OFFBOARD on the
            # setpoint above it that the service streams.
            altitude = self.takeoff_altitude_m
            self._takeoff_sent = True
            self._send(mav.takeoff(altitude), f"takeoff to {altitude} m")
        return state

    def climb_input(self, vs: VehicleState, vin: VehicleInput) -> VehicleInput:
        """ArduCopter flies the take-off itself from the moment the climb is planned: the
        service must stream nothing until it is over (see service.tick), which ArduCopter
        reports by EXTENDED_SYS_STATE leaving MAV_LANDED_STATE_TAKEOFF for IN_AIR
        (GCS_MAVLINK_Copter::landed_state: TAKEOFF while ModeGuided::is_taking_off)."""
        if vs.flavor != "ardupilot" or not self.takeoff_requested:
            return vin
        done = self._climb_seen and vs.landed_state == MAV_LANDED_STATE_IN_AIR
        return replace(vin, autopilot_climbs=True, climb_done=done)

    def after_tick(self, state: ServiceState, decision_state: str) -> None:
        """The climb is over once the service has left it for the mission (with a vehicle to
        fly): failures count from zero again."""
        if (
            not self.takeoff_requested
            or state.takeoff_point is not None
            or decision_state in ("failsafe", "waiting_for_vehicle", "waiting_for_position")
        ):
            return
        self._takeoff_accepted_m = None
        self._climb_seen = False
        if self._failures:
            log.info("bring-up succeeded after %d failed tries", self._failures)
        self._failures = 0

    def _watch_climb(
        self, mav: MavlinkLink, vs: VehicleState, state: ServiceState, now_m: float
    ) -> ServiceState:
        """Follow ArduCopter's climb after NAV_TAKEOFF was accepted; give up past its timeout."""
        if self._takeoff_accepted_m is None or state.takeoff_point is None:
            return state
        if vs.landed_state == MAV_LANDED_STATE_TAKEOFF:
            self._climb_seen = True
        altitude_m = self.takeoff_altitude_m
        limit_s = CLIMB_TIMEOUT_BASE_S + altitude_m / CLIMB_TIMEOUT_RATE_M_S
        if now_m - self._takeoff_accepted_m > limit_s:
            why = f"the climb to {altitude_m:.1f} m took longer than {limit_s:.0f} s"
            return self._give_up(mav, vs, state, why)
        return state

    def _failure(
        self, mav: MavlinkLink, vs: VehicleState, state: ServiceState, what: str, now_m: float
    ) -> ServiceState:
        """One failed try: report it; try again after a growing wait, or give up."""
        self._failures += 1
        if self._failures >= BRING_UP_ATTEMPTS:
            return self._give_up(mav, vs, state, f"{what}; gave up after {self._failures} tries")
        wait_s = COMMAND_RETRY_S * 2.0 ** (self._failures - 1)
        self._retry_after_m = now_m + wait_s
        self._report(mav, vs, f"{what}; try {self._failures + 1} in {wait_s:.0f} s")
        return state

    def _give_up(
        self, mav: MavlinkLink, vs: VehicleState, state: ServiceState, why: str
    ) -> ServiceState:
        message = self._report(mav, vs, why)
        self.takeoff_requested = self._takeoff_sent = False
        self._takeoff_accepted_m = None
        self._climb_seen = False
        return service.bring_up_failed(state, message)

    def _report(self, mav: MavlinkLink, vs: VehicleState, what: str) -> str:
        """``what`` with the autopilot's last STATUSTEXT, to last_error, the log and the GCS."""
        text = vs.last_statustext
        message = what if not text else f"{what} (autopilot: {text!r})"
        self._on_error(message)
        log.warning("bring-up: %s", message)
        mav.statustext(SEVERITY_WARNING, f"APF: {what}")
        return message

    def _send(self, handle: CommandHandle, what: str) -> None:
        self._pending, self._pending_what = handle, what
        log.info("asking the autopilot: %s", what)

    def _check_pending(
        self, mav: MavlinkLink, vs: VehicleState, state: ServiceState, now_m: float
    ) -> tuple[bool, ServiceState]:
        """True when no command is in flight (the last one's outcome reported)."""
        handle = self._pending
        if handle is None:
            return True, state
        if not handle.done:
            return False, state
        self._pending = None
        if handle.accepted:
            log.info("autopilot accepted: %s", self._pending_what)
            # Its effect shows in the next heartbeats: do not ask again before they can arrive.
            self._retry_after_m = now_m + COMMAND_SETTLE_S
            if self._pending_what.startswith("takeoff"):
                self._takeoff_accepted_m = now_m
                self._climb_seen = False
            return True, state
        if self._pending_what.startswith("takeoff"):
            self._takeoff_sent = False  # asked again after the retry delay
        what = f"autopilot refused {self._pending_what}: {handle.describe()}"
        return True, self._failure(mav, vs, state, what, now_m)
