"""Faults the daemon survives, end to end over real UDP and Zenoh on loopback: a lossy, slow
MAVLink link; garbage on its port and a Zenoh flood; jumps in position and in feed clocks; and
deaths (the stub, a required feed, the daemon itself). Each flight is a few metres long."""

from __future__ import annotations

import json
import logging
import math
import subprocess
import sys
import threading
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import zenoh
from pymavlink.dialects.v20 import ardupilotmega as mavlink2

from apf_companion.codec.reports import encode_cloud, encode_report
from apf_companion.daemon import Daemon
from apf_companion.geometry import Primitive
from apf_companion.service import Decision
from tests.e2e.rig import (
    REPO,
    VID,
    Rig,
    TickLog,
    TickRecord,
    rig,
    send_udp,
    start_flood,
    wait_truth,
    world_file,
)
from tests.helpers import zenoh_config

WORLDS = Path(__file__).parent / "worlds"
POSITION_TIMEOUT_S = 0.5  # control.position_timeout_s of the rig's config
LINK_TIMEOUT_S = 1.5  # vehicle.link_timeout_s of the rig's config
# The setpoint's lead on the vehicle: the stopping distance at the rig's 3 m/s and 3 m/s^2
# (v^2 / 2a = 1.5 m) plus one planner step (0.2 m) that the look-ahead may take beyond it.
MAX_LEAD_M = 1.5 + 0.2
FLOOD_RATE_HZ = 100_000.0
FLOOD_S = 3.0


def assert_no_motion_from_missing_data(
    ticks: list[TickRecord], link_timeout_s: float = LINK_TIMEOUT_S
) -> None:
    """Every motion setpoint came from a fresh position and a live link."""
    assert ticks, "no ticks recorded"
    for tick in ticks:
        if tick.motion:
            assert tick.position_age_s <= POSITION_TIMEOUT_S, tick
            assert tick.heartbeat_age_s <= link_timeout_s, tick


def collisions(r: Rig) -> list[dict[str, Any]]:
    return collisions_in(r.sitl_log())


def collisions_in(log: list[dict[str, Any]]) -> list[dict[str, Any]]:
    assert any("collision" in line for line in log), "the stub logged no ticks"
    return [line for line in log if line.get("collision") or line.get("event") == "collision"]


POST = (4.0, 0.2)  # tests/e2e/worlds/post.yaml's post


def assert_passed_the_post(log: list[dict[str, Any]], post: tuple[float, float] = POST) -> None:
    """By the stub's log: the vehicle went from short of the post to beyond it (north), so the
    flight's collision check had an obstacle to miss."""
    xs = [t["position"][0] for t in stub_ticks(log)]
    assert min(xs) < post[0] - 1.0 and max(xs) > post[0] + 1.0, (min(xs), max(xs))


def tick_at(ticks: list[dict[str, Any]], t: float) -> dict[str, Any]:
    """The stub's logged tick nearest simulated time ``t``."""
    return min(ticks, key=lambda tick: abs(tick["t"] - t))


def stub_ticks(log: list[dict[str, Any]]) -> list[dict[str, Any]]:
    return [line for line in log if "collision" in line and "event" not in line]


def assert_setpoints_lead_the_vehicle(log: list[dict[str, Any]], since_t: float = 0.0) -> None:
    """By the stub's log: every setpoint it got from ``since_t`` on was, horizontally, within a
    setpoint's lead of where the vehicle then was (so none came from an old position)."""
    ticks = stub_ticks(log)
    setpoints = [e for e in log if e.get("event") == "setpoint" and e["t"] >= since_t]
    assert setpoints and ticks
    for sp in setpoints:
        then = tick_at(ticks, sp["t"])
        lead = np.subtract(sp["target"][:2], then["position"][:2])
        assert np.hypot(*lead) <= MAX_LEAD_M + 0.2, (sp, then)


def assert_setpoints_followed_at(log: list[dict[str, Any]], from_t: float, at: list[float]) -> None:
    """By the stub's log: every setpoint it was sent from ``from_t`` (simulated s) on was
    followed and within 0.3 m of ``at``."""
    setpoints = [e for e in log if e.get("event") == "setpoint" and e["t"] >= from_t]
    assert setpoints
    for e in setpoints:
        assert e["outcome"] == "followed" and np.linalg.norm(np.subtract(e["target"], at)) < 0.3, e


def sent_to(daemon: Daemon) -> int:
    """Setpoints the daemon has sent to the vehicle."""
    return daemon.counters.setpoints_sent


