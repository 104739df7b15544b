"""Deconfliction between the vehicles of a fleet: reciprocal velocity obstacles (pure).

The paper's APF steers each vehicle round the *static* obstacles; the other vehicles are moving
and steer too, so treating them as frozen spheres of the same field makes two vehicles dodge into
each other, or stall face to face (issue 26). This module owns the vehicle term instead: the
velocity the APF asks for (its *preferred* velocity) is replaced by the nearest velocity that
leaves every other vehicle outside the keep-out within ``horizon_s``, after ORCA, "Optimal
Reciprocal Collision Avoidance" (van den Berg, Guy, Lin, Manocha, "Reciprocal n-body collision
avoidance", ISRR 2009; RVO2's Agent::computeNewVelocity and its linearProgram1/2/3, read for the
method, written anew here). DESIGN.md ("The fleet term") says why it enters after the APF.

The rules, which every vehicle applies the same way (so that what one leaves the other takes):

- *Where the other is*: its state message's position moved on by its velocity for the message's
  age (clamped to ``max_age_s``): a vehicle 0.3 s stale at 2 m/s is 0.6 m further on.
- *Keep-out*: both radii and both margins, ``radius_m + other.radius_m + 2 margin_m`` between
  centres (a fleet shares its config, so the other's margin is ours), in the horizontal plane,
  for every vehicle whose altitude is within that keep-out of ours (a vertical separation
  larger than the keep-out is clear).
- *Reciprocity*: each vehicle of a pair takes its share of the smallest velocity change that
  clears their velocity obstacle; the shares sum to one, ``0.5 + id_share`` for the vehicle of
  the greater id, ``0.5 - id_share`` for the other (ties broken by id, the same on both sides).
- *Keep right*: while a vehicle is in conflict its preferred velocity turns right by
  ``keep_right_rad`` (north to east in NED, seen from above), so that a crossing of several
  becomes a roundabout rather than a standoff.
- *Stall breaking*: when the constraints leave less than ``stall_fraction`` of the preferred
  speed, the preferred velocity is turned right by a quarter turn: both sides of a stalled
  pair side-step to their own right and pass.

Units are metres, seconds and m/s; positions and velocities local NED. No I/O, no clock: ``now``
is a parameter.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from apf_companion.geometry import FloatArray

_EPS = 1e-9


@dataclass(frozen=True)
class Neighbour:
    """Another vehicle as its last state message placed it (our local NED)."""

    vid: str
    position: FloatArray  # at ``stamp``, m
    velocity: FloatArray  # m/s
    stamp: float  # unix s
    radius_m: float  # its radius (feeds.other_vehicle_radius_m)


@dataclass(frozen=True)
class FleetParams:
    """The deconfliction's parameters; ours, applied the same way by every vehicle."""

    vid: str  # our vehicle id (the tie-breaker)
    radius_m: float  # our radius
    margin_m: float  # our safety margin
    max_speed_m_s: float  # no velocity chosen is faster
    horizon_s: float = 3.0  # velocity obstacles truncated at this time ahead, s
    period_s: float = 0.05  # control period: a keep-out already entered is left within it
    max_age_s: float = 1.0  # a state message older than this is not extrapolated further, s
    keep_right_rad: float = math.radians(15.0)  # preferred velocity's turn while in conflict
    id_share: float = 0.1  # the greater id takes 0.5 + this of a pair's avoidance
    stall_fraction: float = 0.2  # speed left below this share of the preferred: a stall


@dataclass(frozen=True)
class Resolution:
    """The velocity to fly and why."""

    velocity: FloatArray  # the preferred one when nothing conflicts, m/s
    changed: bool  # the vehicle term changed the preferred velocity
    conflicts: tuple[str, ...]  # vehicles whose velocity obstacle constrained the choice
    stalled: bool  # the stall rule turned the preferred velocity
    nearest_m: float  # centre distance to the nearest other vehicle now (inf if none)
    nearest_vid: str | None


