"""The route planner's child process (`python -m apf_companion.route_worker`): reads jobs on its
stdin, plans each with `route.plan_route`, answers on its stdout, until its stdin closes.

The daemon starts it (`daemon/route_process.py`, `ProcessPlanner`) so that a plan's C calls
(scipy's Dijkstra holds the GIL for tens of ms) never stall the daemon's threads. It imports only
the route and geometry packages. The framing, both ways: a 4-byte big-endian length and a pickle
(between the daemon and the child it started: nobody else writes to these pipes). A job:
(primitives, cell size, start, goal, keep-out, cell, easing, fence); an answer: ("ok", Planned)
or ("error", the exception's repr), and the child lives on after an error.
"""

from __future__ import annotations

import pickle
import struct
import sys
from typing import IO, Any

_LENGTH = struct.Struct(">I")


def send(stream: IO[bytes], value: Any) -> None:
    """One framed message: ``value`` pickled, after its length."""
    data = pickle.dumps(value, protocol=pickle.HIGHEST_PROTOCOL)
    stream.write(_LENGTH.pack(len(data)) + data)
    stream.flush()


def receive(stream: IO[bytes]) -> Any:
    """One framed message back (EOFError when the other end closed)."""
    head = stream.read(_LENGTH.size)
    if len(head) < _LENGTH.size:
        raise EOFError("the other end closed the pipe")
    (size,) = _LENGTH.unpack(head)
    data = stream.read(size)
    if len(data) < size:
        raise EOFError("the other end closed the pipe mid-message")
    return pickle.loads(data)


def serve(inp: IO[bytes], out: IO[bytes]) -> None:
    """The child's loop: plan each job read from ``inp``, answer on ``out``, until EOF."""
    from apf_companion.geometry import ObstacleSet
    from apf_companion.route import plan_route, warm_up

    warm_up()
    while True:
        try:
            job = receive(inp)
        except EOFError:
            return
        primitives, cell_size_m, start, goal, keep_out_m, cell_m, ease_m, fence = job
        try:
            obstacles = ObstacleSet.build(primitives, cell_size_m=cell_size_m)
            planned = plan_route(start, goal, obstacles, keep_out_m, cell_m, ease_m, fence)
            answer: tuple[str, Any] = ("ok", planned)
        except Exception as exc:  # said to the parent, which logs it; the child lives on
            answer = ("error", repr(exc))
        send(out, answer)


def main() -> None:
    """The child: its stdout is the answers' pipe, so anything printed goes to stderr; Ctrl-C
    in the daemon's terminal is the daemon's to handle (it closes the pipe: EOF ends this)."""
    import signal

    signal.signal(signal.SIGINT, signal.SIG_IGN)
    out = sys.stdout.buffer
    sys.stdout = sys.stderr
    serve(sys.stdin.buffer, out)


if __name__ == "__main__":
    main()
