"""A float64 block under a seqlock: one writer, any number of readers, no lock held across processes.

The writer makes the sequence number odd, writes, and makes it even again; a reader copies the block
and retries while the number was odd or changed during the copy. Used by the servo process's shared
memory (app/control/rt/shared.py) and the twin's world ring (app/sim/world_ring.py).
"""

from __future__ import annotations

import time

import numpy as np

Values = list[tuple[int | slice, "float | np.ndarray"]]


class SeqBlock:
    """A float64 block with a seqlock: ``write`` (one writer) and ``read`` (consistent copies)."""

    def __init__(self, array: np.ndarray) -> None:
        self.a = array

    def write(self, values: Values) -> None:
        """``values``: (index or slice, value) pairs (a list: slices are no dict keys before 3.12)."""
        a = self.a
        a[0] += 1.0  # odd: a write is under way
        for key, value in values:
            a[key] = value
        a[0] += 1.0

    def try_read(self, attempts: int = 3) -> np.ndarray | None:
        """A consistent copy, or None when the writer was inside the block each time (the servo loop
        uses its previous copy then: it never waits for the parent, which may be preempted mid-write)."""
        for _ in range(attempts):
            before = self.a[0]
            copy = self.a.copy()
            if before % 2 == 0 and self.a[0] == before:
                return copy
        return None

    def read(self, timeout_s: float = 0.05) -> np.ndarray:
        deadline = time.monotonic() + timeout_s
        while True:
            before = self.a[0]
            copy = self.a.copy()
            if before % 2 == 0 and self.a[0] == before:
                return copy
            if time.monotonic() > deadline:  # a writer died mid-write: the copy is the best there is
                return copy
