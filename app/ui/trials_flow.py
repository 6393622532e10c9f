"""The Trials pane's job: a batch through :func:`app.workflows.trials.run_trials` (what ``python -m app
trials`` runs) on the session's cell, with the live stage and prediction in a latest-value slot and the
table read back from the trial log itself after every trial."""

from __future__ import annotations

import logging
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from app.workflows.dry_run_jobs import DryRun
from app.workflows.trials import StageFamilies, TrialsOutcome
from app.workflows.trials import run_trials as run_batch
from app.workflows.trials import trial_log_path as workflow_log_path

if TYPE_CHECKING:  # the session imports these jobs
    from app.ui.session import Session

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class TrialLive:
    """What the Trials pane shows while a trial runs (replaced whole, never edited)."""

    trial: int = 0  # 0-based index in the batch
    n: int = 0
    stage: str = "starting"
    stage_state: str = ""  # "running", or how the stage ended
    t_xyz_m: tuple[float, ...] = ()
    yaw_deg: float | None = None
    predictions: int = 0


def trial_log_path(session: Session, object_name: str) -> Path:
    return workflow_log_path(session.paths, object_name)


def planned_models(session: Session, object_name: str, rotation: bool) -> list[str]:
    """One line per stage model a batch would load: family, folder, when trained, validation error."""
    from app.errors import AppError
    from app.learn.store import ModelStore, read_metadata

    store = ModelStore(session.models_root)
    lines = []
    fam = StageFamilies.of(session.profile.controller, rotation)
    for stage, family in (("coarse", fam.coarse), ("refine", fam.refine)):
        folder = store.path(object_name, family)
        try:
            meta = read_metadata(folder)
        except AppError:
            lines.append(f"{stage} {family}: NO MODEL in {folder}: train one on the Train pane first")
            continue
        trained = str(meta.get("created_utc", "?"))[:16].replace("T", " ")
        val = (meta.get("eval") or {}).get("validation") or {}
        t_mm = (val.get("translation_error_m") or {}).get("median")
        r_rad = (val.get("rotation_error_rad") or {}).get("median")
        error = "no validation figures" if t_mm is None else f"val median {t_mm * 1e3:.2f} mm"
        if t_mm is not None and r_rad is not None:
            error += f" / {r_rad:.4f} rad"
        lines.append(f"{stage} {family}: {folder}  trained {trained} UTC  {error}")
    return lines


def run_trials(
    session: Session, object_name: str, n: int, yaw_range_deg: float, seed: int, rotation: bool = False,
    refine: bool = True, fusion: bool | None = None, confirm: Any = None,
) -> TrialsOutcome | DryRun:  # fmt: skip
    """Run ``n`` trials on the session's cell; the stop key brakes and ends the batch.

    ``rotation``: the object turns within +- ``yaw_range_deg`` and the -rot model families serve
    (cone-rot, planar-rot); without it the profile's families and no yaw.
    """
    from app.control.trials import TrialOptions, read_trial_records
    from app.ui import dry_run  # it imports TrialLive from here

    if session.dry_run:
        return dry_run.trials_job(session, object_name, n, yaw_range_deg, seed, rotation, refine, fusion)
    profile = session.profile
    session.require_motion("trials")
    options = TrialOptions(
        n=int(n), seed=int(seed), yaw_range_deg=float(yaw_range_deg) if rotation else 0.0,
        fusion=profile.controller.fusion if fusion is None else bool(fusion), refine=refine,
    )  # fmt: skip
    path = trial_log_path(session, object_name)
    with session.jobs.run("trials", motion=True) as job:
        job.progress = TrialLive(0, options.n)
        session.clear_path()
        live = _LiveFeed(job, options.n)

        def finished_one(p: Any) -> None:
            job.history = read_trial_records(path, batch_id=options.batch_id)  # the table reads the log
            live.next_trial(p.index + 1)
            session.clear_path()

        families = StageFamilies.of(profile.controller, rotation)
        outcome = run_batch(
            profile, session.paths, object_name, options, families=families,
            log_path=path, cell=session.cell, cancel=session.stop_event, progress=finished_one,
            on_stage=live.on_stage, on_prediction=live.on_prediction, confirm=confirm,
            profile_arg=profile.name,
        )  # fmt: skip
        job.history = list(outcome.records)
        job.result = outcome
        return outcome


class _LiveFeed:
    """Turns the runner's callbacks (worker thread) into :class:`TrialLive` values on the job."""

    def __init__(self, job: Any, n: int) -> None:
        self.job, self.n = job, n
        self.trial = 0

    def next_trial(self, index: int) -> None:
        self.trial = index
        self.job.progress = TrialLive(
            min(index, self.n - 1), self.n, "next trial" if index < self.n else "done"
        )

    def on_stage(self, name: str, record: Any) -> None:
        last = self.job.progress or TrialLive(self.trial, self.n)
        state = "running" if record is None else (record.end_reason or ("ok" if record.ok else "failed"))
        self.job.progress = TrialLive(
            self.trial, self.n, name, state, last.t_xyz_m, last.yaw_deg, last.predictions
        )

    def on_prediction(self, event: Any) -> None:
        last = self.job.progress or TrialLive(self.trial, self.n)
        q = np.asarray(event.q_wxyz, dtype=float)
        yaw = float(np.degrees(2.0 * np.arctan2(q[3], q[0])))  # about the tool z axis
        self.job.progress = TrialLive(
            self.trial, self.n, event.stage, "running", tuple(float(v) for v in event.t_xyz_m), yaw,
            last.predictions + 1,
        )  # fmt: skip
