"""The twin's world, published by the servo process for its parent: a ring of physics ticks.

When the twin's physics steps in the servo process (``arm_kind = "twin"``), the parent still renders the
wrist camera and answers ground-truth questions from its own copy of the model. After every physics
period the child writes the tick into the next slot of a ring in shared memory (each slot under its own
seqlock: the time, every joint position of the world, the gripper's state) and writes one byte to a
pipe, so the parent's mirror thread sleeps in the kernel until there is something to copy and never
polls. A parent that fell behind by more than the ring holds jumps to the newest tick (the camera's
latency and blur history then miss the gap: nothing else needs every tick).
"""

from __future__ import annotations

import contextlib
import os
from dataclasses import dataclass
from multiprocessing import shared_memory

import numpy as np

from app.hw.seqlock import SeqBlock

SLOTS = 256  # 0.5 s at 500 Hz: a parent preempted that long still sees every tick
HEADER = 2  # [newest tick, nq]
# a slot: seq, tick, time, gripper (width mm, busy, grip detected, force N), then qpos
W_SEQ, W_TICK, W_TIME = 0, 1, 2
W_GRIP = slice(3, 7)
W_QPOS = 7


@dataclass(frozen=True)
class WorldTick:
    tick: int
    time_s: float
    qpos: np.ndarray
    gripper: tuple[float, float, float, float]  # width mm, busy, grip detected, target force N


class WorldRing:
    """The ring's shared memory: ``WorldRing.create(nq)`` in the parent, ``WorldRing(name)`` in the child."""

    def __init__(self, name: str) -> None:
        self._shm = shared_memory.SharedMemory(name=name)
        self._owner = False
        self._map()

    @classmethod
    def create(cls, nq: int) -> WorldRing:
        ring = cls.__new__(cls)
        size = 8 * (HEADER + SLOTS * (W_QPOS + nq))
        ring._shm = shared_memory.SharedMemory(create=True, size=size)
        ring._owner = True
        header = np.ndarray((HEADER,), np.float64, ring._shm.buf, 0)
        header[:] = (-1.0, float(nq))
        del header
        ring._map()
        ring._all[:] = 0.0
        return ring

    def _map(self) -> None:
        buf = self._shm.buf
        self._header = np.ndarray((HEADER,), np.float64, buf, 0)
        self.nq = int(self._header[1])
        width = W_QPOS + self.nq
        self._all = np.ndarray((SLOTS * width,), np.float64, buf, 8 * HEADER)
        self._rows = [SeqBlock(self._all[k * width : (k + 1) * width]) for k in range(SLOTS)]

    @property
    def name(self) -> str:
        return self._shm.name

    # --- the child (one writer) ----------------------------------------------------------------------

    def publish(self, tick: int, time_s: float, qpos: np.ndarray, gripper: tuple) -> None:
        row = self._rows[tick % SLOTS]
        row.write(
            [
                (W_TICK, float(tick)),
                (W_TIME, time_s),
                (W_GRIP, np.asarray(gripper, float)),
                (slice(W_QPOS, None), qpos),
            ]
        )
        self._header[0] = float(tick)

    # --- the parent ----------------------------------------------------------------------------------

    @property
    def newest(self) -> int:
        return int(self._header[0])

    def read(self, tick: int) -> WorldTick | None:
        """Tick ``tick`` if the ring still holds it (None once the writer has lapped it)."""
        row = self._rows[tick % SLOTS].read()
        if int(row[W_TICK]) != tick:
            return None
        grip = row[W_GRIP]
        return WorldTick(tick, float(row[W_TIME]), row[W_QPOS:].copy(), (grip[0], grip[1], grip[2], grip[3]))

    def close(self) -> None:
        del self._header, self._all, self._rows  # the views hold the buffer
        self._shm.close()
        if self._owner:
            self._shm.unlink()


def notify(fd: int) -> None:
    """One byte down the tick pipe; a full pipe (a parent that stopped reading) is not waited for."""
    with contextlib.suppress(BlockingIOError, BrokenPipeError):
        os.write(fd, b"\0")