def test_lossy_slow_link_still_reaches_the_goal(tmp_path: Path) -> None:
    """20 % loss and 100 ms latency each way, and a 1 s blackout mid-flight: the vehicle goes
    round the post to the goal without a collision, holds (no motion) while the position is
    stale, and no motion setpoint ever came from a position older than its timeout. The link
    timeout is the product's default (3 s): the rig's 1.5 s is less than two 1 Hz heartbeats,
    and 20 % loss loses two in a row every few seconds. The 1.5 s either side of the blackout
    lose nothing, so that a heartbeat arrives on each side of it: else two heartbeats lost next
    to it (a few % of runs) make it a link loss (failsafe, tested elsewhere), not a stale
    position."""
    ticks = TickLog()
    faults = {"packet_loss": 0.2, "latency_ms": 100.0}
    config = {"mission": {"goal": [8.0, 0.0]}, "vehicle": {"link_timeout_s": 3.0}}
    with rig(tmp_path, WORLDS / "post.yaml", sitl_extra=faults) as r:
        r.start_daemon_thread(config, on_tick=ticks.record)
        wait_truth(r, lambda t: t.position[0] > 1.5 and t.mode == "GUIDED", "under way", 60.0)
        r.sitl.set_link_faults(0.0, 100.0)
        time.sleep(1.5)
        r.sitl.set_link_faults(1.0, 100.0)
        dark, dark_at = r.sitl.truth(), time.monotonic()
        time.sleep(1.0)
        r.sitl.set_link_faults(0.0, 100.0)
        back, back_at = r.sitl.truth(), time.monotonic()
        time.sleep(1.5)
        r.sitl.set_link_faults(0.2, 100.0)
        r.wait_state("reached")
        truth = r.sitl.truth()
        hit = collisions(r)
        log = r.sitl_log()
    # The vehicle's side: in the blackout it went no further than its last target leads, and
    # every setpoint it got after it led it from where it was (a fresh position, not an old one).
    in_blackout = [t for t in stub_ticks(log) if dark.t <= t["t"] <= back.t]
    assert in_blackout
    travelled = [np.linalg.norm(np.subtract(t["position"], dark.position)) for t in in_blackout]
    assert max(travelled) <= MAX_LEAD_M + 0.5
    assert_setpoints_lead_the_vehicle(log, since_t=back.t)
    assert np.linalg.norm(np.subtract(truth.position[:2], [8.0, 0.0])) < 0.6
    assert hit == [] and truth.collisions == 0
    recorded = ticks.all()
    assert_no_motion_from_missing_data(recorded, link_timeout_s=3.0)
    stale = [t for t in recorded if t.reason is not None and t.reason.startswith("stale position")]
    assert stale and all(t.state == "holding" and not t.motion for t in stale)
    # The blackout's hold ended in motion again. Judged on the blackout's own stale ticks: at
    # 20 % loss a stale position can also come on the last approach and be followed by
    # `reached` with no motion in between (a CI run saw it).
    blackout = [t for t in stale if dark_at <= t.at_s <= back_at + POSITION_TIMEOUT_S]
    assert blackout, "the blackout made no stale-position hold"
    assert any(t.motion for t in recorded if t.at_s > blackout[-1].at_s)


def test_telemetry_blackout_stops_the_stream_at_the_vehicle(tmp_path: Path) -> None:
    """Mid-flight the vehicle's telemetry goes dark for 1.5 s while the companion's messages
    still reach it (inside the link timeout): once the position is older than its timeout the
    vehicle gets no setpoint at all (nothing is latched from stale data), so it holds by its
    last target; when telemetry returns the daemon flies on from the fresh position to the goal.
    Judged by the stub's log of what it was sent."""
    goal = [8.0, 0.0]
    config = {"mission": {"goal": goal}, "vehicle": {"link_timeout_s": 3.0}}
    # The post on the way (known to the daemon from the stub's sensor): the flight must pass it.
    with rig(tmp_path, WORLDS / "post.yaml") as r:
        r.start_daemon_thread(config)
        wait_truth(r, lambda t: t.position[0] > 2.0 and t.mode == "GUIDED", "under way", 60.0)
        r.sitl.set_link_faults(1.0, 0.0, inbound_loss=0.0)
        dark = r.sitl.truth()
        back = wait_truth(r, lambda t: t.t > dark.t + 1.5, "the blackout's end")
        r.sitl.set_link_faults(0.0, 0.0)
        r.wait_state("reached")
        truth = r.sitl.truth()
        hit = collisions(r)
        log = r.sitl_log()
    setpoints = [e for e in log if e.get("event") == "setpoint"]
    # The daemon's position goes stale POSITION_TIMEOUT_S after the last telemetry; a tick and
    # a datagram's trip later, nothing more arrives until telemetry is back.
    stale = [e for e in setpoints if dark.t + POSITION_TIMEOUT_S + 0.3 < e["t"] <= back.t]
    assert stale == [], stale
    assert any(e["t"] < dark.t for e in setpoints) and any(e["t"] > back.t for e in setpoints)
    in_blackout = [t for t in stub_ticks(log) if dark.t <= t["t"] <= back.t]
    travelled = [np.linalg.norm(np.subtract(t["position"], dark.position)) for t in in_blackout]
    assert in_blackout and max(travelled) <= MAX_LEAD_M + 0.5
    assert_setpoints_lead_the_vehicle(log, since_t=back.t + 0.2)
    assert np.linalg.norm(np.subtract(truth.position[:2], goal)) < 0.6
    assert_passed_the_post(log)
    assert hit == [] and truth.collisions == 0


