"""The planner's parameters: `PlannerParams` (gains and limits of one run), its defaults and
the validation of a file's ``planner:`` block (pure, no I/O).

Bottom of the planner package: it imports nothing of the package and, of apf_companion, only
`errors`.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, replace
from typing import Any, Literal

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
    "route",
)


@dataclass(frozen=True)
class PlannerParams:
    """Gains and limits of one planner run. Lengths in metres.

    ``z`` left as None takes the scale-consistent default k_s * g0^(4 - m) (docs/algorithm.md,
    "Gains with a length scale"); ``goal_tolerance`` left as None takes ``step``.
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
    # The global route over the known map hands the APF its sub-goals (the route package; not
    # read by the planner itself); False flies the APF straight at the goal, as before issue 23.
    route: bool = True
    # No step comes closer than this to an obstacle surface, and the field's rho is measured from
    # it (the keep-out); set from robot_radius, not a file key.
    robot_radius_m: float = 0.0
    # The clearance the goal-line shortcut (and the escape's side probe) asks of a line, m; None:
    # robot_radius_m and a quarter of the standoff's margin. Not a file key: the route sets it
    # while the goal is one of its corners, to which it has checked a line that keeps the
    # keep-out (a quarter of the standoff's margin does not fit through a door).
    goal_line_clearance_m: float | None = None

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
            elif key in ("escape", "route"):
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
