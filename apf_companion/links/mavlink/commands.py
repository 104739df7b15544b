"""Commands and their acks, by the MAVLink command protocol
(https://mavlink.io/en/services/command.html): a COMMAND_LONG is retransmitted until its
COMMAND_ACK, with the confirmation field counting the retransmissions; one of each command is in
flight at a time and the rest wait their turn; MAV_RESULT_IN_PROGRESS extends the wait.

Owns :class:`CommandHandle` (what the caller holds) and :class:`CommandQueue` (what is in flight
and queued). Sends through a callback, so it never sees the connection; imports ``wire`` of the
package only, never the link, the state, signing or the peer.
"""

from __future__ import annotations

import threading
from collections import deque
from collections.abc import Callable, Sequence

from apf_companion.links.mavlink.wire import (
    MAV_RESULT_ACCEPTED,
    MAV_RESULT_IN_PROGRESS,
    _enum_name,
)

COMMAND_ATTEMPT_TIMEOUT_S = 1.0  # wait this long for an ACK before retransmitting
COMMAND_ATTEMPTS = 3  # first send plus two retransmissions (confirmation 0, 1, 2)
COMMAND_IN_PROGRESS_TIMEOUT_S = 10.0  # after MAV_RESULT_IN_PROGRESS, how long a final ACK may take


class CommandHandle:
    """One COMMAND_LONG in flight. ``result()`` is None until its COMMAND_ACK arrives, then the
    MAV_RESULT; ``timed_out`` turns true after every attempt went unanswered. Never blocks."""

    def __init__(self, command: int, params: Sequence[float], name: str) -> None:
        self.command = command
        self.name = name  # the MAV_CMD name, for logs
        self.params = tuple(float(p) for p in params)
        self.attempts = 0
        self.started: float | None = None  # our clock at the first send
        self.deadline: float | None = None  # next retransmission or give-up time
        self._result: int | None = None
        self._timed_out = False
        self._done = threading.Event()

    def result(self) -> int | None:
        """The MAV_RESULT of the final ACK, or None (pending or timed out)."""
        return self._result

    @property
    def timed_out(self) -> bool:
        return self._timed_out

    @property
    def done(self) -> bool:
        """An ACK with a final result arrived, or the command timed out."""
        return self._done.is_set()

    @property
    def accepted(self) -> bool:
        return self._result == MAV_RESULT_ACCEPTED

    def wait(self, timeout_s: float) -> int | None:
        """Block until done or ``timeout_s``; for start-up code and tests, not the control loop."""
        self._done.wait(timeout_s)
        return self._result

    def describe(self) -> str:
        """One line for a log or STATUSTEXT: the command and its outcome."""
        if self._timed_out:
            return f"{self.name}: no COMMAND_ACK after {self.attempts} attempts"
        if self._result is None:
            return f"{self.name}: pending"
        return f"{self.name}: {_enum_name('MAV_RESULT', self._result)}"

    def _finish(self, result: int | None, timed_out: bool = False) -> None:
        self._result = result
        self._timed_out = timed_out
        self._done.set()


class CommandQueue:
    """The commands in flight (one per MAV_CMD) and those queued behind them. The link's I/O
    lock guards it: the caller holds that lock for every method. ``send(handle, confirmation)``
    writes one COMMAND_LONG."""

    def __init__(self, send: Callable[[CommandHandle, int], None]) -> None:
        self._send = send
        self._pending: dict[int, CommandHandle] = {}  # by MAV_CMD: one in flight per command
        self._queued: dict[int, deque[CommandHandle]] = {}

    @property
    def in_flight(self) -> bool:
        return bool(self._pending)

    def submit(self, handle: CommandHandle, now: float) -> None:
        if handle.command in self._pending:
            # The command protocol allows one of each command in flight: queue the rest.
            self._queued.setdefault(handle.command, deque()).append(handle)
        else:
            self._pending[handle.command] = handle
            self._transmit(handle, now)

    def ack(self, command: int, result: int, now: float) -> CommandHandle | None:
        """A COMMAND_ACK for us: the handle it finished, or None (unknown, or in progress)."""
        handle = self._pending.get(command)
        if handle is None:
            return None
        if result == MAV_RESULT_IN_PROGRESS:
            handle.deadline = now + COMMAND_IN_PROGRESS_TIMEOUT_S
            handle.attempts = COMMAND_ATTEMPTS  # no retransmission while it is in progress
            return None
        del self._pending[handle.command]
        handle._finish(result)
        self._start_next(handle.command, now)
        return handle

    def service(self, now: float) -> list[CommandHandle]:
        """Retransmit unanswered commands; those out of attempts end timed out (returned)."""
        expired: list[CommandHandle] = []
        for command, handle in list(self._pending.items()):
            if handle.deadline is None or now < handle.deadline:
                continue
            if handle.attempts < COMMAND_ATTEMPTS:
                self._transmit(handle, now)
            else:
                del self._pending[command]
                handle._finish(None, timed_out=True)
                expired.append(handle)
                self._start_next(command, now)
        return expired

    def abandon(self) -> None:
        """The link closes: everything in flight or queued ends as timed out."""
        for handle in list(self._pending.values()):
            handle._finish(None, timed_out=True)
        for queue in self._queued.values():
            for handle in queue:
                handle._finish(None, timed_out=True)
        self._pending.clear()
        self._queued.clear()

    def _start_next(self, command: int, now: float) -> None:
        queue = self._queued.get(command)
        if queue:
            handle = queue.popleft()
            self._pending[command] = handle
            self._transmit(handle, now)

    def _transmit(self, handle: CommandHandle, now: float) -> None:
        # confirmation counts the retransmissions (command protocol).
        if handle.started is None:
            handle.started = now
        confirmation = handle.attempts
        handle.attempts += 1
        handle.deadline = now + COMMAND_ATTEMPT_TIMEOUT_S
        self._send(handle, confirmation)
