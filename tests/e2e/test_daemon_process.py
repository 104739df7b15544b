"""The `apf-companion run` process against faults: a bad config, the autopilot dying and coming
back, a required obstacle feed going away.

The link-loss story is one flight (module fixture), asserted one behaviour per test: with the
stub's sensor as a *required* feed, the vehicle flies towards its goal; the stub is killed
mid-flight (``failsafe``) and restarted, on the ground at its start and disarmed (the flight is
over: the daemon does not re-arm by itself; the goal sent again, it flies from that fresh
position to the goal); then the stub is restarted without its sensor, so the feed's liveliness
token goes away (``holding``, with the reason in the status).
"""

from __future__ import annotations

import signal
import subprocess
import sys
import tempfile
import time
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from sitl.runner import Truth
from tests.e2e.rig import MASK_IGNORE_VELOCITY, REPO, NotifySocket, is_motion, rig

# The module's tests share one flight (a module fixture): pytest-xdist keeps them on one
# worker.
pytestmark = pytest.mark.xdist_group("outage-flight")

WORLDS = Path(__file__).parent / "worlds"
GOAL = [4.0, 0.0]
POST_X_M = 1.5  # the yard's post, on the way (tests/e2e/worlds/yard.yaml)
KILLED_AT_X_M = 2.5  # killed this far north: farther from the start than a setpoint leads
LINK_TIMEOUT_S = 1.5  # vehicle.link_timeout_s of the rig's config
POSITION_TIMEOUT_S = 0.5  # control.position_timeout_s of the rig's config
MAX_LEAD_M = 1.5 + 0.2  # a setpoint's lead: the stopping distance at 3 m/s, 3 m/s^2, and a step
DOWN_S = 3.5  # the stub stays down well past the link timeout
REQUIRED = {"feeds": {"sources": {"sitl": {"policy": "required"}}}}


def test_unknown_config_key_exits_2_naming_it(tmp_path: Path) -> None:
    """`apf-companion run` with an unknown key exits 2, names the key path on its output, and
    never tells systemd it is ready."""
    with tempfile.TemporaryDirectory(prefix="apf-") as sock_dir, rig(tmp_path) as r:
        notify = NotifySocket(Path(sock_dir))
        try:
            r.start_daemon_process(
                {"vehicle": {"colour": "red"}}, env={"NOTIFY_SOCKET": notify.path}
            )
            code = r.wait_process(30.0)
            time.sleep(0.2)
            lines = notify.lines()
        finally:
            notify.close()
    output = "\n".join(r.process_output)
    assert code == 2, output
    assert "vehicle.colour" in output
    assert "unknown key" in output
    assert lines == []


def test_bad_arguments_exit_2(tmp_path: Path) -> None:
    """`apf-companion run` without --config exits 2 with a usage message, not a traceback."""
    done = subprocess.run(
        [sys.executable, "-m", "apf_companion", "run"],
        cwd=REPO,
        capture_output=True,
        text=True,
        timeout=30,
    )
    assert done.returncode == 2
    assert "--config" in done.stderr
    assert "Traceback" not in done.stderr


@dataclass
class Outage:
    """What the flight left behind for the tests to judge."""

    before_kill: list[dict[str, Any]]  # statuses up to the kill
    during: list[dict[str, Any]]  # statuses from the kill to the reach after the restart
    heard_while_down: list[tuple[float, Any]]  # (s since the kill, MAVLink sent to the dead port)
    after_resume: Truth  # the restarted stub's truth once the goal was reached again
    resumed_log: list[dict[str, Any]]  # the restarted stub's log
    feed_hold: dict[str, Any]  # the status that reported the hold for the lost feed
    feed_hold_later: dict[str, Any]  # a status a second later
    held_log: list[dict[str, Any]]  # the log of the stub restarted without its sensor, then
    exit_code: int
    output: list[str]


@pytest.fixture(scope="module")
def outage(tmp_path_factory: pytest.TempPathFactory) -> Iterator[Outage]:
    tmp = tmp_path_factory.mktemp("outage")
    with rig(tmp, WORLDS / "yard.yaml") as r:
        r.start_daemon_process({**REQUIRED, "mission": {"goal": GOAL}})
        r.wait_status(
            lambda s: s["state"] == "navigating" and s["position"][0] > KILLED_AT_X_M,
            "on the way to the goal",
        )
        before_kill = r.status.all()
        heard_while_down = r.restart_sitl(DOWN_S)
        # The autopilot came back on the ground, disarmed: the mission ended with that flight
        # (nothing re-arms by itself); the operator sends the goal again.
        r.wait_status(
            lambda s: s["state"] == "idle" and "mission ended" in (s["reason"] or ""),
            "the mission ended by the reboot",
        )
        r.publish_goal({"position": [*GOAL, -2.0]})
        r.wait_status(
            lambda s: s["state"] == "reached" and s["position"][2] < -1.0,
            "the goal reached again after the restart",
        )
        after_resume = r.sitl.truth()
        during = r.status.all()[len(before_kill) :]
        resumed_log = r.sitl_log()

        restarts = r.status.all()[-1]["link"]["restarts"]
        r.restart_sitl(0.0, sensor_range_m=None)
        # Back at once on a new port: the link follows it after the link timeout (a rogue
        # address is never followed), so the hold to look at is the one after that.
        feed_hold = r.wait_status(
            lambda s: (
                s["state"] == "holding"
                and "sitl" in (s["reason"] or "")
                and s["link"]["restarts"] > restarts
            ),
            "a hold for the lost feed",
        )
        time.sleep(1.0)
        feed_hold_later = r.status.latest()
        assert feed_hold_later is not None
        held_log = r.sitl_log()
        assert r.process is not None
        r.process.send_signal(signal.SIGTERM)
        exit_code = r.wait_process()
        yield Outage(
            before_kill=before_kill,
            during=during,
            heard_while_down=heard_while_down,
            after_resume=after_resume,
            resumed_log=resumed_log,
            feed_hold=feed_hold,
            feed_hold_later=feed_hold_later,
            held_log=held_log,
            exit_code=exit_code,
            output=list(r.process_output),
        )