def garbage_datagrams(rng: np.random.Generator) -> tuple[list[bytes], int, int]:
    """Random bytes, truncated frames that claim the vehicle's ids, duplicated frames and frames
    from other system ids; returns them with the number truncated and the number from others."""
    vehicle = mavlink2.MAVLink(None, srcSystem=1, srcComponent=1)
    other = mavlink2.MAVLink(None, srcSystem=42, srcComponent=1)
    stranger = mavlink2.MAVLink(None, srcSystem=2, srcComponent=1)
    forged = bytes(vehicle.local_position_ned_encode(0, 9.0, 9.0, -2.0, 0, 0, 0).pack(vehicle))
    beat = bytes(other.heartbeat_encode(2, 3, 0, 0, 4).pack(other))
    elsewhere = bytes(stranger.local_position_ned_encode(0, 9.0, 9.0, -2.0, 0, 0, 0).pack(stranger))
    datagrams: list[bytes] = []
    truncated = from_others = 0
    for _ in range(40):
        datagrams.append(rng.integers(0, 256, int(rng.integers(1, 300)), dtype=np.uint8).tobytes())
        datagrams.append(forged[: int(rng.integers(1, len(forged) - 1))])
        truncated += 1
        datagrams += [beat + beat, beat + beat, elsewhere]
        from_others += 5
    return datagrams, truncated, from_others


def test_garbage_and_a_flood_leave_the_loop_at_its_rate(
    tmp_path: Path, caplog: pytest.LogCaptureFixture
) -> None:
    """While hovering at the goal: random datagrams, truncated, duplicated and other-id MAVLink
    frames on the daemon's port, a ~100,000 reports/s Zenoh flood and payloads over the size
    limit. The loop keeps its rate, nothing forged is believed, the flood's last report is the
    one the daemon keeps, and the status counts the garbage (link counters), the overwritten
    flood samples (dropped) and the oversize payloads (rejected_reports; each named in the log,
    the last in last_error): no flood sample is rejected, up to and after the flood's close."""
    caplog.set_level(logging.WARNING, logger="apf_companion.daemon")
    with rig(tmp_path) as r:
        daemon = r.start_daemon_thread(
            {"mission": {"goal": [3.0, 0.0]}, "feeds": {"max_payload_bytes": 2048}}
        )
        before = r.wait_state("reached")
        # The loop's rate on this machine, as it is now, hovering: the flood's is judged by it.
        base_m, base_ticks, base_sent = time.monotonic(), periodic_ticks(daemon), sent_to(daemon)
        time.sleep(FLOOD_S)
        base_rate = (periodic_ticks(daemon) - base_ticks) / (time.monotonic() - base_m)
        assert sent_to(daemon) - base_sent > 0
        flood = start_flood(r.router_endpoint, f"apf/{VID}/obstacles/flood", FLOOD_RATE_HZ, FLOOD_S)
        try:
            assert flood.stdout is not None and flood.stdout.readline().strip() == "flooding"
            start_m, start_ticks = time.monotonic(), periodic_ticks(daemon)
            start_sent, start_got = sent_to(daemon), r.setpoints_received()
            start_t = r.sitl.truth().t
            datagrams, truncated, from_others = garbage_datagrams(np.random.default_rng(6))
            for i in range(0, len(datagrams), 20):
                send_udp(r.mavlink_port, datagrams[i : i + 20])
                time.sleep(0.02)
            oversize = json.dumps({"obstacles": [], "pad": "x" * 4096}).encode()
            for _ in range(3):
                r.put(f"apf/{VID}/obstacles/big", oversize)
                time.sleep(0.3)
            sent, flood_s = flood.stdout.readline().split()  # the flood is over, FLOOD_LAST sent
            elapsed_s, ticks = time.monotonic() - start_m, periodic_ticks(daemon) - start_ticks
            sent_during = sent_to(daemon) - start_sent
            # what the vehicle got of them, once the last can have arrived
            time.sleep(0.3)
            got_during = r.setpoints_received() - start_got
            # FLOOD_LAST (two points) came after every flood sample on the same link
            after = r.wait_status(
                lambda s: s["sources"].get("flood", {}).get("count") == 2, "the flood's last report"
            )
        finally:
            # Closes the flood's stdin: its session closes, its link idle now that the daemon
            # has read it all (closed while backed up, zenoh 1.x splices one sample: start_flood).
            flood.communicate(timeout=30.0)
        closed_w = time.time()
        final = r.wait_status(lambda s: s["stamp"] > closed_w + 0.5, "a status after the close")
        during = [s for s in r.status.all() if before["stamp"] < s["stamp"] <= after["stamp"]]
        truth = r.sitl.truth()
        log = r.sitl_log()
    superseded = after["dropped"].get("reports_superseded", 0)
    print(
        f"flood: {int(sent)} reports in {float(flood_s):.2f} s, {superseded} superseded; "
        f"{ticks} ticks in {elapsed_s:.2f} s (hovering: {base_rate:.1f}/s); "
        f"{sent_during} setpoints sent, {got_during} handled by the stub"
    )
    # A flood relative to the loop, whatever this machine: a hundred reports a tick and more.
    assert int(sent) > 100 * ticks, (sent, ticks)
    # The loop kept its rate: as many ticks a second as it made hovering just before, on the
    # same machine (half, for the flood's own process on a 2-core machine), and the vehicle
    # handled every setpoint sent meanwhile (one may still be in flight), each followed and at
    # the goal.
    assert ticks / elapsed_s >= 0.5 * base_rate, (ticks, elapsed_s, base_rate)
    assert sent_during > 0 and got_during >= sent_during - 1, (sent_during, got_during)
    assert_setpoints_followed_at(log, start_t, [3.0, 0.0, -2.0])
    assert all(s["state"] == "reached" for s in during)
    believed = [np.linalg.norm(np.subtract(s["position"][:2], [3.0, 0.0])) for s in during]
    assert max(believed) < 0.6 and np.linalg.norm(np.subtract(truth.position[:2], [3, 0])) < 0.6
    link = after["link"]
    assert link["bad_data"] - before["link"]["bad_data"] >= truncated
    assert link["other_source"] - before["link"]["other_source"] >= from_others
    # the flood was overwritten in the link's buffer, not decoded report by report: far more
    # samples superseded than ticks could have taken
    assert superseded > 10 * ticks, (superseded, ticks)
    # Every report rejected, up to half a second after the flood's close, is one of the three
    # oversize ones, each named and counted: not one flood sample is lost to a rejection.
    rejected = [m.getMessage() for m in caplog.records if "rejected report" in m.getMessage()]
    assert len(rejected) == 3, rejected
    assert all(m.startswith("rejected report: big: payload: too large") for m in rejected)
    assert final["rejected_reports"] - before["rejected_reports"] == 3
    assert final["last_error"] is not None and "too large" in final["last_error"]
    assert after["sources"]["flood"]["count"] == 2 and "big" not in after["sources"]


