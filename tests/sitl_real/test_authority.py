"""The pilot's authority on the real autopilots: mid-mission a ground station on the autopilot's
second link (ArduCopter's SERIAL1, PX4's GCS link: the `Observer`) switches the mode, as a pilot
with a ground station or an RC switch does, and the daemon lets it have the vehicle.

Judged by the autopilot: its own HEARTBEAT (the mode it is in), LOCAL_POSITION_NED and the
STATUSTEXT it forwards from the companion, all on the observer's link, and the relay's record of
every command the daemon sent (no mode change, no arming from the daemon after the switch).

ArduCopter: BRAKE holds where it stops; its LOITER, in a SITL with no RC (the throttle stick at
its minimum), descends and lands, which is the landing case here. PX4: Hold (AUTO.LOITER) holds;
AUTO.LAND for the landing case. Mode numbers: ArduCopter's Mode::Number (ArduCopter/mode.h),
PX4's main and sub modes (src/modules/commander/px4_custom_mode.h).
"""

from __future__ import annotations

import math
import time
from pathlib import Path

from tests.sitl_real.flight import Flight, px4_mode, real_flight

WORLD = Path(__file__).parent / "worlds" / "open-run.yaml"
ALTITUDE_M = 3.0
FLIGHT_S = 150.0
MAV_CMD_DO_SET_MODE = 176
MAV_CMD_NAV_TAKEOFF = 22
MAV_CMD_COMPONENT_ARM_DISARM = 400
MAV_RESULT_ACCEPTED = 0
ARDU = {"GUIDED": 4, "LOITER": 5, "LAND": 9, "BRAKE": 17}
PX4_OFFBOARD, PX4_HOLD, PX4_LAND = (6, 0), (4, 3), (4, 6)
PAUSE_S = 10.0
BRAKE_S = 3.0  # from 2 m/s at the 2 m/s^2 of the config: a second, and settled
HELD_M = 0.5  # no closer to the goal than this once braked (SIH's estimate wanders too)
QUIET_S = 15.0  # on the ground after the disarm: past DISARM_DELAY and the bring-up's retries


def under_way(flight: Flight) -> None:
    flight.wait_airborne(FLIGHT_S)
    flight.observer.wait_for(
        lambda s: s.position[0] > 6.0 and s.speed_m_s > 0.8, FLIGHT_S, "the vehicle 6 m out"
    )


def daemon_commands(flight: Flight, since: float) -> list[tuple[str, int | None]]:
    """What the daemon asked of the autopilot after ``since``: mode changes, arming, take-off."""
    assert flight.relay is not None
    return [
        (m.name, m.command)
        for m in flight.relay.messages()
        if m.t >= since
        and (m.name == "SET_MODE" or (m.name == "COMMAND_LONG" and m.command != 511))
    ]


def judge_pause(flight: Flight, switched: float, expected_reason: str, in_mode) -> None:
    """PAUSE_S with the pilot's mode: every heartbeat in it, no command from the daemon, no
    progress toward the goal once braked, the reason on the status and as STATUSTEXT."""
    time.sleep(PAUSE_S)
    beats = flight.observer.heartbeats_since(switched + 1.5)
    assert beats and all(in_mode(h.custom_mode) for h in beats), beats
    assert daemon_commands(flight, switched) == [], flight.diagnostics()
    held = [s for s in flight.observer.since(switched + BRAKE_S) if s.t <= switched + PAUSE_S]
    xs = [s.position[0] for s in held]
    assert xs and max(xs) - xs[0] < HELD_M, (xs[0], max(xs))
    status = flight.status.latest()
    assert status is not None and (status["state"], status["reason"]) == (
        "paused",
        expected_reason,
    ), status
    texts = [text for t, text in flight.observer.statustexts if t >= switched]
    assert [t for t in texts if expected_reason in t] == [f"APF paused: {expected_reason}"], texts


def test_arducopter_brake_mid_mission_then_handed_back(tmp_path: Path) -> None:
    with real_flight(tmp_path, "arducopter", WORLD, ALTITUDE_M, relay=True) as flight:
        flight.start_daemon_thread()
        under_way(flight)
        switched = time.monotonic()
        accepted = flight.observer.command(MAV_CMD_DO_SET_MODE, 1, ARDU["BRAKE"])
        assert accepted == MAV_RESULT_ACCEPTED
        judge_pause(flight, switched, "pilot took over: mode BRAKE", lambda m: m == ARDU["BRAKE"])
        assert flight.relay is not None
        targets = [
            m
            for m in flight.relay.messages()
            # the daemon sees the mode in ArduCopter's next HEARTBEAT (1 Hz), and stops then
            if m.name == "SET_POSITION_TARGET_LOCAL_NED" and m.t > switched + 1.5
        ]
        assert targets == [], "ArduCopter got targets while the pilot had it"
        handed = time.monotonic()
        assert flight.observer.command(MAV_CMD_DO_SET_MODE, 1, ARDU["GUIDED"]) == 0
        flight.wait_goal(FLIGHT_S)
        assert daemon_commands(flight, handed) == []
        summary = flight.metrics()
        assert summary.reached and not summary.collided, summary


