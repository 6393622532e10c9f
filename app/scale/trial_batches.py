"""A trial batch on N workers: trial i on its own fresh twin, the log written by the driver in trial order.

Trial i draws its start, its placement and its scene from (seed, i) (``TrialRunner.run_one``) and here
also starts from a new twin (the arm at home, the clock at zero), so its outcome depends on (profile,
models, seed, i) only: the same at any N. (In one process trial i starts where trial i-1 left the arm.)
A worker returns the record and its failure sheet; the driver writes the sheet beside the log, then the
record, each trial in turn once every trial before it is written, so the log reads as one process writes
it, crash-safe the same way. A stop kills the running trials: the log holds every trial before the
first unfinished one.
"""

from __future__ import annotations

import os
import tempfile
import threading
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from app.cell_factory import open_cell
from app.config.schema import Profile
from app.control.grasping import StageModel, load_stage_model
from app.control.p0 import P0
from app.control.trials import TrialLog, TrialOptions, TrialProgress, TrialRecord
from app.control.trials.runner import BatchResult, TrialRunner
from app.dataset.format import write_file_atomic
from app.errors import AppError
from app.scale import ScaleOptions, ScaleProgress
from app.scale.engine import Engine, report, start_worker
from app.workflows.dataset_runs import render_size_px

WHAT = "trial"
_MODELS: dict[tuple[Any, ...], StageModel] = {}  # a worker's loaded models, kept between its trials


@dataclass(frozen=True)
class TrialJob:
    """What every trial of the batch shares (sent to the workers once per trial)."""

    profile: Profile
    p0: P0
    models_root: str
    object_name: str
    coarse_family: str
    refine_family: str
    options: TrialOptions
    log_name: str  # the driver's log file name: a failure sheet is named after it


@dataclass
class TrialOutput:
    record: TrialRecord
    sheet_png: bytes | None  # the failure sheet the record names, if any


def _model(job: TrialJob, family: str) -> StageModel:
    from app.learn.store import ModelStore

    store = ModelStore(job.models_root)
    weights = store.path(job.object_name, family) / "model.safetensors"
    stamp = weights.stat().st_mtime_ns if weights.is_file() else None
    key = (str(weights), stamp, repr(job.profile.controller))
    if key not in _MODELS:
        _MODELS[key] = load_stage_model(store, job.object_name, family, job.profile.controller)
    return _MODELS[key]


def stage_models(job: TrialJob) -> tuple[StageModel | None, StageModel | None]:
    """The batch's coarse and refine models, as ``run_trials`` chooses them (none for the blind one)."""
    if job.options.mode == "blind":
        return None, None
    refine = _model(job, job.refine_family) if job.options.refine else None
    return _model(job, job.coarse_family), refine


def run_trial(job: TrialJob, index: int) -> TrialOutput:
    """Trial ``index`` on a new twin of the job's profile, logged to a scratch log of the same name."""
    coarse, refine = stage_models(job)
    with tempfile.TemporaryDirectory(prefix="c2f-trial-") as scratch:
        cell = open_cell(job.profile, render_size_px(job.profile))
        try:
            with TrialLog(Path(scratch) / job.log_name) as scratch_log:
                runner = TrialRunner(cell, job.profile, job.p0, coarse, refine, scratch_log)
                record = runner.run_one(index, job.options)
        finally:
            cell.close()
        sheet = record.extra.get("failure_sheet")
        path = Path(scratch) / sheet["file"] if isinstance(sheet, dict) else None
        png = path.read_bytes() if path is not None and path.is_file() else None
    return TrialOutput(record, png)


def trial_task(job: TrialJob, index: int, board: Any, unit: int) -> TrialOutput:
    start_worker()
    report(board, unit, 0)
    return run_trial(job, index)


def _progress(index: int, n: int, records: list[TrialRecord]) -> TrialProgress:
    last = records[-1]
    errors = {s.name: s.planar_error_m for s in last.stages if s.name in ("coarse", "refine")}
    successes = sum(1 for r in records if r.outcome == "success")
    return TrialProgress(index, n, last.outcome, last.failure_kind, successes, errors)


class _OrderedLog:
    """Finished trials waiting for the ones before them; written (sheet, then record) in order."""

    def __init__(self, trial_log: TrialLog, batch: BatchResult, n: int, progress_cb: Any) -> None:
        self.log, self.batch, self.n, self.progress_cb = trial_log, batch, n, progress_cb
        self.waiting: dict[int, TrialOutput] = {}
        self.next = 0

    def add(self, index: int, output: TrialOutput) -> None:
        self.waiting[index] = output
        while self.next in self.waiting:
            out = self.waiting.pop(self.next)
            if out.sheet_png is not None:
                sheet = out.record.extra["failure_sheet"]["file"]
                write_file_atomic(self.log.path.parent / Path(sheet).name, out.sheet_png)
            self.log.append(out.record)
            self.batch.records.append(out.record)
            if self.progress_cb is not None:
                self.progress_cb(_progress(self.next, self.n, self.batch.records))
            if out.record.abort_batch:
                raise AppError(f"trial {out.record.trial_id} stopped the batch: {out.record.failure_reason}")
            self.next += 1


def run_trial_batch(
    engine: Engine, job: TrialJob, trial_log: TrialLog,
    progress_cb: Callable[[TrialProgress], None] | None = None, cancel: threading.Event | None = None,
    on_scale: Callable[[ScaleProgress], None] | None = None,
) -> BatchResult:  # fmt: skip
    """``job.options.n`` trials on ``engine``'s workers, at most one per worker at a time."""
    n, cancel = job.options.n, cancel or threading.Event()
    batch = BatchResult(job.options.batch_id)
    ordered = _OrderedLog(trial_log, batch, n, progress_cb)
    pool = engine.pool(trial_task, WHAT)
    submitted = 0
    try:
        while ordered.next < n and not cancel.is_set():
            while len(pool) < engine.workers and submitted < n:
                pool.submit(submitted, job, submitted)
                submitted += 1
            for index, output in pool.finished():
                ordered.add(index, output)
            if on_scale is not None:
                running = set(pool.running.values())
                units = {u: v for u, v in engine.progress().items() if u in running}
                on_scale(ScaleProgress(WHAT, engine.workers, ordered.next, units, n, engine.startup_s))
    finally:
        pool.cancel()
    batch.cancelled = ordered.next < n
    return batch


def trials_on_workers(
    scale: ScaleOptions, job: TrialJob, trial_log: TrialLog,
    progress_cb: Callable[[TrialProgress], None] | None, cancel: threading.Event | None,
    on_scale: Callable[[ScaleProgress], None] | None,
) -> BatchResult:  # fmt: skip
    engine = Engine(scale)
    try:
        return run_trial_batch(engine, job, trial_log, progress_cb, cancel, on_scale)
    finally:
        engine.close()


def job_of(profile: Profile, p0: P0, models_root: os.PathLike | str, object_name: str, families: Any,
           options: TrialOptions, log_path: Path) -> TrialJob:  # fmt: skip
    return TrialJob(
        profile, p0, str(models_root), object_name, str(families.coarse), str(families.refine), options,
        log_path.name,
    )  # fmt: skip
