"""Control-loop timing in one place: cycle counting, overruns, period-error statistics and a watchdog.

The pacing itself comes from ``Arm.wait_period()`` (the UR controller's 500 Hz cycle on the real cell,
the physics step on the twin); this timer only *measures* it. Timestamps should come from the cell
clock: the motion loops feed it each cycle's ``ArmState.timestamp_s``, so on the twin's fast clock it
measures simulated time and on the real cell ``time.monotonic()``.
"""

from __future__ import annotations

import logging
import time
from collections import deque
from collections.abc import Callable
from dataclasses import asdict, dataclass
from typing import Any

import numpy as np

from app.errors import HardwareError

log = logging.getLogger(__name__)

OVERRUN_FRACTION = 0.2  # a cycle longer than period * 1.2 is an overrun
DEFAULT_WATCHDOG_PERIODS = 25.0  # 50 ms at 500 Hz: far beyond jitter, well before the arm drifts
HISTORY_CYCLES = 60_000  # two minutes at 500 Hz kept for the percentiles


@dataclass(frozen=True)
class LoopStats:
    cycles: int
    overruns: int
    p50_error_s: float  # absolute difference between the measured and the nominal period
    p99_error_s: float
    max_error_s: float
    mean_period_s: float

    def as_dict(self) -> dict[str, float]:
        return asdict(self)


class LoopTimer:
    """Measures a periodic loop: call :meth:`tick` once per cycle with the cycle's timestamp."""

    def __init__(
        self,
        period_s: float,
        now_s: Callable[[], float] = time.monotonic,
        watchdog_periods: float | None = DEFAULT_WATCHDOG_PERIODS,
        overrun_fraction: float = OVERRUN_FRACTION,
    ) -> None:
        if period_s <= 0:
            raise ValueError(f"period_s must be positive, got {period_s}")
        if watchdog_periods is not None and watchdog_periods <= 1.0:
            raise ValueError(f"watchdog_periods must exceed 1 period, got {watchdog_periods}")
        self.period_s = float(period_s)
        self.watchdog_periods = watchdog_periods
        self._now_s = now_s
        self._overrun_limit_s = self.period_s * (1.0 + overrun_fraction)
        self._errors_s: deque[float] = deque(maxlen=HISTORY_CYCLES)
        self.reset()

    def reset(self) -> None:
        self.cycles = 0
        self.overruns = 0
        self._last_s: float | None = None
        self._first_s: float | None = None
        self._max_error_s = 0.0
        self._errors_s.clear()

    def start(self, now_s: float | None = None) -> None:
        """Mark the start of the first cycle (a first :meth:`tick` without it only sets the mark)."""
        self._last_s = self._first_s = self._now(now_s)

    def tick(self, now_s: float | None = None) -> float:
        """Close one cycle; returns its measured length in seconds (0.0 for the first mark).

        Raises HardwareError when the cycle lasted longer than the watchdog allows.
        """
        t = self._now(now_s)
        if self._last_s is None:
            self._last_s = self._first_s = t
            return 0.0
        dt = t - self._last_s
        self._last_s = t
        self.cycles += 1
        error = abs(dt - self.period_s)
        self._errors_s.append(error)
        self._max_error_s = max(self._max_error_s, error)
        if dt > self._overrun_limit_s:
            self.overruns += 1
            log.debug(
                "cycle %d overran: %.2f ms (period %.2f ms)", self.cycles, dt * 1e3, self.period_s * 1e3
            )
        self._check_watchdog(dt)
        return dt

    def check_watchdog(self, now_s: float | None = None) -> None:
        """Raise HardwareError if the cycle in progress has already outlasted the watchdog."""
        if self._last_s is not None:
            self._check_watchdog(self._now(now_s) - self._last_s)

    def stats(self) -> LoopStats:
        errors = np.fromiter(self._errors_s, dtype=float) if self._errors_s else np.zeros(1)
        first, last = self._first_s, self._last_s
        span = (last - first) if last is not None and first is not None else 0.0
        return LoopStats(
            cycles=self.cycles,
            overruns=self.overruns,
            p50_error_s=float(np.percentile(errors, 50)),
            p99_error_s=float(np.percentile(errors, 99)),
            max_error_s=self._max_error_s,
            mean_period_s=span / self.cycles if self.cycles else 0.0,
        )

    def _now(self, now_s: float | None) -> float:
        return float(self._now_s() if now_s is None else now_s)

    def _check_watchdog(self, dt: float) -> None:
        if self.watchdog_periods is None or dt <= self.watchdog_periods * self.period_s:
            return
        raise HardwareError(
            f"control loop watchdog: a cycle took {dt * 1e3:.1f} ms, more than {self.watchdog_periods:g} "
            f"periods ({self.watchdog_periods * self.period_s * 1e3:.1f} ms) after cycle {self.cycles}; "
            "the motion loop stops the arm. Check the CPU load and the connection to the arm, then retry"
        )


def watchdog_periods_for(arm: Any, periods: float | None) -> float | None:
    """The watchdog of a motion loop on ``arm``: ``periods``, or longer where the arm tolerates a late
    cycle (``tolerated_gap_s``: the servo process keeps the arm on its last setpoint meanwhile)."""
    gap_s = float(getattr(arm, "tolerated_gap_s", 0.0))
    if periods is None or gap_s <= 0:
        return periods
    return max(periods, gap_s / float(arm.period_s))
