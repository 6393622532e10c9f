"""The twin's two cell clocks (both implement ``app.hw.contracts.Clock``).

- ``FastClock``: simulated time only. ``sleep`` and ``wait_period`` step physics synchronously in the
  caller's thread, so a run is as fast as the CPU and repeats exactly under a seed.
- ``RealtimeClock``: a stepping thread paces physics to the wall clock (deadline sleep, then a short
  spin that yields the GIL); ``wait_period`` blocks until the next tick and ``now`` is simulated time
  aligned to the wall clock. While it runs, the interpreter's GIL switch interval is shortened
  (``SWITCH_INTERVAL_S``) so Python work in other threads cannot hold the stepper past a deadline.
"""

from __future__ import annotations

import logging
import math
import sys
import threading
import time
from collections.abc import Callable
from typing import Any

from app.errors import HardwareError
from app.sim.twin import TwinPhysics

log = logging.getLogger(__name__)

# Real-time pacing: sleep until this close to the deadline, then spin; resync if further behind.
SPIN_S = 0.0004
MAX_LAG_S = 0.02  # well under the motion watchdog (25 periods): a catch-up burst must not trip it
# While a real-time clock runs, a thread computing in Python hands the GIL over after at most this
# long (CPython's default is 5 ms, more than two control periods).
SWITCH_INTERVAL_S = 0.0002
# A busy machine can make the stepper fall behind many times a second: the first fall is logged at
# once, later ones are summed into one line at most this often, so real warnings are not buried.
LAG_REPORT_EVERY_S = 10.0


class LagReport:
    """Rate-limited "fell behind" warnings: the first at once, then one summary per interval."""

    def __init__(self, every_s: float = LAG_REPORT_EVERY_S, now: Callable[[], float] = time.monotonic):
        self.every_s, self._now = every_s, now
        self._logged_at: float | None = None
        self._count, self._worst_s = 0, 0.0

    def fell_behind(self, lag_s: float) -> None:
        t = self._now()
        if self._logged_at is None:
            log.warning("twin physics fell %.0f ms behind the wall clock; resynchronising", lag_s * 1e3)
            self._logged_at = t
            return
        self._count += 1
        self._worst_s = max(self._worst_s, lag_s)
        if t - self._logged_at >= self.every_s:
            self.flush()

    def flush(self) -> None:
        """Log the falls summed since the last line (called at the interval and when the clock stops)."""
        if self._logged_at is None:
            return
        now = self._now()
        if self._count:
            log.warning(
                "twin physics fell behind the wall clock %d more times in the last %.0f s (worst %.0f ms); "
                "resynchronised each time (a busy machine: close other jobs for smoother motion)",
                self._count, now - self._logged_at, self._worst_s * 1e3,
            )  # fmt: skip
        self._logged_at = now
        self._count, self._worst_s = 0, 0.0


class FastClock:
    """Simulated time that moves only when someone waits on it."""

    realtime = False

    def __init__(self, physics: TwinPhysics) -> None:
        self._physics = physics
        self.period_s = physics.period_s

    def start(self) -> None:
        pass

    def now(self) -> float:
        return self._physics.time_s

    def sleep(self, duration_s: float) -> None:
        steps = math.ceil(max(0.0, duration_s) / self.period_s - 1e-9)
        for _ in range(steps):
            self._physics.step_period()

    def wait_period(self) -> None:
        self._physics.step_period()

    def wait_until(self, predicate: Callable[[], bool], timeout_s: float) -> bool:
        """Step until ``predicate()`` holds (True) or ``timeout_s`` of cell time passed (False)."""
        deadline = self.now() + timeout_s
        while not predicate():
            if self.now() >= deadline - 1e-9:
                return False
            self._physics.step_period()
        return True

    def close(self) -> None:
        pass


