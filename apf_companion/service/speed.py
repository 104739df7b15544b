"""Speed limits: the speed the vehicle can still stop from before the keep-out (after the
autopilot's reaction time), towards the obstacles it approaches, and the feed-forward target sent
with a velocity so that the autopilot's position correction does not add speed on top.

Imports `settings` and `records` of the service package; never the tick, navigation or holds.
"""

from __future__ import annotations

import math

import numpy as np

from apf_companion.geometry import FloatArray, Nearest, ObstacleSet
from apf_companion.service.records import Decision
from apf_companion.service.settings import ServiceSettings


def feed_forward_target(
    decision: Decision, position: FloatArray, period_s: float
) -> FloatArray | None:
    """The position to send with ``decision``'s velocity feed-forward (PX4's position+velocity
    setpoint): where that velocity takes the vehicle in one control period, never past the
    carrot. PX4's position controller flies the feed-forward plus a P correction towards the
    position (vel_sp = vel_ff + MPC_XY_P * (pos_sp - pos)): a carrot metres ahead would add its
    whole correction on top of the speed the service limited, and the vehicle would close on
    an obstacle faster than it can stop. A hold (no velocity) is sent as it is."""
    if decision.setpoint is None or decision.velocity is None:
        return decision.setpoint
    speed = float(np.linalg.norm(decision.velocity))
    offset = decision.setpoint - position
    distance_m = float(np.linalg.norm(offset))
    if speed * period_s >= distance_m:
        return decision.setpoint
    return position + decision.velocity * period_s


def stoppable_speed(room_m: float, accel_m_s2: float, reaction_s: float) -> float:
    """The highest speed that stops within ``room_m``, braking at ``accel_m_s2`` after flying on
    for ``reaction_s``: the root of v t + v^2 / 2a = d (v = sqrt(2 a d) when t = 0)."""
    room_m = max(room_m, 0.0)
    if reaction_s <= 0.0:
        return math.sqrt(2.0 * accel_m_s2 * room_m)
    at = accel_m_s2 * reaction_s
    two_ad = 2.0 * accel_m_s2 * room_m
    if two_ad <= 0.0:
        return 0.0
    # The root as 2ad / (sqrt(at^2 + 2ad) + at), not sqrt(at^2 + 2ad) - at: the difference of
    # two near-equal roundings came out below zero where at^2 underflows (reaction times near
    # 1e-160 s, found by hypothesis); this form is never negative and never cancels.
    return two_ad / (math.sqrt(at * at + two_ad) + at)


def speed_limit(clearance_m: float, settings: ServiceSettings) -> float:
    """The speed from which the vehicle can still stop before the keep-out (v t + v^2 / 2a = d,
    t the autopilot's reaction time); ``clearance_m`` is the distance from the vehicle's centre
    to the nearest surface."""
    room_m = clearance_m - settings.keep_out_m
    return min(
        settings.max_speed_m_s,
        stoppable_speed(room_m, settings.max_accel_m_s2, settings.reaction_time_s),
    )


def approached(position: FloatArray, obstacles: ObstacleSet, settings: ServiceSettings) -> Nearest:
    """The obstacles that can limit the speed at ``position``: every one within the keep-out
    plus the braking distance from the top speed (what `approach_speed_limit` reads)."""
    limit = settings.max_speed_m_s
    braking_m = limit * settings.reaction_time_s + limit**2 / (2.0 * settings.max_accel_m_s2)
    return obstacles.query(position, settings.keep_out_m + braking_m)


def approach_speed_limit(near: Nearest, direction: FloatArray, settings: ServiceSettings) -> float:
    """The highest speed along ``direction`` from which the vehicle can still stop before the
    keep-out distance of every obstacle it approaches (v_n t + v_n^2 / 2a = d for the speed
    component v_n towards each one, t the autopilot's reaction time, of the obstacles ``near``,
    from `approached`): it shrinks with the distance to the obstacles ahead, while flying along
    a wall is not slowed by it."""
    a = settings.max_accel_m_s2
    limit = settings.max_speed_m_s
    if near.distances.shape[0] == 0:
        return limit
    closing = -(near.normals @ direction)  # speed fraction towards each obstacle
    approaching = closing > 1e-9
    if not approaching.any():
        return limit
    room_m = np.maximum(near.distances[approaching] - settings.keep_out_m, 0.0)
    at = a * settings.reaction_time_s
    allowed = (np.sqrt(at * at + 2.0 * a * room_m) - at) / closing[approaching]
    return float(min(limit, allowed.min()))
