"""The route thread: the service's route requests planned away from the control loop (issue 23).

A replan of a 50 x 50 m map costs 47-81 ms (docs/benchmarks.md, "Route"), about one 20 Hz
period: made in the tick, it made that tick late. Here the tick only asks (`route.ask`, a
`RouteRequest` in the service's state) and takes what came (`service.route_arrived`, judged by
`route.accept` on the map in force); this thread makes the plans, one at a time:

- requests wait in a one-place slot: a newer one replaces one not yet begun (latest wins: the
  service asks anew for a new goal while a plan is in flight), so at most one plan is made
  after the one in hand;
- results wait in a one-place slot too, the newest kept, taken once by the loop before a tick;
- a plan that raises is a result without a route (its reason says so, the APF flies to the goal
  itself) and is logged: the thread never dies silently.

The plans themselves are pure (`route.plan_for`, numpy and scipy on an immutable snapshot), so
nothing but the two slots is shared, under one lock. Imports of apf_companion only `route`.
"""

from __future__ import annotations

import logging
import threading
from collections.abc import Callable

from apf_companion.route import Planned, RouteRequest, RouteResult, plan_for

log = logging.getLogger("apf_companion.daemon")


class RouteThread:
    """Plans the route requests handed to `submit` on a thread of its own (see the module)."""

    def __init__(self, plan: Callable[[RouteRequest], RouteResult] = plan_for) -> None:
        self._plan = plan
        self._lock = threading.Lock()
        self._wake = threading.Condition(self._lock)
        self._queued: RouteRequest | None = None
        self._done: RouteResult | None = None
        self._busy = False
        self._stop = False
        self._thread: threading.Thread | None = None
        self.plans = 0  # plans made
        self.superseded = 0  # requests replaced in the slot before they were begun
        self.failures = 0  # plans that raised

    def start(self) -> None:
        """Start the thread (idempotent)."""
        with self._lock:
            if self._thread is not None:
                return
            self._stop = False
            self._thread = threading.Thread(target=self._run, name="apf-route", daemon=True)
            self._thread.start()

    def stop(self) -> None:
        """Take no more requests (one waiting is dropped); the plan in hand ends as it will (a
        plan abandoned from now on, by the daemon stopping its planner, is not an error)."""
        with self._lock:
            self._stop = True
            self._queued = None
            self._wake.notify_all()

    def close(self) -> None:
        """Stop the thread once the plan in hand is done (it is not waited for longer)."""
        self.stop()
        with self._lock:
            thread, self._thread = self._thread, None
        if thread is not None:
            thread.join(timeout=2.0)

    def submit(self, request: RouteRequest) -> None:
        """Have ``request`` planned next (a request waiting in the slot is dropped for it)."""
        with self._lock:
            if self._queued is not None:
                self.superseded += 1
            self._queued = request
            self._wake.notify_all()

    def take(self) -> RouteResult | None:
        """The newest plan made since the last call, or None."""
        with self._lock:
            done, self._done = self._done, None
            return done

    @property
    def idle(self) -> bool:
        """Nothing waiting, nothing in hand (the results may still wait to be taken)."""
        with self._lock:
            return self._queued is None and not self._busy

    def _run(self) -> None:
        while True:
            with self._lock:
                while self._queued is None and not self._stop:
                    self._wake.wait()
                if self._stop:
                    return
                request, self._queued = self._queued, None
                assert request is not None
                self._busy = True
            result = self._make(request)
            with self._lock:
                self._busy = False
                self.plans += 1
                self._done = result

    def _make(self, request: RouteRequest) -> RouteResult:
        try:
            return self._plan(request)
        except Exception as exc:  # the thread must not die: no route, the APF flies to the goal
            self.failures += 1
            if self._stop:
                log.debug("route plan abandoned on stop: %r", exc)
            else:
                log.exception("route planning failed")
            return RouteResult(request, Planned(None, f"route planning failed: {exc!r}"))
