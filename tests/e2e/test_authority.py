"""The pilot's authority on the stub, for both flavours: a ground station on the stub's second
MAVLink link (``--mavlink`` repeated) takes the vehicle mid-mission, and the daemon lets it.

Judged by the vehicle: the stub's log (its mode events name the link and sender that asked; its
setpoint events say what it got) and the LOCAL_POSITION_NED the ground station reads on its own
link; the daemon's status is checked for its words only.
"""

from __future__ import annotations

import math
import os
import threading
import time
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Any

import numpy as np
import pytest

os.environ.setdefault("MAVLINK20", "1")
from pymavlink import mavutil

from tests.e2e.rig import Rig, is_hold, rig
from tests.e2e.test_faults import MAX_LEAD_M, WORLDS, stub_ticks, wait_truth
from tests.helpers import free_udp_port

GOAL = [24.0, 0.0]  # far enough that the vehicle is mid-way when the ground station takes it
ALTITUDE_M = 2.0  # the rig's take-off altitude
CONTROL = {"ardupilot": "GUIDED", "px4": "OFFBOARD"}
# DO_SET_MODE params (base_mode, custom...) of each mode: ArduCopter's mode number; PX4's main
# and sub mode (px4_custom_mode.h)
MODES: dict[str, dict[str, tuple[float, ...]]] = {
    "ardupilot": {"GUIDED": (1, 4), "BRAKE": (1, 17), "LOITER": (1, 5), "LAND": (1, 9)},
    "px4": {"OFFBOARD": (1, 6, 0), "AUTO.LOITER": (1, 4, 3), "AUTO.LAND": (1, 4, 6)},
}
# The mode whose hold the test judges: ArduCopter's BRAKE holds where it stops (its LOITER with
# no RC has the throttle at minimum and descends, as the real SITL does); PX4's Hold.
HOLD_MODE = {"ardupilot": "BRAKE", "px4": "AUTO.LOITER"}
LAND_MODE = {"ardupilot": "LAND", "px4": "AUTO.LAND"}
PAUSE_S = 10.0  # of the stub's clock with the pilot's mode in force
BRAKE_S = 2.0  # from at most 3 m/s to rest (the rig's 3 m/s^2), and settled
HELD_M = 0.3  # no farther than this toward the goal once braked
HEARTBEAT_S = 1.0  # the autopilots' HEARTBEAT period: how late the daemon may see a mode


class GroundStation:
    """A pymavlink ground station (system 255, component 190) on one of the stub's links: its
    own LOCAL_POSITION_NED, heartbeats, STATUSTEXT and COMMAND_ACKs, read in a thread."""

    def __init__(self, port: int) -> None:
        self.conn: Any = mavutil.mavlink_connection(
            f"udpout:127.0.0.1:{port}", source_system=255, source_component=190
        )
        self.positions: list[tuple[float, tuple[float, float, float]]] = []
        self.statustexts: list[tuple[int, int, str]] = []
        self.acks: list[tuple[int, int]] = []
        self._lock = threading.Lock()
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, name="gcs", daemon=True)
        self._thread.start()

    def _run(self) -> None:
        next_beat = 0.0
        while not self._stop.is_set():
            if time.monotonic() >= next_beat:
                next_beat = time.monotonic() + 1.0
                self.conn.mav.heartbeat_send(6, 8, 0, 0, 0)  # MAV_TYPE_GCS
            msg = self.conn.recv_match(blocking=True, timeout=0.1)
            if msg is None:
                continue
            kind = msg.get_type()
            with self._lock:
                if kind == "LOCAL_POSITION_NED":
                    self.positions.append((time.monotonic(), (msg.x, msg.y, msg.z)))
                elif kind == "STATUSTEXT":
                    self.statustexts.append((msg.get_srcSystem(), msg.get_srcComponent(), msg.text))
                elif kind == "COMMAND_ACK":
                    self.acks.append((int(msg.command), int(msg.result)))

    def set_mode(self, params: tuple[float, ...], timeout_s: float = 5.0) -> int | None:
        """MAV_CMD_DO_SET_MODE; the result of its ack (None if none came)."""
        with self._lock:
            self.acks.clear()
        p = [*params, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0][:7]
        self.conn.mav.command_long_send(1, 1, 176, 0, *p)
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            with self._lock:
                for command, result in self.acks:
                    if command == 176:
                        return result
            time.sleep(0.02)
        return None

    def since(self, t: float) -> list[tuple[float, tuple[float, float, float]]]:
        with self._lock:
            return [p for p in self.positions if p[0] >= t]

    def texts(self) -> list[str]:
        with self._lock:
            return [text for _, _, text in self.statustexts]

    def close(self) -> None:
        self._stop.set()
        self._thread.join(2.0)
        self.conn.close()


