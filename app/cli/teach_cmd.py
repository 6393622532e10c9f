"""``python -m app teach --profile P --object NAME``: save the arm's current TCP pose as the object's P0.

On the real cell jog or free-drive the arm to the pre-grasp pose first. On the twin ``--from-object``
puts P0 at the profile's pre-grasp height above the object's true pose instead (tool down, yaw aligned).
``--twin`` dry-runs a real profile on the twin: the arm at the real cell's saved P0, the teach and the
grasp pose below it checked (reach, joint limits, singularities, safety box, table contacts); it writes
dry_run.json and dry_run_paths.png under DATA_ROOT/dry_runs/ and never touches the real P0.
"""

from __future__ import annotations

import argparse
from pathlib import Path

from app.cli.output import add_common, add_twin_flag, emit
from app.config import load_profile
from app.workflows.dry_run_jobs import dry_run_teach
from app.workflows.p0_store import DEFAULT_DATA_ROOT
from app.workflows.paths import Paths
from app.workflows.teach import teach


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
    add_twin_flag(parser)
    parser.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    profile = load_profile(args.profile)
    if args.twin:
        dry = dry_run_teach(
            profile, Paths(data_root=Path(args.data_root)), args.object, from_object=args.from_object,
            grasp_depth_m=args.grasp_depth_m, open_mm=args.open_mm,
        )  # fmt: skip
        return emit(args, dry.report, dry.text)
    done = teach(
        profile, Paths(data_root=Path(args.data_root)), args.object, from_object=args.from_object,
        grasp_depth_m=args.grasp_depth_m, open_mm=args.open_mm,
    )  # fmt: skip
    p0, path, previous = done.p0, done.path, done.previous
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
