"""The Teach, Collect and Train panes' jobs: each runs one use case of :mod:`app.workflows` (the same
functions the CLI calls) on the session's cell, as one job on its board. The TUI runs them in thread
workers and shows ``job.progress`` / ``job.history`` while they run.
"""

from __future__ import annotations

import logging
import os
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

from app.control.collection import VaryCallback
from app.control.p0 import P0
from app.dataset import CheckReport, check_dataset
from app.dataset.format import read_meta
from app.errors import AppError
from app.scale import ScaleOptions
from app.ui import dry_run
from app.workflows.cells import require_shown_object
from app.workflows.collect import CollectOutcome, collect_dataset, resume_settings, with_vary_every
from app.workflows.dry_run_jobs import DryRun
from app.workflows.evaluate import store_table
from app.workflows.p0_store import p0_path, read_p0_file
from app.workflows.teach import teach
from app.workflows.train import train

if TYPE_CHECKING:  # the session imports these jobs
    from app.ui.session import Session

log = logging.getLogger(__name__)


# --- Teach ----------------------------------------------------------------------------------------------


def list_objects(session: Session) -> list[str]:
    """Objects with a taught P0 under the data root, plus the twin's scene object."""
    names = {p.parent.name for p in (session.data_root / "objects").glob("*/p0.json")}
    if session.twin is not None:
        names.add(session.twin.object_name)
    return sorted(names)


def require_twin_object(session: Session, object_name: str) -> None:
    """The twin shows another object than the job names: refused, naming the fix."""
    if session.connected:
        require_shown_object(session.cell, object_name)


def current_p0(session: Session, object_name: str) -> P0 | None:
    path = p0_path(session.data_root, object_name)
    return read_p0_file(path) if path.is_file() else None


def save_p0_here(
    session: Session, object_name: str, grasp_depth_m: float, open_mm: float, from_object: bool = False
) -> tuple[P0, Path] | DryRun:
    """Teach P0 from the arm's current TCP pose (or, on the twin, above the object's true pose); in
    dry-run mode the dry run of it (the real P0 untouched)."""
    if session.dry_run:
        return dry_run.teach_job(session, object_name, grasp_depth_m, open_mm, from_object)
    require_twin_object(session, object_name)
    with session.jobs.run("teach", motion=False) as job:
        done = teach(
            session.profile, session.paths, object_name, cell=session.cell, from_object=from_object,
            grasp_depth_m=grasp_depth_m, open_mm=open_mm,
        )  # fmt: skip
        job.result = (done.p0, done.path)
        return job.result


# --- Doctor -------------------------------------------------------------------------------------------


def doctor_job(session: Session, move: bool = False) -> Any:
    """``python -m app doctor`` on the session's open cell: each device checked (``move``: the arm 5 mm
    up and back, the gripper open-close-open). Returns ``app.doctor.DoctorReport``."""
    from app.doctor import diagnose_cell

    if move:
        session.require_motion("the doctor's test move")
    with session.jobs.run("doctor", motion=move) as job:
        job.result = diagnose_cell(session.cell, session.profile, move=move)
        return job.result


def doctor_text(report: Any) -> str:
    lines = [
        f"doctor: {'all devices OK' if report.ok else 'PROBLEMS'}"
        + (" (with test moves)" if report.moved else "")
    ]
    for d in report.devices:
        lines.append(f"  {d.device} ({d.address}): {'OK' if d.ok else d.message}")
    return "\n".join(lines)


# --- Collect --------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class DatasetEntry:
    dir: Path
    object: str
    family: str
    run_id: str
    samples: int
    requested: int
    ended: bool

    @property
    def resumable(self) -> bool:
        return not self.ended or self.samples < self.requested

    @property
    def label(self) -> str:
        state = "complete" if not self.resumable else "resumable"
        return f"{self.object}/{self.family}/{self.run_id}  {self.samples}/{self.requested}  {state}"