# The linear programs run on plain float pairs: a handful of lines a tick, where numpy's
# per-call overhead would cost more than the arithmetic (benchmarks/fleet.py, "cost").
_V = tuple[float, float]


@dataclass(frozen=True)
class _Line:
    """A half-plane of admissible velocities: left of ``direction`` (unit) through ``point``."""

    point: _V
    direction: _V


def keep_out_m(params: FleetParams, other: Neighbour) -> float:
    """Centre distance two vehicles keep: both radii and both margins (the other's margin is the
    fleet's shared one, ours: the state message carries none)."""
    return params.radius_m + other.radius_m + 2.0 * params.margin_m


def predicted_position(other: Neighbour, now: float, max_age_s: float) -> FloatArray:
    """Where ``other`` is at ``now``: its position moved on by its velocity for the message's age
    (0 for a stamp in the future, at most ``max_age_s``)."""
    age_s = min(max(now - other.stamp, 0.0), max_age_s)
    dims = min(other.position.shape[0], other.velocity.shape[0])
    out = np.array(other.position, dtype=np.float64)
    out[:dims] += other.velocity[:dims] * age_s
    return out


def share(own_vid: str, other_vid: str, id_share: float) -> float:
    """Our share of a pair's avoidance: the greater id takes 0.5 + id_share; the two sum to 1."""
    if own_vid == other_vid:
        return 0.5
    return 0.5 + id_share if own_vid > other_vid else 0.5 - id_share


def rotate(v: FloatArray, angle_rad: float) -> FloatArray:
    """``v`` (x north, y east) turned by ``angle_rad``; positive is to the right (north to
    east, seen from above)."""
    c, s = math.cos(angle_rad), math.sin(angle_rad)
    return np.array([c * v[0] - s * v[1], s * v[0] + c * v[1]])


def resolve(
    position: FloatArray,
    velocity: FloatArray,
    preferred: FloatArray,
    others: Sequence[Neighbour],
    now: float,
    params: FleetParams,
) -> Resolution:
    """The velocity nearest ``preferred`` (keep-right and stall rules applied) that keeps every
    vehicle of ``others`` outside the keep-out for ``horizon_s``, given our ``velocity`` now and
    theirs; within ``max_speed_m_s``. Horizontal only: the vertical component of ``preferred``
    is kept. ``others`` at other altitudes (beyond the keep-out) impose nothing."""
    px, py = float(position[0]), float(position[1])
    pz = float(position[2]) if len(position) > 2 else None
    vax, vay = float(velocity[0]), float(velocity[1])
    pref_xy = (float(preferred[0]), float(preferred[1]))
    lines: list[_Line] = []
    conflicts: list[str] = []
    nearest_m, nearest_vid = math.inf, None
    for other in others:
        age_s = min(max(now - other.stamp, 0.0), params.max_age_s)
        ov = other.velocity
        ox = float(other.position[0]) + float(ov[0]) * age_s
        oy = float(other.position[1]) + float(ov[1]) * age_s
        combined = keep_out_m(params, other)
        if pz is not None and len(other.position) > 2 and len(ov) > 2:
            oz = float(other.position[2]) + float(ov[2]) * age_s
            if abs(oz - pz) >= combined:
                continue
        rel_pos = (ox - px, oy - py)
        distance = math.hypot(*rel_pos)
        if distance < nearest_m:
            nearest_m, nearest_vid = distance, other.vid
        side = 1.0 if params.vid > other.vid else -1.0
        rel_vel = (vax - float(ov[0]), vay - float(ov[1]))
        found = _orca_line(rel_pos, rel_vel, combined, side, params)
        if found is None:
            continue
        u_share = share(params.vid, other.vid, params.id_share)
        line = _Line((vax + u_share * found[0][0], vay + u_share * found[0][1]), found[1])
        lines.append(line)
        # the preferred velocity leaves this half-plane: this vehicle changes it
        if _det(line.direction, _sub(line.point, pref_xy)) > 0.0:
            conflicts.append(other.vid)
    out = np.array(preferred, dtype=np.float64)
    if not conflicts:
        return Resolution(out, False, (), False, nearest_m, nearest_vid)
    pref_speed = math.hypot(*pref_xy)
    aim = _turn(pref_xy, params.keep_right_rad) if pref_speed > _EPS else pref_xy
    chosen = _solve(lines, params.max_speed_m_s, aim)
    stalled = False
    if pref_speed > _EPS and math.hypot(*chosen) < params.stall_fraction * pref_speed:
        stalled = True
        chosen = _solve(lines, params.max_speed_m_s, _turn(pref_xy, math.pi / 2.0))
    changed = math.hypot(chosen[0] - pref_xy[0], chosen[1] - pref_xy[1]) > 1e-6
    out[0], out[1] = chosen
    return Resolution(out, changed, tuple(conflicts), stalled, nearest_m, nearest_vid)


