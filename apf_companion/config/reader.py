"""Reading a config document: the error that lists every problem (:class:`ConfigErrors`), and
:class:`_Reader`, whose getters check one value each, record what is wrong under its key path and
go on with the default, so that the rest of the document is still checked.

Owns the wording of every type and range error. Imports only errors of ours; no section module,
no yaml, no file access (a file name is only resolved against the config's directory).
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

from apf_companion.errors import ConfigError

Point = tuple[float, ...]


class ConfigErrors(ConfigError):  # noqa: N818  # the name the brief and check-config use
    """Every problem found in one config document; ``errors`` lists them in document order."""

    def __init__(self, errors: Sequence[ConfigError]) -> None:
        self.errors: list[ConfigError] = list(errors)
        first = self.errors[0] if self.errors else ConfigError("", "invalid config")
        super().__init__(first.path, first.reason)
        # The message lists all of them, one a line, so a plain str(exc) is already complete.
        self.args = ("\n".join(str(error) for error in self.errors),)

    def __str__(self) -> str:
        return str(self.args[0])


# Characters with a meaning in Zenoh key expressions: not allowed in one chunk of ours.
_KEYEXPR_SPECIAL = frozenset("/*$?#")


class _Reader:
    """Collects errors while reading values; each getter returns the default after an error, so
    that the rest of the document is still checked."""

    def __init__(self) -> None:
        self.errors: list[ConfigError] = []

    def fail(self, path: str, reason: str) -> None:
        self.errors.append(ConfigError(path, reason))

    def section(self, data: Any, path: str, keys: Sequence[str]) -> dict[str, Any]:
        if data is None:
            return {}
        if not isinstance(data, Mapping):
            self.fail(path, f"expected a mapping, got {_kind(data)}")
            return {}
        known: dict[str, Any] = {}
        for key, value in data.items():
            if not isinstance(key, str):
                self.fail(f"{path}.{key}", "keys must be strings")
            elif key not in keys:
                self.fail(f"{path}.{key}", f"unknown key (one of {', '.join(keys)})")
            else:
                known[key] = value
        return known

    def number(
        self,
        data: Mapping[str, Any],
        key: str,
        path: str,
        default: float,
        *,
        minimum: float | None = None,
        exclusive: bool = False,
        maximum: float | None = None,
    ) -> float:
        if key not in data:
            return default
        value = self.real(data[key], f"{path}.{key}", minimum=minimum, exclusive=exclusive)
        if value is None:
            return default
        if maximum is not None and value > maximum:
            self.fail(f"{path}.{key}", f"must be <= {maximum}, got {value}")
            return default
        return value

    def optional_number(
        self,
        data: Mapping[str, Any],
        key: str,
        path: str,
        *,
        minimum: float | None = None,
        exclusive: bool = False,
    ) -> float | None:
        if data.get(key) is None:
            return None
        return self.real(data[key], f"{path}.{key}", minimum=minimum, exclusive=exclusive)

    def real(
        self, value: Any, where: str, *, minimum: float | None = None, exclusive: bool = False
    ) -> float | None:
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            self.fail(where, f"expected a number, got {_kind(value)}")
            return None
        number = float(value)
        if not math.isfinite(number):
            self.fail(where, f"must be finite, got {number}")
            return None
        if minimum is not None:
            if exclusive and number <= minimum:
                self.fail(where, f"must be > {_fmt(minimum)}, got {_fmt(number)}")
                return None
            if not exclusive and number < minimum:
                self.fail(where, f"must be >= {_fmt(minimum)}, got {_fmt(number)}")
                return None
        return number

    def integer(
        self, data: Mapping[str, Any], key: str, path: str, default: int, low: int, high: int
    ) -> int:
        if key not in data:
            return default
        value = data[key]
        where = f"{path}.{key}"
        if isinstance(value, bool) or not isinstance(value, int):
            self.fail(where, f"expected a whole number, got {_kind(value)}")
            return default
        if not low <= value <= high:
            self.fail(where, f"must be in {low}..{high}, got {value}")
            return default
        return value

    def boolean(self, data: Mapping[str, Any], key: str, path: str, default: bool) -> bool:
        if key not in data:
            return default
        value = data[key]
        if not isinstance(value, bool):
            self.fail(f"{path}.{key}", f"must be true or false, got {_kind(value)}")
            return default
        return value

    def string(
        self, data: Mapping[str, Any], key: str, path: str, default: str, *, chunk: bool = False
    ) -> str:
        if key not in data:
            return default
        value = self.text(data[key], f"{path}.{key}", chunk=chunk)
        return default if value is None else value

    def text(self, value: Any, where: str, *, chunk: bool = False) -> str | None:
        if not isinstance(value, str):
            self.fail(where, f"expected a string, got {_kind(value)}")
            return None
        if not value.strip():
            self.fail(where, "must not be empty")
            return None
        if chunk and (_KEYEXPR_SPECIAL & set(value) or value != value.strip()):
            self.fail(where, f"must be one Zenoh key chunk (no / * $ ? # or spaces), got {value!r}")
            return None
        return value

    def choice(
        self, data: Mapping[str, Any], key: str, path: str, default: str, options: Sequence[str]
    ) -> str:
        if key not in data:
            return default
        value = data[key]
        if not isinstance(value, str) or value not in options:
            listed = " | ".join(options)
            self.fail(f"{path}.{key}", f"must be one of {listed}, got {value!r}")
            return default
        return value

    def strings(
        self, data: Mapping[str, Any], key: str, path: str, default: tuple[str, ...]
    ) -> tuple[str, ...]:
        if key not in data:
            return default
        value = data[key]
        where = f"{path}.{key}"
        if value is None:
            return ()
        if isinstance(value, str) or not isinstance(value, Sequence):
            self.fail(where, f"expected a list of strings, got {_kind(value)}")
            return default
        items: list[str] = []
        for index, item in enumerate(value):
            text = self.text(item, f"{where}[{index}]")
            if text is None:
                continue
            if "/" not in text:
                self.fail(
                    f"{where}[{index}]",
                    f"expected a Zenoh endpoint like tcp/host:port, got {text!r}",
                )
                continue
            items.append(text)
        return tuple(items)

    def point(self, value: Any, where: str) -> Point | None:
        if isinstance(value, str) or not isinstance(value, Sequence):
            self.fail(where, f"expected a point [x, y] or [x, y, z], got {_kind(value)}")
            return None
        if len(value) not in (2, 3):
            self.fail(where, f"expected 2 or 3 numbers, got {len(value)}")
            return None
        numbers = [self.real(item, f"{where}[{index}]") for index, item in enumerate(value)]
        if any(number is None for number in numbers):
            return None
        return tuple(float(number) for number in numbers if number is not None)


def _kind(value: Any) -> str:
    if value is None:
        return "null"
    if isinstance(value, bool):
        return f"boolean {value}".lower()
    if isinstance(value, (int, float, str)):
        return f"{type(value).__name__} {value!r}"
    return type(value).__name__


def _fmt(number: float) -> str:
    return f"{number:g}"


def _resolve(path_text: str | None, base_dir: Path | None) -> str | None:
    if path_text is None or base_dir is None:
        return path_text
    path = Path(path_text).expanduser()
    return str(path if path.is_absolute() else base_dir / path)
