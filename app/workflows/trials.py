"""Trials: a batch of coarse-to-fine grasp trials with the object's stage models, logged one JSON line
per trial (crash-safe) and summarised next to the log (markdown and CSV, read back from the log itself:
what the summary says is what the file holds). A failed trial's contact sheet (the frames its controller
acted on, predicted and true corrections drawn) lies beside the log, named in its record and listed at
the end of the markdown summary."""

from __future__ import annotations

import threading
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from app.cell_factory import profile_for_object
from app.config.schema import Profile
from app.control.collection import Family
from app.control.grasping import PredictionEvent, StageRecord, load_stage_model
from app.control.trials import (
    TrialLog,
    TrialOptions,
    TrialProgress,
    TrialRecord,
    TrialRunner,
    read_trial_records,
    summarise,
)
from app.control.trials.log import records_csv, summary_markdown
from app.dataset.format import write_file_atomic
from app.errors import ConfigError
from app.hw.contracts import Cell
from app.scale import ScaleOptions, ScaleProgress
from app.workflows.cells import cell_for, require_shown_object
from app.workflows.dataset_runs import render_size_px
from app.workflows.paths import Paths
from app.workflows.teach import ensure_p0


@dataclass(frozen=True)
class StageFamilies:
    coarse: Family  # family names (str) are taken too
    refine: Family

    def __post_init__(self) -> None:
        object.__setattr__(self, "coarse", Family.parse(self.coarse))
        object.__setattr__(self, "refine", Family.parse(self.refine))

    @classmethod
    def of(cls, controller_cfg: Any, rotation: bool = False) -> StageFamilies:
        """The profile's families, or the -rot ones when the object turns (``rotation``)."""
        if rotation:
            return cls(Family.CONE_ROT, Family.PLANAR_ROT)
        return cls(controller_cfg.coarse_family, controller_cfg.refine_family)


@dataclass
class TrialsOutcome:
    batch_id: str
    log_path: Path
    summary_md: Path
    summary_csv: Path
    records: list[TrialRecord] = field(default_factory=list)
    summary: dict[str, Any] = field(default_factory=dict)
    cancelled: bool = False
    failure_sheets: list[Path] = field(default_factory=list)  # beside the log, one per failed trial


def trial_log_path(paths: Paths, object_name: str) -> Path:
    return paths.trials_root / object_name / "trials.jsonl"


def summary_paths(log_path: Path, batch_id: str) -> tuple[Path, Path]:
    stem = log_path.name.removesuffix(".jsonl")
    return (
        log_path.with_name(f"{stem}-{batch_id}.summary.md"),
        log_path.with_name(f"{stem}-{batch_id}.summary.csv"),
    )


def failure_sheets(log_path: Path, records: list[TrialRecord]) -> list[tuple[TrialRecord, Path]]:
    """The failed trials whose record names a contact sheet, with the sheet's path (beside the log)."""
    out = []
    for r in records:
        sheet = r.extra.get("failure_sheet")
        if isinstance(sheet, dict) and isinstance(sheet.get("file"), str):
            out.append((r, log_path.with_name(Path(sheet["file"]).name)))  # a bare name, beside the log
    return out


def failure_sheets_markdown(sheets: list[tuple[TrialRecord, Path]]) -> str:
    """The summary's list of contact sheets (empty without any)."""
    if not sheets:
        return ""
    lines = ["", "### Failure contact sheets (beside the log)", ""]
    lines += [f"- {r.trial_id} ({r.failure_kind}): `{path.name}`" for r, path in sheets]
    return "\n".join(lines) + "\n"


def run_trials(
    profile: Profile, paths: Paths, object_name: str, options: TrialOptions, *,
    families: StageFamilies | None = None, log_path: Path | None = None, cell: Cell | None = None,
    cancel: threading.Event | None = None, progress: Callable[[TrialProgress], None] | None = None,
    on_stage: Callable[[str, StageRecord | None], None] | None = None,
    on_prediction: Callable[[PredictionEvent], None] | None = None, confirm: Any = None,
    profile_arg: str = "sim", title: str = "", scale: ScaleOptions | None = None,
    on_scale: Callable[[ScaleProgress], None] | None = None,
) -> TrialsOutcome:  # fmt: skip
    """``options.n`` trials on ``cell`` (or a cell of the profile opened for the batch).

    On the twin a missing P0 is taught from the object first. ``progress`` hears each finished trial,
    ``on_stage`` / ``on_prediction`` the live stage and each prediction (the TUI's view).
    ``scale`` (``--workers`` / ``--ray-address``): the trials on Ray workers, each on a new twin
    (:mod:`app.scale.trial_batches`), logged in trial order; ``on_scale`` hears the workers, and the
    live stage and predictions are not reported."""
    from app.learn.store import ModelStore

    profile = profile_for_object(profile, object_name)  # the twin shows that object
    fam = families or StageFamilies.of(profile.controller)
    cfg = profile.controller
    if scale is not None:
        check_scalable(profile, cell)
    if cell is not None:
        require_shown_object(cell, object_name)
    p0 = ensure_p0(profile, paths, object_name, profile_arg=profile_arg)
    store = ModelStore(paths.models_root)
    blind = options.mode == "blind"  # the baseline: no camera, no model
    coarse = None if blind else load_stage_model(store, object_name, fam.coarse, cfg)
    refine = load_stage_model(store, object_name, fam.refine, cfg) if options.refine and not blind else None
    log_path = log_path or trial_log_path(paths, object_name)
    with TrialLog(log_path) as trial_log:
        if scale is None:
            with cell_for(profile, cell, render_size_px(profile), cancel) as c:
                runner = TrialRunner(
                    c, profile, p0, coarse, refine, trial_log, confirm=confirm, cancel_event=cancel,
                    on_stage=on_stage, on_prediction=on_prediction,
                )  # fmt: skip
                batch = runner.run(options, progress)
        else:
            from app.scale.trial_batches import job_of, trials_on_workers

            job = job_of(profile, p0, paths.models_root, object_name, fam, options, log_path)
            batch = trials_on_workers(scale, job, trial_log, progress, cancel, on_scale)
    records = read_trial_records(log_path, batch_id=options.batch_id)
    summary = summarise(records)
    md_path, csv_path = summary_paths(log_path, options.batch_id)
    heading = title or f"trials {options.batch_id}: {object_name}, profile {profile.name}"
    sheets = failure_sheets(log_path, records)
    write_file_atomic(
        md_path, (summary_markdown(summary, heading) + failure_sheets_markdown(sheets)).encode()
    )
    write_file_atomic(csv_path, records_csv(records).encode())
    return TrialsOutcome(
        options.batch_id, log_path, md_path, csv_path, records, summary, batch.cancelled,
        [path for _, path in sheets],
    )  # fmt: skip


def check_scalable(profile: Profile, cell: Cell | None) -> None:
    """Workers run trials on twins of their own: refuse a real cell, or a cell handed in."""
    if profile.kind != "sim":
        raise ConfigError(
            f"--workers / --ray-address run trials on twins, and profile {profile.name!r} is a real cell "
            "(one arm runs one trial at a time): run the batch without them"
        )
    if cell is not None:
        raise ConfigError("trials on workers open their own twins: pass no cell (or no workers)")
