"""The safety of a move: the keep-out test of a clearance, the query and follow radii, the
standoff, the first safe step among rotated and shortened ones, and whether the line towards the
goal is free (shared by the goal-line shortcut of the step rule and the escape's leave rule).

Imports `params`, `field` (the `Obstacles` protocol) of the package; never `step`, `stall` or
`escape`, which use it.
"""

from __future__ import annotations

import math
from typing import Any

from apf_companion.planner.field import Obstacles
from apf_companion.planner.params import FloatArray, PlannerParams

# Rotations tried, in this order, when the step along the heading is not safe (degrees).
_ROTATIONS_DEG = (
    0,
    *(sign * a for a in (15, 30, 45, 60, 75, 90, 120, 150) for sign in (1, -1)),
    180,
)
_SHORTENINGS = (1.0, 0.5, 0.25)
_SAFETY_MARGIN_STEPS = 1e-6


def _reach(params: PlannerParams) -> float:
    """The radius of the planner's query: every surface the field feels (within g0 of the
    keep-out, robot_radius + g0) or that one step can reach (robot_radius + step)."""
    return params.robot_radius_m + max(params.g0, params.step)


def _clear(clearance_m: float, params: PlannerParams) -> bool:
    """A segment with this clearance is safe: more than robot_radius from every surface, by a
    margin above rounding, since a segment crossing a zero-thickness wall measures ~1e-17."""
    return clearance_m > params.robot_radius_m + _SAFETY_MARGIN_STEPS * params.step


def _nearest(near: Any) -> float:
    return float(near.distances.min()) if len(near.distances) else math.inf


def _standoff(params: PlannerParams) -> float:
    """The distance kept from the surface while following it: a step, or a quarter of g0."""
    return params.robot_radius_m + max(params.step, 0.125 * params.g0)


def _follow_radius(params: PlannerParams) -> float:
    return _standoff(params) + params.g0 + 2.0 * params.step


def _rotate(vector: FloatArray, angle_rad: float) -> FloatArray:
    """``vector`` turned by ``angle_rad`` about the vertical axis (counter-clockwise in x-y)."""
    c, s = math.cos(angle_rad), math.sin(angle_rad)
    out = vector.copy()
    out[0] = c * vector[0] - s * vector[1]
    out[1] = s * vector[0] + c * vector[1]
    return out


def _safe_step(
    x: FloatArray,
    heading: FloatArray,
    length: float,
    obstacles: Obstacles,
    params: PlannerParams,
    turn_sign: int = 1,
    free_m: float = 0.0,
) -> tuple[FloatArray, FloatArray, float] | None:
    """The first safe step (target, direction, clearance) trying the heading, then headings
    rotated alternately either way (``turn_sign`` picks which way first), then shorter steps.
    Safe: the whole segment keeps more than ``robot_radius_m`` from every surface.

    ``free_m`` is a known lower bound on the distance from ``x`` to every surface. Distance is
    1-Lipschitz, so a step of length l keeps at least free_m - l anywhere along it: when that is
    enough the step is safe without a segment check, and that bound is the clearance returned.
    """
    if length <= 0.0 or not heading.any():
        return None
    bound = free_m - length
    if _clear(bound, params):
        return x + length * heading, heading, bound
    for fraction in _SHORTENINGS:
        for degrees in _ROTATIONS_DEG:
            direction = _rotate(heading, math.radians(turn_sign * degrees)) if degrees else heading
            target = x + (length * fraction) * direction
            clr = obstacles.segment_clearance(x, target)
            if _clear(clr, params):
                return target, direction, clr
    return None


def _free_margin(params: PlannerParams) -> float:
    """The clearance a line needs to count as free: a quarter of the standoff's margin (or the
    route's, while the goal is one of its corners: `PlannerParams.goal_line_clearance_m`)."""
    if params.goal_line_clearance_m is not None:
        return params.goal_line_clearance_m
    rr = params.robot_radius_m
    return rr + 0.25 * (_standoff(params) - rr)


def _goal_line_free(
    x: FloatArray,
    g: FloatArray,
    rho_g: float,
    obstacles: Obstacles,
    params: PlannerParams,
    radius: float,
) -> bool:
    """The goal direction is free: the line towards the goal, as far as ``radius`` (a local
    check, so its cost does not grow with the distance to the goal), keeps a quarter of the
    standoff's margin (a narrow passage such as S1's ring passes, a grazing tangent does not),
    or, for a goal nearer an obstacle than that, the goal's own clearance."""
    needed = _free_margin(params)
    to_goal = rho_g <= radius
    end = g if to_goal else x + (radius / rho_g) * (g - x)
    # The margin lies a quarter step or more above _clear's bound: one test decides both.
    if obstacles.segment_clear(x, end, needed - 1e-9):
        return True
    if not to_goal:
        return False
    clr = obstacles.segment_clearance(x, end)
    return _clear(clr, params) and clr >= min(needed, obstacles.distance(g)) - 1e-9
