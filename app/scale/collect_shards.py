"""A collection on N workers: the run's segments cut into shards, merged in order into one dataset.

Shard k is segments ``k*S .. k*S + S - 1`` (S: the dataset's ``shards.segments``, fixed when the run
starts), collected on its own fresh twin (:mod:`app.scale.shard_run`). The driver keeps at most N shards
running, and appends each finished shard's samples to the dataset in shard order, as soon as every shard
before it is in; the dataset is shards 0, 1, 2, ... cut at n samples, the same at any N.

Only the driver writes, through the crash-safe writer, so a killed worker leaves nothing (Ray runs its
shard again), and a stop (Ctrl-C, the stop key) kills the running shards and leaves a valid dataset of
whole merged shards plus, at most, the start of the one being merged. A resume finds where to go on
from the dataset itself: its last sample's segment names the shard, and the samples of that shard it
already holds are skipped when the shard (collected again, the same samples) is merged.
"""

from __future__ import annotations

import threading
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

from app.config.schema import Profile
from app.control.collection import CollectProgress, CollectResult
from app.control.p0 import P0
from app.dataset.reader import open_dataset
from app.errors import ConfigError, HardwareError
from app.scale import ScaleOptions, ScaleProgress
from app.scale.engine import Engine, report, start_worker
from app.scale.shard_run import ShardResult, collect_shard

SHARDS_KEY = "shards"  # the dataset meta's {"segments": S} of a run collected in shards
WHAT = "collection shard"


def shard_task(
    profile: Profile, p0: P0, family: str, seed: int, shard: int, segments: int,
    storage_size: tuple[int, int], board: Any, unit: int,
) -> ShardResult:  # fmt: skip
    """The shard, in a worker (its progress on the board)."""
    start_worker()
    report(board, unit, 0)
    return collect_shard(
        profile, p0, family, seed, shard, segments, storage_size, lambda count: report(board, unit, count)
    )


def shard_segments(meta: dict[str, Any]) -> int | None:
    """S of a run collected in shards (None: collected in one process)."""
    shards = meta.get(SHARDS_KEY)
    return int(shards["segments"]) if isinstance(shards, dict) else None


def mark_sharded(writer: Any, options: ScaleOptions) -> int:
    """A new run's shard size, in its meta on disk before the first sample (a resume needs it); a
    resumed run keeps its own, and one collected in one process is refused."""
    if writer.count == 0 and shard_segments(writer.meta) is None and writer.meta.get("resumed_at") is None:
        writer.meta[SHARDS_KEY] = {"segments": int(options.shard_segments)}
        writer.save_meta()
    segments = shard_segments(writer.meta)
    if segments is None:
        raise ConfigError(
            f"{writer.dir} was collected in one process: resume it without --workers / --ray-address "
            "(its samples continue the single run's path, which shards do not)"
        )
    return segments


