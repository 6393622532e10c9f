"""``MirrorClock``: the cell clock of a twin whose physics steps in the servo process.

A thread sleeps on the tick pipe and, for every new tick in the world ring, shows it in the parent's
copy of the model (``TwinPhysics.mirror_period``: the joints, the frames, the camera's tick hook). The
clock's time is the newest mirrored tick's, aligned to the wall clock as ``RealtimeClock``'s is;
``wait_period`` waits for the next tick. The gripper's state of the newest tick is kept here too.
"""

from __future__ import annotations

import logging
import os
import select
import threading
import time
from collections.abc import Callable
from typing import Any

from app.errors import HardwareError
from app.sim.clock import interpolated_now, wait_until_wall
from app.sim.world_ring import SLOTS, WorldRing

log = logging.getLogger(__name__)

WAIT_TICK_S = 2.0  # an edit not shown by then: the servo process stalled or died


class MirrorClock:
    """Implements ``app.hw.contracts.Clock`` on the servo process's ticks."""

    realtime = True

    def __init__(self, physics: Any, ring: WorldRing, tick_conn: Any, period_s: float) -> None:
        self._physics, self._ring, self._conn = physics, ring, tick_conn
        self.period_s = float(period_s)
        self._cond = threading.Condition()
        self.tick = -1  # the newest tick shown
        self.gripper: tuple[float, float, float, float] = (0.0, 0.0, 0.0, 0.0)
        self.gripper_time_s = 0.0
        self.gaps = 0  # ticks the ring no longer held when read (this side stalled > SLOTS periods)
        self._last = (physics.time_s, time.perf_counter())  # (sim time, wall time) of the newest tick
        self._stop = threading.Event()
        self._ended = ""  # why the mirror stopped (the servo process closed or died)
        self._thread = threading.Thread(target=self._run, name="twin-mirror", daemon=True)

    @property
    def overruns(self) -> int:
        return self.gaps

    def start(self) -> None:
        self._catch_up()
        if not self._thread.is_alive():
            self._thread.start()

    def now(self) -> float:
        return interpolated_now(self._last, self.period_s)

    def sleep(self, duration_s: float) -> None:
        time.sleep(max(0.0, duration_s))

    def wait_period(self) -> None:
        with self._cond:
            start = self.tick
            if not self._cond.wait_for(lambda: self.tick > start or self._gone(), 1.0):
                raise HardwareError(
                    "the twin's servo process showed no physics step for 1 s: it stalled or the CPU is "
                    "overloaded; close the cell and build it again"
                )
        self._raise_if_gone()

    def wait_tick(self, tick: int, timeout_s: float = WAIT_TICK_S) -> None:
        """Until tick ``tick`` is shown (an edit's tick: after it, reads here see the edit)."""
        with self._cond:
            if not self._cond.wait_for(lambda: self.tick >= tick or self._gone(), timeout_s):
                raise HardwareError(
                    f"the twin's servo process did not show tick {tick} within {timeout_s:.0f} s "
                    f"(newest {self.tick}): close the cell and build it again"
                )
        if self.tick < tick:
            self._raise_if_gone()

    def wait_until(self, predicate: Callable[[], bool], timeout_s: float) -> bool:
        return wait_until_wall(self, predicate, timeout_s)

    def close(self) -> None:
        self._stop.set()
        if self._thread.is_alive() and self._thread is not threading.current_thread():
            self._thread.join(timeout=2.0)
        with self._cond:
            self._cond.notify_all()
        self._conn.close()

    # --- the mirror thread ---------------------------------------------------------------------------

    def _gone(self) -> bool:
        return self._stop.is_set() or bool(self._ended)

    def _raise_if_gone(self) -> None:
        if self._gone():
            raise HardwareError(
                f"the twin's clock is closed ({self._ended or 'the cell was closed'}): build the cell again"
            )

    def _run(self) -> None:
        fd = self._conn.fileno()
        while not self._stop.is_set():
            ready, _, _ = select.select([fd], [], [], 0.2)
            if ready:
                try:
                    data = os.read(fd, 65536)
                except OSError as exc:
                    data, why = b"", str(exc)
                else:
                    why = "the servo process closed the tick pipe"
                if not data:
                    self._catch_up()
                    self._ended = why
                    with self._cond:
                        self._cond.notify_all()
                    return
            try:
                self._catch_up()
            except Exception:  # a dead mirror must not hang every waiter: log, stop, wake them
                log.exception("mirroring the twin's servo process failed")
                self._ended = "mirroring failed (see the log)"
                with self._cond:
                    self._cond.notify_all()
                return

    def _catch_up(self) -> None:
        newest = self._ring.newest
        if newest <= self.tick:
            return
        first = max(self.tick + 1, newest - SLOTS + 1)
        self.gaps += first - (self.tick + 1) if self.tick >= 0 else 0
        for k in range(first, newest + 1):
            world = self._ring.read(k)
            if world is None:  # lapped while we read: the next round starts from the newest
                self.gaps += 1
                continue
            self._physics.mirror_period(world.time_s, world.qpos)
            with self._cond:
                self.tick = k
                self.gripper, self.gripper_time_s = world.gripper, world.time_s
                self._last = (world.time_s, time.perf_counter())
                self._cond.notify_all()
