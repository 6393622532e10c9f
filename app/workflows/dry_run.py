"""Dry runs of a real profile on the twin (``teach|collect|trials --twin``): the twin built from the real
profile's geometry and limits and the real cell's saved P0, running the same workflow functions.

``twin_of(real, p0)`` is the one place a real profile becomes a twin profile (kind "sim"); nothing of
the real cell connects. A dry run works in its own folder ``DATA_ROOT/dry_runs/<command>-<stamp>/``
(the real P0 is copied there, so the real data root is only read) and writes ``dry_run.json`` and
``dry_run_paths.png`` into it. The commands' runners are in :mod:`app.workflows.dry_run_jobs`.
"""

from __future__ import annotations

import dataclasses
import datetime as dt
import json
import logging
from pathlib import Path
from typing import Any

import numpy as np

from app.config.schema import Profile, SceneConfig
from app.control.p0 import P0
from app.errors import PlanningError
from app.geometry import pose_to_matrix, yaw_of
from app.kinematics.tcp import joints_for_tcp
from app.workflows.dry_run_report import outside_box
from app.workflows.p0_store import p0_path, read_p0_file, save_p0

log = logging.getLogger(__name__)

DRY_RUNS_DIR = "dry_runs"
REASON = "dry run on the twin"
_TOOL_DOWN = np.diag([1.0, -1.0, -1.0])  # the tool pointing down (app.control.p0)
# Keys a real profile sets that the twin does not model, grouped by what that means for the dry run.
TWIN_IGNORES = {
    "no device connects in a dry run": (
        "arm.host", "arm.connect_timeout_s", "gripper.host", "gripper.port", "gripper.unit_id",
    ),
    "the twin tracks each setpoint exactly: servoL's lookahead filter, its lag and gain are not modelled": (
        "arm.servo_lookahead_s", "arm.servo_gain",
    ),
    "the twin renders its own wrist camera": ("camera.source", "camera.device"),
}  # fmt: skip
# Geometry the twin does build from the profile: left at the defaults, the dry run shows the default cell.
GEOMETRY_KEYS = (
    "arm.tcp_offset_m", "arm.home_joints_rad", "camera.mount_offset_m", "camera.mount_tilt_deg",
    "camera.hfov_deg",
)  # fmt: skip
MAX_LISTED = 20  # planned poses listed in full


def object_place_under(p0: P0, yaw_offset_deg: float) -> tuple[list[float], float]:
    """Where the twin stands the object for a P0 taught above it: its xy, and the yaw the tool has
    (less ``teach.yaw_offset_deg``), so the twin's trials place the object as the real cell had it."""
    t = pose_to_matrix(p0.pose)
    yaw = np.degrees(yaw_of(t[:3, :3] @ _TOOL_DOWN)) - yaw_offset_deg
    return [float(t[0, 3]), float(t[1, 3])], float((yaw + 180.0) % 360.0 - 180.0)


def twin_of(real: Profile, p0: P0 | None = None, object_name: str | None = None) -> Profile:
    """The twin profile of ``real``: its geometry, limits, safety box, motion, collection, controller and
    trial settings kept; kind "sim", the twin's camera, the fast clock, no operator pauses; the object
    (``object_name`` when the twin has it) stood under ``p0``."""
    twin = dataclasses.replace(real, kind="sim", name=f"{real.name}-twin")
    scene: dict[str, Any] = {}
    if object_name in _twin_objects():
        scene["object"] = object_name
    if p0 is not None:
        scene["object_xy_m"], scene["object_yaw_deg"] = object_place_under(p0, real.teach.yaw_offset_deg)
    changes: dict[str, dict[str, Any]] = {
        "camera": {"source": "twin"},
        "sim": {"clock": "fast"},
        "collect": {"vary_every_segments": 0},  # the twin has no operator to vary the scene
    }
    if scene:
        changes["scene"] = scene
    return twin.with_overrides(changes, reason=f"{REASON} of profile {real.name!r}")


def _twin_objects() -> tuple[str, ...]:
    return next(f for f in dataclasses.fields(SceneConfig) if f.name == "object").metadata["choices"]


def stand_in(object_name: str, real: Profile) -> str:
    """The twin object for a real one: itself when the twin has it, else the profile's scene object."""
    return object_name if object_name in _twin_objects() else real.scene.object


