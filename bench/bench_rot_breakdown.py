"""Where a rotation-family model's error lies: by height above P0 and by the frame's true yaw.

    python bench/bench_rot_breakdown.py --model models/cube/cone-rot --dataset DIR

DIR is a held-out set (e.g. one kept by ``bench_table2.py --held-out-root``). Prints the whole set's
figures, then per quarter of the heights and per band of abs(yaw): the rotation error (the paper's sum
over the axes, rad), the translation median, and the slope of predicted against true yaw (1 = the
model reads the whole turn; below 1 it answers towards the middle of its range).
"""

from __future__ import annotations

import argparse
import itertools

import numpy as np
from common import machine_line

from app.dataset import load_for_training
from app.learn.inference import predict_stored
from app.learn.metrics import pose_metrics
from app.learn.rotations import yaw_of_quats
from app.learn.store import load_model

YAW_BANDS_DEG = ((0, 10), (10, 20), (20, 25), (25, 31))


def yaw_deg(q_wxyz: np.ndarray) -> np.ndarray:
    return np.degrees(yaw_of_quats(q_wxyz))


def row(label: str, sel: np.ndarray, t, q, data) -> str:
    m = pose_metrics(t[sel], q[sel], data.t_xyz_m[sel], data.q_wxyz[sel])
    true, pred = yaw_deg(data.q_wxyz[sel]), yaw_deg(q[sel])
    slope = np.polyfit(true, pred, 1)[0] if np.ptp(true) > 1.0 else float("nan")
    r, tm = m["rotation_error_rad"], m["translation_error_m"]
    return (
        f"| {label} | {int(sel.sum())} | {r['mean']:.4f} / {r['median']:.4f} | {1e3 * tm['median']:.2f} "
        f"| {slope:.2f} |"
    )


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--model", required=True)
    parser.add_argument("--dataset", required=True)
    args = parser.parse_args()
    model, data = load_model(args.model), load_for_training([args.dataset])
    t, q = predict_stored(model, data.images)
    print(machine_line())
    print(f"\n{args.model} on {args.dataset}\n")
    print("| frames | n | rotation mean / median (rad) | translation median (mm) | yaw slope |")
    print("|---|---|---|---|---|")
    print(row("all", np.ones(len(t), dtype=bool), t, q, data))
    z = data.t_xyz_m[:, 2]
    if np.ptp(z) > 0.002:  # a planar set has one height: no height bands
        edges = np.quantile(z, [0.0, 0.25, 0.5, 0.75, 1.0])
        for lo, hi in itertools.pairwise(edges):
            print(row(f"{1e3 * lo:.0f}-{1e3 * hi:.0f} mm above P0", (z >= lo) & (z <= hi), t, q, data))
    yaw = np.abs(yaw_deg(data.q_wxyz))
    for lo, hi in YAW_BANDS_DEG:
        sel = (yaw >= lo) & (yaw < hi)
        if sel.any():
            print(row(f"abs(yaw) {lo}-{hi} deg", sel, t, q, data))


if __name__ == "__main__":
    main()