def test_coordinates_out_of_range_are_refused_and_the_loop_goes_on(tmp_path: Path) -> None:
    """While hovering at the goal, with feeds.max_coordinate_m at 100 km: a report with a point
    500 km out and a goal 200 km out are refused whole (named in last_error, counted); the
    source keeps its last good report and the vehicle holds its goal at the loop's rate."""
    with rig(tmp_path) as r:
        r.start_daemon_thread({"mission": {"goal": [3.0, 0.0]}, "feeds": {"max_coordinate_m": 1e5}})
        r.wait_state("reached")
        good = [Primitive("point", np.array([[9.0, 9.0, -2.0]]))]
        r.put(f"apf/{VID}/obstacles/map", report(good, time.time(), 30.0))
        before = r.wait_status(lambda s: "map" in s["sources"], "the good report")
        far = [*good, Primitive("cloud", np.array([[9.0, 9.0, -2.0], [5e5, 0.0, -2.0]]))]
        r.put(f"apf/{VID}/obstacles/map", report(far, time.time(), 30.0))
        rejected = r.wait_status(
            lambda s: s["rejected_reports"] > before["rejected_reports"], "the far report"
        )
        r.publish_goal({"position": [2e5, 0.0, -2.0]})
        refused = r.wait_status(lambda s: s["rejected_goals"] > 0, "the far goal")
        since = r.sitl.truth()
        wait_truth(r, lambda t: t.t > since.t + 1.0, "a second of the stub's clock")
        until = r.sitl.truth()
        held = r.next_status()
        log = r.sitl_log()
    assert "map: obstacles[1].points[1][0]" in rejected["last_error"]
    assert "max_coordinate_m" in rejected["last_error"]
    assert rejected["sources"]["map"]["count"] == 1  # the good report is still in force
    assert refused["last_error"].startswith("goal: position[0]")
    assert held["state"] == "reached" and held["goal"][:2] == [3.0, 0.0]
    # the vehicle went on being sent its hold at the goal, every setpoint followed
    assert any(since.t <= e["t"] <= until.t for e in log if e.get("event") == "setpoint")
    assert_setpoints_followed_at(log, since.t, [3.0, 0.0, -2.0])


