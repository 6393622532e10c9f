"""The dry runs of ``teach``, ``collect`` and ``trials`` (``--twin``): each opens the recorded twin of the
real profile and calls the same workflow function its command calls, then reports what the twin saw
(:mod:`app.workflows.dry_run_report`) and draws the paths (:mod:`app.workflows.dry_run_plot`)."""

from __future__ import annotations

import itertools
import threading
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from app.cell_factory import OpenedCell
from app.config.schema import Profile
from app.control.collection import family_config, offset_to_pose
from app.control.collection.trajectories import iter_segments, segments_per_pass
from app.control.p0 import P0
from app.errors import AppError, ConfigError, DatasetError, ModelError
from app.kinematics.tcp import joints_for_tcp
from app.workflows.collect import collect_dataset
from app.workflows.dataset_runs import collection_profile, render_size_px
from app.workflows.dry_run import (
    check_planned,
    dry_run_folder,
    grasp_pose,
    stage_p0,
    stand_in,
    twin_notes,
    twin_of,
    write_report,
)
from app.workflows.dry_run_plot import plot_paths
from app.workflows.dry_run_record import Recording, recorded_cell
from app.workflows.dry_run_report import human_text, joint_findings, problems_of, recording_findings
from app.workflows.p0_store import load_p0
from app.workflows.paths import Paths
from app.workflows.teach import teach
from app.workflows.trials import StageFamilies, run_trials

BAD_INPUT = (ConfigError, DatasetError, ModelError)  # the command's input is wrong: no report, exit 2


@dataclass(frozen=True)
class DryRun:
    report: dict[str, Any]  # JSON-able, "ok" included
    text: str
    folder: Path


@dataclass
class Job:
    """One dry run in the making: the twin, its folder and paths, the staged P0."""

    command: str
    real: Profile
    twin: Profile
    object_name: str  # the twin's object (the real one or its stand-in)
    folder: Path
    paths: Paths
    p0: P0 | None
    p0_source: str
    notes: list[str]
    planned: dict[str, Any] = field(default_factory=lambda: {"_joints": [], "_points": []})  # static checks
    used_p0: P0 | None = None  # the P0 the run went around (the real one, or taught on the twin)


Body = Callable[[Job, OpenedCell], dict[str, Any]]


def _job(command: str, real: Profile, paths: Paths, object_name: str) -> Job:
    twin_object = stand_in(object_name, real)
    folder = dry_run_folder(paths.data_root, command)
    p0, source = stage_p0(paths.data_root, object_name, folder, twin_object)
    twin = twin_of(real, p0, twin_object)
    dry_paths = Paths(data_root=folder, models_root=paths.models_root, trials_root=folder / "trials")
    return Job(command, real, twin, twin_object, folder, dry_paths, p0, source, twin_notes(real, object_name))


def _run(job: Job, body: Body, cancel: threading.Event | None = None) -> DryRun:
    error, outcome = None, {}
    with recorded_cell(job.twin, render_size_px(job.twin), cancel) as (cell, rec):
        try:
            outcome = body(job, cell)
        except BAD_INPUT:
            raise
        except AppError as exc:  # refused, out of reach, a device error: what the dry run is for
            error = str(exc)
    return _finish(job, rec, outcome, error)


def _finish(job: Job, rec: Recording, outcome: dict, error: str | None) -> DryRun:
    planned = dict(job.planned)
    joints = np.array([*rec.joints, *planned.pop("_joints")]).reshape(-1, 6)
    planned_points = np.array(planned.pop("_points")).reshape(-1, 3)
    found, warnings = joint_findings(joints)
    overrides = job.twin.source_overrides[len(job.real.source_overrides) :]
    p0_pose = None if job.p0 is None else list(job.p0.pose_in_base)
    report: dict[str, Any] = {
        "command": job.command,
        "profile": job.real.name,
        "object": job.object_name,
        "folder": str(job.folder),
        "p0": {"source": job.p0_source, "pose_in_base": p0_pose},
        "twin_changes": [
            {"key": "kind", "value": "sim", "reason": "dry run"},
            *(o.to_json() for o in overrides),
        ],
        "twin_ignores": job.notes,
        "outcome": outcome.get("text", "-"),
        "result": outcome,
        "error": error,
        **recording_findings(rec, job.twin.safety),
        **found,
        "planned": planned,
        "warnings": warnings,
    }
    report["problems"] = problems_of(report)
    report["ok"] = not report["problems"]
    png = job.folder / "dry_run_paths.png"
    report["files"] = {"report": str(job.folder / "dry_run.json"), "plot": str(png)}
    refused = np.array([e.pose for e in rec.refusals]).reshape(-1, 6)
    setpoints = np.array(rec.setpoints).reshape(-1, 6)
    title = f"dry run: {job.command} {job.object_name}, profile {job.real.name} on the twin"
    p0 = job.used_p0 or job.p0
    plot_paths(
        png, setpoints, refused, planned_points, None if p0 is None else p0.pose, job.twin.safety, title
    )
    write_report(job.folder, report)
    return DryRun(report, human_text(report), job.folder)


