"""The long operator workflows behind the Teach, Collect and Train panes, as blocking functions.

Each takes the :class:`~app.ui.session.Session`, runs as one job on its board, and calls the same
functions the CLI's ``teach``, ``collect``, ``dataset check`` and ``train`` commands call. The TUI runs
them in thread workers and shows ``job.progress`` / ``job.history`` while they run.
"""

from __future__ import annotations

import dataclasses
import logging
import os
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from app.config.schema import train_config_for
from app.control.collection.collect import CollectResult, collect
from app.control.collection.trajectories import family_config
from app.control.p0 import P0, check_reachable, make_p0, p0_pose_from_object
from app.dataset import CheckReport, check_dataset, load_for_training
from app.dataset.format import read_meta
from app.errors import AppError, ConfigError, DatasetError
from app.workflows.dataset_runs import open_writer, read_run_meta, resume_writer
from app.workflows.p0_store import load_p0, p0_path, read_p0_file, save_p0

log = logging.getLogger(__name__)


# --- Teach ----------------------------------------------------------------------------------------------


def list_objects(session: Any) -> list[str]:
    """Objects with a taught P0 under the data root, plus the twin's scene object."""
    names = {p.parent.name for p in (session.data_root / "objects").glob("*/p0.json")}
    if session.twin is not None:
        names.add(session.twin.object_name)
    return sorted(names)


def require_twin_object(session: Any, object_name: str) -> None:
    """On the twin a job for another object than the one it shows would teach, collect or grasp the
    wrong thing: refuse it, naming the fix."""
    if session.twin is not None and object_name != session.twin.object_name:
        raise ConfigError(
            f"the twin shows the {session.twin.object_name}, not {object_name!r}: pick "
            f"{session.twin.object_name!r}, or restart with `python -m app tui --object {object_name}`"
        )


def current_p0(session: Any, object_name: str) -> P0 | None:
    path = p0_path(session.data_root, object_name)
    return read_p0_file(path) if path.is_file() else None


def save_p0_here(
    session: Any, object_name: str, grasp_depth_m: float, open_mm: float, from_object: bool = False
) -> tuple[P0, Path]:
    """Teach P0 from the arm's current TCP pose (or, on the twin, above the object's true pose)."""
    profile = session.profile
    if from_object and session.twin is None:
        raise ConfigError("P0 above the object needs the twin: on the real cell jog to the pose and save it")
    require_twin_object(session, object_name)
    with session.jobs.run("teach", motion=False) as job:
        state = session.cell.arm.read_state()
        extra: dict[str, Any] = {}
        pose = np.asarray(state.tcp_pose_in_base, dtype=float)
        if from_object:
            object_pose = session.twin.object_pose_in_base()
            pose, extra = p0_pose_from_object(object_pose, state.tcp_pose_in_base, profile.teach)
            check_reachable(pose, state.joints_rad, profile.arm.tcp_offset_m)
        p0 = make_p0(
            object_name, pose, float(grasp_depth_m), float(open_mm),
            method="from-object" if from_object else "current-pose",
            profile_name=profile.name, profile_hash=profile.source_hash,
            joints_rad=np.asarray(state.joints_rad).tolist(), extra=extra,
        )  # fmt: skip
        path = save_p0(session.data_root, p0)
        job.result = (p0, path)
        return p0, path


# --- Doctor -------------------------------------------------------------------------------------------


def doctor_job(session: Any, move: bool = False) -> Any:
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


def list_datasets(session: Any) -> list[DatasetEntry]:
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


@dataclass(frozen=True)
class CollectOutcome:
    result: CollectResult
    dir: Path


def run_collection(
    session: Any, object_name: str, family: str, samples: int | None, seed: int = 0,
    resume_dir: str | os.PathLike | None = None,
) -> CollectOutcome:  # fmt: skip
    """Collect (or resume) a dataset around the object's P0; the stop key leaves it resumable."""
    profile = session.profile
    session.require_motion("collection")
    if resume_dir is not None:
        meta = read_run_meta(resume_dir)
        object_name, family = meta["object"], meta["family"]
        samples = samples or int(meta["requested_samples"])
    require_twin_object(session, object_name)
    n = int(samples or family_config(profile.collect, family).samples)
    if n < 1:
        raise ConfigError(f"samples {n} must be at least 1")
    p0 = load_p0(session.data_root, object_name, profile_arg=profile.name)
    with session.jobs.run("collect", motion=True) as job:
        if resume_dir is not None:
            writer = resume_writer(profile, p0, resume_dir, family, n)
        else:
            writer = open_writer(profile, p0, family, n, seed, None, session.data_root, profile.kind)
        job.progress = None
        job.history.append(str(writer.dir))
        session.clear_path()

        def progress(p: Any) -> None:
            job.progress = p  # latest value only

        try:
            result = collect(session.cell, profile, p0, family, n, writer, progress, session.stop_event)
        finally:
            writer.close(end=writer.count >= n)
        job.result = CollectOutcome(result, Path(writer.dir))
        return job.result


def check_dataset_job(session: Any, dataset_dir: str | os.PathLike) -> CheckReport:
    """``dataset check``: read every label and image of a run."""
    with session.jobs.run("check", motion=False) as job:
        job.result = check_dataset(dataset_dir)
        return job.result


# --- Train ----------------------------------------------------------------------------------------------


def model_dir_for(models_root: Path, metas: list[dict[str, Any]]) -> tuple[Path, dict[str, str]]:
    """``MODELS_ROOT/<object>/<family>`` from the datasets' metadata, which must agree (as the CLI)."""
    names = {}
    for key in ("object", "family"):
        found = {str(m.get(key)) for m in metas}
        if len(found) != 1:
            raise ConfigError(
                f"the selected datasets disagree on their {key} ({', '.join(sorted(found))}): train on "
                "runs of one object and family, or use `python -m app train --object --family`"
            )
        names[key] = found.pop()
    return models_root / names["object"] / names["family"], names


@dataclass(frozen=True)
class TrainOutcome:
    result: Any  # app.learn.train.TrainResult
    store_table: str  # the model store's objects x families table (``eval --table``), after this run


def train_job(session: Any, dataset_dirs: list[str], **overrides: Any) -> TrainOutcome:
    """Train on ``dataset_dirs`` with the profile's [train] section, the family's [family_train.<family>]
    keys and ``overrides`` on top; the stop key ends it after the current batch (the best epoch so far
    is stored)."""
    from app.learn.evaluate import format_table, results_table
    from app.learn.train import train_model

    if not dataset_dirs:
        raise DatasetError("select at least one dataset to train on")
    with session.jobs.run("train", motion=False) as job:
        data = load_for_training(dataset_dirs)
        folder, names = model_dir_for(session.models_root, data.metas)
        cfg = dataclasses.replace(train_config_for(session.profile, names["family"]), **overrides)
        job.progress = folder
        result = train_model(
            data, cfg, folder, callback=job.history.append, stop_requested=session.stop_event.is_set,
            metadata=names,
        )  # fmt: skip
        job.result = TrainOutcome(result, format_table(results_table(session.models_root)))
        return job.result
