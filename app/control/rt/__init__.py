"""The real-time servo path in its own process (issue #17).

The 500 Hz loop (Ruckig online follower -> the safety filter -> ``servo_tcp`` -> wait for the period)
runs in a child process that owns the arm driver; the parent (vision, inference, the UI, the twin's
renderer) only sets targets and reads states through shared memory, so nothing it does can stall a
cycle. ``ServoLink`` is the parent's side and implements the ``Arm`` contract, so the guarded arm and
every motion above it are unchanged.

- ``shared.py``: the shared-memory blocks (a seqlock each way).
- ``child.py``: the loop in the child.
- ``link.py``: ``ServoLink``, which starts the child and speaks to it.
"""

from app.control.rt.link import ServoLink, ServoStats

__all__ = ["ServoLink", "ServoStats"]
