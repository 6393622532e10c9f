"""Collection throughput on the twin: labelled samples per wall-clock second.

    python bench/bench_collect.py [--family cone] [--samples 2750] [--periods 0,0.01,0.02]
                                  [--realtime-samples 150] [--profile bench-paper]
                                  [--randomize segment] [--transit teleport]

- fast clock (as fast as the CPU): the family's paper-sized dataset, once per control period in
  ``--periods`` (each sets collect.twin_control_period_s: 0 = motion.period_s, the real UR's 2 ms;
  0.02 = the collection default on the twin's fast clock);
- real-time clock (paced like the real camera, 30 fps): ``--realtime-samples`` samples.
``--profile`` picks the scene (``bench-paper``: shadows, fabric table, clutter, the C920-like camera) and
``--randomize segment`` draws a new scene for every segment; ``--transit teleport`` puts the arm at each
segment's start instead of moving it there (``collect.twin_transit``). Prints one line per run and a
JSON summary.
Timings depend on the machine and its load.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import tempfile
import time
from pathlib import Path

os.environ.setdefault("MUJOCO_GL", "egl")
sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from app.cell_factory import guard_cell
from app.config import load_profile
from app.control.collection.collect import collect
from app.control.collection.labels import label_closure_error
from app.control.collection.trajectories import family_config
from app.control.p0 import make_p0, pregrasp_pose_above
from app.dataset import check_dataset, open_dataset
from app.errors import AppError
from app.sim import build_twin_cell
from app.workflows.dataset_runs import collection_profile, open_writer, render_size_px


def run_once(profile, family: str, samples: int, folder: Path) -> dict:
    profile = collection_profile(profile)
    cell = build_twin_cell(profile, image_size_px=render_size_px(profile))
    pose = pregrasp_pose_above(cell.object_pose_in_base(), profile.teach.pregrasp_height_m)
    p0 = make_p0("cube", pose, profile.teach.grasp_depth_m, profile.gripper.open_width_mm)
    writer = open_writer(profile, p0, family, samples, 0, folder, folder.parent, "sim")
    cpu0 = time.process_time()
    try:
        result = collect(guard_cell(cell, profile), profile, p0, family, samples, writer)
    finally:
        writer.close(end=True)
        cell.close()
    cpu_s = time.process_time() - cpu0
    ds = open_dataset(folder)
    worst_m = max(label_closure_error(row, p0.pose)[0] for row in ds.rows)
    return {
        "profile": profile.name,
        "randomize": profile.randomize.per,
        "clock": profile.sim.clock,
        "period_ms": profile.motion.period_s * 1e3,
        "render_px": list(render_size_px(profile)),
        "samples": result.samples,
        "seconds": round(result.seconds, 2),
        "samples_per_s": round(result.rate_sps, 1),
        "cell_seconds": round(result.cell_seconds, 2),
        "sim_speedup": round(result.cell_seconds / result.seconds, 2),
        "cpu_s": round(cpu_s, 2),
        "skipped_frames": result.skipped_frames,
        "check_ok": check_dataset(folder).ok,
        "worst_closure_mm": worst_m * 1e3,
        "load_avg_1min": os.getloadavg()[0],
    }


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--family", default="cone")
    parser.add_argument("--samples", type=int, default=None, help="default: the family's samples")
    parser.add_argument("--periods", default="0,0.02", help="fast-clock control periods (s), 0 = profile")
    parser.add_argument("--realtime-samples", type=int, default=150)
    parser.add_argument(
        "--realtime-period",
        type=float,
        default=0.0,
        help="control period for the real-time run (0 = profile)",
    )
    parser.add_argument("--profile", default="sim", help="the scene and camera (a profile name or file)")
    parser.add_argument("--randomize", default="off", choices=("off", "session", "segment"))
    parser.add_argument(
        "--transit", default="move", choices=("move", "teleport"), help="collect.twin_transit (fast clock)"
    )
    args = parser.parse_args()
    base = load_profile(args.profile).with_overrides(
        {"randomize": {"per": args.randomize}, "collect": {"twin_transit": args.transit}},
        reason="bench_collect --randomize / --transit",
    )
    samples = args.samples or family_config(base.collect, args.family).samples
    runs = []
    with tempfile.TemporaryDirectory() as tmp:
        for i, period in enumerate(float(p) for p in args.periods.split(",") if p.strip()):
            profile = base.with_overrides({"collect": {"twin_control_period_s": period}}, "bench --periods")
            runs.append(run_once(profile, args.family, samples, Path(tmp) / f"fast{i}"))
            print(json.dumps(runs[-1]), flush=True)
        if args.realtime_samples > 0:
            profile = base.with_overrides({"sim": {"clock": "realtime"}}, "bench: the real-time run")
            if args.realtime_period > 0:  # a loaded machine cannot pace a 500 Hz twin in Python
                profile = profile.with_overrides({"motion": {"period_s": args.realtime_period}}, "bench")
            try:
                runs.append(run_once(profile, args.family, args.realtime_samples, Path(tmp) / "realtime"))
            except AppError as exc:  # the real-time twin stalls when the machine lacks the CPU it paces
                runs.append({"clock": "realtime", "error": str(exc), "load_avg_1min": os.getloadavg()[0]})
            print(json.dumps(runs[-1]), flush=True)
    print(json.dumps({"family": args.family, "cpus": os.cpu_count(), "runs": runs}))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
