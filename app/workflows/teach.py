"""Teach: save P0 for an object from the arm's current TCP pose, or on the twin above the object's true
pose (``from_object``, checked for reach). ``ensure_p0`` gives the object's P0 and, on the twin, teaches
it from the object first when there is none (a fresh clone)."""

from __future__ import annotations

import logging
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from app.cell_factory import profile_for_object
from app.config.schema import Profile
from app.control.p0 import P0, check_reachable, make_p0, p0_pose_from_object
from app.errors import ConfigError
from app.hw.contracts import Cell, GroundTruth
from app.workflows.cells import cell_for, require_shown_object
from app.workflows.p0_store import list_p0_versions, load_p0, p0_path, save_p0
from app.workflows.paths import Paths

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class TeachResult:
    p0: P0
    path: Path
    previous: Path | None  # the P0 this one replaced, kept beside it


def teach(
    profile: Profile, paths: Paths, object_name: str, *, cell: Cell | None = None, from_object: bool = False,
    grasp_depth_m: float | None = None, open_mm: float | None = None,
) -> TeachResult:  # fmt: skip
    """P0 of ``object_name`` from the current pose (or, on the twin, above the object), saved."""
    profile = profile_for_object(profile, object_name)  # the twin shows that object
    if from_object and profile.kind != "sim":
        raise ConfigError(
            'P0 above the object needs the twin (a profile with kind = "sim"): on the real cell jog or '
            "free-drive the arm to the pre-grasp pose and save it from there"
        )
    with cell_for(profile, cell) as c:
        require_shown_object(c, object_name)
        opening = gripper_opening_mm(profile, c.truth) if open_mm is None else float(open_mm)
        state = c.arm.read_state()
        pose = np.asarray(state.tcp_pose_in_base, dtype=float)
        extra: dict[str, Any] = {}
        if from_object:
            if c.truth is None:
                raise ConfigError("P0 above the object needs the twin's ground truth: this cell has none")
            pose, extra = p0_pose_from_object(
                c.truth.object_pose_in_base(), state.tcp_pose_in_base, profile.teach
            )
            check_reachable(pose, state.joints_rad, profile.arm.tcp_offset_m)
    p0 = make_p0(
        object_name, pose,
        profile.teach.grasp_depth_m if grasp_depth_m is None else float(grasp_depth_m),
        opening,
        method="from-object" if from_object else "current-pose",
        profile_name=profile.name, profile_hash=profile.source_hash,
        joints_rad=np.asarray(state.joints_rad).tolist(), extra=extra,
    )  # fmt: skip
    existed = p0_path(paths.data_root, object_name).exists()
    path = save_p0(paths.data_root, p0)
    previous = list_p0_versions(paths.data_root, object_name)[-1] if existed else None
    return TeachResult(p0, path, previous)


def gripper_opening_mm(profile: Profile, truth: GroundTruth | None) -> float:
    """How wide the gripper opens before a grasp: ``gripper.open_width_mm``, or, with
    ``gripper.open_margin_mm`` > 0, the object's width plus that margin (an operator opens just enough to
    clear the neighbours): ``trials.object_width_mm``, else on the twin the object's larger side."""
    g = profile.gripper
    if g.open_margin_mm <= 0:
        return float(g.open_width_mm)
    width_mm = profile.trials.object_width_mm
    if width_mm <= 0 and truth is not None:
        width_mm = 1e3 * float(np.max(truth.object_size_m[:2]))
    if width_mm <= 0:
        raise ConfigError(
            "gripper.open_margin_mm needs the object's width: set trials.object_width_mm (mm across the "
            "fingers), or set open_margin_mm = 0 to open to gripper.open_width_mm"
        )
    return min(width_mm + g.open_margin_mm, g.max_width_mm)


def ensure_p0(profile: Profile, paths: Paths, object_name: str, profile_arg: str = "sim") -> P0:
    """The object's P0; on the twin, taught from the object first when there is none.

    On the real cell a missing P0 stays an error (``load_p0``'s, naming the teach command)."""
    if p0_path(paths.data_root, object_name).is_file() or profile.kind != "sim":
        return load_p0(paths.data_root, object_name, profile_arg=profile_arg)
    log.info("no P0 for %s under %s: teaching it from the twin's object", object_name, paths.data_root)
    return teach(profile, paths, object_name, from_object=True).p0
