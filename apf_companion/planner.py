"""Classic (Khatib) and modified (the paper's) artificial potential field planners (pure, no I/O).

See ALGORITHM.md in the shared docs and the paper in ``paper/``. This module owns the parameters,
the forces and potentials, the step rule, stall detection and the escape.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping
from dataclasses import dataclass, replace
from typing import Any, Literal, NamedTuple, Protocol

import numpy as np
import numpy.typing as npt

from apf_companion.errors import InputError

FloatArray = npt.NDArray[np.float64]

PlannerKind = Literal["apf", "modified"]

_PLANNER_KEYS = (
    "kind",
    "k_s",
    "z",
    "g0",
    "m",
    "step",
    "goal_tolerance",
    "escape",
    "max_steps",
)


@dataclass(frozen=True)
class PlannerParams:
    """Gains and limits of one planner run. Lengths in metres.

    ``z`` left as None takes the scale-consistent default k_s * g0^(4 - m) (ALGORITHM.md, "Gains
    carry a length scale"); ``goal_tolerance`` left as None takes ``step``.
    """

    kind: PlannerKind = "modified"
    k_s: float = 1.1  # attraction gain (the paper's k_S)
    z: float | None = None  # repulsion gain (the paper's Z); None: k_s * g0^(4 - m)
    # Influence distance (the paper's G0), m: no repulsion farther than g0 beyond the keep-out
    # (the clearance rho is measured from the surface grown by robot_radius_m; see evaluate_field).
    g0: float = 1.0
    m: float = 2.0  # regulative exponent on the distance to the goal (the paper's M); modified only
    step: float = 0.1  # step length L, m
    goal_tolerance: float | None = None  # reached when distance to goal <= this, m; None: step
    escape: bool = True  # leave local minima (ours, beyond the paper); False reproduces the paper
    max_steps: int = 10000  # simulate gives up after this many steps
    # No step comes closer than this to an obstacle surface, and the field's rho is measured from
    # it (the keep-out); set from robot_radius, not a file key.
    robot_radius_m: float = 0.0

    @property
    def z_effective(self) -> float:
        """The repulsion gain in force: ``z`` or its scale-consistent default."""
        if self.z is not None:
            return self.z
        return self.k_s * self.g0 ** (4.0 - self.m)

    @property
    def tolerance(self) -> float:
        """The goal tolerance in force: ``goal_tolerance`` or ``step``."""
        return self.step if self.goal_tolerance is None else self.goal_tolerance

    @classmethod
    def from_mapping(
        cls,
        data: Mapping[str, Any] | None,
        path: str,
        error: type[InputError],
        robot_radius_m: float = 0.0,
    ) -> PlannerParams:
        """The ``planner:`` block of a scenario or config file; every key optional, unknown keys
        and wrong values raise ``error`` naming ``path.key``."""
        params = cls(robot_radius_m=robot_radius_m)
        if data is None:
            return params
        if not isinstance(data, Mapping):
            raise error(path, f"expected a mapping, got {type(data).__name__}")
        for key in data:
            if key not in _PLANNER_KEYS:
                raise error(f"{path}.{key}", f"unknown key (one of {', '.join(_PLANNER_KEYS)})")
        values: dict[str, Any] = {}
        for key, value in data.items():
            where = f"{path}.{key}"
            if key == "kind":
                if value not in ("apf", "modified"):
                    raise error(where, f"must be 'apf' or 'modified', got {value!r}")
                values[key] = value
            elif key == "escape":
                if not isinstance(value, bool):
                    raise error(where, f"must be true or false, got {value!r}")
                values[key] = value
            elif key == "max_steps":
                if isinstance(value, bool) or not isinstance(value, int) or value < 1:
                    raise error(where, f"must be a whole number >= 1, got {value!r}")
                values[key] = value
            elif value is None and key in ("z", "goal_tolerance"):
                values[key] = None
            else:
                number = _number(value, where, error)
                if key in ("m", "z"):
                    if number < 0:
                        raise error(where, f"must be >= 0, got {number}")
                elif number <= 0:
                    raise error(where, f"must be > 0, got {number}")
                values[key] = number
        return replace(params, **values)


def _number(value: Any, where: str, error: type[InputError]) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise error(where, f"expected a number, got {value!r}")
    number = float(value)
    if number != number or number in (float("inf"), float("-inf")):
        raise error(where, "must be finite")
    return number


# ---------------------------------------------------------------------------------------------
# The obstacle snapshot the planner reads (geometry.ObstacleSet satisfies it structurally).


class Obstacles(Protocol):
    """What the planner needs from an obstacle snapshot: local queries and a segment check."""

    def query(self, position: FloatArray, radius_m: float) -> Any:
        """Nearest(points, distances, normals) of every field primitive within ``radius_m``."""

    def segment_clearance(self, a: FloatArray, b: FloatArray) -> float:
        """The smallest signed surface distance anywhere on the segment a -> b."""

    def segment_clear(self, a: FloatArray, b: FloatArray, clearance_m: float) -> bool:
        """Whether `segment_clearance` is at least ``clearance_m`` (decided with less work)."""

    def distance(self, position: FloatArray) -> float:
        """The signed surface distance of the nearest obstacle (inf if none)."""


# ---------------------------------------------------------------------------------------------
# Forces and potentials (ALGORITHM.md, "Forces"): pure functions of nearest points.


class Field(NamedTuple):
    """Attraction and summed repulsion at one position: force vectors and potential energies."""

    f_att: FloatArray
    f_rep: FloatArray
    u_att: float
    u_rep: float

    @property
    def force(self) -> FloatArray:
        """The total force F_att + F_rep."""
        return self.f_att + self.f_rep


def attraction(position: FloatArray, goal: FloatArray, k_s: float) -> tuple[FloatArray, float]:
    """F_att = k_s rho_g e_RG = k_s (goal - x) and U_att = 1/2 k_s rho_g^2 (both planners)."""
    offset = goal - position
    return k_s * offset, 0.5 * k_s * float(offset @ offset)


def evaluate_field(
    position: FloatArray,
    goal: FloatArray,
    distances: FloatArray,
    normals: FloatArray,
    params: PlannerParams,
) -> Field:
    """The field of the planner ``params.kind`` at ``position``, one repulsion per primitive.

    ``distances`` (P,) are the signed surface distances and ``normals`` (P, d) the unit vectors
    e_OR (obstacle -> robot) of the field primitives. The field acts on the clearance beyond the
    keep-out, rho = distance - ``params.robot_radius_m``; primitives with rho beyond g0 contribute
    nothing.
    """
    f_att, u_att = attraction(position, goal, params.k_s)
    g0 = params.g0
    z = params.z_effective
    if not distances.shape[0]:
        return Field(f_att, np.zeros_like(position), u_att, 0.0)
    # The paper's R_R is the distance to the obstacle itself: its robot is a point. Ours has a
    # radius r (the vehicle plus its margins), and no step comes closer than r to a surface, so on
    # R_R a field with g0 <= r would never act and g0 would mean something else for every vehicle
    # size. The field is therefore that of configuration-space obstacles (every surface grown by
    # r): rho = R_R - r, and g0 is the influence distance beyond the keep-out (ALGORITHM.md,
    # "Symbols"). With r = 0, the paper's scenarios, rho is R_R.
    rho = distances - params.robot_radius_m
    # Inside the keep-out (rho <= 0) the field is undefined; the step rule never goes there, and a
    # floor keeps the numbers finite if a moving obstacle overlaps the vehicle.
    rho = np.maximum(rho, _RHO_FLOOR_FRACTION * g0)
    # Clipping at zero is the "no repulsion beyond g0" of both potentials, without an index.
    excess = np.maximum(1.0 / rho - 1.0 / g0, 0.0)
    # Eq. 8 prints Z(1/R_R - 1/R_R^3)(1/R_R^3), without G0 and negative below 1 m (it would
    # attract); the gradient of U_rep = 1/2 z (1/rho - 1/g0)^2 is z (1/rho - 1/g0) / rho^2 e_OR.
    magnitudes = z * excess / (rho * rho)
    # Eqs. 9-10 and 22-23 project on the robot->obstacle angle; the force points obstacle->robot.
    direction_sum = magnitudes @ normals
    excess_sq = float(excess @ excess)
    energy = 0.5 * z * excess_sq
    if params.kind == "apf":
        return Field(f_att, direction_sum, u_att, energy)
    rho_g = math.sqrt(u_att * 2.0 / params.k_s)
    if rho_g == 0.0:
        return Field(f_att, np.zeros_like(position), u_att, 0.0)
    m = params.m
    e_rg = f_att / (params.k_s * rho_g)
    # Eqs. 20-21 add the two parts as scalars, divide F_R1 by R_A^3 and use R_A^M in F_R2; the
    # exact gradient of U_rep = 1/2 z (1/rho - 1/g0)^2 rho_g^m is F_rep1 e_OR + F_rep2 e_RG:
    f_rep1 = direction_sum * rho_g**m
    f_rep2 = (0.5 * m * z * excess_sq * rho_g ** (m - 1.0)) * e_rg
    return Field(f_att, f_rep1 + f_rep2, u_att, energy * rho_g**m)


def field_at(
    position: FloatArray, goal: FloatArray, obstacles: Obstacles, params: PlannerParams
) -> Field:
    """The field at ``position`` from the primitives within g0 of its keep-out (for plots and
    traces)."""
    near = obstacles.query(position, params.robot_radius_m + params.g0)
    return evaluate_field(position, goal, near.distances, near.normals, params)


# ---------------------------------------------------------------------------------------------
# The step rule, stall detection and the escape.

Status = Literal["moving", "reached", "stalled", "escaping", "blocked"]
Mode = Literal["field", "follow", "direct"]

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
# A reversal (heading turned by more than 90 degrees) is damped by stepping along the mean of the
# two headings; when the mean is shorter than this fraction of a step the walker is sitting on an
# equilibrium (period-2 oscillation) and the stall is declared at once.
_EQUILIBRIUM_FRACTION = 1e-3
_RHO_FLOOR_FRACTION = 1e-9
# Rotations tried, in this order, when the step along the heading is not safe (degrees).
_ROTATIONS_DEG = (
    0,
    *(sign * a for a in (15, 30, 45, 60, 75, 90, 120, 150) for sign in (1, -1)),
    180,
)
_SHORTENINGS = (1.0, 0.5, 0.25)
_SAFETY_MARGIN_STEPS = 1e-6
# Rays probed either side of the goal direction to choose the side to follow (degrees).
_PROBE_DEG = tuple(range(10, 181, 10))
# At a hit, boundary following is simulated this many steps on each side to choose the side.
_SIDE_LOOK_AHEAD_STEPS = 40
# A look-ahead that comes back this close (step lengths) to a point it passed has no way on.
_REVISIT_STEPS = 0.5
# Boundary following halves its standoff after each full loop down to this fraction of it.
_MIN_STANDOFF_FRACTION = 0.2
# Boundary following gives up (blocked) after this many steps of one escape; it also ends
# (blocked) when it comes back to its hit point without a way to the goal.
FOLLOW_MAX_STEPS = 4000
# An escape hands back to the field once it is g0 closer to the goal than where it stalled, so
# that the rest of the way is the smooth APF path and not a boundary hug around every obstacle
# (the minimum it left is then behind it: it was farther from the goal). After this many stalls
# the escape keeps the robot to the goal, so that two minima cannot trade it back and forth.
MAX_FIELD_RETURNS = 3


class PlannerState(NamedTuple):
    """What the planner remembers between steps (small, immutable, tuples only; a NamedTuple,
    since building a frozen dataclass on every step costs more than the step's geometry).

    - ``best_distance_m``, ``since_progress``, ``window_*``: stall detection on the best distance
      to the goal; ``stalled`` once a stall is declared;
    - ``last_heading``: the direction of the last step taken, to damp reversals;
    - ``mode``: ``field`` (APF), ``follow`` (boundary following) or ``direct`` (line to the goal);
    - ``hit_*``: where boundary following started (Bug2's hit point), its distance to the goal and
      to the nearest surface; ``loops``: how often the following came back to it;
    - ``escape_from_m``: the distance to the goal at the stall that started the escape: once the
      escape has brought the robot ``g0`` closer than that, the field takes over again.
    """

    steps: int = 0
    best_distance_m: float = math.inf
    since_progress: int = 0
    window_anchor: tuple[float, ...] | None = None
    window_steps: int = 0
    stalled: bool = False
    last_heading: tuple[float, ...] | None = None
    mode: Mode = "field"
    hit_point: tuple[float, ...] | None = None
    hit_distance_m: float = math.inf
    hit_clearance_m: float = 0.0  # the surface distance at the hit point
    loops: int = 0  # completed loops round the followed boundary since the hit
    follow_side: int = 1
    follow_standoff_m: float = 0.0
    follow_steps: int = 0
    left_hit: bool = False
    stuck_events: int = 0
    escape_from_m: float = math.inf  # distance to the goal where the current escape began

    @classmethod
    def initial(cls) -> PlannerState:
        """The state before the first step."""
        return cls()


class StepResult(NamedTuple):
    """One planner step: the next setpoint, its heading, the field where it started, the status,
    the next state and the clearance: the smallest surface distance along the step, or a lower
    bound on it when the step was far from everything."""

    setpoint: FloatArray
    heading: FloatArray
    f_att: FloatArray
    f_rep: FloatArray
    u_att: float
    u_rep: float
    status: Status
    state: PlannerState
    clearance: float


def plan_step(
    position: FloatArray,
    goal: FloatArray,
    obstacles: Obstacles,
    params: PlannerParams,
    state: PlannerState,
) -> StepResult:
    """The next setpoint from ``position`` towards ``goal`` (ALGORITHM.md, "The step rule").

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
    # fixed-step one, whose bounces are what carry it through S1's ring (ALGORITHM.md).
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


_ResultFn = Callable[[FloatArray, FloatArray, Status, PlannerState, float], StepResult]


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


def _on_stall(
    x: FloatArray,
    g: FloatArray,
    obstacles: Obstacles,
    params: PlannerParams,
    state: PlannerState,
    near: Any,
    result: _ResultFn,
) -> StepResult:
    """A stall: hold (escape off, the paper's behaviour) or start the escape in ``direct`` mode,
    which walks the line to the goal and follows a boundary where the line is blocked."""
    events = state.stuck_events + (0 if state.stalled else 1)
    if not params.escape:
        new = state._replace(stuck_events=events, stalled=True)
        return result(x.copy(), np.zeros_like(x), "stalled", new, _nearest(near))
    rho_g = math.sqrt(float((g - x) @ (g - x)))
    new = state._replace(
        stuck_events=events,
        mode="direct",
        since_progress=0,
        window_steps=0,
        loops=0,
        escape_from_m=rho_g,
    )
    return _direct_step(x, g, obstacles, params, new, near, result)


def _look_ahead(params: PlannerParams, state: PlannerState) -> float:
    """How far the goal line must be free to leave a boundary: the follow radius, or after a
    loop round it (another obstacle near the goal line kept the wider check from passing) just
    past the standoff, so the escape leaves and meets that obstacle as a boundary of its own."""
    if state.loops == 0:
        return _follow_radius(params)
    return state.follow_standoff_m + 2.0 * params.step


def _free_margin(params: PlannerParams) -> float:
    """The clearance a line needs to count as free: a quarter of the standoff's margin."""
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


def _direct_step(
    x: FloatArray,
    g: FloatArray,
    obstacles: Obstacles,
    params: PlannerParams,
    state: PlannerState,
    near: Any,
    result: _ResultFn,
) -> StepResult:
    """Escape, motion to the goal: a straight step to the goal while it keeps the standoff (or
    the whole line to the goal is free); else boundary following starts here (Bug2's hit)."""
    offset = g - x
    rho_g = math.sqrt(float(offset @ offset))
    heading = offset / rho_g
    length = min(params.step, rho_g)
    target = x + length * heading
    standoff = _standoff(params)
    # ``near`` lists every surface within at least the step's reach (see _safe_step's bound).
    free_m = float(near.distances.min()) if len(near.distances) else _reach(params)
    clr = free_m - length
    if clr < standoff:
        clr = obstacles.segment_clearance(x, target)
    ahead = _look_ahead(params, state)
    if _clear(clr, params) and (
        clr >= standoff or _goal_line_free(x, g, rho_g, obstacles, params, ahead)
    ):
        new = state._replace(steps=state.steps + 1, last_heading=tuple(heading.tolist()))
        if state.stuck_events <= MAX_FIELD_RETURNS and rho_g - length < state.escape_from_m - (
            params.g0
        ):
            # Past the minimum: back to the field, with fresh stall detection.
            new = new._replace(
                mode="field",
                best_distance_m=rho_g - length,
                since_progress=0,
                window_anchor=tuple(target.tolist()),
                window_steps=0,
                hit_point=None,
                loops=0,
                escape_from_m=math.inf,
            )
            return result(target, heading, "moving", new, clr)
        return result(target, heading, "escaping", new, clr)
    near_follow = obstacles.query(x, _follow_radius(params))
    if not len(near_follow.distances):
        return result(x.copy(), heading, "blocked", state, clr)
    normal = near_follow.normals[int(np.argmin(near_follow.distances))]
    tangent = np.zeros_like(x)
    tangent[0], tangent[1] = -normal[1], normal[0]
    new = _hit(state, x, rho_g, near_follow, params)
    # Follow the side whose way round is shorter, by a look-ahead of the follower itself (see
    # _look_ahead_side); when that ties (a symmetric wall), the side whose probe ray opens nearer
    # the goal (see _probe_side); when neither ray opens within the follow radius, the side that
    # turns less away from the goal, an exact tie going left (deterministic).
    side = _look_ahead_side(x, g, obstacles, params, new, near_follow, result)
    if not side:
        side = _probe_side(x, g, heading, obstacles, params)
    if not side:
        side = 1 if float(tangent @ heading) >= 0.0 else -1
    new = new._replace(follow_side=side)
    return _follow_step(x, g, obstacles, params, new, near_follow, result, leave=False)


def _hit(
    state: PlannerState, x: FloatArray, rho_g: float, near_follow: Any, params: PlannerParams
) -> PlannerState:
    """Boundary following starts at ``x`` (Bug2's hit point), ``rho_g`` from the goal."""
    return state._replace(
        mode="follow",
        hit_point=tuple(x.tolist()),
        hit_distance_m=rho_g,
        hit_clearance_m=float(near_follow.distances.min()),
        loops=0,
        follow_steps=0,
        left_hit=False,
        follow_standoff_m=_standoff(params),
    )


def follow_from(
    position: FloatArray,
    goal: FloatArray,
    obstacles: Obstacles,
    params: PlannerParams,
    side: int,
) -> PlannerState | None:
    """A fresh escape that follows the nearest boundary from ``position`` on ``side`` (1 or -1,
    as ``follow_side``), whatever side the look-ahead would choose: the way round the other end
    for a caller whose first way failed. None when no boundary is within the follow radius."""
    x = np.asarray(position, dtype=np.float64)
    offset = np.asarray(goal, dtype=np.float64) - x
    near_follow = obstacles.query(x, _follow_radius(params))
    if not len(near_follow.distances):
        return None
    rho_g = math.sqrt(float(offset @ offset))
    start = PlannerState.initial()._replace(stuck_events=1, escape_from_m=rho_g)
    return _hit(start, x, rho_g, near_follow, params)._replace(follow_side=side)


def restarted(state: PlannerState) -> PlannerState:
    """``state`` for a walker moved to a new point by its caller (a carrot restarted at the
    vehicle): a boundary follower's loop detection starts afresh, so that the jump, which may
    land next to the hit point, is not read as a loop round the obstacle (each such loop halves
    the standoff, and the second ends the escape as blocked)."""
    if state.mode != "follow" or not state.left_hit:
        return state
    return state._replace(left_hit=False)


def _look_ahead_side(
    x: FloatArray,
    g: FloatArray,
    obstacles: Obstacles,
    params: PlannerParams,
    hit: PlannerState,
    near: Any,
    result: _ResultFn,
) -> int:
    """The side to follow from a hit (1 or -1, as ``follow_side``), or 0 on a tie.

    Each side's follow is simulated with the follower's own step (pure, at most
    _SIDE_LOOK_AHEAD_STEPS steps) until Bug2's leave rule would let it go; its cost is the path so
    far plus the straight distance left to the goal, a lower bound on the way round that side.
    The cheaper side wins. Rays from the hit (_probe_side) cross a gap in a wall at a slant and
    rarely count it as open, so alone they choose the way round the wall's far end about as often
    as the gap (campaign gap worlds flown offline at the daemon's planning radius 0.75: median
    path ratio 1.64 with the rays alone, 1.23 with this look-ahead).
    """
    costs = []
    bound = math.inf  # the second side stops once its lower bound exceeds the first side's cost
    for side in (1, -1):
        cost = _follow_cost(
            x, g, obstacles, params, hit._replace(follow_side=side), near, result, bound
        )
        costs.append(cost)
        bound = min(bound, cost)
    if costs[0] == costs[1]:
        return 0
    return 1 if costs[0] < costs[1] else -1


def _follow_cost(
    x: FloatArray,
    g: FloatArray,
    obstacles: Obstacles,
    params: PlannerParams,
    state: PlannerState,
    near: Any,
    result: _ResultFn,
    bound: float,
) -> float:
    """The look-ahead of one side (see _look_ahead_side): path length plus the distance left, at
    the first point where the follower would leave or after the last step; infinite when the
    follow is blocked, comes back to where it was (it is caught between two surfaces, or has
    gone round a small obstacle) or its lower bound passes ``bound``."""
    position = x
    path_m = 0.0
    visited = np.empty((_SIDE_LOOK_AHEAD_STEPS + 1, len(x)))
    visited[0] = x
    for index in range(_SIDE_LOOK_AHEAD_STEPS + 1):
        offset = g - position
        rho_g = math.sqrt(float(offset @ offset))
        if path_m + rho_g > bound:
            return math.inf
        if index == _SIDE_LOOK_AHEAD_STEPS:
            break
        if index > 0 and _may_leave(position, g, rho_g, obstacles, params, state):
            break
        out = _follow_step(position, g, obstacles, params, state, near, result, leave=False)
        if out.status != "escaping":
            return math.inf
        moved = out.setpoint - position
        path_m += math.sqrt(float(moved @ moved))
        position, state = out.setpoint, out.state
        visited[index + 1] = position
        if index > 0:
            back = np.linalg.norm(visited[:index] - position, axis=1)
            if float(back.min()) < _REVISIT_STEPS * params.step:
                return math.inf
    return path_m + rho_g


def _probe_side(
    x: FloatArray, g: FloatArray, heading: FloatArray, obstacles: Obstacles, params: PlannerParams
) -> int:
    """The side to follow from a hit (1 or -1, as ``follow_side``), or 0 when neither opens.

    Tangent Bug's choice with a range sensor of the follow radius: on each side, the first ray
    turned from the goal direction (in _PROBE_DEG steps) that is free as far as that radius
    (the margin of _goal_line_free) ends at a point round the obstacle's edge as seen from here;
    the side whose point is nearer the goal is the shorter way round. The nearest-surface
    tangent alone picks the side of the local slope, which at a wall met off its middle is
    often the long way (campaign: that choice was about half of the escape's excess).
    """
    radius = _follow_radius(params)
    needed = _free_margin(params)
    best: tuple[float, int] | None = None
    for side in (1, -1):
        for degrees in _PROBE_DEG:
            # follow_side 1 turns the tangent counter-clockwise from the outward normal, which
            # with the obstacle ahead is a clockwise turn from the goal direction.
            direction = _rotate(heading, math.radians(-side * degrees))
            end = x + radius * direction
            if obstacles.segment_clear(x, end, needed):
                rest = g - end
                left_m = math.sqrt(float(rest @ rest))
                if best is None or left_m < best[0]:  # a tie keeps side 1 (deterministic)
                    best = (left_m, side)
                break
    return 0 if best is None else best[1]


def _may_leave(
    x: FloatArray,
    g: FloatArray,
    rho_g: float,
    obstacles: Obstacles,
    params: PlannerParams,
    state: PlannerState,
) -> bool:
    """Bug2's leave rule while following: closer to the goal than the hit point (by the stall
    progress), and the goal direction free as far as the leave look-ahead."""
    if rho_g >= state.hit_distance_m - STALL_PROGRESS_STEPS * params.step:
        return False
    return _goal_line_free(x, g, rho_g, obstacles, params, _look_ahead(params, state))


def _follow_step(
    x: FloatArray,
    g: FloatArray,
    obstacles: Obstacles,
    params: PlannerParams,
    state: PlannerState,
    near: Any,
    result: _ResultFn,
    leave: bool = True,
) -> StepResult:
    """Escape, boundary following at the standoff, keeping the obstacle on one side; leaves by
    Bug2's rule (closer to the goal than the hit point, and the goal direction free)."""
    offset = g - x
    rho_g = math.sqrt(float(offset @ offset))
    radius = _follow_radius(params)
    rr = params.robot_radius_m
    if leave and _may_leave(x, g, rho_g, obstacles, params, state):
        return _direct_step(x, g, obstacles, params, state._replace(mode="direct"), near, result)
    near = obstacles.query(x, radius)
    if not len(near.distances):
        # The boundary fell out of reach (it cannot at the standoff); walk to the goal again.
        return _direct_step(x, g, obstacles, params, state._replace(mode="direct"), near, result)
    if state.hit_point is not None and state.follow_steps > 0:
        back = np.asarray(state.hit_point) - x
        back_m = math.sqrt(float(back @ back))
        # The hit point lies off the followed path: met at hit_clearance_m from the surface, the
        # path keeps the standoff. A loop has come back when it passes the hit point within
        # that difference (plus two steps), after having been two steps farther than that.
        return_m = abs(state.follow_standoff_m - state.hit_clearance_m) + 2.0 * params.step
        away = state.left_hit or back_m > return_m + 2.0 * params.step
        if state.left_hit and back_m < return_m:
            # Around the whole obstacle without a way to the goal. A closer standoff may find the
            # narrow passages the wider one went round (S1's ring), and the leave rule looks
            # less far ahead (another obstacle near the goal line kept it from leaving); after
            # that, no safe route.
            closer = rr + 0.5 * (state.follow_standoff_m - rr)
            if closer - rr < _MIN_STANDOFF_FRACTION * (_standoff(params) - rr):
                return result(x.copy(), np.zeros_like(x), "blocked", state, _nearest(near))
            away = False
            state = state._replace(follow_standoff_m=closer, follow_steps=0, loops=state.loops + 1)
        state = state._replace(left_hit=away)
    if state.follow_steps >= FOLLOW_MAX_STEPS:
        return result(x.copy(), np.zeros_like(x), "blocked", state, _nearest(near))
    index = int(np.argmin(near.distances))
    normal = near.normals[index]
    distance = float(near.distances[index])
    tangent = np.zeros_like(x)
    side = state.follow_side
    tangent[0], tangent[1] = -side * normal[1], side * normal[0]
    # Steer back to the standoff: towards the surface when farther, away when closer.
    pull = max(-1.0, min(1.0, (distance - state.follow_standoff_m) / params.step))
    heading = tangent - pull * normal
    heading /= math.sqrt(float(heading @ heading))
    found = _safe_step(x, heading, params.step, obstacles, params, turn_sign=side, free_m=distance)
    if found is None:
        return result(x.copy(), heading, "blocked", state, _nearest(near))
    target, direction, clr = found
    new = state._replace(
        steps=state.steps + 1,
        follow_steps=state.follow_steps + 1,
        last_heading=tuple(direction.tolist()),
    )
    return result(target, direction, "escaping", new, clr)