def test_only_an_obstacle_coming_closer_replans_at_once(tmp_path: Path) -> None:
    """Flying towards a post ahead and to the side (a 60,000-point cloud, republished unchanged
    at 20 Hz): the repeats trigger no immediate replan, although the vehicle comes closer to the
    post while each one is decoded (the nearest obstacle is compared at one position); a new
    post put just ahead of the vehicle does."""
    angles = np.linspace(0.0, 2.0 * np.pi, 60_000, endpoint=False)
    with rig(tmp_path) as r:
        daemon = r.start_daemon_thread({"mission": {"goal": [40.0, 0.0]}})
        start = wait_truth(
            r, lambda t: float(np.linalg.norm(t.velocity[:2])) > 1.0, "under way", 60.0
        ).position
        centre = (start[0] + 14.0, start[1] + 4.0)
        ring = np.c_[
            centre[0] + 0.5 * np.cos(angles),
            centre[1] + 0.5 * np.sin(angles),
            np.full_like(angles, -2.0),
        ]

        def put_ring() -> None:
            payload, attachment = encode_cloud(ring, stamp=time.time(), ttl=5.0)
            r.session.put(
                f"apf/{VID}/obstacles/ring",
                payload,
                encoding=zenoh.Encoding.APPLICATION_OCTET_STREAM,
                attachment=attachment,
            )

        put_ring()
        r.wait_status(lambda s: "ring" in s["sources"], "the ring")
        time.sleep(0.3)
        replans = daemon.counters.replans
        # Republished at 20 Hz until the vehicle (by the stub) is 3 m closer to the ring, however
        # long this machine takes; at least 20 repeats.
        repeats = 0
        while repeats < 20 or (
            np.linalg.norm(np.subtract(r.sitl.truth().position[:2], centre))
            > np.linalg.norm(np.subtract(start[:2], centre)) - 3.0
        ):
            assert repeats < 400, f"the vehicle did not come closer: {r.sitl.truth()}"
            put_ring()
            repeats += 1
            time.sleep(0.05)
        time.sleep(0.3)
        repeated = daemon.counters.replans - replans
        approached = r.sitl.truth().position
        # A post just ahead replans at once when its report lands between two ticks; one that
        # lands during a tick is taken by the tick itself. So: short-lived posts, one at a time,
        # until one has landed between ticks (counted: how often, not how fast).
        closer = tries = 0
        while closer == 0:
            assert tries < 10, "no post ahead replanned at once"
            here = r.sitl.truth().position
            ahead = [Primitive("sphere", np.array([[here[0] + 3.0, here[1] - 1.0, -2.0]]), 0.3)]
            name = f"post{tries}"
            r.put(f"apf/{VID}/obstacles/{name}", report(ahead, time.time(), 1.0))
            r.wait_status(lambda s, name=name: name in s["sources"], "the post")
            closer = daemon.counters.replans - replans - repeated
            r.wait_status(lambda s, name=name: name not in s["sources"], "the post gone", 5.0)
            tries += 1
    assert (
        np.linalg.norm(np.subtract(approached[:2], centre))
        < np.linalg.norm(np.subtract(start[:2], centre)) - 3.0
    )  # the vehicle did come closer to the ring while it was republished
    assert repeated == 0
    assert closer >= 1


# Reports from another process (its loop must not take the daemon thread's GIL): ``far``, from 10
# sources, a sphere 50 m east that moves a millimetre with every report (each one a change); or
# ``closer``, from one source, a sphere coming from 9 m to 3 m east of (x, y) in ``seconds``.
FEED_SCRIPT = """
import json, sys, time, zenoh
from tests.helpers import zenoh_config
endpoint, vid, mode = sys.argv[1], sys.argv[2], sys.argv[3]
rate_hz, seconds, x, y = (float(v) for v in sys.argv[4:8])
sources = 10 if mode == "far" else 1
with zenoh.open(zenoh_config(connect=[endpoint])) as session:
    pubs = [
        session.declare_publisher(f"apf/{vid}/obstacles/{mode}{i}") for i in range(sources)
    ]
    time.sleep(0.5)  # routes settle
    print("feeding", flush=True)
    sent, start = 0, time.monotonic()
    while (elapsed := time.monotonic() - start) < seconds:
        if mode == "far":
            centre = [x + 0.001 * sent, y + 50.0 + sent % sources, -2.0]
        else:
            centre = [x, y + 9.0 - 6.0 * elapsed / seconds, -2.0]
        body = {"ttl": 5.0, "obstacles": [{"type": "sphere", "c": centre, "r": 0.3}]}
        pubs[sent % sources].put(json.dumps(body).encode())
        sent += 1
        ahead = sent / rate_hz - (time.monotonic() - start)
        if ahead > 0:
            time.sleep(ahead)
    print(sent, time.monotonic() - start, flush=True)
"""


def feed_reports(
    r: Rig,
    mode: str,
    rate_hz: float,
    seconds: float,
    at: list[float],
    on_start: Callable[[], None],
) -> int:
    """Run FEED_SCRIPT to its end; ``on_start`` is called when it starts feeding (after its
    interpreter and session have come up, which a loaded machine makes slow); the number of
    reports it sent."""
    feeder = subprocess.Popen(
        [sys.executable, "-c", FEED_SCRIPT, r.router_endpoint, VID, mode]
        + [str(v) for v in (rate_hz, seconds, at[0], at[1])],
        cwd=REPO,
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
        text=True,
    )
    assert feeder.stdout is not None
    first = feeder.stdout.readline()
    assert first.strip() == "feeding", first
    on_start()
    output, _ = feeder.communicate(timeout=60.0)
    assert feeder.returncode == 0, output
    return int(output.split()[-2])


