"""Stall detection: the window and progress rule that declares a local minimum, counted in
steps and step lengths.

Imports `params` and `state` of the package; never `escape` or `step`.
"""

from __future__ import annotations

import math

import numpy as np

from apf_companion.planner.params import FloatArray
from apf_companion.planner.state import PlannerState

# Stall: no improvement of the best distance to the goal by STALL_PROGRESS_STEPS step lengths
# within a window of STALL_WINDOW_STEPS steps in which the walker stayed within STALL_RADIUS_STEPS
# step lengths of where the window began (a local minimum holds it; a slide along a wall that
# makes no progress yet moves on is not a stall), or no progress at all for STALL_LIMIT_STEPS.
# Counted in steps and step lengths, so the rule is scale-free.
STALL_WINDOW_STEPS = 60
# With the escape off the walker is the paper's plain one: it leaves a near-equilibrium only by
# chance bounces (S1's ring), so it gets a longer window before it is declared stalled.
PAPER_STALL_WINDOW_STEPS = 200
STALL_PROGRESS_STEPS = 0.5
STALL_RADIUS_STEPS = 2.0
STALL_LIMIT_STEPS = 1500


def _advance(
    state: PlannerState, x: FloatArray, rho_g: float, step_m: float, window: int
) -> tuple[PlannerState, bool]:
    """Count one step for stall detection; True when this step completes a stall (see
    STALL_WINDOW_STEPS). Progress is an improvement of the best distance by a part of a step."""
    here = tuple(x.tolist())
    if rho_g < state.best_distance_m - STALL_PROGRESS_STEPS * step_m:
        fresh = state._replace(
            steps=state.steps + 1,
            best_distance_m=rho_g,
            since_progress=0,
            window_anchor=here,
            window_steps=0,
        )
        return fresh, False
    counted = state._replace(
        steps=state.steps + 1,
        since_progress=state.since_progress + 1,
        window_steps=state.window_steps + 1,
    )
    if counted.since_progress >= STALL_LIMIT_STEPS:
        return counted, True
    if counted.window_steps < window or counted.window_anchor is None:
        return counted, False
    moved = x - np.asarray(counted.window_anchor)
    if math.sqrt(float(moved @ moved)) < STALL_RADIUS_STEPS * step_m:
        return counted, True
    return counted._replace(window_anchor=here, window_steps=0), False