def list_datasets(session: Session) -> list[DatasetEntry]:
    """Every collection run (and other dataset) under ``DATA_ROOT/datasets``, newest last."""
    entries = []
    for meta_path in sorted((session.data_root / "datasets").glob("*/*/*/meta.json")):
        folder = meta_path.parent
        try:
            meta = read_meta(folder)
            samples = _count_lines(folder / "labels.jsonl")
        except (AppError, OSError) as exc:
            log.warning("skipping %s: %s", folder, exc)
            continue
        entries.append(DatasetEntry(
            folder, str(meta.get("object", folder.parts[-3])), str(meta.get("family", folder.parts[-2])),
            str(meta.get("run_id", folder.name)), samples, int(meta.get("requested_samples") or samples),
            meta.get("end_time") is not None,
        ))  # fmt: skip
    return entries


def _count_lines(path: Path) -> int:
    """Complete label lines (a torn last line does not count): no JSON parsing, so it stays fast."""
    if not path.is_file():
        return 0
    return path.read_bytes().count(b"\n")


def run_collection(
    session: Session, object_name: str, family: str, samples: int | None, seed: int = 0,
    resume_dir: str | os.PathLike | None = None, on_vary: VaryCallback | None = None,
    workers: int | None = None,
) -> CollectOutcome | DryRun:  # fmt: skip
    """Collect (or resume) a dataset around the object's P0; the stop key leaves it resumable.

    ``workers`` (the twin only): collect in shards on that many Ray workers, each on its own twin
    (``app.scale``), not on the session's; the job's ``scale`` is the workers' progress, and the stop key
    cancels every worker. A run collected so resumes on workers (the pane's field) only.

    With ``collect.vary_every_segments`` > 0 the run pauses between passes and calls ``on_vary`` (the
    Collect pane's dialog) in this worker thread; a resumed run keeps the pauses it was collected with.
    In dry-run mode: the collection's dry run (app.ui.dry_run), in its own folder.
    """
    if session.dry_run:
        return dry_run.collect_job(session, object_name, family, samples, seed, resume_dir, workers)
    session.require_motion("collection")
    profile = session.profile
    if resume_dir is not None:
        every = resume_settings(resume_dir).vary_every
        if every is not None:  # the run was collected with `collect --vary-every`: the same profile
            profile = with_vary_every(profile, every, "the resumed run's collect --vary-every")
    with session.jobs.run("collect", motion=True) as job:
        job.progress = None

        def started(folder: Path) -> None:
            job.history.append(str(folder))
            session.clear_path()

        def progress(p: Any) -> None:
            job.progress = p  # latest value only

        scale = None if not workers else ScaleOptions(workers)

        def on_scale(p: Any) -> None:
            job.scale = p  # latest value only

        job.result = collect_dataset(
            profile, session.paths, object_name, family, samples=samples, seed=seed,
            resume_dir=resume_dir, cell=session.cell if scale is None else None, cancel=session.stop_event,
            progress=progress, profile_arg=session.profile.name, on_writer=started, on_vary=on_vary,
            scale=scale, on_scale=on_scale if scale is not None else None,
        )  # fmt: skip
        return job.result


def check_dataset_job(session: Session, dataset_dir: str | os.PathLike) -> CheckReport:
    """``dataset check``: read every label and image of a run."""
    with session.jobs.run("check", motion=False) as job:
        job.result = check_dataset(dataset_dir)
        return job.result


# --- Train ----------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class TrainJobResult:
    result: Any  # app.learn.train.TrainResult
    store_table: str  # the model store's objects x families table (``eval --table``), after this run


def train_job(
    session: Session, dataset_dirs: list[str], overrides: dict[str, Any] | None = None
) -> TrainJobResult:
    """Train on ``dataset_dirs`` with the profile's [train] section, the family's [family_train.<family>]
    keys and ``overrides`` on top; the stop key ends it after the current batch (the best epoch so far
    is stored)."""
    from app.learn.evaluate import format_table

    with session.jobs.run("train", motion=False) as job:
        outcome = train(
            session.profile, session.paths, dataset_dirs, overrides=overrides, cancel=session.stop_event,
            progress=job.history.append,
        )  # fmt: skip
        job.result = TrainJobResult(outcome.result, format_table(store_table(session.paths)))
        return job.result
