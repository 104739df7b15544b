"""The route planned away from the tick (issue 23): `route.ask` / `route.accept` (pure), the
service's tick on the route thread's terms, and the daemon's `RouteThread` (a real thread)."""

from __future__ import annotations

import itertools
import threading
from dataclasses import replace

import numpy as np
import pytest
from hypothesis import example, given, settings
from hypothesis import strategies as st

from apf_companion import route, service
from apf_companion.daemon.route_thread import RouteThread
from apf_companion.geometry import ObstacleSet
from apf_companion.route import RouteRequest, RouteResult, accept, ask, plan_for
from apf_companion.service import ServiceState
from tests.unit.test_route import ALT, SETTINGS, _at, box, wall

KEEP_OUT_M = SETTINGS.planner.robot_radius_m
THREAD = replace(SETTINGS, route_thread=True)
# A wall longer to the north between the vehicle and the goal: the route goes round its south.
WALL = ObstacleSet.build([wall((5.0, -2.0), (5.0, 8.0))], cell_size_m=1.0)
# The same wall and another across the south way round: the first route is blocked on it.
WALLED = ObstacleSet.build(
    [wall((5.0, -2.0), (5.0, 8.0)), wall((3.0, -2.5), (8.0, -2.5))], cell_size_m=1.0
)
EMPTY = ObstacleSet.build([], cell_size_m=1.0)
START = np.array([0.0, 0.0, ALT])
GOAL = np.array([10.0, 0.0, ALT])


def _mission(world: ObstacleSet, goal: np.ndarray) -> ServiceState:
    state, error = service.set_waypoints(ServiceState(), (goal,), world, SETTINGS.keep_out_m)
    assert error is None
    return state


def _request(seq: int, world: ObstacleSet, goal: np.ndarray = GOAL) -> RouteRequest:
    return RouteRequest(seq, START, goal, world, 0.0, KEEP_OUT_M, 0.2)


class TestAsk:
    def test_a_new_goal_asks_at_once_and_flies_the_goal_meanwhile(self) -> None:
        """No route for the goal: a request (seq 1) on this map from here; no keeper flown."""
        flying, asked = ask(None, None, START, GOAL, WALL, KEEP_OUT_M, 3.0)
        assert flying is None
        assert asked is not None and asked.seq == 1 and asked.obstacles is WALL
        assert np.array_equal(asked.goal, GOAL) and asked.asked_at == 3.0

    def test_a_request_in_flight_for_the_goal_is_not_asked_again(self) -> None:
        """While a plan for the goal is in flight, newer maps ask nothing more: its result is
        judged on arrival (`accept`)."""
        _, asked = ask(None, None, START, GOAL, WALL, KEEP_OUT_M, 0.0)
        again = ask(None, asked, START, GOAL, WALLED, KEEP_OUT_M, 5.0)
        assert again[1] is asked

    def test_a_new_goal_supersedes_the_request_in_flight(self) -> None:
        """A goal changed while a plan is in flight: a newer request for the new goal."""
        _, asked = ask(None, None, START, GOAL, WALL, KEEP_OUT_M, 0.0)
        other = np.array([0.0, 10.0, ALT])
        _, newer = ask(None, asked, START, other, WALL, KEEP_OUT_M, 0.1)
        assert asked is not None and newer is not None and newer.seq == asked.seq + 1
        assert np.array_equal(newer.goal, other)

    def test_a_clear_route_on_a_new_map_asks_nothing_until_due(self) -> None:
        """The route in force still clear on a new map: kept, checked on it; a period later a
        replan is asked (the bounded rate), and at once when the new map blocks it."""
        keeper, why = accept(None, plan_for(_request(1, WALL)), GOAL, WALL, KEEP_OUT_M)
        assert keeper is not None and why is None
        same = ObstacleSet.build([wall((5.0, -2.0), (5.0, 8.0))], cell_size_m=1.0)
        flying, asked = ask(keeper, None, START, GOAL, same, KEEP_OUT_M, 0.5)
        assert asked is None and flying is not None and flying.checked_on is same
        _, due = ask(keeper, None, START, GOAL, same, KEEP_OUT_M, route.REPLAN_PERIOD_S)
        assert due is not None and due.seq == 2
        _, blocked = ask(keeper, None, START, GOAL, WALLED, KEEP_OUT_M, 0.5)
        assert blocked is not None and blocked.obstacles is WALLED


