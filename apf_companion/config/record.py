"""The ``record`` section: the flight recorder's directory, its file and total caps, and the
live view's port and address (README "Recording", docs/recording.md)."""

from __future__ import annotations

import ipaddress
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from apf_companion.config.reader import _Reader


@dataclass(frozen=True)
class RecordConfig:
    """``record.*``: off unless ``dir`` (a file) or ``live_port`` (the live view) is set."""

    dir: Path | None = None  # MCAP files go here, one per run (None: no file)
    max_file_mb: float = 64.0  # a file is closed and the next begun past this size, MB (10^6 B)
    max_total_mb: float = 1024.0  # the oldest flight-*.mcap files go past this total, MB
    live_port: int = 0  # Foxglove WebSocket live view, TCP port (0: off)
    live_host: str = "127.0.0.1"  # the live view's address: loopback unless told otherwise

    @property
    def enabled(self) -> bool:
        return self.dir is not None or self.live_port != 0


def _record(r: _Reader, data: Any, base: Path | None) -> RecordConfig:
    path = "record"
    keys = ("dir", "max_file_mb", "max_total_mb", "live_port", "live_host")
    d = r.section(data, path, keys)
    base_record = RecordConfig()
    directory: Path | None = None
    if d.get("dir") is not None:
        text = r.text(d["dir"], f"{path}.dir")
        if text is not None:
            directory = Path(text).expanduser()
            if base is not None and not directory.is_absolute():
                directory = base / directory
    max_file = r.number(
        d, "max_file_mb", path, base_record.max_file_mb, minimum=0.0, exclusive=True
    )
    max_total = r.number(
        d, "max_total_mb", path, base_record.max_total_mb, minimum=0.0, exclusive=True
    )
    if "max_total_mb" in d and max_total < max_file:
        r.fail(
            f"{path}.max_total_mb",
            f"{max_total:g} is below record.max_file_mb ({max_file:g}): a file could not be kept",
        )
    port = r.integer(d, "live_port", path, 0, 0, 65535)
    host = r.string(d, "live_host", path, base_record.live_host)
    try:
        ipaddress.ip_address(host)
    except ValueError:
        r.fail(f"{path}.live_host", f"expected an IP address to bind to, got {host!r}")
        host = base_record.live_host
    return RecordConfig(
        dir=directory, max_file_mb=max_file, max_total_mb=max_total, live_port=port, live_host=host
    )
