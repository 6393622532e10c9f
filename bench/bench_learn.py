"""Learning benchmarks: ``python bench/bench_learn.py [--part latency,epoch,compare] [--epochs 40]``.

- latency: PoseCorrector.predict batch of one (640x480 frame in, correction out: to_storage, resize,
  normalise, network, decode) p50 / p99 at 64 and 128 px, and the network alone.
- epoch: training seconds per epoch on a paper-sized dataset (~2,800 samples) at 64x64.
- compare: the architecture options (paper vs coordconv / bn / rot6d / yaw ...) trained with the same
  settings on the same procedurally drawn data (app.learn.synthetic), validation metrics per option.
Prints figures; asserts nothing. Set --threads to match the target machine (default 2).
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
import torch

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from app.config.schema import TrainConfig
from app.dataset import load_for_training
from app.learn.inference import PoseCorrector
from app.learn.model import build_model, parse_arch
from app.learn.store import load_model, save_model
from app.learn.synthetic import render, write_synthetic_dataset
from app.learn.train import train_model

DEFAULT_ARCHS = "paper,paper+coordconv,paper+bn,paper+rot6d,paper+yaw,paper+coordconv+rot6d,paper+bn+rot6d"


def _percentiles(samples_ms: list[float]) -> tuple[float, float]:
    return float(np.percentile(samples_ms, 50)), float(np.percentile(samples_ms, 99))


def bench_latency(work: Path, threads: int, repeats: int) -> dict:
    """Interleaved rounds of each variant, so a burst of load on the machine hits all of them alike."""
    from app.learn.preprocess import Normalisation

    torch.set_num_threads(threads)
    frame = render(np.array([0.01, -0.005, 0.0]), 0.1, size=(640, 480), noise_seed=1)
    out = {}
    for size in (64, 128):
        norm = Normalisation(size, (160, 120), (0.1, 0.2, 0.6), (0.1, 0.1, 0.2), (0.0, 0.0, 0.0), 0.02)
        net = build_model(parse_arch("paper", size))
        save_model(work / f"lat{size}", net, norm, {"object": "x", "family": "y"})
        variants = {
            "predict_optimised": PoseCorrector(load_model(work / f"lat{size}"), warmup=20),
            "predict_eager": PoseCorrector(load_model(work / f"lat{size}"), warmup=20, optimise=False),
        }
        times: dict[str, list[float]] = {k: [] for k in variants}
        for _ in range(max(1, repeats // 10)):
            for name, corrector in variants.items():
                times[name] += [corrector.predict(frame).latency_s * 1e3 for _ in range(10)]
        out[size] = {name: _percentiles(t) for name, t in times.items()}
        print(f"latency {size}px batch 1 (640x480 frame in): " + " | ".join(
            f"{name} p50 {p50:.2f} ms p99 {p99:.2f} ms" for name, (p50, p99) in out[size].items()
        ), flush=True)  # fmt: skip
    return out


def make_data(work: Path, samples: int, seed: int) -> Path:
    folder = work / f"synthetic_{samples}_{seed}"
    if not (folder / "meta.json").exists():
        start = time.perf_counter()
        write_synthetic_dataset(
            folder, segments=samples // 20, frames_per_segment=20, seed=seed, frame_size=(640, 480)
        )
        print(f"drew {samples} samples in {time.perf_counter() - start:.1f} s -> {folder}", flush=True)
    return folder


def bench_epoch(data, work: Path, threads: int) -> dict:
    cfg = TrainConfig(
        epochs=3, batch_size=64, input_size_px=64, cpu_threads=threads, early_stop_patience_epochs=100
    )
    result = train_model(data, cfg, work / "epoch_model")
    times = [h["epoch_time_s"] for h in result.history]
    print(f"epoch time 64px, {len(data)} samples ({result.samples['train_samples']} train), batch 64: "
          f"{', '.join(f'{t:.1f}' for t in times)} s (mean {np.mean(times):.1f} s)", flush=True)  # fmt: skip
    return {"epoch_times_s": times, "samples": result.samples}


def subset(data, samples: int):
    """The first ``samples`` samples (whole segments: the synthetic data is stored segment by segment)."""
    if samples >= len(data):
        return data
    keys = ("images", "t_xyz_m", "q_wxyz", "segment", "index", "source", "tcp_pose_in_base")
    cut = {k: getattr(data, k)[:samples] for k in keys}
    return dataclasses.replace(data, **cut, content_hash=f"{data.content_hash}:first{samples}")


def bench_compare(data, work: Path, args: argparse.Namespace) -> list[dict]:
    rows = []
    for arch in args.archs.split(","):
        for seed in (int(s) for s in args.seeds.split(",")):
            cfg = TrainConfig(
                epochs=args.epochs, batch_size=args.batch_size, lr=args.lr, input_size_px=args.input_size,
                arch=arch, seed=seed, cpu_threads=args.threads,
            )  # fmt: skip
            start = time.perf_counter()
            r = train_model(data, cfg, work / f"cmp_{arch}_{seed}")
            m = r.val_metrics
            row = {
                "arch": arch, "seed": seed, "best_epoch": r.best_epoch, "epochs_run": r.epochs_run,
                "val_loss": r.best_val_loss, "t_mean_mm": m["translation_error_m"]["mean"] * 1e3,
                "t_median_mm": m["translation_error_m"]["median"] * 1e3,
                "r_mean_rad": m["rotation_error_rad"]["mean"],
                "r_median_rad": m["rotation_error_rad"]["median"],
                "accuracy": m["accuracy"], "minutes": (time.perf_counter() - start) / 60,
            }  # fmt: skip
            rows.append(row)
            print(f"compare {arch:24s} seed {seed}: best epoch {r.best_epoch:3d}/{r.epochs_run:3d} val "
                  f"loss {r.best_val_loss:.3e} | t mean {row['t_mean_mm']:.2f} mm median "
                  f"{row['t_median_mm']:.2f} | "
                  f"r mean {row['r_mean_rad']:.4f} median {row['r_median_rad']:.4f} rad | acc "
                  f"{row['accuracy']:.3f} | {row['minutes']:.1f} min", flush=True)  # fmt: skip
    return rows


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--part", default="latency,epoch,compare")
    parser.add_argument("--samples", type=int, default=2800)
    parser.add_argument("--epochs", type=int, default=40, help="epoch cap per compared option")
    parser.add_argument("--archs", default=DEFAULT_ARCHS)
    parser.add_argument("--compare-samples", type=int, default=2800, help="first N samples for compare")
    parser.add_argument("--batch-size", type=int, default=32, help="compare: batch size")
    parser.add_argument("--lr", type=float, default=1e-4, help="compare: Adam learning rate")
    parser.add_argument("--input-size", type=int, default=64, help="compare: network input side")
    parser.add_argument("--seeds", default="0", help="comma-separated training seeds per option")
    parser.add_argument("--threads", type=int, default=2)
    parser.add_argument("--repeats", type=int, default=500)
    parser.add_argument("--work", help="folder for data and models (default: a temp folder)")
    parser.add_argument("--json", help="write all figures to this JSON file")
    args = parser.parse_args()
    parts = set(args.part.split(","))
    work = Path(args.work or tempfile.mkdtemp(prefix="bench_learn_"))
    work.mkdir(parents=True, exist_ok=True)
    print(f"torch {torch.__version__}, {args.threads} threads, work {work}", flush=True)
    figures: dict = {}
    if "latency" in parts:
        figures["latency"] = bench_latency(work, args.threads, args.repeats)
    if parts & {"epoch", "compare"}:
        data = load_for_training([make_data(work, args.samples, seed=123)])
        if "epoch" in parts:
            figures["epoch"] = bench_epoch(data, work, args.threads)
        if "compare" in parts:
            figures["compare"] = bench_compare(subset(data, args.compare_samples), work, args)
    if args.json:
        Path(args.json).write_text(json.dumps(figures, indent=2, default=str))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