class TestAccept:
    def test_a_result_for_another_goal_is_discarded(self) -> None:
        result = plan_for(_request(1, WALL, np.array([0.0, 10.0, ALT])))
        assert accept(None, result, GOAL, WALL, KEEP_OUT_M) == (None, "made for another goal")

    def test_a_result_older_than_the_route_in_force_is_discarded(self) -> None:
        newer, _ = accept(None, plan_for(_request(2, WALL)), GOAL, WALL, KEEP_OUT_M)
        older = plan_for(_request(1, WALL))
        made, why = accept(newer, older, GOAL, WALL, KEEP_OUT_M)
        assert made is None and why == "older than the route in force"

    def test_a_result_blocked_on_the_newer_map_is_discarded(self) -> None:
        """Made on the map before the wall across its way came: discarded on the new map."""
        result = plan_for(_request(1, WALL))
        assert result.planned.route is not None
        assert accept(None, result, GOAL, WALLED, KEEP_OUT_M) == (None, "blocked on a newer map")

    def test_a_result_still_clear_on_the_newer_map_is_taken(self) -> None:
        """Planned on one map, clear on the newer: taken, planned on the old, checked on the
        new, its number kept, its corner the first."""
        result = plan_for(_request(3, WALL))
        made, why = accept(None, result, GOAL, EMPTY, KEEP_OUT_M)
        assert why is None and made is not None
        assert made.planned_on is WALL and made.checked_on is EMPTY
        assert made.seq == 3 and made.target == 1 and made.route is result.planned.route


# Events of a flight: a new map (the one wall, or the wall and the wall across), a goal change,
# the route thread finishing its plan in hand, a tick's time passing.
_event = st.sampled_from(["map_wall", "map_walled", "goal", "finish", "time"])


@settings(max_examples=40, deadline=None)
@given(st.lists(_event, min_size=1, max_size=25))
@example(["map_wall", "map_walled", "finish"])  # planned before the wall across, taken after
@example(["map_wall", "goal", "finish", "goal", "finish", "finish"])
def test_the_route_in_force_is_for_the_goal_newest_first_and_clear(events: list[str]) -> None:
    """Over any order of new maps, goal changes and plans finishing (a model of the route
    thread: one plan in hand, a one-place slot, latest wins): the route in force is always for
    the goal in force and clear of the keep-out on the map in force when it was taken; a taken
    route is never older than the one it replaces; at most one request is in flight; request
    numbers only grow."""
    goals = [GOAL, np.array([10.0, 6.0, ALT])]
    which = 0
    world = WALL
    now = 0.0
    keeper = None
    asked: RouteRequest | None = None
    in_hand: RouteRequest | None = None
    queued: RouteRequest | None = None
    seqs: list[int] = []
    for event in events:
        goal = goals[which]
        if event == "map_wall":
            world = ObstacleSet.build(list(WALL.primitives), cell_size_m=1.0)
        elif event == "map_walled":
            world = ObstacleSet.build(list(WALLED.primitives), cell_size_m=1.0)
        elif event == "goal":
            which = 1 - which
            goal = goals[which]
        elif event == "time":
            now += 0.4
        elif event == "finish" and in_hand is not None:
            result = plan_for(in_hand)
            in_hand, queued = queued, None
            if asked is not None and result.request.seq >= asked.seq:
                asked = None
            before = keeper
            made, _ = accept(keeper, result, goal, world, KEEP_OUT_M)
            if made is not None:
                assert np.array_equal(made.goal, goal)
                if before is not None and np.array_equal(before.goal, goal):
                    assert made.seq > before.seq
                if made.route is not None and made.planned_on is not world:
                    pts = made.route.points
                    assert all(
                        world.segment_clear(a, b, KEEP_OUT_M) for a, b in itertools.pairwise(pts)
                    )
                keeper = made
        last = seqs[-1] if seqs else 0
        keeper, new = ask(keeper, asked, START, goal, world, KEEP_OUT_M, now, last_seq=last)
        if keeper is not None:
            assert np.array_equal(keeper.goal, goal)
        if new is not None and new is not asked:
            assert not seqs or new.seq > seqs[-1]
            seqs.append(new.seq)
            if in_hand is None:
                in_hand = new
            else:
                queued = new
            asked = new
        assert asked is None or asked.seq == seqs[-1]


