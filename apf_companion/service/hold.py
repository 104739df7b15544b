"""Holds and stop points: where the vehicle comes to rest braking, the latched hold at it (latched
only from fresh data), the tick that sends nothing, and the yaw kept while holding.

Imports `settings` and `records` of the service package; never the tick or navigation.
"""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np

from apf_companion.geometry import FloatArray
from apf_companion.service.records import Decision, ServiceState, State
from apf_companion.service.settings import ServiceSettings


def stop_point(
    position: FloatArray, velocity: FloatArray | None, max_accel_m_s2: float
) -> FloatArray:
    """Where the vehicle comes to rest braking at ``max_accel_m_s2``: p + v|v| / 2a."""
    if velocity is None:
        return position.copy()
    speed = float(np.linalg.norm(velocity))
    if speed == 0.0:
        return position.copy()
    return position + velocity * (speed / (2.0 * max_accel_m_s2))


def _yaw_hold(
    state: ServiceState, latch: tuple[FloatArray, FloatArray | None, float | None] | None
) -> float | None:
    if state.hold_yaw_rad is not None:
        return state.hold_yaw_rad
    return latch[2] if latch is not None else None


def _hold(
    state: ServiceState,
    name: State,
    reason: str,
    nearest_m: float,
    goal: FloatArray | None,
    settings: ServiceSettings,
    latch: tuple[FloatArray, FloatArray | None, float | None] | None,
) -> tuple[Decision, ServiceState]:
    """Hold at the latched stop point; latch one from fresh data (``latch``) if there is none."""
    if state.hold_point is None:
        if latch is None:
            return _nothing(state, name, reason)
        position, velocity, _ = latch
        state = replace(
            state,
            hold_point=stop_point(position, velocity, settings.max_accel_m_s2),
            hold_yaw_rad=_yaw_hold(state, latch),
        )
    assert state.hold_point is not None
    decision = Decision(
        name,
        reason,
        state.hold_point,
        None,
        state.hold_yaw_rad,
        state.last_planner_status,
        nearest_m,
        goal,
    )
    return decision, _settled(state, name, reason)


def _nothing(state: ServiceState, name: State, reason: str) -> tuple[Decision, ServiceState]:
    decision = Decision(name, reason, None, None, None, None, math.inf, None)
    return decision, _settled(state, name, reason)


def _settled(state: ServiceState, name: State, reason: str) -> ServiceState:
    """``state`` in ``name`` for ``reason``, with no carrot. A hold repeats every tick with the
    same state and reason: then it is the same object, not a copy."""
    if state.state == name and state.reason == reason and state.carrot is None:
        return state
    return replace(state, state=name, reason=reason, carrot=None)
