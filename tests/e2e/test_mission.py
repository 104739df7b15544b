"""A mission flown by the `apf-companion run` process, ended by SIGTERM, under a notify socket.

One flight (module fixture), asserted by the tests below one behaviour at a time: two waypoints
from the config flown in order; a goal from Zenoh replaced by another mid-flight; a cancel that
holds; then, while flying to a last goal, SIGTERM. The daemon runs as systemd would run it:
NOTIFY_SOCKET on a real unix datagram socket, WATCHDOG_USEC and WATCHDOG_PID naming its own pid.
The stub's side of the story (its log, its truth, its setpoint counter) is the judge of motion.
"""

from __future__ import annotations

import signal
import tempfile
import time
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from sitl.runner import Truth
from tests.e2e.rig import NotifySocket, is_hold, rig

# The module's tests share one flight (a module fixture): pytest-xdist keeps them on one
# worker.
pytestmark = pytest.mark.xdist_group("mission-flight")

WAYPOINTS = ([2.0, 0.0], [2.0, 2.0])
ALTITUDE_M = 2.0  # the rig's takeoff altitude: 2-D waypoints are flown there
FIRST_GOAL = [9.0, 2.0, -ALTITUDE_M]  # replaced before the vehicle gets there
SECOND_GOAL = [3.0, 7.0, -ALTITUDE_M]  # cancelled before the vehicle gets there
LAST_GOAL = [3.0, 0.0, -ALTITUDE_M]  # SIGTERM on the way
WATCHDOG_USEC = 1_000_000  # WATCHDOG=1 expected every 0.25 s
GUIDED_TIMEOUT_S = 3.0  # ArduPilot's GUID_TIMEOUT: a velocity target older than this is dropped
MAX_ACCEL_M_S2 = 3.0  # control.max_accel_m_s2 of the rig's config: the stop point's braking
STOP_S = 2.0  # from at most 3 m/s at 3 m/s^2 to rest, and settled


@dataclass
class Flight:
    """What the flight left behind for the tests to judge."""

    statuses: list[dict[str, Any]]
    sitl_log: list[dict[str, Any]]
    notify_lines: list[str]
    notify_arrivals: list[tuple[float, str]]
    output: list[str]
    exit_code: int
    at_wp2: dict[str, Any]  # the status that said the last waypoint was reached
    first_goal_seen: dict[str, Any]  # the status on the way to FIRST_GOAL, just before replacing
    after_cancel: Truth  # the stub's truth a while after the cancel
    at_sigterm: Truth
    at_exit: Truth  # the stub's truth once the process had exited
    after_sigterm: Truth  # STOP_S + GUIDED_TIMEOUT_S and more of simulated time after the exit


def _near(a: Any, b: Any, tol: float) -> bool:
    return bool(np.linalg.norm(np.asarray(a, dtype=float) - np.asarray(b, dtype=float)) < tol)


@pytest.fixture(scope="module")
def flight(tmp_path_factory: pytest.TempPathFactory) -> Iterator[Flight]:
    tmp = tmp_path_factory.mktemp("mission")
    with tempfile.TemporaryDirectory(prefix="apf-") as sock_dir, rig(tmp) as r:
        notify = NotifySocket(Path(sock_dir))
        try:
            r.start_daemon_process(
                {"mission": {"waypoints": [list(w) for w in WAYPOINTS]}},
                env={"NOTIFY_SOCKET": notify.path},
                watchdog_usec=WATCHDOG_USEC,
            )
            at_wp2 = r.wait_status(
                lambda s: s["state"] == "reached" and _near(s["goal"][:2], WAYPOINTS[1], 1e-6),
                "the last waypoint reached",
            )

            r.publish_goal({"position": FIRST_GOAL})
            first_goal_seen = r.wait_status(
                lambda s: (
                    s["state"] == "navigating"
                    and _near(s["goal"], FIRST_GOAL, 1e-6)
                    and s["position"][0] > 3.5
                ),
                "on the way to the first goal",
            )
            r.publish_goal({"position": SECOND_GOAL})
            r.wait_status(
                lambda s: _near(s["goal"], SECOND_GOAL, 1e-6) and s["position"][1] > 4.0,
                "on the way to the second goal",
            )
            r.publish_goal({"cancel": True})
            r.wait_state("holding")
            time.sleep(2.0)  # long enough to stop from 3 m/s at 3 m/s^2
            after_cancel = r.sitl.truth()

            r.publish_goal({"position": LAST_GOAL})
            r.wait_status(
                lambda s: (
                    s["state"] == "navigating"
                    and _near(s["goal"], LAST_GOAL, 1e-6)
                    and float(np.linalg.norm(s["velocity"])) > 1.5
                ),
                "flying fast to the last goal",
            )
            at_sigterm = r.sitl.truth()
            assert r.process is not None
            r.process.send_signal(signal.SIGTERM)
            exit_code = r.wait_process()
            at_exit = r.sitl.truth()
            # Judged in simulated time: the stub's clock, whatever this machine's load.
            deadline = time.monotonic() + 30.0
            while r.sitl.truth().t < at_exit.t + STOP_S + GUIDED_TIMEOUT_S + 0.5:
                assert time.monotonic() < deadline, "the stub's clock stalled"
                time.sleep(0.1)
            after_sigterm = r.sitl.truth()
            time.sleep(0.3)  # the notify socket's reader takes the last datagram
            yield Flight(
                statuses=r.status.all(),
                sitl_log=r.sitl_log(),
                notify_lines=notify.lines(),
                notify_arrivals=notify.arrivals(),
                output=list(r.process_output),
                exit_code=exit_code,
                at_wp2=at_wp2,
                first_goal_seen=first_goal_seen,
                after_cancel=after_cancel,
                at_sigterm=at_sigterm,
                at_exit=at_exit,
                after_sigterm=after_sigterm,
            )
        finally:
            notify.close()