def continue_point(writer: Any, segments: int) -> tuple[int, int]:
    """(shard to merge next, its samples the dataset already holds)."""
    if writer.count == 0:
        return 0, 0
    rows = open_dataset(writer.dir).rows
    shard = int(rows[-1]["segment"]) // segments
    return shard, sum(1 for r in rows if int(r["segment"]) // segments == shard)


@dataclass
class _Merge:
    """Finished shards waiting for the ones before them, and what merging them added."""

    writer: Any
    target: int
    shard: int  # the next shard to merge
    skip: int  # its samples already in the dataset (a resumed run)
    waiting: dict[int, ShardResult] = field(default_factory=dict)
    merged: list[ShardResult] = field(default_factory=list)
    last_segment: int | None = None

    def add(self, result: ShardResult) -> None:
        if not result.samples:
            raise HardwareError(
                f"{WHAT} {result.shard} labelled no frame in its {result.segments_run} segments: check "
                "the twin's camera (`python -m app sim check`) and collect.frame_timeout_s"
            )
        self.waiting[result.shard] = result
        while self.shard in self.waiting and self.writer.count < self.target:
            done = self.waiting.pop(self.shard)
            for png, label in done.samples[self.skip :]:
                if self.writer.count >= self.target:
                    break
                self.writer.append_png(png, label)
                self.last_segment = int(label["segment"])
            self.merged.append(done)
            self.shard, self.skip = self.shard + 1, 0

    def waiting_samples(self) -> int:
        return sum(len(r.samples) for r in self.waiting.values())

    def per_shard(self) -> float | None:
        done = [len(r.samples) for r in (*self.merged, *self.waiting.values())]
        return sum(done) / len(done) if done else None


class _Driver:
    def __init__(
        self, engine: Engine, writer: Any, n: int, stop: threading.Event, segments: int, task: tuple
    ) -> None:
        self.engine, self.writer, self.n, self.stop = engine, writer, n, stop
        self.segments, self.task = segments, task  # task: (profile, p0, family, seed)
        self.storage = tuple(writer.meta["storage_size_px"])
        self.pool = engine.pool(shard_task, WHAT)
        self.merge = _Merge(writer, n, *continue_point(writer, segments))
        self.next_shard = self.merge.shard
        self.start_count = writer.count
        self.started = time.monotonic()

    def wants_more(self) -> bool:
        """Another shard may be needed: the expected samples of the ones merged, waiting and running
        fall short of n (before any shard is in: fill every worker)."""
        per_shard = self.merge.per_shard()
        if per_shard is None:
            return True
        expected = self.writer.count + self.merge.waiting_samples() + per_shard * len(self.pool)
        return expected < self.n

    def step(self) -> dict[int, tuple[int, int]]:
        while len(self.pool) < self.engine.workers and self.wants_more():
            self.pool.submit(self.next_shard, *self.task, self.next_shard, self.segments, self.storage)
            self.next_shard += 1
        for _, result in self.pool.finished():
            self.merge.add(result)
        running = set(self.pool.running.values())
        return {u: v for u, v in self.engine.progress().items() if u in running}

    def progress(self, running: dict[int, tuple[int, int]]) -> CollectProgress:
        count = self.writer.count + self.merge.waiting_samples() + sum(c for c, _ in running.values())
        samples = min(self.n, count)
        added = samples - self.start_count
        elapsed = time.monotonic() - self.started
        rate = added / elapsed if elapsed > 0 else 0.0
        segment = -1 if self.merge.last_segment is None else self.merge.last_segment
        eta = (self.n - samples) / rate if rate > 0 else None
        return CollectProgress(samples, self.n, added, segment, elapsed, rate, eta)

    def result(self) -> CollectResult:
        merged, seconds = self.merge.merged, time.monotonic() - self.started
        added = self.writer.count - self.start_count
        return CollectResult(
            samples=self.writer.count, target=self.n, added=added, complete=self.writer.count >= self.n,
            stopped=self.stop.is_set(), seconds=seconds, rate_sps=added / seconds if seconds > 0 else 0.0,
            segments_run=sum(r.segments_run for r in merged), last_segment=self.merge.last_segment,
            skipped_frames=sum(r.skipped_frames for r in merged), clamps=sum(r.clamps for r in merged),
            cell_seconds=sum(r.cell_seconds for r in merged),
        )  # fmt: skip


def collect_sharded(
    engine: Engine, profile: Profile, p0: P0, family: str, n: int, writer: Any, options: ScaleOptions,
    progress_cb: Callable[[CollectProgress], None] | None = None, stop: threading.Event | None = None,
    on_scale: Callable[[ScaleProgress], None] | None = None,
) -> CollectResult:  # fmt: skip
    """Collect until ``writer`` holds ``n`` samples or ``stop`` is set (the caller closes the writer), as
    :func:`app.control.collection.collect` does, on ``engine``'s workers. ``profile`` is the collection's
    (:func:`app.workflows.dataset_runs.collection_profile`)."""
    stop = stop or threading.Event()
    segments = mark_sharded(writer, options)
    driver = _Driver(engine, writer, n, stop, segments, (profile, p0, family, int(writer.meta["seed"])))
    try:
        while writer.count < n and not stop.is_set():
            running = driver.step()
            if progress_cb is not None:
                progress_cb(driver.progress(running))
            if on_scale is not None:
                done = len(driver.merge.merged)
                on_scale(ScaleProgress(WHAT, engine.workers, done, running, None, engine.startup_s))
    except BaseException:
        driver.pool.cancel()  # an error or a second Ctrl-C: every worker killed at once
        raise
    # shards begun beyond n end with their workers: an interrupt that left a worker alive could land in its
    # first `import torch`, which cannot be imported again in that process (the next job's shard failed)
    driver.pool.cancel()
    writer.sync()
    if progress_cb is not None:
        progress_cb(driver.progress({}))
    return driver.result()