def _turn(v: _V, angle_rad: float) -> _V:
    c, s = math.cos(angle_rad), math.sin(angle_rad)
    return (c * v[0] - s * v[1], s * v[0] + c * v[1])


def _sub(a: _V, b: _V) -> _V:
    return (a[0] - b[0], a[1] - b[1])


def _dot(a: _V, b: _V) -> float:
    return a[0] * b[0] + a[1] * b[1]


def _det(a: _V, b: _V) -> float:
    return a[0] * b[1] - a[1] * b[0]


def _along(p: _V, t: float, d: _V) -> _V:
    return (p[0] + t * d[0], p[1] + t * d[1])


def _solve(lines: list[_Line], max_speed: float, preferred: _V) -> _V:
    """RVO2's linearProgram2, then linearProgram3 when the constraints cannot all hold (the
    velocity that violates them least)."""
    fail, result = _lp2(lines, max_speed, preferred, direction_opt=False)
    if fail < len(lines):
        result = _lp3(lines, fail, max_speed, result)
    speed = math.hypot(*result)
    if speed > max_speed:  # rounding in the projected programs: never faster than the limit
        result = (result[0] * max_speed / speed, result[1] * max_speed / speed)
    return result


def _orca_line(
    rel_pos: _V, rel_vel: _V, combined: float, side: float, params: FleetParams
) -> tuple[_V, _V] | None:
    """The whole avoidance ``u`` against one vehicle and the direction of its line (RVO2's
    ORCA line, before the share): the smallest change of our relative velocity that takes it
    out of the velocity obstacle (or, outside it, to its boundary). None for a vehicle too far
    to come within the keep-out in the horizon. ``side`` (+1 or -1, by id) parts two vehicles
    exactly on top of each other at the same velocity."""
    x, y = rel_pos
    dist_sq = x * x + y * y
    combined_sq = combined * combined
    inv_h = 1.0 / params.horizon_s
    if dist_sq > combined_sq:
        reach_m = (2.0 * params.max_speed_m_s + math.hypot(*rel_vel)) * params.horizon_s
        if math.sqrt(dist_sq) - combined > reach_m:
            return None
        w = (rel_vel[0] - inv_h * x, rel_vel[1] - inv_h * y)
        w_len_sq = _dot(w, w)
        dot1 = _dot(w, rel_pos)
        if dot1 < 0.0 and dot1 * dot1 > combined_sq * w_len_sq:
            # nearest the cut-off circle (the keep-out, scaled to the horizon)
            w_len = math.sqrt(w_len_sq)
            unit_w = (w[0] / w_len, w[1] / w_len)
            direction = (unit_w[1], -unit_w[0])
            k = combined * inv_h - w_len
            return (k * unit_w[0], k * unit_w[1]), direction
        # nearest a leg of the cone; exactly head-on (det 0) takes the leg that passes to the
        # right in NED
        leg = math.sqrt(dist_sq - combined_sq)
        if _det(rel_pos, w) >= 0.0:
            direction = ((x * leg - y * combined) / dist_sq, (x * combined + y * leg) / dist_sq)
        else:
            direction = (-(x * leg + y * combined) / dist_sq, -(-x * combined + y * leg) / dist_sq)
        k = _dot(rel_vel, direction)
        return (k * direction[0] - rel_vel[0], k * direction[1] - rel_vel[1]), direction
    # inside the keep-out already: out of it within one control period
    inv_t = 1.0 / params.period_s
    w = (rel_vel[0] - inv_t * x, rel_vel[1] - inv_t * y)
    w_len = math.hypot(*w)
    if w_len < _EPS:
        w, w_len = (0.0, side), 1.0
    unit_w = (w[0] / w_len, w[1] / w_len)
    k = combined * inv_t - w_len
    return (k * unit_w[0], k * unit_w[1]), (unit_w[1], -unit_w[0])


