"""Table 2 on the twin: held-out error per object x family, training time, inference latency.

    python bench/bench_table2.py [--models-root models] [--samples 400] [--train-dataset DIR]
                                 [--repeats 300] [--only FAMILY[,FAMILY]] [--held-out-root DIR]
                                 [--held-out-set A|B|R[,...]] [--workers N] [--ray-address ADDR]

- held-out error: for every model of the store, a fresh dataset of its family collected on paths the
  model never saw (other zig-zag rows and yaw sweep, other cone start grid, heights and yaws, another
  seed); set R takes A's paths in randomised twin scenes (``[randomize]``, a new scene per segment drawn
  from a seed no collection uses: lights, table, clutter, object colour, camera exposure, white balance
  and noise), so its rows beside A's show what a scene the model never saw costs. Then
  ``app.learn.evaluate.evaluate_dirs``: translation (mm) and rotation (rad, the paper's sum
  over the three axes) errors, and the accuracy (t < 5 mm and r < 5 deg).
- ``--workers N``: the held-out sets are collected in shards on N Ray workers and scored there
  (app/scale); such a set is the same at any N but not the one-process set of the same seed.
- training time (``--train-dataset``, e.g. the demo's 2,750-sample cone run): the profile's own
  ``[train]`` recipe (64 x 64, Adam 1e-4 halved on plateau) run to its early stop; wall time, epochs,
  seconds per epoch and the validation figures of the best epoch.
- inference latency, batch of one, 640 x 480 frame in -> correction out, one torch thread: p50 / p99.
"""

from __future__ import annotations

import argparse
import json
import tempfile
import threading
import time
from pathlib import Path

import numpy as np
import torch
from common import bench_profile, machine_line, twin_p0

from app.cell_factory import open_cell
from app.config import load_profile
from app.control.collection.collect import collect
from app.control.collection.trajectories import Family
from app.dataset.format import read_meta
from app.learn.evaluate import evaluate_dirs
from app.learn.inference import PoseCorrector
from app.learn.store import ModelStore, load_model
from app.learn.train import train_from_dirs
from app.scale import ScaleOptions
from app.scale.collect_shards import collect_sharded
from app.scale.engine import Engine, start_worker
from app.workflows.dataset_runs import collection_profile, open_writer, render_size_px

# paths that avoid the training ones (demo: side 0.05, rows 5, grid 3, 3 heights, start yaws drawn in 5
# shares of the range). Set A: 4 shares and another seed. Set B, a second test set made after the
# models and the calibration's first form were chosen on A, but before the final through-zero
# calibration (RESULTS.md, set B): rows, starts and heights that neither the training data nor A has,
# 3 yaw shares, a third seed.
HELD_OUT_SETS = {
    "A": (1, {
        "planar": {"side_m": 0.046, "rows": 4},
        "planar-rot": {"side_m": 0.046, "rows": 4, "yaw_sweep_m": 0.061},
        "cone": {"side_m": 0.044, "grid": 3, "heights": 4},
        "cone-rot": {"side_m": 0.044, "grid": 3, "heights": 4, "yaw_steps": 4},
    }),
    "B": (2, {
        "planar": {"side_m": 0.044, "rows": 6},
        "planar-rot": {"side_m": 0.044, "rows": 6, "yaw_sweep_m": 0.053},
        "cone": {"side_m": 0.036, "grid": 3, "heights": 5},
        "cone-rot": {"side_m": 0.036, "grid": 3, "heights": 5, "yaw_steps": 3},
    }),
}  # fmt: skip
# Held-out scenes: set R is A's paths, each segment in its own randomised scene from an unseen seed.
HELD_OUT_SETS["R"] = HELD_OUT_SETS["A"]
HELD_OUT_SCENES = {"R": {"randomize": {"per": "segment", "seed": 424242}}}
PAPER = (
    "paper Table 2 (real robot): translation 5.3-10 mm, rotation 2.5e-4-0.889 rad across objects x families"
)