@contextmanager
def with_gcs(tmp: Path, flavor: str, world: str | Path | None = None) -> Iterator[tuple[Rig, Any]]:
    port = free_udp_port()
    extra = {"extra_mavlink_urls": (f"udpin:127.0.0.1:{port}",)}
    with rig(tmp, world, flavor=flavor, sitl_extra=extra) as r:
        gcs = GroundStation(port)
        try:
            yield r, gcs
        finally:
            gcs.close()


def mode_events(r: Rig, since_t: float = 0.0) -> list[dict[str, Any]]:
    return [e for e in r.sitl_log() if e.get("event") == "mode" and e["t"] >= since_t]


def under_way(r: Rig, flavor: str, x_m: float = 4.0) -> Any:
    return wait_truth(
        r,
        lambda t: t.position[0] > x_m and t.mode == CONTROL[flavor] and not t.on_ground,
        "the vehicle under way",
        60.0,
    )


@pytest.mark.parametrize("flavor", ["ardupilot", "px4"])
def test_the_pilot_takes_over_mid_mission_and_hands_back(tmp_path: Path, flavor: str) -> None:
    """Mid-mission the ground station switches to BRAKE (ArduCopter) or Hold (PX4): the daemon
    says ``paused``, "pilot took over: mode ...", on its status and once as STATUSTEXT (the
    ground station reads it, forwarded by the autopilot), changes no mode for 10 s, and the
    vehicle goes no closer to the goal. PX4 keeps getting position-only setpoints at the
    vehicle's own position; ArduCopter gets nothing. Handed back (GUIDED / OFFBOARD from the
    ground station), the daemon re-plans from where the vehicle is and the mission finishes."""
    hold, control = HOLD_MODE[flavor], CONTROL[flavor]
    with with_gcs(tmp_path, flavor) as (r, gcs):
        r.start_daemon_thread({"mission": {"goal": GOAL}})
        under_way(r, flavor)
        assert gcs.set_mode(MODES[flavor][hold]) == mavutil.mavlink.MAV_RESULT_ACCEPTED
        switched = r.sitl.truth()
        switched_m = time.monotonic()
        paused = r.wait_state("paused", timeout_s=3.0)
        braked = wait_truth(r, lambda t: t.t > switched.t + BRAKE_S, "the brake")
        braked_m = time.monotonic()
        end = wait_truth(r, lambda t: t.t > switched.t + PAUSE_S, "the pause", 30.0)
        end_m = time.monotonic()
        still = r.status.latest()
        handed = r.sitl.truth()  # just before the hand-back
        assert gcs.set_mode(MODES[flavor][control]) == mavutil.mavlink.MAV_RESULT_ACCEPTED
        reached = r.wait_state("reached")
        final = r.sitl.truth()
        log = r.sitl_log()
        texts = gcs.texts()
        held = gcs.since(braked_m)
        during = gcs.since(switched_m)
    expected = f"pilot took over: mode {hold}"
    assert paused["reason"] == expected and still is not None
    assert (still["state"], still["reason"]) == ("paused", expected)
    assert [t for t in texts if expected in t] == [f"APF paused: {expected}"], texts
    # The vehicle's side, on the ground station's own link: braked, then no closer to the goal.
    xs = [p[1][0] for p in held if p[0] <= end_m]
    assert xs and max(xs) - xs[0] < HELD_M, (xs[0], max(xs))
    speed = math.hypot(*switched.velocity[:2])
    drift = max(math.dist(p[1][:2], switched.position[:2]) for p in during if p[0] <= end_m)
    # braking at 3 m/s^2 (the stub's limit); PX4's Hold aims 0.6 s further (its stop point)
    stop_m = speed**2 / (2 * 3.0) + (0.6 * speed if flavor == "px4" else 0.0)
    assert drift <= stop_m + 0.5, (drift, stop_m)
    assert abs(braked.position[2] - end.position[2]) < 0.3  # BRAKE / Hold keep the altitude
    # No mode change but the ground station's from the switch to the hand-back.
    changes = [e for e in log if e.get("event") == "mode" and switched.t - 0.5 <= e["t"]]
    # (a mode event carries the stub's time of the tick before it: <= handed.t)
    assert [(e["mode"], e["link"]) for e in changes] == [(hold, 1), (control, 1)], changes
    assert changes[1]["t"] >= round(end.t, 6)  # the log rounds its t to the microsecond
    # What the vehicle got while paused. The daemon learns the mode from the next HEARTBEAT (1 Hz,
    # as both autopilots send it): until then its setpoints reach a vehicle that ignores them.
    seen_s = HEARTBEAT_S + 0.5
    late = [e for e in log if e.get("event") == "setpoint" and switched.t < e["t"] < handed.t]
    assert all(e["outcome"].startswith("ignored") for e in late), late[:3]
    paused_sp = [e for e in late if e["t"] > switched.t + seen_s]
    if flavor == "ardupilot":
        assert paused_sp == [], (switched.t, [(e["t"], e["outcome"]) for e in paused_sp])
    else:
        ticks = stub_ticks(log)
        assert len(paused_sp) > 10 * (PAUSE_S - seen_s)  # streaming on (20 Hz), proof of life
        for sp in paused_sp:
            assert is_hold(sp) and sp["outcome"] == "ignored: not in OFFBOARD", sp
            then = min(ticks, key=lambda t: abs(t["t"] - sp["t"]))
            assert math.dist(sp["target"], then["position"]) < 0.3, (sp, then)
    # Handed back: the first followed setpoint leads from where the vehicle was then.
    after = [e for e in log if e.get("event") == "setpoint" and e["t"] >= round(handed.t, 6)]
    followed = [e for e in after if e["outcome"] == "followed"]
    assert followed
    lead = math.dist(followed[0]["target"][:2], handed.position[:2])
    assert lead <= MAX_LEAD_M + 0.2, (followed[0], handed.position)
    assert reached["state"] == "reached"
    assert np.linalg.norm(np.subtract(final.position[:2], GOAL)) < 0.6
    assert final.collisions == 0