def twin_notes(real: Profile, object_name: str) -> list[str]:
    """What the twin leaves out of ``real``: keys it sets that the twin ignores, geometry left at the
    defaults, an object the twin does not have."""
    set_keys = _keys_set(real)
    notes = []
    for why, keys in TWIN_IGNORES.items():
        if ignored := [key for key in keys if key in set_keys]:
            notes.append(f"{', '.join(ignored)}: {why}")
    defaulted = [key for key in GEOMETRY_KEYS if key not in set_keys]
    if defaulted:
        notes.append(
            f"{', '.join(defaulted)} not set in the profile: the twin uses the defaults; measure them on "
            "your cell and set them so the dry run shows your cell"
        )
    if object_name not in _twin_objects():
        notes.append(f"the twin has no {object_name!r}: its {real.scene.object} stands in")
    return notes


def _keys_set(real: Profile) -> set[str]:
    if not real.source_path:
        return set()
    from app.config.loader import profile_tables

    tables = profile_tables(real.source_path)
    return {f"{section}.{key}" for section, values in tables.items() for key in values}


def dry_run_folder(data_root: Path, command: str) -> Path:
    stamp = dt.datetime.now(dt.UTC).strftime("%Y%m%dT%H%M%S.%fZ")
    folder = Path(data_root) / DRY_RUNS_DIR / f"{command}-{stamp}"
    folder.mkdir(parents=True)
    return folder


def stage_p0(data_root: Path, object_name: str, folder: Path, twin_object: str) -> tuple[P0 | None, str]:
    """The real cell's saved P0, copied into the dry run's folder under the twin object's name (the
    workflows read it there and the real file is never written); None when there is none."""
    path = p0_path(data_root, object_name)
    if not path.is_file():
        return None, f"no P0 saved for {object_name!r} under {data_root} ({path})"
    p0 = read_p0_file(path)
    save_p0(folder, dataclasses.replace(p0, object_name=twin_object))
    return p0, f"the real cell's P0 {path} (taught {p0.taught_at}, {p0.method})"


def grasp_pose(p0: P0) -> np.ndarray:
    """Where the grasp closes: P0 moved ``grasp_depth_m`` along the tool z axis."""
    t = pose_to_matrix(p0.pose)
    pose = p0.pose.copy()
    pose[:3] = t[:3, 3] + p0.grasp_depth_m * t[:3, 2]
    return pose


def check_planned(
    poses: list[tuple[str, np.ndarray]], profile: Profile, q_near: np.ndarray
) -> dict[str, Any]:
    """Each named TCP pose against the safety box and the arm's reach (IK from ``q_near``)."""
    outside, unreachable, joints = [], [], []
    for name, pose in poses:
        if outside_box(pose[:3], profile.safety)[0]:
            outside.append({"pose": name, "tcp": np.round(pose[:3], 4).tolist()})
        try:
            joints.append(joints_for_tcp(pose, q_near, profile.arm.tcp_offset_m))
        except PlanningError as exc:
            unreachable.append({"pose": name, "why": str(exc)})
    text = [f"{len(poses)} poses checked: {len(outside)} outside the box, {len(unreachable)} out of reach"]
    text += [f"outside the box: {o['pose']} at {o['tcp']} m" for o in outside[:3]]
    text += [f"out of reach: {u['pose']}: {u['why']}" for u in unreachable[:3]]
    return {
        "checked": len(poses),
        "outside_box": outside[:MAX_LISTED],
        "outside_box_count": len(outside),
        "out_of_reach": unreachable[:MAX_LISTED],
        "out_of_reach_count": len(unreachable),
        "text": text,
        "_joints": joints,  # for the joint findings and the plot; dropped from the report
        "_points": [pose[:3] for _, pose in poses],
    }


def write_report(folder: Path, report: dict[str, Any]) -> Path:
    path = folder / "dry_run.json"
    path.write_text(json.dumps(report, indent=2, default=_plain) + "\n")
    return path


def _plain(o: Any) -> Any:
    if isinstance(o, np.ndarray):
        return o.tolist()
    if isinstance(o, np.generic):
        return o.item()
    return str(o)
