"""What the output calibration changes on held-out data: every stored model, raw against calibrated.

    python bench/bench_calibration.py --held-out-root DIR [--models-root models]

DIR holds held-out sets as ``DIR/<object>/<family>`` (``bench_table2.py --held-out-root DIR`` collects
and keeps them). For each model the same frames are predicted twice: with the calibration its metadata
carries (``app/learn/calibration.py``), and with it reset to identity (the raw network).
"""

from __future__ import annotations

import argparse
from pathlib import Path

from common import machine_line

from app.dataset import load_for_training
from app.learn.calibration import uncalibrated
from app.learn.inference import predict_stored
from app.learn.metrics import pose_metrics
from app.learn.store import ModelStore, load_model


def figures(report: dict) -> str:
    t, r = report["translation_error_m"], report["rotation_error_rad"]
    accuracy = 100 * report["accuracy"]
    return f"{1e3 * t['mean']:.2f} / {1e3 * t['median']:.2f} | {r['mean']:.4f} | {accuracy:.1f} %"


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--held-out-root", required=True)
    parser.add_argument("--models-root", default="models")
    args = parser.parse_args()
    print(machine_line())
    print(f"held-out sets: {args.held_out_root}\n")
    print(
        "| object | family | raw: t mean / median (mm) | raw: r mean (rad) | raw: accuracy "
        "| calibrated: t mean / median (mm) | calibrated: r mean (rad) | calibrated: accuracy "
        "| gains x, y, z; yaw |"
    )
    print("|---|---|---|---|---|---|---|---|---|")
    for entry in ModelStore(args.models_root).list_models():
        folder = Path(args.held_out_root) / entry["object"] / entry["family"]
        if not (folder / "meta.json").is_file():
            continue
        data = load_for_training([folder])
        model = load_model(entry["path"])
        calibrated_norm = model.norm
        reports = []
        for norm in (uncalibrated(calibrated_norm), calibrated_norm):
            model.norm = norm
            t, q = predict_stored(model, data.images)
            reports.append(pose_metrics(t, q, data.t_xyz_m, data.q_wxyz))
        gains = ", ".join(f"{g:.3f}" for g in calibrated_norm.t_gain) + f"; {calibrated_norm.yaw_gain:.3f}"
        print(
            f"| {entry['object']} | {entry['family']} | {figures(reports[0])} | {figures(reports[1])} "
            f"| {gains} |"
        )


if __name__ == "__main__":
    main()
