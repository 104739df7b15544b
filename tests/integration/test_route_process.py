"""The route planner's child process (apf_companion.daemon.route_process): a real child, real
pipes; the same plans as `route.plan_for` in-process, and a child that dies is replaced."""

from __future__ import annotations

import logging
import threading
import time
from collections.abc import Iterator

import numpy as np
import pytest

from apf_companion.daemon.route_process import ProcessPlanner, RouteProcessError
from apf_companion.daemon.route_thread import RouteThread
from apf_companion.geometry import ObstacleSet
from apf_companion.route import RouteRequest, RouteResult, plan_for
from tests.unit.test_route import box
from tests.unit.test_route_thread import EMPTY, GOAL, WALL, WALLED, _request


@pytest.fixture
def planner() -> Iterator[ProcessPlanner]:
    p = ProcessPlanner()
    try:
        yield p
    finally:
        p.close()


def _same(a: RouteRequest, planner: ProcessPlanner) -> None:
    here = plan_for(a).planned
    there = planner(a).planned
    assert (here.reason, here.enclosed) == (there.reason, there.enclosed)
    assert (here.route is None) == (there.route is None)
    if here.route is not None and there.route is not None:
        np.testing.assert_array_equal(there.route.points, here.route.points)
        assert there.route.length_m == here.route.length_m


def test_the_same_plans_as_in_process(planner: ProcessPlanner) -> None:
    """Round a wall, round two, across an empty map, and to a goal inside a box: point for
    point the in-process plan (the child builds its own index of the same primitives)."""
    for world in (WALL, WALLED, EMPTY):
        _same(_request(1, world), planner)
    _same(_request(2, WALL, GOAL + np.array([0.0, 40.0, 0.0])), planner)
    boxed = ObstacleSet.build([box(6.0, 10.0)], cell_size_m=1.0)
    inside = _request(3, boxed, np.array([8.0, 8.0, GOAL[2]]))
    assert planner(inside).planned.enclosed  # the verdict crosses the pipe too
    _same(inside, planner)
    assert planner.starts == 1  # one child for them all


def test_a_dead_child_is_started_again(planner: ProcessPlanner) -> None:
    """The child killed between two plans: the next one starts another and plans."""
    planner(_request(1, WALL))
    child = planner._child
    assert child is not None
    child.kill()
    child.wait(timeout=10.0)
    result = planner(_request(2, WALL))
    assert result.planned.route is not None and planner.starts == 2


def test_a_plan_that_raises_in_the_child_is_an_error_here_and_the_child_lives(
    planner: ProcessPlanner,
) -> None:
    """A request the planner refuses (a start of the wrong dimension): RouteProcessError with
    the child's reason; the same child plans the next request."""
    bad = RouteRequest(1, np.array([0.0, 0.0, 0.0, 0.0]), GOAL, WALL, 0.0, 0.5, 0.2)
    with pytest.raises(RouteProcessError, match="answered error"):
        planner(bad)
    assert planner(_request(2, WALL)).planned.route is not None
    assert planner.starts == 1


def test_close_stops_the_child_for_good(planner: ProcessPlanner) -> None:
    """close() ends the child; a plan asked after it is refused, no child started."""
    planner.start()
    child = planner._child
    assert child is not None
    planner.close()
    assert child.wait(timeout=10.0) is not None
    with pytest.raises(RouteProcessError, match="closed"):
        planner(_request(1, WALL))
    assert planner.starts == 1 and planner._child is None


def test_the_route_thread_plans_through_the_child(planner: ProcessPlanner) -> None:
    """The daemon's pairing: RouteThread(plan=ProcessPlanner()): a submitted request comes
    back planned by the child, as plan_for plans it."""
    thread = RouteThread(plan=planner)
    thread.start()
    try:
        request = _request(1, WALL)
        thread.submit(request)
        deadline = time.monotonic() + 60.0
        result = None
        while result is None and time.monotonic() < deadline:
            result = thread.take()
            time.sleep(0.01)
        assert result is not None and result.request is request and thread.failures == 0
        assert result.planned.route is not None and planner.starts == 1
        expected = plan_for(request).planned.route
        assert expected is not None
        np.testing.assert_array_equal(result.planned.route.points, expected.points)
    finally:
        thread.close()


def test_a_plan_abandoned_on_stop_is_no_error(caplog: pytest.LogCaptureFixture) -> None:
    """The daemon's stop: the route thread told to stop, then its planner closed under the
    plan in hand (that plan raises): counted, logged at debug, not as an error; a plan that
    fails while running is an error (logged with its traceback)."""
    started, release = threading.Event(), threading.Event()

    def plan(request: RouteRequest) -> RouteResult:
        started.set()
        release.wait(10.0)
        raise RouteProcessError("the route process failed: EOFError()")

    for stopping in (True, False):
        started.clear()
        release.clear()
        caplog.clear()
        thread = RouteThread(plan=plan)
        thread.start()
        try:
            thread.submit(_request(1, WALL))
            assert started.wait(10.0)
            if stopping:
                thread.stop()
            release.set()
            deadline = time.monotonic() + 10.0
            while thread.failures == 0 and time.monotonic() < deadline:
                time.sleep(0.01)
            assert thread.failures == 1
        finally:
            thread.close()
        errors = [r for r in caplog.records if r.levelno >= logging.ERROR]
        assert (errors == []) is stopping
