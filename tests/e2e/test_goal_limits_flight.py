"""Goals that would fly into the ground or far away (issue 21, item 2), flown on the stub: refused
over Zenoh (counted, named in ``last_error``), the vehicle holding where it was, as the stub's
own record of its position shows."""

from __future__ import annotations

from pathlib import Path

from tests.e2e.rig import rig, wait_truth


def test_a_goal_below_home_or_900_km_away_is_refused_and_the_vehicle_holds(
    tmp_path: Path,
) -> None:
    """Hovering at a first goal 2 m up: a goal at z = +2 (2 m below home, the NED sign slip) and
        one 900 km away are each refused and counted; for the stub's next 2 s the vehicle stays
        within 0.3 m of where it hovered (it neither descends nor flies off). `last_error_age` says
    how old the error is."""
    with rig(tmp_path) as r:
        r.start_daemon_thread({"mission": {"goal": [3.0, 0.0, -2.0]}})
        r.wait_state("reached")
        hover = wait_truth(r, lambda t: abs(t.position[2] + 2.0) < 0.2, "the hover")
        r.publish_goal({"position": [5.0, 0.0, 2.0]})
        low = r.wait_status(lambda s: s["rejected_goals"] == 1, "the low goal's refusal")
        r.publish_goal({"position": [900_000.0, 0.0, -5.0]})
        far = r.wait_status(lambda s: s["rejected_goals"] == 2, "the far goal's refusal")
        since = r.sitl.truth()
        wait_truth(r, lambda t: t.t > since.t + 2.0, "two seconds of the stub's clock")
        later = r.wait_status(lambda s: (s["last_error_age"] or 0.0) > 1.5, "the error aged")
        log = r.sitl_log()
    assert "below mission.min_altitude_m" in low["last_error"]
    assert low["last_error"].startswith("goal from zenoh: waypoint 0 [5.00, 0.00, 2.00]")
    assert "beyond mission.max_distance_m" in far["last_error"]
    assert far["state"] == "reached" and far["goal"] == [3.0, 0.0, -2.0]
    # the error stays until the next one, and its age says when it was
    assert far["last_error_age"] is not None and far["last_error_age"] < 1.0
    assert later["last_error"] == far["last_error"]
    ticks = [e for e in log if "event" not in e and "position" in e and e["t"] >= since.t]
    assert ticks, "the stub logged no tick after the refusals"
    for event in ticks:
        offset = [a - b for a, b in zip(event["position"], hover.position, strict=True)]
        assert max(abs(v) for v in offset) < 0.3, f"moved after a refused goal: {event}"