@pytest.mark.parametrize("flavor", ["ardupilot", "px4"])
def test_landing_after_a_takeover_ends_the_mission_and_nothing_rearms(
    tmp_path: Path, flavor: str
) -> None:
    """The ground station lands the vehicle mid-mission (LAND, PX4's AUTO.LAND): it lands and
    disarms, the mission is over ("mission ended: ..."), and for 15 s (past ArduCopter's
    DISARM_DELAY and the bring-up's retry waits) nothing arms, takes off or changes the mode.
    A new goal then asks for a flight again: armed and flown from the ground."""
    land = LAND_MODE[flavor]
    with with_gcs(tmp_path, flavor) as (r, gcs):
        r.start_daemon_thread({"mission": {"goal": GOAL}})
        under_way(r, flavor)
        assert gcs.set_mode(MODES[flavor][land]) == mavutil.mavlink.MAV_RESULT_ACCEPTED
        r.wait_state("paused", timeout_s=3.0)
        down = wait_truth(r, lambda t: not t.armed and t.on_ground, "landed and disarmed", 30.0)
        ended = r.wait_state("idle", timeout_s=5.0)
        quiet = wait_truth(r, lambda t: t.t > down.t + 15.0, "15 s on the ground", 40.0)
        log_quiet = r.sitl_log()
        still = r.status.latest()
        r.publish_goal({"position": [2.0, 2.0, -ALTITUDE_M]})
        again = r.wait_state("reached")
        final = r.sitl.truth()
    assert (ended["reason"] or "").startswith("mission ended:"), ended
    assert still is not None and still["state"] == "idle"
    assert not quiet.armed and quiet.on_ground
    after = [e for e in log_quiet if "event" in e and e["t"] > down.t]
    assert not [e for e in after if e["event"] in ("armed", "takeoff", "mode")], after
    assert again["state"] == "reached" and final.armed and not final.on_ground
    assert math.dist(final.position[:2], (2.0, 2.0)) < 0.6


