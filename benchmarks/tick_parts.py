"""Where the daemon's CPU goes, part by part: budget.py's flight (the same stub, leg, feeds and
config), the daemon started through `benchmarks/timed_daemon.py`, which counts the thread CPU
time of each part of the tick and of the MAVLink reader (its PARTS), and of the garbage
collector's passes (GC_PARTS), as the daemon runs.

Per shape (idle on the ground, then flying with no feed and with each of budget.py's feeds),
over a window: each part's CPU in ms per tick (tick = one control period, 1/20 s) and its calls
per tick, and the process's CPU from /proc beside it. The figures are what the parts cost where
they run, cold: a tick comes every 50 ms, and by then its code and data are out of the caches, so
a part costs several times what the same call costs in a loop of a micro-benchmark (the
72-sector OBSTACLE_DISTANCE: 75 us a message in a loop, 0.7-1 ms in the daemon). The counters
cost about a microsecond a call: a few percent of the figures.

    .venv/bin/python benchmarks/tick_parts.py [--window S] [SHAPE ...]   # idle none scan ...
"""

from __future__ import annotations

import argparse
import json
import os
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from benchmarks import loop  # after the path set-up above
from benchmarks.budget import CONTROL_HZ, SETTLE_S, SHAPES, BudgetBench
from benchmarks.timed_daemon import GC_PARTS, PARTS

RUNNER = Path(__file__).resolve().parent / "timed_daemon.py"
ALL_SHAPES = ("idle", *(shape for _, shape, _ in SHAPES))
LABELS = (*(label for _, _, label in PARTS), *GC_PARTS)


class PartsBench(BudgetBench):
    """budget.py's bench with the daemon run by timed_daemon.py, its counters in ``out``."""

    def __init__(self, tmp: Path) -> None:
        self.out = tmp / "parts.json"
        original = subprocess.Popen

        def popen(command: Any, *args: Any, **kwargs: Any) -> Any:
            if isinstance(command, list) and command[1:3] == ["-m", "apf_companion"]:
                command = [command[0], str(RUNNER), *command[3:]]
                kwargs["env"] = {**os.environ, "APF_TIMED_OUT": str(self.out)}
            return original(command, *args, **kwargs)

        loop.subprocess.Popen = popen  # type: ignore[assignment]  # only this bench's start
        try:
            super().__init__(tmp)
        finally:
            loop.subprocess.Popen = original  # type: ignore[assignment]

    def counters(self) -> dict[str, list[float]]:
        """The daemon's counters now (it writes them on SIGUSR1)."""
        before = self.out.stat().st_mtime_ns if self.out.exists() else 0
        self.daemon.send_signal(signal.SIGUSR1)
        deadline = time.monotonic() + 5.0
        while time.monotonic() < deadline:
            if self.out.exists() and self.out.stat().st_mtime_ns != before:
                return json.loads(self.out.read_text(encoding="utf-8"))  # type: ignore[no-any-return]
            time.sleep(0.02)
        raise RuntimeError("the timed daemon wrote no counters")

    def measure_parts(self, window_s: float) -> tuple[float, dict[str, tuple[float, float]]]:
        """(process CPU %, part -> (ms per tick, calls per tick)) over ``window_s``."""
        first = self.counters()
        cpu0, t0 = self.proc.cpu_s(), time.monotonic()
        time.sleep(window_s)
        cpu1, t1 = self.proc.cpu_s(), time.monotonic()
        last = self.counters()
        ticks = (t1 - t0) * CONTROL_HZ
        parts = {
            label: (
                1e3 * (last[label][0] - first[label][0]) / ticks,
                (last[label][1] - first[label][1]) / ticks,
            )
            for label in LABELS
        }
        return 100.0 * (cpu1 - cpu0) / (t1 - t0), parts


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=(__doc__ or "").split("\n\n")[0])
    parser.add_argument("--window", type=float, default=10.0, help="window per shape, s")
    parser.add_argument("shapes", nargs="*", help=f"of {', '.join(ALL_SHAPES)} (default: all)")
    args = parser.parse_args(argv)
    shapes = args.shapes or list(ALL_SHAPES)
    unknown = [s for s in shapes if s not in ALL_SHAPES]
    if unknown:
        parser.error(f"unknown shape {unknown[0]!r} (of {', '.join(ALL_SHAPES)})")
    results: dict[str, tuple[float, dict[str, tuple[float, float]]]] = {}
    with tempfile.TemporaryDirectory(prefix="apf-parts-") as tmp:
        bench = PartsBench(Path(tmp))
        try:
            bench.wait(lambda s: s["state"] == "idle", "idle")
            time.sleep(1.0)
            if "idle" in shapes:
                results["idle"] = bench.measure_parts(args.window)
            flying = [s for s in shapes if s != "idle"]
            if flying:
                bench.fly()
            for shape in flying:
                bench.feed_conn.send(shape)
                time.sleep(SETTLE_S)
                results[shape] = bench.measure_parts(args.window)
                bench.feed_conn.send("stop")
                bench.feed_conn.recv()
        finally:
            bench.close()
    names = list(results)
    print(f"the daemon's parts, CPU ms per tick (20 Hz; calls per tick), {args.window:g} s a shape")
    print(f"{'part':40s} | " + " | ".join(f"{n:>14s}" for n in names))
    print("-" * (43 + 17 * len(names)))
    print(f"{'the process, /proc (% of a core)':40s} | " + " | ".join(
        f"{results[n][0]:13.2f}%" for n in names
    ))  # fmt: skip
    for label in LABELS:
        cells = [results[n][1][label] for n in names]
        print(f"{label:40s} | " + " | ".join(f"{ms:6.3f} ({c:4.2f})" for ms, c in cells))
    return 0


if __name__ == "__main__":
    sys.exit(main())