def held_out_dataset(
    obj: str, family: str, n: int, root: Path, held_out_set: str = "A", engine: Engine | None = None
) -> Path:
    """Collect (or, when ``root`` already holds it, reuse) the held-out set of one object x family;
    with ``engine``, in shards on its workers (the same set at any worker count, not the one-process one)."""
    out = root / obj / family
    if (out / "meta.json").is_file():  # the collection is seeded: the same arguments give the same set
        meta = read_meta(out)
        if ("shards" in meta) != (engine is not None):
            raise SystemExit(
                f"{out} was collected {'on workers' if 'shards' in meta else 'in one process'}, a different "
                "set: give the same --workers choice, or another --held-out-root"
            )
        if meta.get("end_time") and meta.get("requested_samples") == n:
            return out
        raise SystemExit(
            f"{out} holds an unfinished held-out set or one of {meta.get('requested_samples')} samples, not "
            f"{n}: delete it or give another --held-out-root"
        )
    profile = bench_profile(obj, with_yaw=Family.parse(family).has_yaw)
    field = Family.parse(family).field
    seed, paths = HELD_OUT_SETS[held_out_set]
    changes = {f"collect.{field}": paths.get(family, {}), **HELD_OUT_SCENES.get(held_out_set, {})}
    profile = profile.with_overrides(changes, reason=f"held-out set {held_out_set}")
    p0 = twin_p0(profile, obj)
    cprofile = collection_profile(profile)
    writer = open_writer(cprofile, p0, family, n, seed, out, root / "data", "sim")
    try:
        if engine is None:
            cell = open_cell(cprofile, render_size_px(cprofile))
            try:
                collect(cell, cprofile, p0, family, n, writer, None, threading.Event())
            finally:
                cell.close()
        else:
            collect_sharded(engine, cprofile, p0, family, n, writer, ScaleOptions(engine.workers))
    finally:
        writer.close(end=True)
    return out


def evaluate_task(model_dir: str, dataset: str, board: object, unit: int) -> dict:
    """One (model, held-out set) score, in a worker."""
    start_worker()
    return evaluate_dirs(model_dir, [dataset])


def score(pairs: list[tuple[str, Path]], engine: Engine | None) -> list[dict]:
    """``evaluate_dirs`` of every (model, dataset) pair, in order; with ``engine`` on its workers."""
    if engine is None:
        return [evaluate_dirs(model, [ds]) for model, ds in pairs]
    pool, reports = engine.pool(evaluate_task, "held-out score"), {}
    for unit, (model, ds) in enumerate(pairs):
        pool.submit(unit, model, str(ds))
    while len(pool):
        reports.update(pool.finished())
    return [reports[unit] for unit in range(len(pairs))]


def latency(model_dir: Path, repeats: int) -> dict | None:
    if repeats <= 0:  # --repeats 0: accuracy only (e.g. while another job loads the CPU)
        return None
    torch.set_num_threads(1)
    corrector = PoseCorrector(load_model(model_dir))
    frame = np.random.default_rng(0).integers(0, 255, size=(480, 640, 3), dtype=np.uint8)
    times = np.array([corrector.predict(frame).latency_s for _ in range(repeats)]) * 1e3
    return {
        "p50_ms": round(float(np.percentile(times, 50)), 3),
        "p99_ms": round(float(np.percentile(times, 99)), 3),
    }