def _p0_on_twin(job: Job, cell: OpenedCell) -> P0:
    """The staged real P0, or without one a P0 taught on the twin above its object (said in the report)."""
    if job.p0 is not None:
        job.used_p0 = load_p0(job.paths.data_root, job.object_name)
    else:
        job.p0_source += ": taught on the twin above its object instead (teach the real P0 first)"
        job.used_p0 = teach(job.twin, job.paths, job.object_name, cell=cell, from_object=True).p0
    return job.used_p0


def dry_run_teach(
    real: Profile, paths: Paths, object_name: str, *, from_object: bool = False,
    grasp_depth_m: float | None = None, open_mm: float | None = None,
) -> DryRun:  # fmt: skip
    """``teach --twin``: the twin arm at the real P0 (at home without one), ``teach`` into the dry run's
    folder, then the arm placed at the grasp pose below it (reach, limits, table contacts)."""

    def body(job: Job, cell: OpenedCell) -> dict[str, Any]:
        if job.p0 is not None:
            q = job.p0.joints_rad or joints_for_tcp(
                job.p0.pose, job.twin.arm.home_joints_rad, job.twin.arm.tcp_offset_m
            )
            cell.twin.set_joints(np.asarray(q, dtype=float))
        done = teach(
            job.twin, job.paths, job.object_name, cell=cell, from_object=from_object,
            grasp_depth_m=grasp_depth_m, open_mm=open_mm,
        )  # fmt: skip
        job.used_p0, q_p0 = done.p0, np.asarray(done.p0.joints_rad, dtype=float)
        job.planned = check_planned([("P0", done.p0.pose), ("grasp", grasp_pose(done.p0))], job.twin, q_p0)
        if not job.planned["out_of_reach"]:  # the descent's end: do the fingers reach the table?
            cell.twin.set_joints(joints_for_tcp(grasp_pose(done.p0), q_p0, job.twin.arm.tcp_offset_m))
        return {"text": f"P0 saved to {done.path} ({done.p0.method})", "p0_file": str(done.path)}

    return _run(_job("teach", real, paths, object_name), body)


def dry_run_collect(
    real: Profile, paths: Paths, object_name: str, family: str, *, samples: int | None = None, seed: int = 0,
    cancel: threading.Event | None = None, progress: Any = None, derive: bool | None = None,
    residual_log: str | None = None,
) -> DryRun:  # fmt: skip
    """``collect --twin``: one pass of the family's planned segments checked, then ``collect_dataset``
    (``samples`` small for a quick look) into the dry run's folder."""
    job = _job("collect", real, paths, object_name)
    job.twin = collection_profile(job.twin)  # as collect_dataset does for a cell it opens itself

    def body(job: Job, cell: OpenedCell) -> dict[str, Any]:
        p0 = _p0_on_twin(job, cell)
        cfg = family_config(job.twin.collect, family)
        planned_poses = [
            (f"segment {seg.segment_id} {end}", offset_to_pose(p0.pose, getattr(seg, end)))
            for seg in itertools.islice(
                iter_segments(family, cfg, seed), segments_per_pass(family, cfg, seed)
            )
            for end in ("start", "end")
        ]
        q0 = np.asarray(p0.joints_rad or job.twin.arm.home_joints_rad, dtype=float)
        job.planned = check_planned(planned_poses, job.twin, q0)
        out = collect_dataset(
            job.twin, job.paths, job.object_name, family, samples=samples, seed=seed, cell=cell,
            cancel=cancel, progress=progress, derive=derive, residual_log=residual_log,
        )  # fmt: skip
        r = out.result
        text = f"{r.samples}/{out.target} samples in {out.dir}" + (
            f"; region: {out.region}" if out.region else ""
        )
        return {"text": text, "samples": r.samples, "dir": str(out.dir), "complete": r.complete}

    return _run(job, body, cancel)


def dry_run_trials(
    real: Profile, paths: Paths, object_name: str, options: Any, *, families: StageFamilies | None = None,
    cancel: threading.Event | None = None, progress: Any = None,
) -> DryRun:  # fmt: skip
    """``trials --twin``: the start poses and the grasp pose checked, then ``run_trials`` (``--blind``
    needs no models) with its log in the dry run's folder."""

    def body(job: Job, cell: OpenedCell) -> dict[str, Any]:
        p0 = _p0_on_twin(job, cell)
        t = job.twin.trials
        corners = [(sx * t.start_offset_m, sy * t.start_offset_m) for sx in (-1, 1) for sy in (-1, 1)]
        poses = [
            (f"start corner {c}", offset_to_pose(p0.pose, np.array([*c, t.start_height_m, 0.0])))
            for c in corners
        ]
        q0 = np.asarray(p0.joints_rad or job.twin.arm.home_joints_rad, dtype=float)
        job.planned = check_planned([*poses, ("P0", p0.pose), ("grasp", grasp_pose(p0))], job.twin, q0)
        out = run_trials(
            job.twin, job.paths, job.object_name, options, families=families, cell=cell, cancel=cancel,
            progress=progress,
        )  # fmt: skip
        s = out.summary
        kinds = sorted({r.failure_kind for r in out.records if r.failure_kind})
        text = f"{s.get('successes', 0)}/{s.get('trials', 0)} trials succeeded" + (
            f" (failures: {', '.join(kinds)})" if kinds else ""
        )
        return {"text": text, "log": str(out.log_path), "summary": s}

    return _run(_job("trials", real, paths, object_name), body, cancel)
