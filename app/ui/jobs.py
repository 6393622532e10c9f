"""The session's jobs: at most one at a time, each with a latest-value progress slot.

A job is any operator action that takes longer than a frame: a jog, a gripper move, a collection, a
training run, trials. The TUI runs each one in a Textual thread worker; the board is what the header
and the panes read (current job, its progress, how the last one ended). The board never clears the
shared stop event: only the operator's next action does (``Session.release_stop``, called by the UI
thread when it launches the job), so a stop pressed while a worker is still starting is never lost.
"""

from __future__ import annotations

import logging
import threading
import time
from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import dataclass, field
from typing import Any

from app.errors import AppError

log = logging.getLogger(__name__)


class JobBusyError(AppError):
    """Another job is running; the new one was not started."""


@dataclass
class JobRecord:
    name: str  # jog, gripper, free-drive, collect, train, trials, check, ...
    motion: bool  # the job moves the arm or the gripper
    started_wall_s: float
    status: str = "running"  # running, done, stopped, failed
    progress: Any = None  # latest value only: the UI reads whatever is newest
    scale: Any = None  # on Ray workers: the workers' progress (app.scale.ScaleProgress), latest only
    history: list[Any] = field(default_factory=list)  # e.g. one entry per training epoch
    result: Any = None
    error: str = ""
    ended_wall_s: float | None = None

    @property
    def running(self) -> bool:
        return self.status == "running"

    def elapsed_s(self) -> float:
        end = self.ended_wall_s if self.ended_wall_s is not None else time.monotonic()
        return end - self.started_wall_s


class JobBoard:
    def __init__(self, stop_event: threading.Event) -> None:
        self.stop_event = stop_event
        self._lock = threading.Lock()
        self._idle = threading.Condition(self._lock)
        self._current: JobRecord | None = None
        self._last: JobRecord | None = None
        self.finished: list[JobRecord] = []

    def current(self) -> JobRecord | None:
        """The running job, or None."""
        return self._current

    def last(self) -> JobRecord | None:
        """The running job, else the one that ended last."""
        return self._current or self._last

    def last_of(self, name: str) -> JobRecord | None:
        with self._lock:
            if self._current is not None and self._current.name == name:
                return self._current
            return next((r for r in reversed(self.finished) if r.name == name), None)

    def begin(self, name: str, motion: bool) -> JobRecord:
        with self._lock:
            if self._current is not None:
                raise JobBusyError(
                    f"cannot start {name}: {self._current.name} is running; wait for it or stop it "
                    "(space) first"
                )
            record = JobRecord(name, motion, time.monotonic())
            self._current = record
        log.info("job %s started", name)
        return record

    def finish(self, record: JobRecord, status: str, result: Any = None, error: str = "") -> None:
        with self._lock:
            record.status, record.result, record.error = status, result, error
            record.ended_wall_s = time.monotonic()
            if self._current is record:
                self._current = None
            self._last = record
            self.finished.append(record)
            del self.finished[:-50]
            self._idle.notify_all()
        log.info("job %s %s%s", record.name, status, f": {error}" if error else "")

    @contextmanager
    def run(self, name: str, motion: bool) -> Iterator[JobRecord]:
        """Begin a job, yield its record, and finish it as done, stopped (stop event) or failed."""
        record = self.begin(name, motion)
        try:
            yield record
        except BaseException as exc:
            self.finish(record, "failed", error=str(exc) or type(exc).__name__)
            raise
        status = "stopped" if self.stop_event.is_set() else "done"
        self.finish(record, status, result=record.result)

    def wait_idle(self, timeout_s: float) -> bool:
        """Block until no job runs (True) or ``timeout_s`` passes (False)."""
        with self._idle:
            return self._idle.wait_for(lambda: self._current is None, timeout_s)