def _ticks(flight: Flight) -> list[dict[str, Any]]:
    return [line for line in flight.sitl_log if "position" in line and "event" not in line]


def _closest_time(ticks: list[dict[str, Any]], point: list[float]) -> tuple[float, float]:
    """(simulated time, horizontal distance) of the vehicle's closest approach to ``point``."""
    xy = np.array([t["position"][:2] for t in ticks])
    distances = np.linalg.norm(xy - np.asarray(point), axis=1)
    i = int(np.argmin(distances))
    return float(ticks[i]["t"]), float(distances[i])


def test_waypoints_flown_in_order(flight: Flight) -> None:
    """The vehicle passes the first waypoint before it reaches the second, at the takeoff
    altitude, and the daemon says `reached` at the second one."""
    ticks = _ticks(flight)
    t1, d1 = _closest_time(ticks, list(WAYPOINTS[0]))
    t2, d2 = _closest_time(ticks, list(WAYPOINTS[1]))
    assert d1 < 0.4 and d2 < 0.4
    assert t1 < t2
    assert _near(flight.at_wp2["position"][:2], WAYPOINTS[1], 0.4)
    assert abs(flight.at_wp2["position"][2] + ALTITUDE_M) < 0.4


def test_replaced_goal_is_followed_and_the_old_one_never_reached(flight: Flight) -> None:
    """A goal published on Zenoh mid-flight replaces the one being flown: the vehicle turns to
    it and never gets near the first."""
    assert flight.first_goal_seen["position"][0] > 3.5
    xs = np.array([t["position"][0] for t in _ticks(flight)])
    assert xs.max() < FIRST_GOAL[0] - 2.0
    goals = [tuple(s["goal"]) for s in flight.statuses if s["goal"] is not None]
    first, second = tuple(FIRST_GOAL), tuple(SECOND_GOAL)
    assert goals.index(second) > goals.index(first)


def test_cancel_holds_short_of_the_goal(flight: Flight) -> None:
    """A cancel on Zenoh puts the daemon in `holding` with the reason, and the vehicle stops
    where it was, short of the goal it was flying to."""
    holding = [s for s in flight.statuses if s["state"] == "holding"]
    assert holding and holding[0]["reason"] == "cancelled by the operator"
    truth = flight.after_cancel
    assert float(np.linalg.norm(truth.velocity)) < 0.2
    assert not _near(truth.position[:2], SECOND_GOAL[:2], 1.0)
    assert truth.position[1] > 4.0


def _setpoints(flight: Flight) -> list[dict[str, Any]]:
    return [e for e in flight.sitl_log if e.get("event") == "setpoint"]


def _final_hold(flight: Flight) -> dict[str, Any]:
    """The stub's record of the last setpoint it was sent."""
    setpoints = _setpoints(flight)
    assert setpoints, "the stub logged no setpoints"
    return setpoints[-1]


