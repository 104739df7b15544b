"""The control tick's timing while the route is replanned (issue 23): in the tick, on the
daemon's route thread in this process, or on that thread waiting for the daemon's planning
process.

A 20 Hz loop as the daemon's (`daemon.core`'s fixed deadlines) runs `service.tick` on the
49 x 49 m map of 49 rooms of `benchmarks/route_replan.py` (172 walls as segments, or the same
walls as 5,576 cloud points), the vehicle in the corner room, the goal in the opposite one; the
map is a new snapshot object every tick (as a moving sensor's feed makes it: the same walls), so
the route is replanned once a `route.REPLAN_PERIOD_S` as in flight. ``inline``: the plan made
inside the tick (the service's `route.keep`, as before the route thread); ``thread``: the
daemon's `RouteThread` plans, the tick only asks and takes (`route.ask` / `route.accept`);
``process``: the same thread hands each plan to the daemon's child process
(`daemon.route_process.ProcessPlanner`, as `apf-companion run` does), so scipy's search,
which holds the GIL for its whole call, runs in another interpreter. Per
tick: its duration, and how late it began after its deadline; a period is missed when a tick
begins a whole period late (the daemon's dropped_ticks).

    .venv/bin/python benchmarks/route_jitter.py [--seconds S] [--cloud]
"""

from __future__ import annotations

import argparse
import sys
import time
from dataclasses import replace
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from apf_companion import service
from apf_companion.config import parse_config
from apf_companion.daemon import settings_from_config
from apf_companion.daemon.route_process import ProcessPlanner
from apf_companion.daemon.route_thread import RouteThread
from apf_companion.geometry import ObstacleSet
from apf_companion.route import RouteRequest, warm_up
from apf_companion.service import ServiceState, VehicleInput
from benchmarks.route_replan import ROOM_M, as_cloud, as_segments, rooms

RATE_HZ = 20.0
ALT_M = -3.0


def run_loop(seconds: float, how: str, cloud: bool) -> tuple[list[float], list[float], int, int]:
    """(durations s, lateness s, missed periods, route plans) of a loop of ``seconds``."""
    walls = rooms(49.0, seed=1)
    prims = as_cloud(walls) if cloud else as_segments(walls)
    # Three snapshot objects in turn: never both the one planned on and the one last checked.
    maps = [ObstacleSet.build(prims, cell_size_m=1.0) for _ in range(3)]
    config = parse_config({"planner": {"g0": 1.0}, "mission": {"takeoff_altitude_m": 3.0}})
    settings = replace(settings_from_config(config), route_thread=how != "inline")
    start = np.array([ROOM_M / 2, ROOM_M / 2, ALT_M])
    goal = np.array([49.0 - ROOM_M / 2, 49.0 - ROOM_M / 2, ALT_M])
    state, error = service.set_waypoints(ServiceState(), (goal,), maps[0], settings.keep_out_m)
    assert error is None
    vehicle = VehicleInput(0.1, start, np.zeros(3), 0.02, 0.0, True, True)
    warm_up()
    planner = ProcessPlanner()
    if how == "process":
        planner.start()
        planner(RouteRequest(0, start, goal, maps[0], 0.0, settings.keep_out_m))  # its imports
    worker = RouteThread(plan=planner) if how == "process" else RouteThread()
    worker.start()
    submitted = None
    period = 1.0 / RATE_HZ
    durations: list[float] = []
    lateness: list[float] = []
    missed = 0
    plans = 0
    last_route = None
    began = time.monotonic()
    deadline = began
    k = 0
    try:
        while time.monotonic() - began < seconds:
            now = time.monotonic()
            lateness.append(max(now - deadline, 0.0))
            arrived = worker.take()
            if arrived is not None:
                state = service.route_arrived(state, arrived)
            _, state = service.tick(vehicle, maps[k % 3], None, state, settings, now)
            asked = state.route_request
            if asked is not None and asked is not submitted:
                worker.submit(asked)
                submitted = asked
            if state.route is not None and state.route is not last_route:
                if last_route is None or state.route.plans != last_route.plans:
                    plans += 1
                last_route = state.route
            # The vehicle stays put: every tick starts the carrot afresh (the worst case).
            state = replace(state, carrot=None)
            durations.append(time.monotonic() - now)
            k += 1
            deadline += period
            late = time.monotonic() - deadline
            if late > period:
                skipped = int(late / period)
                missed += skipped
                deadline += skipped * period
            pause = deadline - time.monotonic()
            if pause > 0:
                time.sleep(pause)
    finally:
        planner.close()
        worker.close()
    return durations, lateness, missed, plans


def _ms(values: list[float], q: float) -> float:
    return float(np.quantile(np.asarray(values), q)) * 1e3


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--seconds", type=float, default=20.0)
    parser.add_argument("--cloud", action="store_true", help="the walls as a cloud of points")
    args = parser.parse_args()
    print(
        f"{'how':7} {'ticks':>6} {'plans':>6} {'dur_med_ms':>10} {'dur_p99_ms':>10} "
        f"{'dur_max_ms':>10} {'late_p99_ms':>11} {'late_max_ms':>11} {'over_50ms':>9} {'missed':>6}"
    )
    for how in ("inline", "thread", "process"):
        durations, lateness, missed, plans = run_loop(args.seconds, how, args.cloud)
        over = sum(1 for d in durations if d > 1.0 / RATE_HZ)
        print(
            f"{how:7} {len(durations):>6} {plans:>6} "
            f"{_ms(durations, 0.5):>10.1f} {_ms(durations, 0.99):>10.1f} "
            f"{max(durations) * 1e3:>10.1f} {_ms(lateness, 0.99):>11.1f} "
            f"{max(lateness) * 1e3:>11.1f} {over:>9} {missed:>6}",
            flush=True,
        )


if __name__ == "__main__":
    main()
