"""The daemon's configuration: frozen dataclasses and the one loader (config/companion.yaml). Pure.

``parse_config(data)`` turns a decoded YAML document into a :class:`Config`; ``load_config(path)``
reads the file first. Every problem is collected (unknown keys, wrong types, out-of-range values),
each a :class:`ConfigError` naming its key path, and all of them are raised together as one
:class:`ConfigErrors`, so that ``check-config`` can print every one. Files named in the config
(the Zenoh JSON5 config, the signing key) are only resolved against the config's directory here;
they are opened by the links that use them.

The modules, bottom to top (each imports only those before it; ``tests/unit/test_layers.py``),
a section's record beside its parser, since the two change together:

- ``reader``: :class:`ConfigErrors` and the value reader that collects errors by key path;
- ``links``: the ``vehicle`` (MAVLink, signing) and ``zenoh`` sections;
- ``control``: the ``control`` (with the geofence), ``mission`` and ``status`` sections;
- ``feeds``: the ``feeds`` section (sources, limits);
- ``proximity``: the ``proximity`` section;
- ``ros2``: the ``ros2`` section (topics, mounts), which adds its sources' ttl to ``feeds``;
- ``record``: the ``record`` section (the flight recorder and its live view);
- ``load``: :class:`Config`, ``parse_config`` with the rules across sections, ``load_config``.

Every public name is importable from here, as from the single module this package replaces.
Of ours the package imports errors and the planner's parameters only; never codec, fusion,
service, links or daemon (they import it).
"""

from apf_companion.config.control import (
    DEFAULT_GOAL_LIMITS,
    ControlConfig,
    GeofenceConfig,
    GoalLimits,
    MissionConfig,
    StatusConfig,
    YawPolicy,
)
from apf_companion.config.feeds import FeedsConfig, FleetConfig, SourceConfig, SourcePolicy
from apf_companion.config.links import SigningConfig, VehicleConfig, ZenohConfig, serial_device
from apf_companion.config.load import Config, load_config, parse_config
from apf_companion.config.proximity import ProximityConfig
from apf_companion.config.reader import ConfigErrors, Point
from apf_companion.config.record import RecordConfig
from apf_companion.config.ros2 import (
    ROS2_TYPES,
    Mount,
    Ros2Config,
    Ros2Frame,
    Ros2Stamp,
    Ros2TopicConfig,
)

__all__ = [
    "DEFAULT_GOAL_LIMITS",
    "ROS2_TYPES",
    "Config",
    "ConfigErrors",
    "ControlConfig",
    "FeedsConfig",
    "FleetConfig",
    "GeofenceConfig",
    "GoalLimits",
    "MissionConfig",
    "Mount",
    "Point",
    "ProximityConfig",
    "RecordConfig",
    "Ros2Config",
    "Ros2Frame",
    "Ros2Stamp",
    "Ros2TopicConfig",
    "SigningConfig",
    "SourceConfig",
    "SourcePolicy",
    "StatusConfig",
    "VehicleConfig",
    "YawPolicy",
    "ZenohConfig",
    "load_config",
    "parse_config",
    "serial_device",
]