def test_arducopter_loiter_without_rc_lands_and_nothing_rearms(tmp_path: Path) -> None:
    """LOITER with no RC (throttle at minimum): ArduCopter descends and lands where it is; the
    mission ends; ArduCopter disarms by itself; the daemon arms nothing, takes off nothing and
    changes no mode for QUIET_S after that."""
    with real_flight(tmp_path, "arducopter", WORLD, ALTITUDE_M, relay=True) as flight:
        flight.start_daemon_thread()
        under_way(flight)
        switched = time.monotonic()
        assert flight.observer.command(MAV_CMD_DO_SET_MODE, 1, ARDU["LOITER"]) == 0
        landed = flight.observer.wait_for(lambda s: -s.position[2] < 0.2, 60.0, "the ground")
        deadline = time.monotonic() + 40.0
        while flight.observer.wait_heartbeat().armed:
            assert time.monotonic() < deadline, "ArduCopter never disarmed"
        disarmed = time.monotonic()
        time.sleep(QUIET_S)
        beats = flight.observer.heartbeats_since(disarmed + 1.0)
        descent = [
            s for s in flight.observer.since(switched) if 0.5 < -s.position[2] < ALTITUDE_M - 0.5
        ]
        status = flight.status.latest()
        commands = daemon_commands(flight, switched)
    assert beats and not any(h.armed for h in beats), beats
    assert commands == [], commands
    assert status is not None and status["state"] == "idle", status
    assert (status["reason"] or "").startswith("mission ended:"), status
    rate = (descent[-1].position[2] - descent[0].position[2]) / (descent[-1].t - descent[0].t)
    print(f"ArduCopter LOITER without RC: descent {rate:.2f} m/s, landed {landed.position}")
    assert rate > 0.3  # it came down by itself


def test_px4_hold_mid_mission_then_handed_back(tmp_path: Path) -> None:
    """PX4: the ground station's Hold; the daemon streams the vehicle's own position (the relay
    sees the stream go on) and changes no mode; handed OFFBOARD, PX4 accepts it at once (the
    stream is its proof of life) and the mission finishes."""
    with real_flight(tmp_path, "px4", WORLD, ALTITUDE_M, relay=True) as flight:
        flight.start_daemon_thread()
        under_way(flight)
        switched = time.monotonic()
        assert flight.observer.command(MAV_CMD_DO_SET_MODE, 1, *PX4_HOLD) == 0
        judge_pause(
            flight,
            switched,
            "pilot took over: mode AUTO.LOITER",
            lambda m: px4_mode(m) == PX4_HOLD,
        )
        assert flight.relay is not None
        streamed = [
            m
            for m in flight.relay.messages()
            if m.name == "SET_POSITION_TARGET_LOCAL_NED" and m.t > switched + 1.0
        ]
        assert len(streamed) > 10 * PAUSE_S, len(streamed)  # 20 Hz, with room for the load
        handed = time.monotonic()
        assert flight.observer.command(MAV_CMD_DO_SET_MODE, 1, *PX4_OFFBOARD) == 0
        flight.wait_goal(FLIGHT_S)
        assert daemon_commands(flight, handed) == []
        beats = flight.observer.heartbeats_since(handed + 1.5)
        assert beats and px4_mode(beats[0].custom_mode) == PX4_OFFBOARD
        summary = flight.metrics()
        assert summary.reached and not summary.collided, summary


def test_px4_land_mid_mission_and_nothing_rearms(tmp_path: Path) -> None:
    with real_flight(tmp_path, "px4", WORLD, ALTITUDE_M, relay=True) as flight:
        flight.start_daemon_thread()
        under_way(flight)
        switched = time.monotonic()
        assert flight.observer.command(MAV_CMD_DO_SET_MODE, 1, *PX4_LAND) == 0
        flight.observer.wait_for(lambda s: -s.position[2] < 0.3, 60.0, "the ground")
        deadline = time.monotonic() + 40.0
        while flight.observer.wait_heartbeat().armed:
            assert time.monotonic() < deadline, "PX4 never disarmed"
        disarmed = time.monotonic()
        time.sleep(QUIET_S)
        beats = flight.observer.heartbeats_since(disarmed + 1.0)
        status = flight.status.latest()
        commands = daemon_commands(flight, switched)
        where = flight.observer.latest()
    assert beats and not any(h.armed for h in beats), beats
    assert commands == [], commands
    assert status is not None and status["state"] == "idle", status
    assert (status["reason"] or "").startswith("mission ended:"), status
    assert where is not None and math.dist(where.position[:2], (30.0, 0.0)) > 10.0


def test_restarted_in_the_air_it_holds_until_a_goal(tmp_path: Path) -> None:
    """ArduCopter: the daemon killed mid-mission (SIGKILL), ArduCopter stays in GUIDED on the
    last target; a daemon started again there flies not its config goal: it holds where the
    vehicle is ("started in the air: ...") and asks the autopilot nothing; a goal from Zenoh
    then flies."""
    with real_flight(tmp_path, "arducopter", WORLD, ALTITUDE_M, relay=True) as flight:
        flight.start_daemon_process()
        under_way(flight)
        flight.kill_daemon_process()
        killed = time.monotonic()
        time.sleep(3.0)
        flight.start_daemon_process()
        restarted = time.monotonic()
        first = flight.wait_state("idle", timeout_s=30.0)
        settled = time.monotonic()
        time.sleep(8.0)
        held = flight.observer.since(settled)
        beats = flight.observer.heartbeats_since(killed)
        commands = daemon_commands(flight, restarted)
        flight.publish_goal({"position": [6.0, 6.0, -ALTITUDE_M]})
        flight.goal = (6.0, 6.0)
        flight.wait_goal(FLIGHT_S)
        after_goal = daemon_commands(flight, restarted)
    assert first["reason"] == "started in the air: holding until a new goal", first
    assert commands == [] and after_goal == [], (commands, after_goal)
    assert beats and all(h.custom_mode == ARDU["GUIDED"] and h.armed for h in beats)
    xs = [s.position[0] for s in held]
    assert xs and max(xs) - min(xs) < HELD_M, (min(xs), max(xs))
