"""The operator's mission from the autopilot (``mission.source: autopilot``): downloaded each time
a mission starts, turned into legs (`service.plan`), and flown one leg at a time through the
daemon's own goal acceptance, so that every leg is checked as a goal from Zenoh is; the
autopilot's current item kept in step, each item reached a STATUSTEXT, landing by the autopilot.

A mission starts (a) at once with ``vehicle.auto_arm`` (the take-off first, as for any goal),
(b) when the operator hands control over by switching the autopilot to GUIDED / OFFBOARD while
the service is idle, (c) on ``{"mission": "start"}`` on the goal key. A download that fails, or
a mission that cannot be flown, is refused whole (last_error, a STATUSTEXT): the vehicle holds.

Owns the mission's progress; acts only through the MAVLink link it is handed (download, current
item, NAV_LAND, STATUSTEXT) and the :class:`Goals` the daemon gives it. Must not import zenoh or
systemd, nor the loop (`daemon.core`).
"""

from __future__ import annotations

import logging
import math
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any, Literal

import numpy as np

from apf_companion.config import Config
from apf_companion.daemon.inputs import control_mode_of, on_ground
from apf_companion.links.mavlink import CommandHandle, MavlinkLink, MissionDownload, VehicleState
from apf_companion.service import ServiceSettings, VehicleInput
from apf_companion.service.plan import (
    Leg,
    MissionError,
    MissionItemIn,
    MissionPlan,
    global_point,
    plan_from_items,
)

log = logging.getLogger("apf_companion.daemon")

SEVERITY_WARNING = 4  # MAV_SEVERITY_WARNING
SEVERITY_INFO = 6  # MAV_SEVERITY_INFO
MSG_GPS_GLOBAL_ORIGIN = 49
MSG_HOME_POSITION = 242
# after the download, the origin, home and a position are waited for this long (an autopilot
# sends its position only once its estimate is ready)
ORIGIN_WAIT_S = 30.0
ORIGIN_ASK_S = 2.0  # and asked for (MAV_CMD_REQUEST_MESSAGE) this often

Phase = Literal["idle", "downloading", "origin", "flying", "holding", "landing"]


@dataclass(frozen=True)
class Goals:
    """What the mission may do to the daemon's goal: ``set`` a leg's point through the goal
    acceptance (the refusal's message, or None when accepted), ``cancel`` (hold where the
    vehicle can stop), ``end`` (the mission over, saying why: the autopilot lands it),
    ``speed`` (the leg's limit, None: the configured one), ``refuse`` (a refused mission:
    counted, last_error, STATUSTEXT) and ``takeoff_altitude`` (the bring-up's climb, m above
    home)."""

    set: Callable[[tuple[np.ndarray, ...], str], str | None]
    cancel: Callable[[], None]
    end: Callable[[str], None]
    speed: Callable[[float | None], None]
    refuse: Callable[[str], None]
    takeoff_altitude: Callable[[float], None]


