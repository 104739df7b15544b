"""The service's log on stderr: one handler on the root logger, plain lines with a timestamp, or
under systemd (JOURNAL_STREAM set) lines that start with their syslog priority and carry no
timestamp, which journald adds. Owns nothing else and imports nothing of the project; imported
only by the commands that log (the logging package, with threading and traceback, costs a
start-up several milliseconds: docs/benchmarks.md).
"""

from __future__ import annotations

import logging
import os
import sys

_SYSLOG_PRIORITY = {"CRITICAL": 2, "ERROR": 3, "WARNING": 4, "INFO": 6, "DEBUG": 7}


class _JournalFormatter(logging.Formatter):
    """``<3>`` for errors to ``<7>`` for debug, then the logger's name and the message."""

    def format(self, record: logging.LogRecord) -> str:
        priority = _SYSLOG_PRIORITY.get(record.levelname, 6)
        return f"<{priority}>{record.name}: {record.getMessage()}" + (
            "\n" + self.formatException(record.exc_info) if record.exc_info else ""
        )


def configure(level: str) -> None:
    """Send every logger's records at ``level`` (a name: "debug" ... "critical") and above to
    stderr, replacing any handler the root logger had. Records at INFO and above are made
    whatever ``level`` says, since the flight recorder keeps them (its own handler)."""
    handler = logging.StreamHandler(sys.stderr)
    if os.environ.get("JOURNAL_STREAM"):
        handler.setFormatter(_JournalFormatter())
    else:
        handler.setFormatter(logging.Formatter("%(asctime)s %(levelname)s %(name)s: %(message)s"))
    threshold = getattr(logging, level.upper())
    handler.setLevel(threshold)
    root = logging.getLogger()
    root.handlers[:] = [handler]
    root.setLevel(min(threshold, logging.INFO))
