"""The pilot's authority: who has the vehicle, read from the autopilot's mode, arming and landed
state each tick, and what the service does while the pilot has it (pure).

The rule (CONTRACT section 6, issue 20): the service commands the vehicle only while the
autopilot is in GUIDED (ArduPilot) or OFFBOARD (PX4). Whoever moves it out of that mode in the
air (an RC switch, a ground station, the autopilot's own failsafe) has it: the service stops
commanding at once, keeps its place in the mission (the waypoint index) and is ``paused`` until
it is handed control back (the autopilot in GUIDED / OFFBOARD again: it re-plans from where the
vehicle is then). Landing or a disarm after the vehicle flew ends the mission: nothing re-arms
by itself until a new goal. A mission loaded at start-up (the config's) is flown only if the
vehicle is first seen on the ground: a daemon restarted in the air holds, or waits, until a new
goal.

- `observe(state, vehicle)`: the state with this tick's observation applied. Idempotent (a
  second call with the same input changes nothing), so the daemon calls it before its bring-up
  decides anything and `tick` calls it again;
- `paused_decision(state, vehicle, settings)`: the decision while paused: nothing, or (PX4, which
  takes OFFBOARD only while setpoints stream) the vehicle's own current position, from fresh
  data only.

Imports `settings`, `records`, `hold` and `mission` of the service package; never the tick or
navigation.
"""

from __future__ import annotations

from dataclasses import replace

from apf_companion.service.hold import _nothing, _settled
from apf_companion.service.mission import _new_leg, end_mission
from apf_companion.service.records import Decision, ServiceState, VehicleInput
from apf_companion.service.settings import ServiceSettings

STARTED_IN_THE_AIR = "started in the air: holding until a new goal"


def has_mission(state: ServiceState) -> bool:
    """Waypoints left to fly (or a take-off planned), not cancelled."""
    left = state.index < len(state.waypoints) or state.takeoff_point is not None
    return left and not state.cancelled


def observe(state: ServiceState, vehicle: VehicleInput) -> ServiceState:
    """``state`` after this tick's look at the autopilot's mode, arming and landed state."""
    airborne = vehicle.armed and vehicle.airborne
    ours = vehicle.in_control_mode
    mode = vehicle.mode or "unknown"
    s = state
    if s.await_first_look:
        s = replace(s, await_first_look=False)
        if airborne and has_mission(s):
            # A restart in the air takes no control it was not handed.
            s = end_mission(s, STARTED_IN_THE_AIR)
    if s.flown and not vehicle.armed:
        if has_mission(s):
            s = end_mission(s, f"mission ended: disarmed in mode {mode}")
        s = replace(s, flown=False, handed_to_autopilot=False)  # its LAND is over
    elif s.flown and vehicle.armed and not airborne and not ours and has_mission(s):
        # Landed in the pilot's mode (ArduCopter's LOITER with the throttle at its minimum
        # lands): the mission is over, whatever the autopilot does next.
        s = end_mission(s, f"mission ended: landed in mode {mode}")
    if airborne and not s.flown:
        s = replace(s, flown=True)
    if airborne and not ours:
        if s.paused_mode is None:
            taken = s.in_charge and not s.handed_to_autopilot
            s = replace(s, paused_mode=mode, taken_over=taken, hold_point=None, carrot=None)
        elif s.paused_mode != mode:
            s = replace(s, paused_mode=mode)
    elif s.paused_mode is not None:
        # Handed back (our mode again), or on the ground: re-plan from where the vehicle is. A
        # climb the pilot interrupted is over (the vehicle flies; ArduCopter's take-off sub-mode
        # ended with the mode change): the waypoints come next.
        s = _new_leg(
            replace(s, paused_mode=None, taken_over=False, hold_point=None, takeoff_point=None)
        )
    in_charge = ours and vehicle.armed
    if s.in_charge != in_charge:
        s = replace(s, in_charge=in_charge)
    return s


def paused_reason(state: ServiceState) -> str:
    """``pilot took over: mode LOITER`` after a takeover; else the wait for a hand-over (a
    vehicle flown up by the pilot, a daemon restarted in the air). Short enough for one
    STATUSTEXT (50 bytes) with its ``APF: `` prefix."""
    if state.taken_over:
        return f"pilot took over: mode {state.paused_mode}"
    if state.handed_to_autopilot and state.ended:
        return f"{state.ended}: mode {state.paused_mode}"  # our own LAND, flown by the autopilot
    return f"waiting for hand-over: mode {state.paused_mode}"


def paused_decision(
    state: ServiceState, vehicle: VehicleInput, settings: ServiceSettings
) -> tuple[Decision, ServiceState]:
    """While the pilot has the vehicle: no motion of ours. With ``settings.stream_while_paused``
    (PX4) the vehicle's own position, fresh, as a position-only setpoint, so that OFFBOARD can be
    handed back and starts where the pilot left it; a stale position sends nothing."""
    reason = paused_reason(state)
    goal = state.active_goal  # where the mission goes on from the hand-back (None: not yet)
    fresh = vehicle.position is not None and vehicle.position_age_s <= settings.position_timeout_s
    if not settings.stream_while_paused or not fresh:
        decision, state = _nothing(state, "paused", reason)
        return replace(decision, goal=goal), state
    assert vehicle.position is not None
    here = vehicle.position.copy()
    decision = Decision(
        "paused", reason, here, None, vehicle.yaw_rad, state.last_planner_status, float("inf"), goal
    )
    return decision, _settled(state, "paused", reason)
