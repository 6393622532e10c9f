"""The twin's world ring (app/sim/world_ring.py): what the servo process publishes per physics tick and
its parent mirrors. A reader gets each tick whole, and a tick the writer has lapped is reported as gone,
never returned with another tick's joints."""

from __future__ import annotations

import os

import numpy as np

from app.sim.world_ring import SLOTS, WorldRing, notify


def test_a_published_tick_reads_back_whole_and_the_newest_is_known():
    ring = WorldRing.create(9)
    try:
        child = WorldRing(ring.name)  # the child's view of the same memory
        assert ring.newest == -1 and ring.nq == child.nq == 9
        for k in range(5):
            child.publish(k, 0.002 * k, np.full(9, float(k)), (40.0 + k, 1.0, 0.0, 20.0))
        assert ring.newest == 4
        tick = ring.read(3)
        assert tick is not None and tick.tick == 3 and tick.time_s == 0.006
        assert np.array_equal(tick.qpos, np.full(9, 3.0)) and tick.gripper == (43.0, 1.0, 0.0, 20.0)
        child.close()
    finally:
        ring.close()


def test_a_lapped_tick_is_gone_not_another_ticks_joints():
    ring = WorldRing.create(3)
    try:
        for k in range(SLOTS + 7):
            ring.publish(k, float(k), np.full(3, float(k)), (0.0, 0.0, 0.0, 0.0))
        assert ring.read(5) is None  # its slot now holds tick SLOTS + 5
        again = ring.read(SLOTS + 5)
        assert again is not None and np.array_equal(again.qpos, np.full(3, float(SLOTS + 5)))
    finally:
        ring.close()


def test_the_tick_pipe_never_blocks_a_writer_whose_reader_stopped_reading():
    read_fd, write_fd = os.pipe()
    os.set_blocking(write_fd, False)
    try:
        for _ in range(200_000):  # far more than a pipe holds: the extra bytes are dropped, not waited for
            notify(write_fd)
        assert len(os.read(read_fd, 1 << 20)) > 0
    finally:
        os.close(read_fd)
        os.close(write_fd)