def train_time(dataset: str, work: Path) -> dict:
    """The default [train] recipe (64 px) on a paper-sized dataset, run until it stops by itself."""
    cfg = load_profile("sim").train
    t0 = time.monotonic()
    result = train_from_dirs([dataset], cfg, work / "model64")
    best = result.history[result.best_epoch - 1]
    return {
        "dataset": dataset,
        "arch": cfg.arch,
        "input_size_px": cfg.input_size_px,
        "batch_size": cfg.batch_size,
        "stopped_reason": result.stopped_reason,
        "epochs_run": result.epochs_run,
        "best_epoch": result.best_epoch,
        "wall_s": round(time.monotonic() - t0, 1),
        "epoch_s": round(float(np.mean([h["epoch_time_s"] for h in result.history])), 2),
        "val_translation_error_mm": round(1e3 * best["val_translation_error_m"], 2),
        "val_rotation_error_rad": round(best["val_rotation_error_rad"], 4),
        "val_accuracy": round(best["val_accuracy"], 3),
        "model64": str(work / "model64"),
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--models-root", default="models")
    parser.add_argument("--samples", type=int, default=400)
    parser.add_argument("--train-dataset", default=None, help="time the default recipe to early stop")
    parser.add_argument("--repeats", type=int, default=300)
    parser.add_argument("--only", default="", help="comma-separated families (default: every model)")
    parser.add_argument("--held-out-root", default=None, help="keep the held-out sets here and reuse them")
    parser.add_argument(
        "--held-out-set",
        default="A",
        help=f"which sets, comma-separated, of {', '.join(sorted(HELD_OUT_SETS))}",
    )
    parser.add_argument("--workers", type=int, default=None, help="Ray workers (default: one process)")
    parser.add_argument("--ray-address", default=None, help="join this Ray cluster (default: a local Ray)")
    args = parser.parse_args()
    scale = ScaleOptions.of(args.workers, args.ray_address)
    engine = None if scale is None else Engine(scale)
    work = Path(tempfile.mkdtemp(prefix="bench-table2-"))
    held_out_root = Path(args.held_out_root) if args.held_out_root else work / "held_out"
    sets = args.held_out_set.split(",")
    unknown = sorted(set(sets) - set(HELD_OUT_SETS))
    if unknown:
        parser.error(
            f"unknown held-out set(s) {', '.join(unknown)}: choose among {', '.join(sorted(HELD_OUT_SETS))}"
        )
    only = {f for f in args.only.split(",") if f}
    models = [m for m in ModelStore(args.models_root).list_models() if not only or m["family"] in only]
    rows = []
    jobs = [(m, held_out_set) for m in models for held_out_set in sets]
    held_out = [
        held_out_dataset(m["object"], m["family"], args.samples, held_out_root / name, name, engine)
        for m, name in jobs
    ]
    reports = score([(m["path"], ds) for (m, _), ds in zip(jobs, held_out, strict=True)], engine)
    for (m, held_out_set), report in zip(jobs, reports, strict=True):
        rows.append(
            {
                "set": held_out_set,
                "object": m["object"],
                "family": m["family"],
                "arch": m["metadata"].get("arch", {}).get("name"),
                "samples": report["samples"],
                "t_mean_mm": 1e3 * report["translation_error_m"]["mean"],
                "t_median_mm": 1e3 * report["translation_error_m"]["median"],
                "r_mean_rad": report["rotation_error_rad"]["mean"],
                "r_median_rad": report["rotation_error_rad"]["median"],
                "accuracy": report["accuracy"],
                "includes_training_data": report["includes_training_data"],
                "latency": latency(Path(m["path"]), args.repeats) if held_out_set == sets[0] else None,
            }
        )
    print(machine_line())
    print(f"held-out sets {', '.join(sets)} ({held_out_root}); R: randomised scenes, unseen seeds")
    print(
        "\n| object | family | set | held-out samples | translation mean / median (mm) "
        "| rotation mean / median (rad) | accuracy 5 mm & 5 deg | latency p50 / p99 (ms) |"
    )
    print("|---|---|---|---|---|---|---|---|")
    for r in rows:
        lat = r["latency"] or {"p50_ms": float("nan"), "p99_ms": float("nan")}
        print(
            f"| {r['object']} | {r['family']} | {r['set']} | {r['samples']} "
            f"| {r['t_mean_mm']:.2f} / {r['t_median_mm']:.2f} "
            f"| {r['r_mean_rad']:.4f} / {r['r_median_rad']:.4f} | {100 * r['accuracy']:.1f} % "
            f"| {lat['p50_ms']:.2f} / {lat['p99_ms']:.2f} |"
        )
    print(PAPER)
    timing = None
    if args.train_dataset:
        timing = train_time(args.train_dataset, work)
        timing["latency"] = latency(Path(timing["model64"]), max(args.repeats, 1))
        t = timing
        print(
            f"\ntraining {timing['arch']} at {timing['input_size_px']} px on {timing['dataset']}: "
            f"{t['stopped_reason']} after {t['epochs_run']} epochs (best {t['best_epoch']}) in "
            f"{timing['wall_s']:.0f} s ({timing['epoch_s']:.1f} s/epoch); best epoch val translation "
            f"{t['val_translation_error_mm']:.2f} mm, rotation {t['val_rotation_error_rad']:.4f} rad, "
            f"accuracy {100 * timing['val_accuracy']:.1f} %; latency p50 / p99 "
            f"{timing['latency']['p50_ms']:.2f} / {timing['latency']['p99_ms']:.2f} ms"
        )
    print(json.dumps({"rows": rows, "training": timing}))
    if engine is not None:
        engine.close()


if __name__ == "__main__":
    main()