class TestServiceOnTheRouteThread:
    def test_the_tick_plans_nothing_and_flies_the_goal_until_the_route_comes(
        self, monkeypatch: pytest.MonkeyPatch
    ) -> None:
        """On the route thread's terms a tick never plans (plan_route would raise here): the
        first tick asks and flies the plain APF goal (east, at the wall); with the plan handed
        in, the next flies the route's corner (south-east) and the request is answered."""
        state = _mission(WALL, GOAL)

        def no_plan(*_: object, **__: object) -> None:
            raise AssertionError("a route planned in the tick")

        monkeypatch.setattr("apf_companion.route.follow.plan_route", no_plan)
        decision, state = service.tick(_at(START), WALL, None, state, THREAD, 1.0)
        assert decision.state == "navigating" and decision.velocity is not None
        assert state.route is None and state.route_request is not None
        assert abs(decision.velocity[1]) < 0.2 * float(np.linalg.norm(decision.velocity))
        monkeypatch.undo()
        state = service.route_arrived(state, plan_for(state.route_request))
        decision, state = service.tick(_at(START), WALL, None, state, THREAD, 1.1)
        assert state.route is not None and state.route.route is not None
        assert state.route_request is None and state.route_result is None
        assert decision.velocity is not None
        assert decision.velocity[1] < -0.2 * float(np.linalg.norm(decision.velocity))

    def test_an_enclosed_goal_holds_once_the_verdict_comes_and_keeps_holding(self) -> None:
        """A goal in a closed room: holding with "goal unreachable" from the tick that takes
        the verdict, and through the replans the period asks for (a hold while one is pending)."""
        world = ObstacleSet.build([box(6.0, 10.0)], cell_size_m=1.0)
        goal = np.array([8.0, 8.0, ALT])
        state = _mission(world, goal)
        _, state = service.tick(_at(START), world, None, state, THREAD, 0.0)
        assert state.route_request is not None
        state = service.route_arrived(state, plan_for(state.route_request))
        for k in range(1, 40):
            t = 0.05 * k
            fresh = ObstacleSet.build([box(6.0, 10.0)], cell_size_m=1.0)  # a moving feed
            decision, state = service.tick(_at(START), fresh, None, state, THREAD, t)
            assert decision.state == "holding" and decision.velocity is None
            assert "goal unreachable" in str(decision.reason)
            if state.route_request is not None and k % 3 == 0:
                state = service.route_arrived(state, plan_for(state.route_request))

    def test_a_result_blocked_on_the_map_in_force_is_discarded_and_asked_again(self) -> None:
        """A plan made before the wall across its way came: discarded (counted, the reason
        kept), the goal flown meanwhile, and a new request made on the map in force."""
        state = _mission(WALL, GOAL)
        _, state = service.tick(_at(START), WALL, None, state, THREAD, 0.0)
        first = state.route_request
        assert first is not None
        state = service.route_arrived(state, plan_for(first))
        decision, state = service.tick(_at(START), WALLED, None, state, THREAD, 0.05)
        assert state.route_discarded == 1
        assert state.route_discard_reason == "blocked on a newer map"
        assert state.route is None and decision.velocity is not None
        again = state.route_request
        assert again is not None and again.seq > first.seq and again.obstacles is WALLED


class TestRouteThread:
    def test_plans_run_on_the_thread_the_newest_request_waits_and_results_are_taken_once(
        self,
    ) -> None:
        """A plan in hand blocks only the thread; of two requests submitted meanwhile the
        newer replaces the older (superseded); each result is taken once, the newest."""
        release = threading.Event()
        began = threading.Event()
        order: list[int] = []

        def slow(request: RouteRequest) -> RouteResult:
            order.append(request.seq)
            began.set()
            assert release.wait(10.0)
            return plan_for(request)

        worker = RouteThread(slow)
        worker.start()
        try:
            worker.submit(_request(1, WALL))
            assert began.wait(10.0)
            worker.submit(_request(2, WALL))
            worker.submit(_request(3, WALL))
            assert worker.superseded == 1 and worker.take() is None and not worker.idle
            release.set()
            for _ in range(200):
                if worker.idle:
                    break
                threading.Event().wait(0.05)
            assert worker.idle and order == [1, 3]
            taken = worker.take()
            assert taken is not None and taken.request.seq == 3
            assert worker.take() is None and worker.plans == 2
        finally:
            release.set()
            worker.close()

    def test_a_plan_that_raises_is_a_result_without_a_route(self) -> None:
        """The thread survives a failing plan: no route, the reason says so, counted."""

        def broken(request: RouteRequest) -> RouteResult:
            raise ValueError("bad map")

        worker = RouteThread(broken)
        worker.start()
        try:
            worker.submit(_request(1, WALL))
            for _ in range(200):
                taken = worker.take()
                if taken is not None:
                    break
                threading.Event().wait(0.05)
            assert taken is not None and taken.planned.route is None
            assert "route planning failed" in str(taken.planned.reason)
            assert worker.failures == 1
            worker.submit(_request(2, WALL))  # still planning
            for _ in range(200):
                if worker.plans == 2:
                    break
                threading.Event().wait(0.05)
            assert worker.plans == 2
        finally:
            worker.close()
