"""The errors raised on bad input; each message names where (a key path or a field) and why."""

from __future__ import annotations


class InputError(ValueError):
    """Input that cannot be used. `path` names the field (e.g. ``obstacles[3].r``)."""

    def __init__(self, path: str, reason: str) -> None:
        self.path = path
        self.reason = reason
        super().__init__(f"{path}: {reason}" if path else reason)


class ReportError(InputError):
    """An obstacle report or goal command from Zenoh that cannot be used; rejected whole."""


class ScenarioError(InputError):
    """A scenario file that cannot be used."""


class ConfigError(InputError):
    """A daemon config file with a wrong key, type or value; the path is the key path."""
