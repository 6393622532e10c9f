"""One collection shard in one process: segments ``first .. first + count - 1`` of a run, collected on a
fresh twin (the arm at home, the clock at zero), the samples kept in memory as stored PNGs + labels.

A shard depends on (profile, P0, family, seed, its segments) only, never on the shard before it, so the
same shard gives the same samples on any worker, at any worker count, and again after its worker died.
It reuses the collection's own loop pieces (:class:`app.control.collection.collect._Run`: capture,
motions, per-segment scenes); only the choice of segments differs, a range instead of "until n".
"""

from __future__ import annotations

import threading
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from app.cell_factory import open_cell
from app.config.schema import Profile
from app.control.collection.collect import _Run
from app.control.collection.trajectories import (
    check_region_in_workspace,
    iter_segments,
    region_of,
)
from app.control.p0 import P0
from app.dataset.imageproc import encode_png, to_storage
from app.workflows.dataset_runs import render_size_px

NO_QUOTA = 10**9  # a shard runs its segments to their ends: the driver cuts the dataset at n


@dataclass
class ShardResult:
    shard: int
    samples: list[tuple[bytes, dict[str, Any]]] = field(default_factory=list)  # (PNG, label), in order
    segments_run: int = 0
    skipped_frames: int = 0
    clamps: int = 0
    cell_seconds: float = 0.0
    wall_seconds: float = 0.0


class ShardBuffer:
    """The writer a shard's capture appends to: images encoded as the dataset stores them, in memory."""

    def __init__(self, seed: int, storage_size: tuple[int, int]) -> None:
        self.meta = {"seed": int(seed)}
        self.dir = None
        self.storage_size = (int(storage_size[0]), int(storage_size[1]))
        self.samples: list[tuple[bytes, dict[str, Any]]] = []

    @property
    def count(self) -> int:
        return len(self.samples)

    def append(self, image_rgb: np.ndarray, label: dict[str, Any]) -> int:
        self.samples.append((encode_png(to_storage(image_rgb, self.storage_size)), dict(label)))
        return len(self.samples) - 1

    def sync(self) -> None:
        pass  # nothing on disk: the driver writes the shard when it merges it


class _ShardRun(_Run):
    """The collection loop over a fixed range of segment ids (the loop body is the collection's)."""

    def run_range(self, seed: int, first: int, count: int) -> None:
        p0_pose = self.p0.pose
        check_region_in_workspace(p0_pose, region_of(self.family, self.cfg), self.profile.safety)
        self._open_gripper()
        for seg in iter_segments(self.family, self.cfg, seed, from_id=first):
            if seg.segment_id >= first + count or self.halt.is_set() or self.stop_event.is_set():
                break
            if not self.run_segment(seg, p0_pose, seed):
                break


def collect_shard(
    profile: Profile, p0: P0, family: str, seed: int, shard: int, shard_segments: int,
    storage_size: tuple[int, int], progress: Callable[[int], None] | None = None,
    stop: threading.Event | None = None,
) -> ShardResult:  # fmt: skip
    """Shard ``shard`` of a run (its ``shard_segments`` segments) on a new twin of ``profile`` (the
    collection's profile: :func:`app.workflows.dataset_runs.collection_profile`). ``progress`` hears
    the shard's sample count."""
    started = time.monotonic()
    stop = stop or threading.Event()
    buffer = ShardBuffer(seed, storage_size)
    on_progress = None if progress is None else (lambda p: progress(p.added))
    cell = open_cell(profile, render_size_px(profile), stop_event=stop)
    try:
        run = _ShardRun(cell, profile, p0, family, NO_QUOTA, buffer, on_progress, stop)
        cell_start = cell.clock.now()
        try:
            with run.safe_arm.listening(run.capture):
                run.run_range(seed, shard * shard_segments, shard_segments)
        except BaseException:
            run.shutdown(quiet=True)
            raise
        run.shutdown(quiet=False)
        cell_seconds = cell.clock.now() - cell_start
    finally:
        cell.close()
    return ShardResult(
        shard, buffer.samples, run.segments_run, run.capture.skipped, run.safe_arm.clamp_count,
        cell_seconds, time.monotonic() - started,
    )  # fmt: skip
