"""Classic (Khatib) and modified (the paper's) artificial potential field planners (pure, no I/O).

See docs/algorithm.md (the equations, their sources, the corrections). The package, bottom to
top (each module may import only those listed before it):

- `params`: `PlannerParams`, the gains and limits of one run, and the file block's validation;
- `field`: the forces and potentials (`evaluate_field`, `field_at`) and `Obstacles`, what the
  planner reads of a snapshot;
- `state`: `PlannerState` (memory between steps), `StepResult`, the status and mode names;
- `safe`: the keep-out test, the safe step among rotated and shortened ones, the standoff and
  follow radius, the free goal line;
- `stall`: stall detection (the window and progress rule);
- `escape`: the walk along the goal line and the boundary-following escape, `follow_from`,
  `restarted`;
- `step`: `plan_step`, the step rule that ties them together.

The public names are importable from here (``from apf_companion.planner import plan_step``).
The package must not import anything of apf_companion but `errors` (and `geometry`), nor any
I/O library (pymavlink, zenoh).
"""

from apf_companion.planner.escape import FOLLOW_MAX_STEPS, MAX_FIELD_RETURNS, follow_from, restarted
from apf_companion.planner.field import Field, Obstacles, attraction, evaluate_field, field_at
from apf_companion.planner.params import FloatArray, PlannerKind, PlannerParams
from apf_companion.planner.stall import (
    PAPER_STALL_WINDOW_STEPS,
    STALL_LIMIT_STEPS,
    STALL_PROGRESS_STEPS,
    STALL_RADIUS_STEPS,
    STALL_WINDOW_STEPS,
)
from apf_companion.planner.state import Mode, PlannerState, Status, StepResult
from apf_companion.planner.step import plan_step

__all__ = [
    "FOLLOW_MAX_STEPS",
    "MAX_FIELD_RETURNS",
    "PAPER_STALL_WINDOW_STEPS",
    "STALL_LIMIT_STEPS",
    "STALL_PROGRESS_STEPS",
    "STALL_RADIUS_STEPS",
    "STALL_WINDOW_STEPS",
    "Field",
    "FloatArray",
    "Mode",
    "Obstacles",
    "PlannerKind",
    "PlannerParams",
    "PlannerState",
    "Status",
    "StepResult",
    "attraction",
    "evaluate_field",
    "field_at",
    "follow_from",
    "plan_step",
    "restarted",
]
