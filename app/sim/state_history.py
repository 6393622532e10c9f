"""``StateHistory``: the ring of recent twin states the camera reads for its latency (the state a frame
shows) and its motion blur (the camera pose at the start of the exposure).

Apart from the camera effects because it is the twin's physics state, not an image step.
"""

from __future__ import annotations

import math

import numpy as np


class StateHistory:
    """A ring of (cell time, qpos) pushed every control period: the state a frame shows when the
    camera has latency, and the camera pose at the start of its exposure. Pushing copies one qpos."""

    def __init__(self, nq: int, span_s: float, period_s: float) -> None:
        size = math.ceil(span_s / period_s) + 8
        self._times = np.full(size, -np.inf)
        self._qpos = np.zeros((size, nq))
        self._next = 0
        self._count = 0

    def push(self, time_s: float, qpos: np.ndarray) -> None:
        i = self._next
        self._times[i] = time_s
        self._qpos[i] = qpos
        self._next = (i + 1) % len(self._times)
        self._count = min(self._count + 1, len(self._times))

    def at(self, time_s: float) -> np.ndarray | None:
        """qpos at ``time_s``, linear between the two pushes around it (quaternions are normalised by
        mj_kinematics); clamped to the oldest / newest push; None before the first push."""
        if self._count == 0:
            return None
        n = len(self._times)
        order = (np.arange(self._next - self._count, self._next)) % n  # oldest first
        times = self._times[order]
        k = int(np.searchsorted(times, time_s))
        if k <= 0:
            return self._qpos[order[0]].copy()
        if k >= len(order):
            return self._qpos[order[-1]].copy()
        t0, t1 = times[k - 1], times[k]
        a = 0.0 if t1 <= t0 else (time_s - t0) / (t1 - t0)
        return (1.0 - a) * self._qpos[order[k - 1]] + a * self._qpos[order[k]]
