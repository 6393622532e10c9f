"""``python -m app teach --profile P --object NAME``: save the arm's current TCP pose as the object's P0.

On the real cell jog or free-drive the arm to the pre-grasp pose first. On the twin ``--from-object``
puts P0 at the profile's pre-grasp height above the object's true pose instead (tool down, yaw aligned).
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np

from app.cell_factory import profile_for_object
from app.cli.collect_cmd import build_cell
from app.cli.output import add_common, emit
from app.config import load_profile
from app.control.p0 import check_reachable, make_p0, p0_pose_from_object
from app.errors import ConfigError
from app.workflows.p0_store import DEFAULT_DATA_ROOT, list_p0_versions, p0_path, save_p0


def register(subparsers: argparse._SubParsersAction) -> None:
    parser = subparsers.add_parser(
        "teach",
        help="save P0 (the pre-grasp pose) for an object",
        description=__doc__.split("\n\n")[0].replace("``", ""),
    )
    add_common(parser)
    parser.add_argument("--object", required=True, help="object name (a folder under DATA_ROOT/objects)")
    parser.add_argument(
        "--from-object", action="store_true", help="twin only: P0 above the object's true pose, not the arm's"
    )
    parser.add_argument("--grasp-depth-m", type=float, default=None, help="descent below P0 before closing")
    parser.add_argument(
        "--open-mm", type=float, default=None, help="gripper opening (default: gripper.open_width_mm)"
    )
    parser.add_argument("--data-root", default=str(DEFAULT_DATA_ROOT), help="data folder (default ./data)")
    parser.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    profile = profile_for_object(load_profile(args.profile), args.object)  # the twin shows that object
    if args.from_object and profile.kind != "sim":
        raise ConfigError(
            '--from-object needs the twin (a profile with kind = "sim"): on the real cell jog or free-drive '
            "the arm to the pre-grasp pose and run teach without --from-object"
        )
    cell = build_cell(profile)
    try:
        state = cell.arm.read_state()
        extra = {}
        if args.from_object:
            object_pose = cell.object_pose_in_base()
            pose, extra = p0_pose_from_object(object_pose, state.tcp_pose_in_base, profile.teach)
            check_reachable(pose, state.joints_rad, profile.arm.tcp_offset_m)
        else:
            pose = np.asarray(state.tcp_pose_in_base, dtype=float)
    finally:
        cell.close()
    grasp_depth = profile.teach.grasp_depth_m if args.grasp_depth_m is None else args.grasp_depth_m
    opening = profile.gripper.open_width_mm if args.open_mm is None else args.open_mm
    p0 = make_p0(
        args.object, pose, grasp_depth, opening,
        method="from-object" if args.from_object else "current-pose",
        profile_name=profile.name, profile_hash=profile.source_hash,
        joints_rad=np.asarray(state.joints_rad).tolist(), extra=extra,
    )  # fmt: skip
    existed = p0_path(args.data_root, args.object).exists()
    path = save_p0(args.data_root, p0)
    previous = list_p0_versions(args.data_root, args.object)[-1] if existed else None
    result = {
        "ok": True,
        "object": p0.object_name,
        "p0_file": str(path),
        "previous_p0_file": str(previous) if previous else None,
        "pose_in_base": list(p0.pose_in_base),
        "grasp_depth_m": p0.grasp_depth_m,
        "gripper_open_mm": p0.gripper_open_mm,
        "taught_at": p0.taught_at,
        "method": p0.method,
    }
    xyz = ", ".join(f"{v:.4f}" for v in p0.pose_in_base[:3])
    human = f"P0 of {p0.object_name} saved to {path} (TCP at [{xyz}] m, {p0.method})"
    if previous:
        human += f"; the previous P0 is kept as {Path(previous).name}"
    return emit(args, result, human)
