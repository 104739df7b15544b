"""The errors raised on bad input; each message names where (a key path or a field) and why;
and `LinkUnavailableError`, a link that cannot be opened at start."""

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


class LinkUnavailableError(RuntimeError):
    """A link that cannot be opened at start (a Zenoh client whose router is not there): the
    message says which and why; `run` exits 1 with it (systemd restarts the unit)."""