def test_stub_killed_means_failsafe_without_setpoints(outage: Outage) -> None:
    """While the autopilot is gone the daemon reports `failsafe`, with the link loss as its
    reason, and computes no setpoint."""
    failsafe = [s for s in outage.during if s["state"] == "failsafe"]
    assert failsafe, [s["state"] for s in outage.during]
    assert all(s["setpoint"] is None for s in failsafe)
    assert all("link lost" in (s["reason"] or "") for s in failsafe)
    # The vehicle's side: on the dead stub's port, the daemon still speaks (its heartbeat) but,
    # once the link timeout has passed, sends no setpoint; before it, only holds.
    heard = outage.heard_while_down
    assert any(m.get_type() == "HEARTBEAT" for _, m in heard), heard
    setpoints = [(at, m) for at, m in heard if m.get_type() == "SET_POSITION_TARGET_LOCAL_NED"]
    assert all(at < LINK_TIMEOUT_S + 0.5 for at, _ in setpoints), setpoints
    assert all(m.type_mask & MASK_IGNORE_VELOCITY == MASK_IGNORE_VELOCITY for _, m in setpoints)
    # once the position is stale, one latched hold (the same point every time), no new carrot
    latched = {(m.x, m.y, m.z) for at, m in setpoints if at > POSITION_TIMEOUT_S + 0.2}
    assert len(latched) <= 1, latched


def test_restarted_stub_resumes_from_a_fresh_position(outage: Outage) -> None:
    """After the failsafe, the daemon starts from the restarted vehicle's position (on the ground
    at its start), not from the last position before the kill: the autopilot flies the new
    take-off (ArduCopter: no setpoint until the climb is over), the first setpoint comes from
    above the start, by the restarted stub's log every setpoint it got was near it, and the
    mission then goes on to the goal."""
    killed_at = outage.before_kill[-1]["position"]
    assert killed_at[0] > KILLED_AT_X_M and killed_at[2] < -1.0
    states = [s["state"] for s in outage.during]
    after_failsafe = outage.during[states.index("failsafe") :]
    back = after_failsafe[[s["state"] for s in after_failsafe].index("navigating") :]
    seen = next(s for s in back if s["position"] is not None)
    assert np.hypot(seen["position"][0], seen["position"][1]) < 0.3
    assert seen["position"][2] > -0.3
    # (idle on the ground, the mission ended by the reboot, holds at the start: no flight)
    first = next(
        s for s in after_failsafe if s["setpoint"] is not None and s["state"] == "navigating"
    )
    assert np.hypot(first["position"][0], first["position"][1]) < 0.3
    assert first["position"][2] < -1.0
    # The restarted vehicle's side: every setpoint it got is within a setpoint's lead of where
    # it was (horizontally), the first from the start.
    ticks = [t for t in outage.resumed_log if "position" in t and "event" not in t]
    setpoints = [e for e in outage.resumed_log if e.get("event") == "setpoint"]
    assert setpoints and ticks
    for sp in setpoints:
        then = min(ticks, key=lambda t: abs(t["t"] - sp["t"]))
        lead = np.subtract(sp["target"][:2], then["position"][:2])
        assert np.hypot(*lead) <= MAX_LEAD_M + 0.2, (sp, then)
    assert np.hypot(*setpoints[0]["target"][:2]) < MAX_LEAD_M + 0.2
    truth = outage.after_resume
    assert np.hypot(truth.position[0] - GOAL[0], truth.position[1] - GOAL[1]) < 0.6
    # it passed the post on the way, and the stub's world saw no collision on any tick
    xs = [t["position"][0] for t in ticks]
    assert min(xs) < POST_X_M - 1.0 and max(xs) > POST_X_M + 2.0, (min(xs), max(xs))
    assert not any(t["collision"] for t in ticks) and truth.collisions == 0
    assert any(e.get("event") == "takeoff" for e in outage.resumed_log)


def test_lost_required_feed_holds_with_the_reason(outage: Outage) -> None:
    """A required feed whose liveliness token goes away puts the daemon in `holding`, and the
    status says which feed and why, for as long as it is gone."""
    for status in (outage.feed_hold, outage.feed_hold_later):
        assert status["state"] == "holding"
        assert "required source 'sitl'" in status["reason"]
    assert "sitl" not in outage.feed_hold_later["sources"] or (
        outage.feed_hold_later["sources"]["sitl"]["count"] == 0
    )
    # The vehicle's side: the stub restarted without its sensor got no motion setpoint at all
    # and stayed where it started (horizontally), although its goal is 4 m away.
    ticks = [t for t in outage.held_log if "position" in t and "event" not in t]
    setpoints = [e for e in outage.held_log if e.get("event") == "setpoint"]
    assert ticks and not [e for e in setpoints if is_motion(e)], setpoints
    assert max(np.hypot(t["position"][0], t["position"][1]) for t in ticks) < 0.3


def test_sigterm_after_the_faults_exits_0(outage: Outage) -> None:
    """The daemon that lived through the autopilot's restarts still stops cleanly on SIGTERM."""
    assert outage.exit_code == 0, "\n".join(outage.output[-20:])
