"""What one step hands back and remembers: `PlannerState` (stall detection and escape memory
between steps), `StepResult`, the status and mode names.

Imports only `params` of the package: the records, not the rules that fill them.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import Literal, NamedTuple

from apf_companion.planner.params import FloatArray

Status = Literal["moving", "reached", "stalled", "escaping", "blocked"]
Mode = Literal["field", "follow", "direct"]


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


_ResultFn = Callable[[FloatArray, FloatArray, Status, PlannerState, float], StepResult]
