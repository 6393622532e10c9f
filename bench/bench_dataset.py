"""Dataset write/read throughput and size: ``python bench/bench_dataset.py [--samples 2800]``.

Writes a paper-sized dataset of 640x480 camera-like frames (blue table, a lit object, optional sensor
noise) through DatasetWriter (stored as 160x120 PNG), then reads it back, checks it and loads it for
training. Prints samples/s, bytes per sample and the dataset's size; nothing is asserted.
"""

from __future__ import annotations

import argparse
import shutil
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from app.dataset import (
    DatasetWriter,
    check_dataset,
    dataset_info,
    encode_png,
    load_for_training,
    open_dataset,
    to_storage,
)

META = {
    "object": "cube",
    "family": "xy_yaw",
    "run_id": "bench",
    "profile_name": "sim",
    "profile_hash": "bench",
    "p0_pose_in_base": [0.1, -0.45, 0.25, 3.1416, 0.0, 0.0],
    "family_params": {},
    "camera": {"source": "twin", "width_px": 640, "height_px": 480},
    "seed": 0,
    "requested_samples": 0,
}


def camera_like_frames(count: int, noise_std: float, seed: int = 0) -> list[np.ndarray]:
    """A few distinct frames: blue table with shading, a yellow box that moves, sensor noise."""
    rng = np.random.default_rng(seed)
    yy, xx = np.mgrid[0:480, 0:640].astype(np.float32)
    shade = 0.75 + 0.25 * np.cos((xx - 320) / 700) * np.cos((yy - 240) / 600)
    table = np.stack([25 * shade, 65 * shade, 190 * shade], axis=-1)
    frames = []
    for k in range(count):
        image = table.copy()
        cx, cy = 320 + 60 * np.sin(k), 240 + 40 * np.cos(k)
        inside = (np.abs(xx - cx) < 70) & (np.abs(yy - cy) < 55)
        image[inside] = (
            np.array([230, 200, 40], np.float32) * (0.8 + 0.2 * (xx[inside] - cx + 70) / 140)[:, None]
        )
        image += rng.normal(0.0, noise_std, image.shape).astype(np.float32)
        frames.append(np.clip(image, 0, 255).astype(np.uint8))
    return frames


def label(i: int) -> dict:
    yaw = 0.001 * i
    return {
        "segment": i // 40,
        "t_xyz_m": [0.01 * np.sin(i), 0.01 * np.cos(i), 0.001],
        "q_wxyz": [float(np.cos(yaw / 2)), 0.0, 0.0, float(np.sin(yaw / 2))],
        "tcp_pose_in_base": [0.1, -0.45, 0.25, 3.1416, 0.0, yaw],
        "frame_timestamp_s": i / 30.0,
        "state_timestamps_s": [i / 30.0 - 0.001, i / 30.0 + 0.001],
    }


def bench(root: Path, samples: int, noise_std: float) -> None:
    frames = camera_like_frames(16, noise_std)
    path = root / f"noise{noise_std:g}"
    start = time.perf_counter()
    writer = DatasetWriter.create(path, dict(META, requested_samples=samples))
    for i in range(samples):
        writer.append(frames[i % len(frames)], label(i))
    writer.close(end=True)
    write_s = time.perf_counter() - start
    info = dataset_info(path)
    start = time.perf_counter()
    images = open_dataset(path).images()
    read_s = time.perf_counter() - start
    start = time.perf_counter()
    report = check_dataset(path)
    check_s = time.perf_counter() - start
    start = time.perf_counter()
    data = load_for_training([path])
    load_s = time.perf_counter() - start
    print(
        f"noise std {noise_std:g}: write {samples / write_s:7.0f} samples/s ({write_s:.2f} s), "
        f"{info['bytes_per_sample']} B/sample, {info['bytes'] / 1e6:.1f} MB for {samples}; "
        f"read images() {samples / read_s:7.0f}/s, check {check_s:.2f} s (ok={report.ok}), "
        f"load_for_training {load_s:.2f} s; images {images.shape}, hash {data.content_hash[:12]}"
    )


def bench_png_levels(noise_std: float) -> None:
    small = [to_storage(f) for f in camera_like_frames(16, noise_std)]
    for level in (1, 3, 6, 9):
        start = time.perf_counter()
        sizes = [len(encode_png(s, level)) for _ in range(20) for s in small]
        per_s = len(sizes) / (time.perf_counter() - start)
        print(
            f"  png level {level}: {per_s:7.0f} encodes/s, {np.mean(sizes):7.0f} B (noise std {noise_std:g})"
        )


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--samples", type=int, default=2800)
    parser.add_argument("--dir", default=None, help="where to write (default: the system temp dir)")
    parser.add_argument("--noise", type=float, nargs="+", default=[0.0, 2.0, 6.0])
    args = parser.parse_args()
    root = Path(tempfile.mkdtemp(prefix="bench_dataset_", dir=args.dir))
    print(f"writing under {root}")
    try:
        for noise_std in args.noise:
            bench(root, args.samples, noise_std)
        for noise_std in (0.0, 6.0):
            bench_png_levels(noise_std)
    finally:
        shutil.rmtree(root)


if __name__ == "__main__":
    main()