@pytest.mark.parametrize("flavor", ["ardupilot", "px4"])
def test_a_restart_in_the_air_takes_no_control_it_was_not_handed(
    tmp_path: Path, flavor: str
) -> None:
    """SIGKILL mid-flight, a post ahead: ArduCopter holds the last position target, never
    further than the setpoint's lead from where the vehicle was, and stays in GUIDED; PX4 leaves
    OFFBOARD after its 1 s COM_OF_LOSS_T for Hold (its fallback), which stops where it can brake
    to. Started again in the air, the daemon takes no control it was not handed and does not fly
    its config goal: it asks no mode; ArduCopter (GUIDED) holds where it is ("started in the
    air: ..."); PX4 waits paused, streaming the vehicle's own position, and returns to OFFBOARD
    by itself (its fallback clears with the stream: OFFBOARD was never the user's to leave), to
    hold there too. A goal from Zenoh then flies round the post to the goal, no collision."""
    goal = [8.0, 0.0]
    control = CONTROL[flavor]
    with with_gcs(tmp_path, flavor, WORLDS / "post.yaml") as (r, _):
        r.start_daemon_process({"mission": {"goal": goal}})
        at_kill = wait_truth(
            r, lambda t: t.position[0] > 2.0 and t.mode == control, "under way", 60.0
        )
        r.kill_daemon_process()
        if flavor == "px4":
            left = wait_truth(r, lambda t: t.mode != "OFFBOARD", "PX4 leaving OFFBOARD", 5.0)
            assert left.t - at_kill.t > 0.8, "PX4 left OFFBOARD before COM_OF_LOSS_T"
        stopped = wait_truth(
            r,
            lambda t: t.t > at_kill.t + 5.0 and math.hypot(*t.velocity) < 0.05,
            "a stop",
            15.0,
        )
        r.start_daemon_process({"mission": {"goal": goal}})
        first = r.wait_state("idle", timeout_s=20.0)
        seen = r.sitl.truth()
        waited = wait_truth(r, lambda t: t.t > seen.t + 5.0, "five seconds")
        r.publish_goal({"position": [goal[0], goal[1], -ALTITUDE_M]})
        reached = r.wait_state("reached")
        final = r.sitl.truth()
        log = r.sitl_log()
    # the vehicle left by the killed daemon: ArduPilot at most the setpoint's lead (+ 0.5 m: the
    # kill lags `at_kill` by a few ticks) on; PX4 flies the last setpoint for COM_OF_LOSS_T,
    # then Hold brakes it (v^2 / 2 MPC_ACC_HOR + 0.6 v)
    travelled_m = math.dist(stopped.position, at_kill.position)
    speed = math.hypot(*at_kill.velocity)
    bound_m = MAX_LEAD_M + 0.5
    if flavor == "px4":
        bound_m += speed * 1.2 + speed * (speed / 6.0 + 0.6)
    assert travelled_m <= bound_m, (at_kill, stopped)
    assert math.dist(stopped.position[:2], goal) > 2.0  # it did not fly on
    assert stopped.mode == ("GUIDED" if flavor == "ardupilot" else "AUTO.LOITER")
    assert first["reason"] == "started in the air: holding until a new goal"
    assert waited.mode == control
    if flavor == "px4":
        back = [e for e in log if e.get("event") == "mode" and e["t"] > stopped.t]
        assert [(e["mode"], e["reason"]) for e in back][:1] == [("OFFBOARD", "offboard regained")]
    # the restarted daemon moved nothing before it was given a goal
    assert math.dist(waited.position, stopped.position) < 0.3, (stopped, waited)
    by_daemon = [e for e in log if e.get("event") == "mode" and e.get("link") == 0]
    assert [e["mode"] for e in by_daemon] == [control]  # the first bring-up's, on the ground
    assert not [e for e in log if e.get("event") == "armed" and e["t"] > stopped.t]
    assert reached["state"] == "reached" and reached["mode"] == control
    assert np.linalg.norm(np.subtract(final.position[:2], goal)) < 0.6
    assert final.collisions == 0
    assert not [e for e in log if e.get("event") == "collision"]