def interpolated_now(last: tuple[float, float], period_s: float) -> float:
    """Cell time of a real-time clock whose newest tick was at ``last`` = (sim time, wall time): the wall
    time since, up to one period (the next tick is due then)."""
    sim_s, wall_s = last
    return sim_s + min(period_s, max(0.0, time.perf_counter() - wall_s))


def wait_until_wall(clock: Any, predicate: Callable[[], bool], timeout_s: float) -> bool:
    """A real-time clock's ``wait_until``: one period at a time (``clock.wait_period``) until
    ``predicate()`` holds (True) or ``timeout_s`` of wall time passed (False)."""
    deadline = time.perf_counter() + timeout_s
    while not predicate():
        if time.perf_counter() >= deadline:
            return False
        clock.wait_period()
    return True


class RealtimeClock:
    """Physics paced to the wall clock by a stepping thread, one control period per tick."""

    realtime = True

    def __init__(self, physics: TwinPhysics) -> None:
        self._physics = physics
        self.period_s = physics.period_s
        self._tick_cond = threading.Condition()
        self._tick = 0
        self._last = (physics.time_s, time.perf_counter())  # (sim time, wall time) of the last tick
        self._stop = threading.Event()
        self.overruns = 0  # times the stepper fell more than MAX_LAG_S behind and resynchronised
        self._lag_report = LagReport()
        self._saved_switch_interval: float | None = None
        self._thread = threading.Thread(target=self._run, name="twin-physics", daemon=True)

    def start(self) -> None:
        """Start stepping (once every device has hooked into the physics)."""
        if not self._thread.is_alive():
            self._saved_switch_interval = sys.getswitchinterval()
            sys.setswitchinterval(min(self._saved_switch_interval, SWITCH_INTERVAL_S))
            self._last = (self._physics.time_s, time.perf_counter())
            self._thread.start()

    def now(self) -> float:
        return interpolated_now(self._last, self.period_s)

    def sleep(self, duration_s: float) -> None:
        time.sleep(max(0.0, duration_s))

    def wait_period(self) -> None:
        """Block until the next physics tick has completed."""
        with self._tick_cond:
            start = self._tick
            if not self._tick_cond.wait_for(lambda: self._tick > start or self._stop.is_set(), 1.0):
                raise HardwareError(
                    "the twin's physics thread made no step for 1 s: it stopped or the CPU is "
                    "overloaded; close the cell and build it again"
                )
        if self._stop.is_set():
            raise HardwareError("the twin's real-time clock is closed: build the cell again")

    def wait_until(self, predicate: Callable[[], bool], timeout_s: float) -> bool:
        return wait_until_wall(self, predicate, timeout_s)

    def close(self) -> None:
        self._stop.set()
        if self._thread.is_alive() and self._thread is not threading.current_thread():
            self._thread.join(timeout=2.0)
        with self._tick_cond:
            self._tick_cond.notify_all()
        self._lag_report.flush()
        if self._saved_switch_interval is not None:
            sys.setswitchinterval(self._saved_switch_interval)
            self._saved_switch_interval = None

    def _run(self) -> None:
        anchor = time.perf_counter()
        k = 0
        while not self._stop.is_set():
            k += 1
            deadline = anchor + k * self.period_s
            remaining = deadline - time.perf_counter()
            if remaining > SPIN_S:
                time.sleep(remaining - SPIN_S)
            while time.perf_counter() < deadline:
                time.sleep(0)  # yields the GIL to the control thread while spinning
            try:
                self._physics.step_period()
            except Exception:  # a dead stepper must not hang every waiter: log, stop, wake them
                log.exception("twin physics step failed; the real-time clock stops")
                self._stop.set()
            self._last = (self._physics.time_s, time.perf_counter())
            with self._tick_cond:
                self._tick += 1
                self._tick_cond.notify_all()
            lag = time.perf_counter() - deadline
            if lag > MAX_LAG_S:
                self.overruns += 1
                self._lag_report.fell_behind(lag)
                anchor = time.perf_counter() - k * self.period_s
