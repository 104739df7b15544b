"""The route planner in a process of its own: a plan never holds the control loop's GIL.

The route thread (`daemon/route_thread.py`) took the plans off the tick, but not off the
interpreter: scipy's Dijkstra (and ndimage's distance transform) run in C holding the GIL for
the whole call, 60-70 ms on a 250,000-cell raster, and Python cannot switch threads inside a C
call, so the tick waited that long whenever a plan was in its search (an obstacle coming closer
waited up to 58 ms for its setpoint: docs/benchmarks.md). Here the route thread hands each
request to a child process (`python -m apf_companion.route_worker`, started with the daemon,
importing only the route and geometry packages) and waits for the answer on a pipe, which
releases the GIL.

`ProcessPlanner` is the route thread's ``plan`` (a `RouteRequest` -> `RouteResult`, as
`route.plan_for`): it sends the request's inputs (the map's primitives and cell size, start,
goal, keep-out, cell, easing, fence); the child builds the same `ObstacleSet` (the route reads
only exact distances, which do not depend on how the set is indexed) and answers the
`plan_route` outcome. A child that dies or breaks the protocol is started again for the next
request; that request's plan raises (the route thread logs it, and the APF flies to the goal
itself until the next plan).
"""

from __future__ import annotations

import contextlib
import logging
import pickle
import struct
import subprocess
import sys
import threading

from apf_companion.route import Planned, RouteRequest, RouteResult
from apf_companion.route_worker import receive, send

log = logging.getLogger("apf_companion.daemon")


class RouteProcessError(RuntimeError):
    """The planning process died or broke the protocol (it is started again)."""


class ProcessPlanner:
    """`plan_for` in a child process (see the module). One request at a time: the route thread
    makes one plan at a time; a lock keeps it so for any other caller."""

    def __init__(self) -> None:
        self._lock = threading.Lock()
        self._child: subprocess.Popen[bytes] | None = None
        self._closed = False
        self.starts = 0  # children started

    def start(self) -> None:
        """Start the child now (its imports take a second or so), so the first plan need not
        wait for them; idempotent. A child that cannot be started is logged: each plan then
        tries again (and fails, the APF flying without a route)."""
        with self._lock:
            try:
                self._ensure()
            except OSError as exc:
                log.warning("route process not started: %s", exc)

    def __call__(self, request: RouteRequest) -> RouteResult:
        r = request
        job = (
            r.obstacles.primitives,
            r.obstacles.cell_size_m,
            r.start,
            r.goal,
            r.keep_out_m,
            r.cell_m,
            r.ease_m,
            r.fence,
        )
        with self._lock:
            if self._closed:
                raise RouteProcessError("the route process is closed")
            child = self._ensure()
            try:
                assert child.stdin is not None and child.stdout is not None
                send(child.stdin, job)
                kind, value = receive(child.stdout)
            except (OSError, EOFError, pickle.PickleError, ValueError, struct.error) as exc:
                self._stop_child()
                raise RouteProcessError(f"the route process failed: {exc!r}") from exc
        if kind != "ok" or not isinstance(value, Planned):
            raise RouteProcessError(f"the route process answered {kind}: {value}")
        return RouteResult(request, value)

    def close(self) -> None:
        """Stop the child for good (a plan in hand is abandoned: its caller gets an error, as
        every plan asked after this)."""
        self._closed = True
        child = self._child
        if child is not None and child.poll() is None:
            child.terminate()  # a caller blocked on its answer reads EOF and lets the lock go
        with self._lock:
            self._stop_child()

    def _ensure(self) -> subprocess.Popen[bytes]:
        child = self._child
        if child is not None and child.poll() is None:
            return child
        if child is not None:
            log.warning("route process exited (%s): starting another", child.returncode)
            self._stop_child()
        self._child = subprocess.Popen(
            [sys.executable, "-m", "apf_companion.route_worker"],
            stdin=subprocess.PIPE,
            stdout=subprocess.PIPE,
        )
        self.starts += 1
        return self._child

    def _stop_child(self) -> None:
        child, self._child = self._child, None
        if child is not None:
            self._terminate(child)

    @staticmethod
    def _terminate(child: subprocess.Popen[bytes]) -> None:
        for stream in (child.stdin, child.stdout):
            if stream is not None:
                with contextlib.suppress(OSError):
                    stream.close()
        if child.poll() is None:
            child.terminate()
            try:
                child.wait(timeout=2.0)
            except subprocess.TimeoutExpired:
                child.kill()
                child.wait(timeout=2.0)
