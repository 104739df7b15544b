"""`apf-companion report`: a recorded `Flight`'s summary, as a person debugging a flight at the
field asks for it: how long, how far, how close to what was fused, how long in each state,
every hold with its reason, every rejected input. Pure: a function of the flight.
"""

from __future__ import annotations

import math
from collections import Counter
from dataclasses import dataclass
from typing import Any

import numpy as np

from apf_companion.record.read import Flight

MAX_LISTED = 10  # holds and rejection reasons printed one a line; the rest counted


@dataclass(frozen=True)
class Hold:
    at_s: float  # seconds from the start of the recording
    duration_s: float
    reason: str | None


@dataclass(frozen=True)
class Summary:
    """The report's figures (seconds from the recording's start; metres)."""

    files: tuple[str, ...]
    vehicle: str | None
    duration_s: float
    path_length_m: float
    start: tuple[float, ...] | None
    end: tuple[float, ...] | None
    min_clearance_m: float | None  # the service's nearest_obstacle, over the statuses
    min_clearance_at_s: float | None
    time_in_state_s: dict[str, float]
    holds: tuple[Hold, ...]
    rejected: int
    rejected_reasons: tuple[tuple[str, int], ...]  # "<input>: <reason>", count; most first
    final_state: str | None
    log_lines: dict[str, int]
    cut_short: tuple[str, ...]
    dropped: int | None  # records the recorder dropped (its last status), None if unknown

    def as_dict(self) -> dict[str, Any]:
        return {
            "files": list(self.files),
            "vehicle": self.vehicle,
            "duration_s": self.duration_s,
            "path_length_m": self.path_length_m,
            "start": None if self.start is None else list(self.start),
            "end": None if self.end is None else list(self.end),
            "min_clearance_m": self.min_clearance_m,
            "min_clearance_at_s": self.min_clearance_at_s,
            "time_in_state_s": self.time_in_state_s,
            "holds": [
                {"at_s": h.at_s, "duration_s": h.duration_s, "reason": h.reason} for h in self.holds
            ],
            "rejected": self.rejected,
            "rejected_reasons": [{"reason": r, "count": n} for r, n in self.rejected_reasons],
            "final_state": self.final_state,
            "log_lines": self.log_lines,
            "cut_short": list(self.cut_short),
            "recorder_dropped": self.dropped,
        }


def state_intervals(flight: Flight) -> list[tuple[str, float, float, str | None]]:
    """(state, from unix s, to unix s, reason) over the recording: the first state is the
    first change's ``from`` (or the first status's state), each change starts the next."""
    if not math.isfinite(flight.start_s):
        return []
    first = None
    if flight.changes:
        first = flight.changes[0]["from"]
    elif flight.statuses:
        first = flight.statuses[0]["state"]
    if first is None:
        return []
    out: list[tuple[str, float, float, str | None]] = []
    state, since, reason = first, flight.start_s, None
    for change in flight.changes:
        at = max(float(change["stamp"]), since)
        out.append((state, since, at, reason))
        state, since, reason = change["to"], at, change.get("reason")
    out.append((state, since, max(flight.end_s, since), reason))
    return out


def summarize(flight: Flight) -> Summary:
    """The report of ``flight``."""
    start = flight.start_s if math.isfinite(flight.start_s) else 0.0
    duration = flight.end_s - flight.start_s if math.isfinite(flight.start_s) else 0.0
    positions = flight.positions
    length = (
        float(np.linalg.norm(np.diff(positions, axis=0), axis=1).sum()) if len(positions) else 0.0
    )
    clearance, clearance_at = None, None
    for status in flight.statuses:
        nearest = status.get("nearest_obstacle")
        if nearest is not None and (clearance is None or nearest < clearance):
            clearance, clearance_at = float(nearest), float(status["stamp"]) - start
    intervals = state_intervals(flight)
    time_in: dict[str, float] = {}
    holds = []
    for state, t0, t1, reason in intervals:
        time_in[state] = time_in.get(state, 0.0) + (t1 - t0)
        if state == "holding":
            holds.append(Hold(t0 - start, t1 - t0, reason))
    reasons = Counter(f"{r['input']}: {r['reason']}" for r in flight.rejected)
    vehicle = flight.statuses[-1].get("vehicle") if flight.statuses else None
    dropped = None
    if flight.statuses and isinstance(flight.statuses[-1].get("recorder"), dict):
        dropped = int(flight.statuses[-1]["recorder"].get("dropped", 0))
    return Summary(
        files=tuple(str(p) for p in flight.files),
        vehicle=vehicle,
        duration_s=duration,
        path_length_m=length,
        start=tuple(float(v) for v in positions[0]) if len(positions) else None,
        end=tuple(float(v) for v in positions[-1]) if len(positions) else None,
        min_clearance_m=clearance,
        min_clearance_at_s=clearance_at,
        time_in_state_s=time_in,
        holds=tuple(holds),
        rejected=len(flight.rejected),
        rejected_reasons=tuple(reasons.most_common()),
        final_state=intervals[-1][0] if intervals else None,
        log_lines=dict(flight.log_levels),
        cut_short=tuple(flight.cut_short),
        dropped=dropped,
    )


def _point(p: tuple[float, ...] | None) -> str:
    return "none" if p is None else "[" + ", ".join(f"{v:.2f}" for v in p) + "]"


def format_summary(summary: Summary) -> str:
    """The report as lines of text."""
    lines = [
        f"{', '.join(summary.files)}: {summary.duration_s:.1f} s"
        + (f", vehicle {summary.vehicle}" if summary.vehicle else "")
        + (f", ended {summary.final_state}" if summary.final_state else "")
    ]
    for cut in summary.cut_short:
        lines.append(f"  cut short (the daemon did not close it): read up to its last whole "
                     f"chunk ({cut})")  # fmt: skip
    lines.append(
        f"path length {summary.path_length_m:.2f} m, from {_point(summary.start)} "
        f"to {_point(summary.end)} (local NED)"
    )
    if summary.min_clearance_m is None:
        lines.append("minimum clearance: nothing fused")
    else:
        lines.append(
            f"minimum clearance to the fused obstacles {summary.min_clearance_m:.2f} m "
            f"at {summary.min_clearance_at_s:.1f} s (surface distance, at the status rate)"
        )
    if summary.time_in_state_s:
        parts = [f"{state} {t:.1f} s" for state, t in summary.time_in_state_s.items()]
        lines.append("time per state: " + ", ".join(parts))
    lines.append(f"holds: {len(summary.holds)}")
    for hold in summary.holds[:MAX_LISTED]:
        lines.append(f"  at {hold.at_s:.1f} s for {hold.duration_s:.1f} s: {hold.reason or '-'}")
    if len(summary.holds) > MAX_LISTED:
        lines.append(f"  ... and {len(summary.holds) - MAX_LISTED} more")
    lines.append(f"rejected inputs: {summary.rejected}")
    for reason, count in summary.rejected_reasons[:MAX_LISTED]:
        lines.append(f"  {reason}" + (f" (x{count})" if count > 1 else ""))
    if len(summary.rejected_reasons) > MAX_LISTED:
        lines.append(f"  ... and {len(summary.rejected_reasons) - MAX_LISTED} more reasons")
    if summary.log_lines:
        levels = ", ".join(f"{name} {n}" for name, n in sorted(summary.log_lines.items()))
        lines.append(f"log lines: {sum(summary.log_lines.values())} ({levels})")
    if summary.dropped:
        lines.append(f"the recorder dropped {summary.dropped} records (a slow card?)")
    return "\n".join(lines)
