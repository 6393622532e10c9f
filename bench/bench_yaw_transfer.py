"""Does the yaw a rotation-family model learned from camera motion transfer to a turned object?

    python bench/bench_yaw_transfer.py [--object cube] [--models-root models] [--family planar-rot]

Training frames come from the *tool* turning about its axis above a fixed object; at grasp time the
*object* is turned and the tool is not. In the image both look alike (the object turns by the same
angle), except for what stays fixed in the world when the tool turns: the light direction, hence how the
object's faces are shaded. For each yaw in -20..20 deg this renders, at P0's height and place:

- "tool turned": object as taught, tool turned by -yaw (a frame like the training ones);
- "object turned": object turned about its centre so that the tool must turn by the same +yaw about
  its own (downward) axis to face it again: by -yaw about the base z axis; tool at the taught P0.

Both have the same true correction (+yaw about the tool axis). The model's predicted yaw for each,
side by side, shows whether the model reads the object's outline (the two agree) or the shading (the
"object turned" prediction stays near 0).
"""

from __future__ import annotations

import argparse
import json

import numpy as np
from common import bench_profile, machine_line, twin_p0

from app.cell_factory import open_cell
from app.control.grasping.stages import correction_yaw_rad
from app.geometry import invert, pose_to_matrix, rot_z, yaw_of
from app.kinematics.ur5e import inverse
from app.learn.inference import PoseCorrector
from app.learn.store import ModelStore
from app.workflows.dataset_runs import render_size_px

SETTLE_S = 0.3


def tool_at(cell, pose_matrix: np.ndarray) -> None:
    t_flange = pose_matrix @ invert(cell.arm._t_flange_tcp)  # twin helper: TCP -> flange
    q = inverse(t_flange, cell.arm.read_state().joints_rad)
    cell.set_joints(q, settle_s=SETTLE_S)


def frame(cell) -> np.ndarray:
    return cell.camera.render_now()


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--object", default="cube")
    parser.add_argument("--models-root", default="models")
    parser.add_argument("--family", default="planar-rot")
    parser.add_argument("--yaws", default="-20,-10,-5,5,10,20")
    args = parser.parse_args()
    profile = bench_profile(args.object, with_yaw=True)
    p0 = twin_p0(profile, args.object)
    corrector = PoseCorrector(ModelStore(args.models_root).get(args.object, args.family))
    cell = open_cell(profile, render_size_px(profile)).twin
    rows = []
    try:
        taught = pose_to_matrix(cell.object_pose_in_base())
        t_p0 = pose_to_matrix(p0.pose)
        for yaw_deg in (float(v) for v in args.yaws.split(",")):
            yaw = np.radians(yaw_deg)
            cell.place_object(taught[:3, 3][:2], yaw_of(taught[:3, :3]))
            turned_tool = t_p0.copy()
            turned_tool[:3, :3] = t_p0[:3, :3] @ rot_z(-yaw)
            tool_at(cell, turned_tool)
            by_tool = correction_yaw_rad(corrector.predict(frame(cell)).q_wxyz)
            cell.place_object(taught[:3, 3][:2], yaw_of(taught[:3, :3]) - yaw)  # tool z points down
            cell.clock.sleep(SETTLE_S)
            tool_at(cell, t_p0)
            by_object = correction_yaw_rad(corrector.predict(frame(cell)).q_wxyz)
            rows.append(
                {
                    "true_deg": yaw_deg,
                    "tool_turned_pred_deg": float(np.degrees(by_tool)),
                    "object_turned_pred_deg": float(np.degrees(by_object)),
                }
            )
    finally:
        cell.close()
    print(machine_line())
    print(f"\n{args.object} {args.family}: predicted correction yaw (deg)\n")
    print("| true | tool turned (training-like) | object turned (grasp-time) |")
    print("|---|---|---|")
    for r in rows:
        tool, obj = r["tool_turned_pred_deg"], r["object_turned_pred_deg"]
        print(f"| {r['true_deg']:+.0f} | {tool:+.1f} | {obj:+.1f} |")
    true = np.array([r["true_deg"] for r in rows])
    for key in ("tool_turned_pred_deg", "object_turned_pred_deg"):
        gain = float(np.polyfit(true, [r[key] for r in rows], 1)[0])
        print(f"{key}: slope {gain:.2f} (1 = the correction is read in full)")
    print(json.dumps({"object": args.object, "family": args.family, "rows": rows}))


if __name__ == "__main__":
    main()