def test_a_flood_of_reports_costs_one_snapshot_and_one_replan_per_period(tmp_path: Path) -> None:
    """Hovering at the goal: a flood of reports from 10 sources far away, each one a change,
    builds the obstacle snapshot at most once per tick, replans nothing and wakes the loop
    between ticks at most about once a period (the Zenoh link tells such reports apart as they
    arrive; they wait for the tick); a flood of one
    source whose obstacle comes closer with every report is answered by immediate replans, at
    most one per control period, each with its one snapshot build. Counted by the daemon's and
    the fusion's counters, not by timing."""
    screened: list[tuple[float, float]] = []  # (the screen's nearest, the exact one) per tick

    def screen(d: Daemon, _: Decision) -> None:
        if d._screen is not None and d._snapshot is not None:
            here = np.array(d._screen[0])
            screened.append((d._screen[1], float(d._snapshot.obstacles.distance(here))))

    with rig(tmp_path) as r:
        daemon = r.start_daemon_thread({"mission": {"goal": [3.0, 0.0]}}, on_tick=screen)
        r.wait_state("reached")
        # An obstacle 20 m off first: the far feed's, 50 m off, are then never the nearest.
        post = [Primitive("sphere", np.array([[3.0, 20.0, -2.0]]), 0.3)]
        r.put(f"apf/{VID}/obstacles/post", report(post, time.time(), 60.0))
        r.wait_status(lambda s: "post" in s["sources"], "the post")

        def counts() -> tuple[int, int, int]:
            return daemon.counters.ticks, daemon.counters.replans, daemon.fusion.builds

        started: list[tuple[int, int, int, int]] = []

        def mark() -> None:
            started.append((*counts(), daemon.counters.wakes))

        far_sent = feed_reports(r, "far", 1000.0, 2.0, [3.0, 0.0], mark)
        r.wait_status(lambda s: "far9" in s["sources"], "the far feed")
        far_end = counts()
        ticks0, replans0, builds0, wakes0 = started[0]
        far_wakes = daemon.counters.wakes - wakes0
        # 250 reports/s over 6 m in 2 s: each report 12 mm closer than the one before
        closer_sent = feed_reports(r, "closer", 250.0, 2.0, [3.0, 0.0], mark)
        r.wait_status(lambda s: "closer0" in s["sources"], "the closer feed")
        ticks2, replans2, builds2 = counts()
        ticks1, replans1, builds1, _ = started[1]  # the closer feed's start
    print(
        f"far: {far_sent} reports, {far_end[0] - ticks0} ticks, {far_end[1] - replans0} replans, "
        f"{far_end[2] - builds0} builds, {far_wakes} wakes; closer: {closer_sent} reports, "
        f"{ticks2 - ticks1} ticks, "
        f"{replans2 - replans1} replans, {builds2 - builds1} builds"
    )
    far_ticks = far_end[0] - ticks0
    # a flood: more reports than periods (counted from the first report, not from the feeder's
    # start), so one build per tick is fewer builds than reports
    assert far_sent > 2 * far_ticks, (far_sent, far_ticks)
    assert far_end[1] == replans0
    assert far_end[2] - builds0 <= far_ticks + 1  # + 1: a tick may be between its build and count
    # the feed's sources each wake it once or so (new liveliness, first report): not per report
    assert far_wakes <= far_ticks + 20
    closer_ticks, closer_replans = ticks2 - ticks1, replans2 - replans1
    periods = closer_ticks - closer_replans
    assert closer_sent > 2 * periods, (closer_sent, periods)
    assert 1 <= closer_replans <= periods + 1
    assert builds2 - builds1 <= closer_ticks + 1
    # what arriving reports were judged against was, every tick, the exact nearest of the
    # picture planned on, at the vehicle (the tick's own measure, not taken twice)
    assert len(screened) >= closer_ticks and any(math.isfinite(e) for _, e in screened)
    assert all(got == pytest.approx(exact, abs=1e-9) for got, exact in screened)


def periodic_ticks(daemon: Daemon) -> int:
    """Ticks at the loop's rate (without the extra ones a closer obstacle triggers)."""
    return daemon.counters.ticks - daemon.counters.replans


def report(obstacles: list[Primitive], stamp: float, ttl: float) -> bytes:
    return encode_report(obstacles, stamp=stamp, ttl=ttl)


