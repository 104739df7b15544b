"""The status message (docs/interfaces.md, plus a few more keys) from what one tick knew: the
link's vehicle state, the service's decision and state, the fused snapshot and the loop's counts.

Pure: builds a dict, publishes nothing (the loop encodes and sends it). Must not import zenoh,
pymavlink or systemd (`links.mavlink` only for its VehicleState type).
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from apf_companion.fusion import Snapshot
from apf_companion.links.mavlink import VehicleState
from apf_companion.service import Decision, ServiceState


@dataclass
class Counters:
    """What the loop did, for the status and the benchmarks."""

    ticks: int = 0
    replans: int = 0  # extra ticks for a report that brought an obstacle closer (<= 1 a period)
    dropped_ticks: int = 0  # periods missed because a tick overran
    wakes: int = 0  # times the Zenoh link woke the loop between ticks
    setpoints_sent: int = 0
    obstacle_distance_sent: int = 0  # OBSTACLE_DISTANCE messages to the autopilot
    rejected_goals: int = 0
    # apf/<vid>/state of vehicles that fleet.members does not list, ignored (the last such id)
    ignored_states: int = 0
    last_ignored_vehicle: str | None = None
    # samples the Zenoh link's latest-wins buffers overwrote or refused before the loop saw them
    inbound_dropped: dict[str, int] = field(default_factory=dict)


def status_message(
    *,
    vehicle_id: str,
    vs: VehicleState,
    decision: Decision,
    state: ServiceState,
    snapshot: Snapshot,
    last_error: str | None,
    counters: Counters,
    last_error_age_s: float | None = None,
    uptime_s: float,
    now_w: float,
    now_m: float = math.nan,
) -> dict[str, Any]:
    """The status of docs/interfaces.md, "Status". ``last_error`` is the most recent error, the
    daemon's own or the fusion's (the caller decides which), and ``last_error_age_s`` how long
    ago it happened (an error is kept until the next one, so its age says whether it is news);
    ``now_m`` (the monotonic clock the service's tick was given) ages the route."""
    sources = {
        name: {"age": src.age_at(now_w), "count": src.count, "policy": src.policy}
        for name, src in snapshot.sources.items()
    }
    nearest = decision.nearest_obstacle_m
    return {
        "vehicle": vehicle_id,
        "state": decision.state,
        "reason": decision.reason,
        "stamp": now_w,
        "position": _listed(vs.position_ned),
        "velocity": _listed(vs.velocity_ned),
        "goal": _listed(decision.goal),
        "setpoint": _listed(decision.setpoint),
        "nearest_obstacle": None if math.isinf(nearest) else nearest,
        "obstacle_count": snapshot.obstacle_count,
        "sources": sources,
        "rejected_reports": snapshot.rejected_reports,
        "rejected_goals": counters.rejected_goals,
        "last_error": last_error,
        "last_error_age": last_error_age_s,
        "stuck_events": state.stuck_events,
        "setpoints_sent": counters.setpoints_sent,
        "uptime": uptime_s,
        "mode": vs.mode,
        "armed": vs.armed,
        "flavor": vs.flavor,
        "planner_status": decision.planner_status,
        "dropped": _summed(snapshot.dropped, counters.inbound_dropped),
        "dropped_ticks": counters.dropped_ticks,
        "route": _route(decision, state, now_m),
        "fleet": {
            "vehicles": sorted(v.vid for v in snapshot.vehicles),
            "giving_way": decision.reason is not None and decision.reason.startswith("giving way"),
            "ignored_states": counters.ignored_states,
            "last_ignored": counters.last_ignored_vehicle,
        },
        "link": {
            "heartbeat_age": vs.heartbeat_age_s,
            "other_source": vs.counters.other_source,
            "bad_data": vs.counters.bad_data,
            "unsigned_dropped": vs.counters.unsigned_dropped,
            "bad_signature": vs.counters.bad_signature,
            "restarts": vs.counters.restarts,
            "other_address": vs.counters.other_address,
            "unsent": vs.counters.unsent,
            "address_moves": vs.counters.address_moves,
        },
    }


def _route(decision: Decision, state: ServiceState, now_m: float) -> dict[str, Any] | None:
    """``route: {"length_m", "waypoints", "age_s"}`` (CONTRACT section 4) while a route to the
    decision's goal is in force, ``note``: why there is none (``length_m`` null, no
    waypoints), and ``pending``: a replan is being made on the route thread. None with the route
    off, or no goal, or before the first route to the goal has come."""
    keeper = state.route
    if keeper is None or decision.goal is None or not np.array_equal(keeper.goal, decision.goal):
        return None
    route = keeper.route
    age = keeper.age_s(now_m)
    return {
        "length_m": None if route is None else route.length_m,
        "waypoints": [] if route is None else route.points.tolist(),
        "age_s": age if math.isfinite(age) else None,
        "note": keeper.planned.reason,
        "pending": state.route_request is not None,
    }


def _summed(*counts: Mapping[str, int]) -> dict[str, int]:
    total: dict[str, int] = {}
    for mapping in counts:
        for reason, count in mapping.items():
            total[reason] = total.get(reason, 0) + count
    return total


def _listed(values: Any) -> list[float] | None:
    if values is None:
        return None
    return [float(v) for v in values]
