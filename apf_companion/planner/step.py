"""The step rule (docs/algorithm.md, "The step rule"): `plan_step`, one setpoint from the field with
the goal-line shortcut, the damping of reversals and the hand-over to stall detection and the
escape.

Top of the planner package: imports every other module of it; nothing of the package imports it
but its `__init__`.
"""

from __future__ import annotations

import math

import numpy as np

from apf_companion.planner.escape import _direct_step, _follow_step, _on_stall
from apf_companion.planner.field import Obstacles, evaluate_field
from apf_companion.planner.params import FloatArray, PlannerParams
from apf_companion.planner.safe import (
    _clear,
    _follow_radius,
    _goal_line_free,
    _nearest,
    _reach,
    _safe_step,
)
from apf_companion.planner.stall import PAPER_STALL_WINDOW_STEPS, STALL_WINDOW_STEPS, _advance
from apf_companion.planner.state import PlannerState, Status, StepResult

# A reversal (heading turned by more than 90 degrees) is damped by stepping along the mean of the
# two headings; when the mean is shorter than this fraction of a step the walker is sitting on an
# equilibrium (period-2 oscillation) and the stall is declared at once.
_EQUILIBRIUM_FRACTION = 1e-3


def plan_step(
    position: FloatArray,
    goal: FloatArray,
    obstacles: Obstacles,
    params: PlannerParams,
    state: PlannerState,
) -> StepResult:
    """The next setpoint from ``position`` towards ``goal`` (docs/algorithm.md, "The step rule").

    Pure: the same inputs give the same result. Only obstacles within g0 of the keep-out (or the
    step's reach) are queried, and the escape looks no farther than its follow radius (standoff +
    g0 + 2 L), so the cost does not depend on the size of the map.
    """
    x = np.asarray(position, dtype=np.float64)
    g = np.asarray(goal, dtype=np.float64)
    step_m = params.step
    reach = _reach(params)
    near = obstacles.query(x, reach)
    fld = evaluate_field(x, g, near.distances, near.normals, params)
    offset = g - x
    rho_g = math.sqrt(float(offset @ offset))

    def result(
        setpoint: FloatArray, heading: FloatArray, status: Status, new: PlannerState, clr: float
    ) -> StepResult:
        return StepResult(
            setpoint, heading, fld.f_att, fld.f_rep, fld.u_att, fld.u_rep, status, new, clr
        )

    # Converged: the final step onto the goal (without it a fixed-step walker chatters).
    if rho_g <= params.tolerance:
        clr = obstacles.segment_clearance(x, g) if rho_g > 0 else _nearest(near)
        if _clear(clr, params):
            heading = offset / rho_g if rho_g > 0 else np.zeros_like(x)
            reached = state._replace(steps=state.steps + 1)
            return result(g.copy(), heading, "reached", reached, clr)

    if state.mode == "direct":
        return _direct_step(x, g, obstacles, params, state, near, result)
    if state.mode == "follow":
        return _follow_step(x, g, obstacles, params, state, near, result)

    # Field mode. Eqs. 15 and 28 use arctan plus pi when Fx <= 0 (at Fx = +0 that steers away
    # from the goal); the heading is the unit force vector, atan2 in 2-D.
    force = fld.force
    norm = math.sqrt(float(force @ force))
    heading = force / norm if norm > 0 else np.zeros_like(x)
    # The goal-line shortcut (ours, like the escape): with m = 2 far from the goal the repulsion
    # is rho_g^2 times the classic one, so the force turns the walker away from an obstacle it
    # would pass anyway and holds it near g0 beyond the keep-out of every surface (campaign: a
    # detour of about a fifth of the shortest path). Where the line to the goal is free as far
    # as the follow radius (the escape's own leave test), step along it: the field steers only
    # where that line is blocked, and the walker passes obstacles at the standoff instead of
    # near g0 beyond it. Local: the check looks no farther than the escape does, and _safe_step
    # still checks the step itself.
    repelled = bool(fld.f_rep.any())
    shortcut = params.escape and repelled and rho_g > 0.0
    if shortcut and _goal_line_free(x, g, rho_g, obstacles, params, _follow_radius(params)):
        heading = offset / rho_g
        norm = 1.0
    scale = 1.0
    equilibrium = norm == 0.0
    reversal = False
    # The damping is ours, like the escape: with the escape off the walker is the paper's plain
    # fixed-step one, whose bounces are what carry it through S1's ring (docs/algorithm.md).
    if params.escape and state.last_heading is not None and not equilibrium:
        last = np.asarray(state.last_heading)
        if float(heading @ last) < 0.0:
            # A reversal: period-2 oscillation in front of an obstacle end, or a zig-zag along a
            # wall. Step along the mean of both headings (their common, tangential part): the
            # walker slides along the wall instead of bouncing off it; at an equilibrium the
            # mean vanishes. While a repulsion acts, the remembered heading stays the one that
            # was not reversed, so the slide goes on while the force keeps pointing back; free
            # of repulsion the mean is remembered (else, past the wall's end, a stale heading
            # would keep every step damped).
            reversal = True
            mean = 0.5 * (heading + last)
            scale = math.sqrt(float(mean @ mean))
            if scale < _EQUILIBRIUM_FRACTION:
                equilibrium = True
            else:
                heading = mean / scale
    window = STALL_WINDOW_STEPS if params.escape else PAPER_STALL_WINDOW_STEPS
    new, stall = _advance(state, x, rho_g, step_m, window)
    if stall or equilibrium or state.stalled:
        return _on_stall(x, g, obstacles, params, new, near, result)
    length = min(step_m * scale, rho_g)
    # Nothing listed within reach (>= step + robot radius) is at least that far away.
    free_m = float(near.distances.min()) if len(near.distances) else reach
    found = _safe_step(x, heading, length, obstacles, params, free_m=free_m)
    if found is None:
        return result(x.copy(), heading, "blocked", new, _nearest(near))
    target, direction, clr = found
    if not reversal or not repelled:
        new = new._replace(last_heading=tuple(direction.tolist()))
    return result(target, direction, "moving", new, clr)