def test_jumps_in_position_and_clocks_and_a_goal_inside_an_obstacle(tmp_path: Path) -> None:
    """A 3 m jump of the vehicle's position mid-flight (an EKF reset) is flown on from the new
    position; a report stamped a minute ahead is rejected, one a minute behind never acts and a
    short-lived one expires; a goal inside an obstacle is refused with its reason while the
    vehicle holds at its goal."""
    ticks = TickLog()
    goal = [5.0, 0.0, -2.0]
    wall = [Primitive("sphere", np.array([[5.0, 4.0, -2.0]]), radius=1.0)]
    # The stub's world holds the same obstacle as the map report below (its sensor is off, so
    # the daemon knows it only from the report): a goal flown into it would be a collision.
    world = world_file(tmp_path, "wall", wall)
    with rig(tmp_path, world, sitl_extra={"sensor_range_m": None}) as r:
        r.start_daemon_thread({"mission": {"goal": goal[:2]}}, on_tick=ticks.record)
        wait_truth(r, lambda t: t.position[0] > 1.5 and t.mode == "GUIDED", "under way", 60.0)
        jumped_m = time.monotonic()
        r.sitl.jump((0.0, 3.0, 0.0))
        before = r.wait_state("reached")
        now = time.time()
        point = [Primitive("point", np.array([[9.0, 9.0, -2.0]]))]
        r.put(f"apf/{VID}/obstacles/ahead", report(point, now + 60.0, 1.0))
        r.put(f"apf/{VID}/obstacles/behind", report(point, now - 60.0, 1.0))
        r.put(f"apf/{VID}/obstacles/brief", report(point, now, 0.6))
        ahead = r.wait_status(
            lambda s: s["rejected_reports"] > before["rejected_reports"], "the future report"
        )
        r.wait_status(lambda s: "brief" in s["sources"], "the short-lived report")
        r.wait_status(lambda s: "brief" not in s["sources"], "its expiry", 5.0)
        r.put(f"apf/{VID}/obstacles/map", report(wall, time.time(), 30.0))
        r.wait_status(lambda s: "map" in s["sources"], "the map")
        r.publish_goal({"position": [5.0, 4.0, -2.0]})
        refused = r.wait_status(lambda s: s["rejected_goals"] > 0, "the refusal")
        refused_m = time.monotonic()
        time.sleep(1.0)
        held = r.next_status()
        near = wait_truth(r, lambda t: np.linalg.norm(np.subtract(t.position, goal)) < 0.3, "hold")
        hit = collisions(r)
        log = r.sitl_log()
    assert any(line.get("event") == "position_jump" for line in log)
    after_jump = ticks.since(jumped_m)
    assert any(t.position is not None and t.position[1] > 2.0 for t in after_jump)
    for t in after_jump:
        if t.motion:
            assert t.setpoint is not None and t.position is not None
            assert np.linalg.norm(np.subtract(t.setpoint, t.position)) <= MAX_LEAD_M + 0.01, t
    assert_no_motion_from_missing_data(ticks.all())
    assert "ahead" in ahead["last_error"] and "in the future" in ahead["last_error"]
    assert "ahead" not in ahead["sources"] and "behind" not in ahead["sources"]
    assert ahead["dropped"].get("expired_on_arrival", 0) >= 1
    assert "refused" in refused["last_error"] and "waypoint 0" in refused["last_error"]
    for status in (refused, held):
        assert status["state"] == "reached" and status["goal"] == goal
    since = [t.setpoint for t in ticks.since(refused_m)]
    assert since and all(sp is not None and np.allclose(sp, goal) for sp in since)  # held there
    assert hit == [] and near.collisions == 0 and near.clearance_m < 5.0  # the wall is there


FEED_TTL_S = 10.0  # a required feed's reports: only its lost liveliness makes a quick hold


class Feed:
    """A required feed in a session of its own: a liveliness token and a report every 0.1 s."""

    def __init__(self, endpoint: str, name: str) -> None:
        self.session = zenoh.open(zenoh_config(connect=[endpoint]))
        key = f"apf/{VID}/obstacles/{name}"
        self.token = self.session.liveliness().declare_token(key)
        self.publisher = self.session.declare_publisher(key)
        self.stop = threading.Event()
        self.thread = threading.Thread(target=self._run, name=f"feed-{name}", daemon=True)
        self.thread.start()

    def _run(self) -> None:
        while not self.stop.is_set():
            # a long ttl: only the lost liveliness token can make the daemon hold quickly
            self.publisher.put(encode_report([], stamp=time.time(), ttl=FEED_TTL_S))
            self.stop.wait(0.1)

    def kill(self) -> None:
        self.stop.set()
        self.thread.join(2.0)
        self.session.close()


def test_deaths_of_a_required_feed_and_of_the_stub(tmp_path: Path) -> None:
    """A required feed dies mid-flight: holding as soon as its liveliness token goes (its last
    report had 10 s to live), and by the stub the vehicle stops short of the goal; navigating
    again when it is back. The stub dies: failsafe, with nothing streamed; it restarts on the
    ground, disarmed: the flight is over and nothing re-arms by itself ("mission ended"); the
    goal sent again, the daemon flies from the fresh position to it. No motion setpoint ever
    came from missing data."""
    ticks = TickLog()
    config = {
        "mission": {"goal": [5.0, 0.0]},
        "feeds": {"sources": {"guard": {"policy": "required"}}},
    }
    # A post on the way, beyond where the hold stops the vehicle: the flight after the stub's
    # restart must pass it (known to the daemon from the stub's sensor).
    post = (3.5, 0.2)
    world = world_file(
        tmp_path, "post", [Primitive("sphere", np.array([post]), radius=0.4)], goal=(5.0, 0.0)
    )
    with rig(tmp_path, world) as r:
        feed = Feed(r.router_endpoint, "guard")
        try:
            r.start_daemon_thread(config, on_tick=ticks.record)
            wait_truth(r, lambda t: t.position[0] > 1.0 and t.mode == "GUIDED", "under way", 60.0)
            feed.kill()
            killed_m = time.monotonic()
            # The token's loss, not the report's ttl (10 s), makes the hold: well before it.
            lost = r.wait_state("holding", timeout_s=FEED_TTL_S / 2)
            held_after_s = time.monotonic() - killed_m
            # The vehicle's side of the hold: 1.5 s of its clock later it has stopped, short of
            # the goal (from at most 3 m/s at 3 m/s^2 it stops within a second).
            seen = r.sitl.truth()
            stopped = wait_truth(r, lambda t: t.t > seen.t + 1.5, "the stop")
            feed = Feed(r.router_endpoint, "guard")
            r.wait_state("navigating")
            heard = r.restart_sitl(down_s=LINK_TIMEOUT_S + 1.5)
            restarted_m = time.monotonic()
            ended = r.wait_state("idle")
            r.publish_goal({"position": [5.0, 0.0, -2.0]})
            r.wait_state("reached")
            truth = r.sitl.truth()
            log = r.sitl_log()  # the restarted stub's
        finally:
            feed.kill()
    # The vehicle's side of the outage: on the dead stub's port, no setpoint after the link
    # timeout; the restarted vehicle got only setpoints that lead it from where it was.
    late = [
        at
        for at, m in heard
        if m.get_type() == "SET_POSITION_TARGET_LOCAL_NED" and at > LINK_TIMEOUT_S + 0.5
    ]
    assert late == [], late
    assert_setpoints_lead_the_vehicle(log)
    assert_passed_the_post(log, post)
    assert collisions_in(log) == [] and truth.collisions == 0
    assert truth.armed and not truth.on_ground
    assert "guard" in lost["reason"] and held_after_s < FEED_TTL_S / 2
    assert ended["reason"] == "mission ended: disarmed in mode STABILIZE", ended
    assert float(np.linalg.norm(stopped.velocity)) < 0.1, stopped
    assert np.linalg.norm(np.subtract(stopped.position[:2], [5.0, 0.0])) > 1.0, stopped
    recorded = ticks.all()
    assert_no_motion_from_missing_data(recorded)
    failsafe = [t for t in recorded if t.state == "failsafe"]
    assert failsafe and all(t.setpoint is None for t in failsafe)
    resumed = [t for t in recorded if t.at_s > failsafe[-1].at_s and t.motion]
    assert resumed and resumed[0].at_s > restarted_m
    assert resumed[0].position is not None
    # the stub restarted at its start, on the ground: the first step is from there
    assert np.linalg.norm(resumed[0].position[:2]) < 0.3
    assert np.linalg.norm(np.subtract(truth.position[:2], [5.0, 0.0])) < 0.6


