"""`apf-companion` with CPU counters round the parts of its tick and of the MAVLink reader: the
runner `benchmarks/tick_parts.py` starts the daemon through (never imported by the product).

Each part listed in PARTS is wrapped where it is looked up (a method of its class, or a name in
the module that calls it), and adds the calling thread's CPU time (CLOCK_THREAD_CPUTIME_ID: user
and system, of that thread only) and one call to its counter. Parts nest (the tick holds the
planner's step): a part's time includes the parts it calls. SIGUSR1 writes the counters so far to
the file named by $APF_TIMED_OUT (JSON: part -> [CPU s, calls]), so the runner can take the
difference over a window; the same is written at exit.

    python benchmarks/timed_daemon.py run --config FILE     # as apf-companion run
"""

from __future__ import annotations

import importlib
import json
import os
import signal
import sys
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

# (module, attribute path, label): the class method or module-level name to wrap.
PARTS: tuple[tuple[str, str, str], ...] = (
    ("apf_companion.daemon.core", "Daemon._tick", "tick (main thread)"),
    ("apf_companion.daemon.core", "Daemon._ingest", "  ingest (tick and wakes)"),
    ("apf_companion.fusion.core", "Fusion.ingest", "    report decode + accept"),
    ("apf_companion.fusion.core", "Fusion.ingest_ros2", "    ROS 2 decode + place + accept"),
    ("apf_companion.fusion.core", "Fusion.ros2_reach", "    ROS 2 reach (a look on a wake)"),
    ("apf_companion.links.zenoh", "ZenohLink.drain", "    Zenoh drain"),
    ("apf_companion.fusion.core", "Fusion.snapshot", "  fusion snapshot (index build)"),
    ("apf_companion.daemon.core", "service.tick", "  service.tick"),
    ("apf_companion.service.decide", "_keep_route", "    route keep / ask"),
    ("apf_companion.service.decide", "_navigate", "    carrot walk (_navigate)"),
    ("apf_companion.daemon.core", "service.give_way", "  fleet give-way"),
    ("apf_companion.proximity.bridge", "ProximityBridge.send", "  OBSTACLE_DISTANCE out"),
    ("apf_companion.proximity.bridge", "ProximityBridge.ingest", "  proximity in"),
    ("apf_companion.daemon.core", "Daemon._publish", "  state + status out"),
    ("apf_companion.links.mavlink.link", "MavlinkLink.send_position_target", "  setpoint out"),
    ("apf_companion.links.mavlink.link", "MavlinkLink.state", "  vehicle state snapshot"),
    ("apf_companion.daemon.core", "Daemon._record_pose", "  pose history"),
    ("apf_companion.links.mavlink.link", "MavlinkLink._drain", "reader: drain (reader thread)"),
    ("pymavlink.dialects.v20.ardupilotmega", "MAVLink.parse_buffer", "  pymavlink parse"),
    ("apf_companion.links.mavlink.link", "MavlinkLink._handle", "  handle a message"),
    ("apf_companion.links.zenoh", "ZenohLink._on_report", "Zenoh report callback"),
)

# The cyclic garbage collector's passes, by generation (`_count_gc`).
GC_PARTS = tuple(f"gc pass, generation {g}" for g in range(3))

_counters: dict[str, list[float]] = {}


def _wrap(module_name: str, path: str, label: str) -> None:
    owner: Any = importlib.import_module(module_name)
    *parents, name = path.split(".")
    for parent in parents:
        owner = getattr(owner, parent)
    original: Callable[..., Any] = getattr(owner, name)
    counter = _counters.setdefault(label, [0.0, 0])
    clock = time.thread_time

    def timed(*args: Any, **kwargs: Any) -> Any:
        start = clock()
        try:
            return original(*args, **kwargs)
        finally:
            counter[0] += clock() - start
            counter[1] += 1

    setattr(owner, name, timed)


def _count_gc() -> None:
    """The cyclic garbage collector's passes, per generation, as parts of their own (a pass
    runs in whichever thread's allocation triggered it, inside the part that was running)."""
    import gc

    started: list[float] = [0.0]
    for label in GC_PARTS:
        _counters[label] = [0.0, 0]

    def on_gc(phase: str, info: dict[str, int]) -> None:
        if phase == "start":
            started[0] = time.thread_time()
            return
        counter = _counters[GC_PARTS[info["generation"]]]
        counter[0] += time.thread_time() - started[0]
        counter[1] += 1

    gc.callbacks.append(on_gc)


def _dump(*_: object) -> None:
    out = os.environ.get("APF_TIMED_OUT")
    if out:
        tmp = f"{out}.tmp"
        Path(tmp).write_text(json.dumps(_counters), encoding="utf-8")
        os.replace(tmp, out)


def main() -> int:
    for part in PARTS:
        _wrap(*part)
    _count_gc()
    signal.signal(signal.SIGUSR1, _dump)
    from apf_companion.cli import main as cli_main

    try:
        return cli_main(sys.argv[1:])
    finally:
        _dump()


if __name__ == "__main__":
    sys.exit(main())
