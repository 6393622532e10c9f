"""Table 2 on the twin: held-out error per object x family, training time, inference latency.

    python bench/bench_table2.py [--models-root models] [--samples 400] [--train-dataset DIR]
                                 [--epochs-64 2] [--repeats 300]

- held-out error: for every model of the store, a fresh dataset of its family collected on paths the
  model never saw (other zig-zag rows, other cone start grid and heights, another seed), then
  ``app.learn.evaluate.evaluate_dirs``; mean translation (mm) and rotation (rad) errors.
- training time at 64 x 64 on a paper-sized dataset (``--train-dataset``, e.g. the demo's 2,750-sample
  cone run): seconds per epoch over ``--epochs-64`` epochs, and that times the epochs the shipped
  model needed to early-stop (a projection, printed as such); the shipped 32 px run's measured time.
- inference latency, batch of one, 640 x 480 frame in -> correction out, one torch thread: p50 / p99.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import tempfile
import threading
import time
from pathlib import Path

import numpy as np
import torch
from common import bench_profile, machine_line, twin_p0

from app.cell_factory import open_cell
from app.control.collect import collect
from app.control.collect_run import collection_profile, open_writer, render_size_px
from app.learn.evaluate import evaluate_dirs
from app.learn.inference import PoseCorrector
from app.learn.store import ModelStore, load_model
from app.learn.train import train_from_dirs

HELD_OUT = {  # paths that avoid the training ones (demo: planar side 0.05 rows 5; cone side 0.05 grid 3)
    "planar": {"side_m": 0.046, "rows": 4},
    "cone": {"side_m": 0.044, "grid": 3, "heights": 4},
}
PAPER = (
    "paper Table 2 (real robot): translation 5.3-10 mm, rotation 2.5e-4-0.889 rad across objects x families"
)


def held_out_dataset(obj: str, family: str, n: int, root: Path) -> Path:
    profile = bench_profile(obj)
    fam_cfg = dataclasses.replace(getattr(profile.collect, family), **HELD_OUT.get(family, {}))
    profile = dataclasses.replace(profile, collect=dataclasses.replace(profile.collect, **{family: fam_cfg}))
    p0 = twin_p0(profile, obj)
    cprofile = collection_profile(profile)
    out = root / obj / family
    writer = open_writer(cprofile, p0, family, n, 1, out, root / "data", "sim")
    cell = open_cell(cprofile, render_size_px(cprofile)).twin
    try:
        collect(cell, cprofile, p0, family, n, writer, None, threading.Event())
    finally:
        cell.close()
        writer.close(end=True)
    return out


def latency(model_dir: Path, repeats: int) -> dict:
    torch.set_num_threads(1)
    corrector = PoseCorrector(load_model(model_dir))
    frame = np.random.default_rng(0).integers(0, 255, size=(480, 640, 3), dtype=np.uint8)
    times = np.array([corrector.predict(frame).latency_s for _ in range(repeats)]) * 1e3
    return {
        "p50_ms": round(float(np.percentile(times, 50)), 3),
        "p99_ms": round(float(np.percentile(times, 99)), 3),
    }


def train_time(dataset: str, epochs: int, store_meta: dict, work: Path) -> dict:
    profile = bench_profile("cube")
    cfg = dataclasses.replace(profile.train, input_size_px=64, epochs=epochs, early_stop_patience_epochs=100)
    t0 = time.monotonic()
    result = train_from_dirs([dataset], cfg, work / "model64")
    per_epoch = float(np.mean([h["epoch_time_s"] for h in result.history]))
    hist = store_meta.get("history") or store_meta.get("training", {}).get("history") or []
    shipped_epochs = len(hist) or None
    shipped_time = sum(h.get("epoch_time_s", 0.0) for h in hist) if hist else None
    return {
        "dataset": dataset,
        "epochs_run": result.epochs_run,
        "wall_s": round(time.monotonic() - t0, 1),
        "epoch_s_64px": round(per_epoch, 2),
        "shipped_epochs_to_stop_32px": shipped_epochs,
        "shipped_train_s_32px": None if shipped_time is None else round(shipped_time, 1),
        "projected_s_to_stop_64px": None if not shipped_epochs else round(per_epoch * shipped_epochs, 1),
        "model64": str(work / "model64"),
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--models-root", default="models")
    parser.add_argument("--samples", type=int, default=400)
    parser.add_argument("--train-dataset", default=None)
    parser.add_argument("--epochs-64", type=int, default=2)
    parser.add_argument("--repeats", type=int, default=300)
    args = parser.parse_args()
    work = Path(tempfile.mkdtemp(prefix="bench-table2-"))
    models = ModelStore(args.models_root).list_models()
    rows = []
    for m in models:
        ds = held_out_dataset(m["object"], m["family"], args.samples, work / "held_out")
        report = evaluate_dirs(m["path"], [ds])
        rows.append(
            {
                "object": m["object"],
                "family": m["family"],
                "samples": report["samples"],
                "t_mean_mm": 1e3 * report["translation_error_m"]["mean"],
                "t_median_mm": 1e3 * report["translation_error_m"]["median"],
                "r_mean_rad": report["rotation_error_rad"]["mean"],
                "includes_training_data": report["includes_training_data"],
                "latency": latency(Path(m["path"]), args.repeats),
            }
        )
    print(machine_line())
    print(
        "\n| object | family | held-out samples | translation mean (mm) | median (mm) | rotation mean (rad) "
        "| latency p50 / p99 (ms) |"
    )
    print("|---|---|---|---|---|---|---|")
    for r in rows:
        lat = r["latency"]
        print(
            f"| {r['object']} | {r['family']} | {r['samples']} | {r['t_mean_mm']:.2f} "
            f"| {r['t_median_mm']:.2f} | "
            f"{r['r_mean_rad']:.4f} | {lat['p50_ms']:.2f} / {lat['p99_ms']:.2f} |"
        )
    print(PAPER)
    timing = None
    if args.train_dataset:
        cone = next((m for m in models if m["family"] == "cone"), models[0])
        timing = train_time(args.train_dataset, args.epochs_64, cone["metadata"], work)
        timing["latency_64px"] = latency(Path(timing["model64"]), args.repeats)
        print(
            f"\ntraining at 64 px on {timing['dataset']}: {timing['epoch_s_64px']:.1f} s/epoch "
            f"({timing['epochs_run']} epochs measured); the shipped 32 px cone model stopped after "
            f"{timing['shipped_epochs_to_stop_32px']} epochs ({timing['shipped_train_s_32px']} s); projected "
            f"64 px time to that stop: {timing['projected_s_to_stop_64px']} s; 64 px latency "
            f"p50 / p99 {timing['latency_64px']['p50_ms']:.2f} / {timing['latency_64px']['p99_ms']:.2f} ms"
        )
    print(json.dumps({"rows": rows, "training": timing}))


if __name__ == "__main__":
    main()