def test_airborne_link_blackout_longer_than_the_link_timeout(tmp_path: Path) -> None:
    """Mid-flight the MAVLink link goes dark both ways for longer than the link timeout, the
    vehicle in the air: it holds there (ArduPilot keeps its last position target), armed and in
    GUIDED; the daemon fails safe and streams nothing (the stub drops only heartbeats while it
    is in failsafe); when the link returns the daemon flies on from the vehicle's fresh position,
    with no new arming or take-off, to the goal. Judged by the stub; the ticks second it."""
    ticks = TickLog()
    goal = [8.0, 0.0]
    # The post on the way (known to the daemon from the stub's sensor): the flight must pass it.
    with rig(tmp_path, WORLDS / "post.yaml") as r:
        r.start_daemon_thread({"mission": {"goal": goal}}, on_tick=ticks.record)
        wait_truth(r, lambda t: t.position[0] > 2.0 and t.mode == "GUIDED", "under way", 60.0)
        r.sitl.set_link_faults(1.0, 0.0)
        dark = r.sitl.truth()
        r.wait_state("failsafe", timeout_s=10.0)
        seen = r.sitl.truth()
        # Then, by the stub's clock, one second to settle and two more in failsafe: the stub's
        # dropped datagrams in those two are the daemon's side of that time.
        failsafe = wait_truth(r, lambda t: t.t > seen.t + 1.0, "a second in failsafe")
        silent = wait_truth(r, lambda t: t.t > failsafe.t + 2.0, "two more seconds")
        r.sitl.set_link_faults(0.0, 0.0)
        back = r.sitl.truth()
        r.wait_state("reached")
        truth = r.sitl.truth()
        log = r.sitl_log()
    in_blackout = [t for t in stub_ticks(log) if dark.t <= t["t"] <= back.t]
    assert back.t - dark.t > LINK_TIMEOUT_S + 1.5 and in_blackout
    assert all(
        t["position"][2] < -1.0 and t["armed"] and t["mode"] == "GUIDED" for t in in_blackout
    )
    travelled = [np.linalg.norm(np.subtract(t["position"], dark.position)) for t in in_blackout]
    assert max(travelled) <= MAX_LEAD_M + 0.5  # it held by its last target, no further
    assert float(np.linalg.norm(back.velocity)) < 0.1
    # ~2 heartbeats at 1 Hz in 2 s; a daemon still streaming at 20 Hz would lose 40 setpoints.
    dropped = silent.counters["dropped_in"] - failsafe.counters["dropped_in"]
    assert dropped <= 4, dropped
    after = [e for e in log if "event" in e and e["t"] >= dark.t]
    assert not [e for e in after if e["event"] in ("armed", "disarmed", "takeoff", "mode")], after
    assert_setpoints_lead_the_vehicle(log, since_t=back.t)
    assert any(e["event"] == "setpoint" and e["outcome"] == "followed" for e in after)
    assert np.linalg.norm(np.subtract(truth.position[:2], goal)) < 0.6
    assert_passed_the_post(log)
    assert collisions_in(log) == [] and truth.collisions == 0
    assert truth.armed and truth.mode == "GUIDED"
    recorded = ticks.all()
    assert_no_motion_from_missing_data(recorded)
    failsafe_ticks = [t for t in recorded if t.state == "failsafe"]
    assert failsafe_ticks and all(t.setpoint is None for t in failsafe_ticks)
