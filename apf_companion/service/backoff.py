"""The back-away: straight out of the safety margin (or to a given clearance), never closer to any
surface than the vehicle is now, else a hold.

Imports `settings`, `records` and `hold` of the service package; never the tick or navigation,
which call it.
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np

from apf_companion.geometry import FloatArray, ObstacleSet
from apf_companion.service.hold import _hold
from apf_companion.service.records import Decision, ServiceState, State
from apf_companion.service.settings import ServiceSettings


def _back_away(
    state: ServiceState,
    position: FloatArray,
    obstacles: ObstacleSet,
    nearest_m: float,
    goal: FloatArray | None,
    settings: ServiceSettings,
    name: State = "navigating",
    clear_to_m: float | None = None,
) -> tuple[Decision, ServiceState]:
    """An obstacle is inside the safety margin: move straight away from it before anything else
    (``name``: the state shown meanwhile, navigating with a goal, holding without one).
    ``clear_to_m``: the distance from the vehicle's centre to reach (default the keep-out)."""
    keep_out_m = settings.keep_out_m if clear_to_m is None else clear_to_m

    def hold(reason: str) -> tuple[Decision, ServiceState]:
        return _hold(state, "holding", reason, nearest_m, goal, settings, (position, None, None))

    near = obstacles.query(position, keep_out_m)
    if near.distances.shape[0] == 0:
        return hold("obstacle inside the safety margin")
    # Sum of the normals of everything inside the margin, weighted by how deep it is.
    depth = keep_out_m - near.distances
    away = (near.normals * depth[:, None]).sum(axis=0)
    norm = float(np.linalg.norm(away))
    if norm == 0.0:
        return hold("obstacle inside the safety margin, no way out")
    away = away / norm
    needed_m = keep_out_m - nearest_m + 0.1 * settings.safety_margin_m
    # Away from one obstacle may be towards another (a pinch between two): the move never comes
    # closer to any surface than the vehicle is now; a shorter one, else a hold.
    for fraction in (1.0, 0.5, 0.25):
        target = position + away * (needed_m * fraction)
        if obstacles.segment_clearance(position, target) >= nearest_m - 1e-9:
            break
    else:
        return hold("obstacle inside the safety margin, no way out")
    reason = f"backing away: obstacle {nearest_m:.2f} m from the vehicle centre"
    speed = min(settings.max_speed_m_s, 0.5)
    decision = Decision(
        name,
        reason,
        target,
        away * speed,
        state.hold_yaw_rad,
        "backing_away",
        nearest_m,
        goal,
    )
    return decision, replace(state, hold_point=None, state=name, reason=reason, carrot=None)
