"""Closed-loop convergence (paper Fig. 4): nine starts around P0, where coarse and refine end.

    python bench/bench_convergence.py [--object cube] [--models-root models] [--span-m 0.03]
                                      [--height-m 0.12] [--grid 3] [--fusion] [--out bench/figures]

A 3 x 3 grid of start positions (+- span in x and y, height above P0), the object at its taught place;
each start runs coarse -> refine -> grasp on the twin. Prints, per stage, the XY enclosing-circle radius,
the 3-D enclosing-sphere radius, the centroid and the mean final height relative to the true P0, and
writes the XY / XZ scatter PNG. Paper (real robot): 9.69 mm after coarse -> 5.38 mm after refine.
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import numpy as np
from common import bench_profile, machine_line, twin_p0

from app.cell_factory import open_cell
from app.control.collection.trajectories import offset_to_pose
from app.control.grasping.controller import CoarseToFine
from app.control.grasping.models import load_stage_model
from app.control.grasping.scene import TwinScene
from app.control.trials.runner import TrialRunner
from app.geometry import pose_to_matrix, yaw_of
from app.learn.store import ModelStore
from app.workflows.dataset_runs import render_size_px
from app.workflows.demo_plots import plot_convergence, stage_end_offsets_mm


def run_grid(args: argparse.Namespace) -> list[dict]:
    profile = bench_profile(args.object)
    p0 = twin_p0(profile, args.object)
    store, cfg = ModelStore(args.models_root), profile.controller
    coarse = load_stage_model(store, args.object, cfg.coarse_family, cfg)
    refine = load_stage_model(store, args.object, cfg.refine_family, cfg)
    opened = open_cell(profile, render_size_px(profile))
    cell = opened.twin
    records = []
    try:
        runner = TrialRunner(opened, profile, p0, coarse, refine, trial_log=None)
        scene = TwinScene.of(cell, p0, profile)
        taught = pose_to_matrix(scene.taught_object)
        steps = np.linspace(-args.span_m, args.span_m, args.grid)
        for dx in steps:
            for dy in steps:
                cell.gripper.move(
                    min(p0.gripper_open_mm, cell.gripper.max_width_mm), profile.gripper.grip_force_n
                )
                runner.move_to(offset_to_pose(p0.pose, [dx, dy, args.height_m, 0.0]))
                cell.place_object(taught[:2, 3], yaw_of(taught[:3, :3]))
                cell.clock.sleep(0.1)
                runner.history.refresh()
                runner.history.reset_excursion()
                truth = scene.true_p0(cell.object_pose_in_base())
                result = CoarseToFine(
                    opened, profile, p0, coarse, refine, history=runner.history, fusion=args.fusion
                ).run()
                records.append(
                    {
                        "start_offset_m": [float(dx), float(dy)],
                        "outcome": result.outcome,
                        "failure_kind": result.failure_kind,
                        "placement": {"true_p0_pose_in_base": truth.tolist()},
                        "stages": result.stages,
                    }
                )
                print(
                    f"start ({dx * 1e3:+.0f}, {dy * 1e3:+.0f}) mm: {result.outcome}"
                    f"{' (' + result.failure_kind + ')' if result.failure_kind else ''}",
                    flush=True,
                )
    finally:
        cell.close()
    return records


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--object", default="cube")
    parser.add_argument("--models-root", default="models")
    parser.add_argument("--span-m", type=float, default=0.03)
    parser.add_argument("--height-m", type=float, default=0.12)
    parser.add_argument("--grid", type=int, default=3)
    parser.add_argument("--fusion", action="store_true")
    parser.add_argument("--out", default="bench/figures")
    args = parser.parse_args()
    t0 = time.monotonic()
    records = run_grid(args)
    tag = f"{args.object}{'_fused' if args.fusion else ''}"
    png = Path(args.out) / f"convergence_{tag}.png"
    span, height = args.span_m * 1e3, args.height_m * 1e3
    title = f"{args.object}: {len(records)} starts, +-{span:.0f} mm, {height:.0f} mm above P0"
    ends = [(r["placement"]["true_p0_pose_in_base"], r["stages"]) for r in records]
    stats = plot_convergence(stage_end_offsets_mm(ends), png, title)
    successes = sum(r["outcome"] == "success" for r in records)
    print(machine_line())
    print(
        f"{len(records)} starts in {time.monotonic() - t0:.1f} s wall; {successes} grasps succeeded; "
        f"figure {png}"
    )
    for stage, s in stats.items():
        if s.get("n"):
            print(
                f"after {stage}: XY circle radius {s['circle_xy_radius_mm']:.2f} mm, sphere radius "
                f"{s['sphere_radius_mm']:.2f} mm, centroid {s['centroid_mm']} mm, mean height "
                f"{s['mean_height_mm']:.2f} mm, mean planar error {s['mean_planar_error_mm']:.2f} mm"
            )
    print("paper (real robot): XY circle 9.69 mm after coarse -> 5.38 mm after refine; target <= 2 mm")
    print(json.dumps({"stats": stats, "successes": successes, "starts": len(records), "figure": str(png)}))


if __name__ == "__main__":
    main()
