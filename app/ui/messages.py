"""What flows from the threads to the UI: finished jobs as messages, log records through a buffer.

The log handler never blocks the thread that logs (a control loop may log): it appends the formatted
record to a bounded deque, and the Logs pane drains it on a timer. When the operator is away for a
while only the newest ``LOG_LINES`` records wait.
"""

from __future__ import annotations

import logging
import threading
from collections import deque
from typing import Any

from textual.message import Message

LOG_LINES = 5000
LOG_FORMAT = "%(asctime)s %(levelname)-7s %(name)s: %(message)s"


class JobEnded(Message):
    """A job's worker ended: ``result`` on success, else ``error`` (an exception)."""

    def __init__(self, name: str, result: Any = None, error: BaseException | None = None) -> None:
        super().__init__()
        self.name = name
        self.result = result
        self.error = error


class BufferLogHandler(logging.Handler):
    """A logging handler that keeps formatted records for the UI to pick up."""

    def __init__(self, level: int = logging.INFO, maxlen: int = LOG_LINES) -> None:
        super().__init__(level)
        self.setFormatter(logging.Formatter(LOG_FORMAT, "%H:%M:%S"))
        self._lines: deque[tuple[int, str]] = deque(maxlen=maxlen)
        self._drain_lock = threading.Lock()

    def emit(self, record: logging.LogRecord) -> None:
        try:
            self._lines.append((record.levelno, self.format(record)))
        except Exception:  # a logging handler must never raise into the code that logs
            self.handleError(record)

    def drain(self) -> list[tuple[int, str]]:
        """Every record since the last drain, oldest first."""
        out = []
        with self._drain_lock:
            while self._lines:
                out.append(self._lines.popleft())
        return out
