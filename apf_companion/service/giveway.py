"""The fleet term of a tick: the APF's decision given way to the other vehicles (pure).

`tick` decides from the static world (the paper's APF walks its carrot round the obstacles);
`give_way` then treats its velocity as the preferred one of `apf_companion.fleet.resolve` and,
when another vehicle conflicts, flies the velocity that the reciprocal rules choose instead
(DESIGN.md, "The fleet term"). Only a navigating decision is touched: a hold stays a hold.

Top of the service package: imports `settings` and `records`; of apf_companion `config`,
`fleet` and `geometry`.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import replace

import numpy as np

from apf_companion.config import FleetConfig
from apf_companion.fleet import FleetParams, Neighbour, resolve
from apf_companion.geometry import FloatArray, ObstacleSet
from apf_companion.service.records import Decision, VehicleInput
from apf_companion.service.settings import ServiceSettings

# How far ahead, in seconds of the new velocity, the position target goes when the planner's
# carrot gives no scale (a preferred velocity near zero): one over the position loops' P gain
# (ArduCopter's PSC_POSXY_P and PX4's MPC_XY_P default to about 1/s), so that the autopilot's
# position controller flies about that velocity towards it.
LEAD_S = 1.0
_SHRINK = (1.0, 0.5, 0.25)  # fractions of the target tried against the static keep-out


def give_way(
    decision: Decision,
    vehicle: VehicleInput,
    others: Sequence[Neighbour],
    obstacles: ObstacleSet,
    settings: ServiceSettings,
    params: FleetParams,
    now: float,
) -> Decision:
    """``decision`` with the fleet's velocity when another vehicle conflicts with it, else
    ``decision`` itself.

    The new position target is where the new velocity leads in the time the planner's carrot
    was ahead at the preferred speed (so the autopilot's position loop flies about the new
    speed, as it flew the old), with its feed-forward the new velocity. The target keeps the
    static keep-out on the straight line to it and stays in the geofence (shortened, or the
    vehicle stops where it is); the reason names the vehicles given way to."""
    if (
        decision.state != "navigating"
        or decision.velocity is None
        or decision.setpoint is None
        or vehicle.position is None
        or not others
    ):
        return decision
    position = vehicle.position
    own = vehicle.velocity if vehicle.velocity is not None else np.zeros_like(position)
    result = resolve(position, own, decision.velocity, others, now, params)
    if not result.changed:
        return decision
    preferred_speed = float(np.linalg.norm(decision.velocity))
    lead_s = LEAD_S
    if preferred_speed > 1e-3:
        lead_s = min(float(np.linalg.norm(decision.setpoint - position)) / preferred_speed, 2.0)
    velocity: FloatArray = result.velocity
    line_m = settings.line_clearance_from(decision.nearest_obstacle_m)
    setpoint = _safe_target(position, velocity * lead_s, obstacles, settings, line_m)
    if setpoint is None:
        setpoint, velocity = position.copy(), np.zeros_like(velocity)
    reason = "giving way to " + ", ".join(result.conflicts)
    if result.stalled:
        reason += " (side-step)"
    return replace(decision, setpoint=setpoint, velocity=velocity, reason=reason)


def _safe_target(
    position: FloatArray,
    offset: FloatArray,
    obstacles: ObstacleSet,
    settings: ServiceSettings,
    line_m: float,
) -> FloatArray | None:
    """The longest of ``_SHRINK`` of ``offset`` whose target the straight line reaches keeping
    ``line_m`` from the static obstacles (the carrot's line rule: the keep-out, plus PX4's
    turn allowance), inside the geofence; None if none."""
    for fraction in _SHRINK:
        target = position + offset * fraction
        if not obstacles.segment_clear(position, target, line_m):
            continue
        if settings.geofence is not None and settings.geofence.violation(target) is not None:
            continue
        return target
    return None


def fleet_params(
    vid: str, settings: ServiceSettings, fleet: FleetConfig, period_s: float, max_age_s: float
) -> FleetParams:
    """Our `FleetParams`: radius, margin and speed limit of the settings, the ``fleet`` keys,
    the control period and how long a state message is extrapolated (its ttl)."""
    return FleetParams(
        vid=vid,
        radius_m=settings.robot_radius_m,
        margin_m=settings.safety_margin_m,
        max_speed_m_s=settings.max_speed_m_s,
        horizon_s=fleet.horizon_s,
        period_s=period_s,
        max_age_s=max_age_s,
        keep_right_rad=math.radians(fleet.keep_right_deg),
    )
