"""`apf-companion run`: the daemon, in five modules, and `check-link` beside it.

- `core`: the Daemon, its links' life cycle and the fixed-rate loop (ingest, tick, outputs).
- `bringup`: mode, arming and take-off, with the retries and the giving up.
- `inputs`: the service's settings and vehicle input from the config and the link's state.
- `status`: the status message and the loop's counters.
- `proximity`: OBSTACLE_DISTANCE out and the autopilot's own proximity sensors in.
- `check_link`: `apf-companion check-link`, the link opened as `run` opens it (not re-exported:
  the CLI imports it only for that command).

The package is the top of the product's layers: it may import every unit below it (DESIGN.md);
only the CLI and the demo import it.
"""

from apf_companion.daemon.bringup import BRING_UP_ATTEMPTS, BringUp
from apf_companion.daemon.core import Clock, Daemon, SystemClock
from apf_companion.daemon.inputs import (
    PX4_REACTION_TIME_S,
    control_mode_of,
    settings_from_config,
    vehicle_input,
)
from apf_companion.daemon.status import Counters

__all__ = [
    "BRING_UP_ATTEMPTS",
    "PX4_REACTION_TIME_S",
    "BringUp",
    "Clock",
    "Counters",
    "Daemon",
    "SystemClock",
    "control_mode_of",
    "settings_from_config",
    "vehicle_input",
]