class AutopilotMission:
    """The autopilot's mission for one daemon: ``start`` it, ``step`` it once a tick."""

    def __init__(self, config: Config, goals: Goals) -> None:
        self.config = config
        self.enabled = config.mission.source == "autopilot"
        self._goals = goals
        self.phase: Phase = "idle"
        self._download: MissionDownload | None = None
        self._plan: MissionPlan | None = None
        self._items: tuple[MissionItemIn, ...] = ()
        self._leg = 0
        self._goal: np.ndarray | None = None
        self._hold_until: float | None = None
        self._origin_since = 0.0
        self._origin_asked = -math.inf
        self._current: CommandHandle | None = None  # DO_SET_MISSION_CURRENT in flight
        self._current_seq = -1
        self._auto_start = self.enabled and config.vehicle.auto_arm
        self._last_mode: str | None = None
        self._home_z = 0.0  # home's NED z about the origin (take-off altitudes count from it)
        self.why = ""

    @property
    def active(self) -> bool:
        return self.phase != "idle"

    def status(self) -> dict[str, Any] | None:
        """``{"source", "item", "count"}`` while a mission is in force (CONTRACT section 4)."""
        if self.phase in ("idle", "downloading", "origin") or self._plan is None:
            return None
        leg = self._plan.legs[min(self._leg, len(self._plan.legs) - 1)]
        return {"source": "autopilot", "item": leg.seq, "count": self._plan.count}

    def start(self, mav: MavlinkLink, why: str) -> None:
        """Download the autopilot's mission now (a mission in force is replaced)."""
        self.why = why
        self.phase = "downloading"
        self._plan = None
        self._download = mav.download_mission()
        log.info("mission start (%s): downloading the autopilot's mission", why)

    def cancel(self) -> None:
        """The operator's own goal or cancel ends the mission."""
        if self.phase != "idle":
            log.info("the autopilot's mission ended: replaced by the operator's command")
        self.phase = "idle"
        self._plan = None
        self._download = None

    def step(
        self,
        mav: MavlinkLink,
        vs: VehicleState,
        vin: VehicleInput,
        settings: ServiceSettings,
        idle: bool,
        decision_state: str,
        ended: str | None,
        now_m: float,
    ) -> None:
        """One tick: the triggers, the download, the legs. ``idle``: the service has no goal;
        ``decision_state``: the service's last decision; ``ended``: why the service ended the
        mission (landed or disarmed after flying: service/authority.py), None while it goes on.
        While ``paused`` (the pilot has the vehicle) no leg is judged or begun, and nothing is
        asked of the autopilot; a hand-back flies on with the same leg."""
        if not self.enabled:
            return
        reached = decision_state == "reached"
        mode, control = vs.mode, control_mode_of(vs)
        handed_over = (
            control is not None
            and mode == control
            and self._last_mode is not None
            and self._last_mode != control
        )
        self._last_mode = mode
        if self._auto_start and vs.link_ok and self.phase == "idle":
            self._auto_start = False
            self.start(mav, "auto_arm")
        elif handed_over and idle and self.phase == "idle" and vs.armed and not on_ground(vs):
            self.start(mav, f"handed over: mode {mode}")
        self._check_current(mav)
        if self.phase in ("flying", "holding") and ended is not None:
            log.info("the autopilot's mission ended: %s", ended)
            self.phase = "idle"
            self._plan = None
            return
        if decision_state == "paused" and self.phase in ("flying", "holding"):
            return
        if self.phase == "downloading":
            self._downloaded(mav, vs, now_m)
        if self.phase == "origin":
            self._planned(mav, vs, vin, settings, now_m)
        elif self.phase in ("flying", "holding"):
            self._fly(mav, vs, vin, settings, reached, now_m)
        elif self.phase == "landing" and (not vs.armed or on_ground(vs)):
            self._say(mav, SEVERITY_INFO, "mission complete: landed")
            self.phase = "idle"

    # --- the download and the plan ------------------------------------------------------------

    def _downloaded(self, mav: MavlinkLink, vs: VehicleState, now_m: float) -> None:
        download = self._download
        if download is None or not download.done:
            return
        if download.error is not None or download.items is None:
            self._refuse(mav, download.error or "mission download failed")
            return
        self._items = tuple(
            MissionItemIn(
                i.seq, i.frame, i.command, i.param1, i.param2, i.param3, i.param4, i.x, i.y, i.z
            )
            for i in download.items
        )
        self.phase = "origin"
        self._origin_since = now_m
        log.info("mission downloaded: %d items", len(self._items))

    def _planned(
        self,
        mav: MavlinkLink,
        vs: VehicleState,
        vin: VehicleInput,
        settings: ServiceSettings,
        now_m: float,
    ) -> None:
        origin, home = vs.global_origin, vs.home
        fresh = vin.position is not None and vin.position_age_s <= settings.position_timeout_s
        if origin is None or home is None or not fresh:
            if now_m - self._origin_since > ORIGIN_WAIT_S:
                what = "position" if origin and home else "origin or home position"
                self._refuse(mav, f"the autopilot's {what} is not known after "
                                  f"{ORIGIN_WAIT_S:.0f} s (GPS_GLOBAL_ORIGIN, HOME_POSITION, "
                                  "LOCAL_POSITION_NED)")  # fmt: skip
            elif (origin is None or home is None) and now_m - self._origin_asked >= ORIGIN_ASK_S:
                self._origin_asked = now_m
                mav.request_message(MSG_GPS_GLOBAL_ORIGIN)
                mav.request_message(MSG_HOME_POSITION)
            return
        try:
            plan = plan_from_items(
                self._items,
                origin,
                home,
                skip_home=vs.flavor == "ardupilot",
                max_speed_m_s=self.config.control.max_speed_m_s,
                max_coordinate_m=self.config.feeds.max_coordinate_m,
            )
        except MissionError as exc:
            self._refuse(mav, str(exc))
            return
        for warning in plan.warnings:
            self._say(mav, SEVERITY_WARNING, warning)
        self._plan = plan
        self._home_z = global_point(origin, home, home[0], home[1], 0.0, relative=True)[2]
        log.info("mission of %d legs (%d items) in force", len(plan.legs), plan.count)
        self._begin(mav, vs, vin, 0)

    def _refuse(self, mav: MavlinkLink, why: str) -> None:
        self.phase = "idle"
        self._plan = None
        self._goals.cancel()
        self._goals.refuse(f"mission refused: {why}")

    # --- flying the legs ------------------------------------------------------------------------

    def _begin(self, mav: MavlinkLink, vs: VehicleState, vin: VehicleInput, index: int) -> None:
        assert self._plan is not None
        self._leg = index
        self._hold_until = None
        leg = self._plan.legs[index]
        here = vin.position
        if here is None:
            self._refuse(mav, "no position to start the mission from")
            return
        point = self._point(leg, here)
        if leg.kind == "takeoff":
            self._goals.takeoff_altitude(self._home_z - float(point[2]))
        self._goals.speed(leg.speed_m_s)
        error = self._goals.set((point,), f"mission item {leg.seq}")
        if error is not None:
            self._refuse(mav, f"mission item {leg.seq}: {error}")
            return
        self._goal = point
        self.phase = "flying"
        self._set_current(mav, leg.seq)

    def _point(self, leg: Leg, here: np.ndarray) -> np.ndarray:
        if leg.kind == "takeoff":
            assert leg.altitude_z is not None
            return np.array([here[0], here[1], leg.altitude_z])
        assert leg.position is not None
        x, y, z = leg.position
        if math.isnan(x) or math.isnan(y):
            x, y = float(here[0]), float(here[1])
        if math.isnan(z):  # land and RTL legs fly at the altitude they start at
            z = float(here[2])
        return np.array([x, y, z])

    def _fly(
        self,
        mav: MavlinkLink,
        vs: VehicleState,
        vin: VehicleInput,
        settings: ServiceSettings,
        reached: bool,
        now_m: float,
    ) -> None:
        assert self._plan is not None and self._goal is not None
        leg = self._plan.legs[self._leg]
        here = vin.position
        if here is None:
            return
        if self.phase == "flying":
            radius = leg.acceptance_m if leg.acceptance_m is not None else settings.goal_tolerance_m
            distance = float(np.linalg.norm(here - self._goal))
            if leg.lands:
                # The autopilot lands where the vehicle is when LAND comes: only once it has
                # stopped at the point (the service's `reached`: within the tolerance and slow
                # enough to stop inside it), else it lands where its braking ends (the real
                # PX4 came down 2.4 m past a LAND point it was told of at 1.7 m/s).
                if not reached:
                    return
            elif distance > radius and not (reached and leg.acceptance_m is None):
                return
            self._say(mav, SEVERITY_INFO, f"mission item {leg.seq} reached")
            self.phase = "holding"
            self._hold_until = now_m + leg.hold_s
        if self._hold_until is not None and now_m < self._hold_until:
            return
        if leg.lands:
            self.phase = "landing"
            self._goals.end(f"mission item {leg.seq}: landing")
            mav.land()
            self._say(mav, SEVERITY_INFO, f"mission item {leg.seq}: landing")
            return
        if self._leg + 1 < len(self._plan.legs):
            self._begin(mav, vs, vin, self._leg + 1)
            return
        self._say(mav, SEVERITY_INFO, "mission complete")
        self.phase = "idle"

    def _set_current(self, mav: MavlinkLink, seq: int) -> None:
        """The autopilot's current item follows ours (a ground station shows the progress, and
        a switch to AUTO goes on from there): MAV_CMD_DO_SET_MISSION_CURRENT, or
        MISSION_SET_CURRENT where the command is refused."""
        self._current_seq = seq
        self._current = mav.set_mission_current(seq)

    def _check_current(self, mav: MavlinkLink) -> None:
        handle = self._current
        if handle is None or not handle.done:
            return
        self._current = None
        if not handle.accepted:
            log.info("DO_SET_MISSION_CURRENT refused (%s): MISSION_SET_CURRENT", handle.describe())
            mav.send_mission_set_current(self._current_seq)

    def _say(self, mav: MavlinkLink, severity: int, text: str) -> None:
        log.log(logging.INFO if severity == SEVERITY_INFO else logging.WARNING, "%s", text)
        mav.statustext(severity, f"APF: {text}")