def _stop_point(ticks: list[dict[str, Any]], t: float) -> tuple[Any, float]:
    """Where the vehicle (by the stub's log at simulated time ``t``) comes to rest braking at the
    rig's deceleration, p + v|v| / 2a, and its speed then."""
    then = min(ticks, key=lambda tick: abs(tick["t"] - t))
    speed = float(np.linalg.norm(then["velocity"]))
    factor = speed / (2 * MAX_ACCEL_M_S2)
    return np.add(then["position"], np.multiply(then["velocity"], factor)), speed


def test_sigterm_exits_0_after_stopping_the_stream(flight: Flight) -> None:
    """SIGTERM ends `apf-companion run` with exit code 0; the last setpoint the vehicle gets is
    one position-only hold at its stop point as it was then (its own truth, p + v|v| / 2a), the
    only setpoint there since the signal (the others are the planner's carrots, ahead of it);
    nothing reaches it after the process has exited."""
    assert flight.exit_code == 0, "\n".join(flight.output[-20:])
    ticks = _ticks(flight)
    after_signal = [e for e in _setpoints(flight) if e["t"] >= flight.at_sigterm.t]
    at_stop = [e for e in after_signal if _near(e["target"], _stop_point(ticks, e["t"])[0], 0.3)]
    assert len(at_stop) == 1, (at_stop, after_signal)
    last = _final_hold(flight)
    assert last is at_stop[0] and is_hold(last) and last["outcome"] == "followed"
    assert _stop_point(ticks, last["t"])[1] > 1.0  # it was still flying when the hold arrived
    # The process had exited by at_exit; a datagram in flight is handled within a tick or two.
    assert last["t"] <= flight.at_exit.t + 0.1, (last, flight.at_exit.t)
    assert any("final hold" in line for line in flight.output)


def test_sigterm_leaves_the_vehicle_holding_where_it_was(flight: Flight) -> None:
    """The last setpoint is a position-only hold ahead of the vehicle by its braking distance:
    the vehicle stops there and stays, by its own log, for more than ArduPilot's velocity-target
    timeout of simulated time, in GUIDED and armed."""
    before, after = flight.at_sigterm, flight.after_sigterm
    assert float(np.linalg.norm(before.velocity)) > 1.0  # it was flying when told to stop
    assert float(np.linalg.norm(after.velocity)) < 0.1
    last = _final_hold(flight)
    assert is_hold(last)
    # where it was: its stop point when the hold arrived (not a carrot ahead, not the goal)
    assert _near(last["target"], _stop_point(_ticks(flight), last["t"])[0], 0.3), last
    assert not _near(last["target"][:2], LAST_GOAL[:2], 1.0)
    stopped_by = last["t"] + 2.0  # from at most 3 m/s at 3 m/s^2, and settled
    assert after.t - stopped_by > GUIDED_TIMEOUT_S
    still = [t for t in _ticks(flight) if t["t"] >= stopped_by]
    assert still and all(_near(t["position"], last["target"], 0.15) for t in still), still[-1]
    timeouts = [e for e in flight.sitl_log if e.get("event") == "guided_timeout"]
    assert timeouts == []
    assert after.mode == "GUIDED" and after.armed


def test_notify_socket_protocol(flight: Flight) -> None:
    """The daemon speaks sd_notify: READY=1 first, STATUS= with each state, WATCHDOG=1 from the
    loop throughout the flight, never a watchdog interval apart (WATCHDOG_PID is its own pid),
    STOPPING=1 last."""
    lines = flight.notify_lines
    assert lines[0] == "READY=1"
    statuses = [line for line in lines if line.startswith("STATUS=")]
    assert "STATUS=holding: cancelled by the operator" in statuses
    assert any(line.startswith("STATUS=navigating") for line in statuses)
    assert any(line.startswith("STATUS=reached") for line in statuses)
    # The daemon sends WATCHDOG=1 every quarter of WATCHDOG_USEC, from READY=1 to STOPPING=1:
    # judged by the count over the span (at least half the quarters), and no gap longer than
    # three intervals (systemd's own test is one; the room is for a loaded machine's stalls).
    stamps = [at for at, line in flight.notify_arrivals if line in ("READY=1", "WATCHDOG=1")]
    stamps.append(next(at for at, line in flight.notify_arrivals if line == "STOPPING=1"))
    interval_s = WATCHDOG_USEC / 1e6
    quarters = (stamps[-1] - stamps[0]) / (interval_s / 4)
    assert len(stamps) > 10 and len(stamps) >= 0.5 * quarters, (len(stamps), quarters)
    assert max(np.diff(stamps)) < 3 * interval_s, np.diff(stamps)
    assert lines[-1] == "STOPPING=1"