def _lp1(lines: list[_Line], n: int, radius: float, opt: _V, direction_opt: bool) -> _V | None:
    """Optimum on line ``n`` within the speed circle and the lines before it (None: none)."""
    line = lines[n]
    dot = _dot(line.point, line.direction)
    disc = dot * dot + radius * radius - _dot(line.point, line.point)
    if disc < 0.0:
        return None
    root = math.sqrt(disc)
    t_left, t_right = -dot - root, -dot + root
    for i in range(n):
        denominator = _det(line.direction, lines[i].direction)
        numerator = _det(lines[i].direction, _sub(line.point, lines[i].point))
        if abs(denominator) <= _EPS:
            if numerator < 0.0:
                return None
            continue
        t = numerator / denominator
        if denominator >= 0.0:
            t_right = min(t_right, t)
        else:
            t_left = max(t_left, t)
        if t_left > t_right:
            return None
    if direction_opt:
        t = t_right if _dot(opt, line.direction) > 0.0 else t_left
    else:
        t = min(max(_dot(line.direction, _sub(opt, line.point)), t_left), t_right)
    return _along(line.point, t, line.direction)


def _lp2(lines: list[_Line], radius: float, opt: _V, direction_opt: bool) -> tuple[int, _V]:
    """The velocity nearest ``opt`` (or farthest along it) within the speed circle and left of
    every line; the index of the first line that cannot be met (len(lines): all met)."""
    speed = math.hypot(*opt)
    if direction_opt:
        result = (opt[0] * radius, opt[1] * radius)
    elif speed > radius:
        result = (opt[0] / speed * radius, opt[1] / speed * radius)
    else:
        result = opt
    for i, line in enumerate(lines):
        if _det(line.direction, _sub(line.point, result)) > 0.0:
            found = _lp1(lines, i, radius, opt, direction_opt)
            if found is None:
                return i, result
            result = found
    return len(lines), result


def _lp3(lines: list[_Line], begin: int, radius: float, result: _V) -> _V:
    """The velocity that minimises the largest violation of the lines from ``begin`` on."""
    distance = 0.0
    for i in range(begin, len(lines)):
        line = lines[i]
        if _det(line.direction, _sub(line.point, result)) <= distance:
            continue
        projected: list[_Line] = []
        for j in range(i):
            other = lines[j]
            determinant = _det(line.direction, other.direction)
            if abs(determinant) <= _EPS:
                if _dot(line.direction, other.direction) > 0.0:
                    continue
                point = (
                    0.5 * (line.point[0] + other.point[0]),
                    0.5 * (line.point[1] + other.point[1]),
                )
            else:
                t = _det(other.direction, _sub(line.point, other.point)) / determinant
                point = _along(line.point, t, line.direction)
            direction = _sub(other.direction, line.direction)
            norm = math.hypot(*direction)
            if norm < _EPS:
                continue
            projected.append(_Line(point, (direction[0] / norm, direction[1] / norm)))
        fail, candidate = _lp2(projected, radius, (-line.direction[1], line.direction[0]), True)
        if fail >= len(projected):
            result = candidate
        distance = _det(line.direction, _sub(line.point, result))
    return result
