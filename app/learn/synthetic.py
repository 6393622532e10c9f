"""Procedurally drawn datasets for tests and benchmarks, until twin-collected data stands in.

A black square with a white corner marker on a blue table, seen from above. Its image position, size
and in-plane rotation are a known function of the label (the correction to P0 in the tool frame):
centre shifts against (tx, ty), size grows as tz brings the camera closer, and the square turns by the
label's yaw. Samples come in trajectory segments: each segment moves linearly between two random
poses, as the collector does, so neighbouring frames are correlated like real data.
"""

from __future__ import annotations

import os
from pathlib import Path
from typing import Any

import numpy as np

from app.dataset import DatasetWriter

BLUE_RGB = np.array([26.0, 64.0, 191.0])
PX_PER_M_AT_160 = 800.0  # image shift per metre of tool translation, at 160 px width
HALF_SIDE_AT_160 = 16.0  # the square's half side at tz = 0, px at 160 px width
DEPTH_M = 0.25  # camera-to-table distance at P0 (sets the size change with tz)


def render(
    t_xyz_m: np.ndarray, yaw_rad: float, size: tuple[int, int] = (160, 120), noise_seed: int | None = None
) -> np.ndarray:
    """The (H, W, 3) uint8 RGB image for one label; ``size`` = (width, height)."""
    width, height = size
    scale = width / 160.0
    tx, ty, tz = (float(v) for v in t_xyz_m)
    cu = width / 2 - tx * PX_PER_M_AT_160 * scale
    cv = height / 2 - ty * PX_PER_M_AT_160 * scale
    half = HALF_SIDE_AT_160 * scale * DEPTH_M / (DEPTH_M - tz)
    yy, xx = np.mgrid[0:height, 0:width].astype(np.float64) + 0.5
    c, s = np.cos(-yaw_rad), np.sin(-yaw_rad)
    a = c * (xx - cu) + s * (yy - cv)
    b = -s * (xx - cu) + c * (yy - cv)
    square = np.clip(0.5 - (np.maximum(np.abs(a), np.abs(b)) - half), 0.0, 1.0)  # 1-px soft edge
    marker = np.clip(0.5 - (np.hypot(a - 0.55 * half, b - 0.55 * half) - 0.25 * half), 0.0, 1.0)
    shade = 1.0 - 0.15 * yy / height  # a light gradient, as under a lamp
    image = BLUE_RGB[None, None, :] * shade[..., None] * (1.0 - square[..., None])
    image = image + 235.0 * marker[..., None]
    if noise_seed is not None:
        image = image + np.random.default_rng(noise_seed).normal(0.0, 2.0, image.shape)
    return np.clip(np.rint(image), 0, 255).astype(np.uint8)


def yaw_quat(yaw_rad: float) -> np.ndarray:
    return np.array([np.cos(yaw_rad / 2), 0.0, 0.0, np.sin(yaw_rad / 2)])


def synthetic_labels(
    segments: int,
    frames_per_segment: int,
    seed: int,
    t_range_m: tuple[float, float, float] = (0.03, 0.03, 0.02),
    yaw_range_rad: float = 0.4,
) -> dict[str, np.ndarray]:
    """Label arrays: segment (N,), t_xyz_m (N, 3), yaw_rad (N,), uniform within +-range per segment end."""
    rng = np.random.default_rng(seed)
    limits = np.array([*t_range_m, yaw_range_rad])
    seg, poses = [], []
    for s in range(segments):
        start, end = rng.uniform(-limits, limits), rng.uniform(-limits, limits)
        frac = np.linspace(0.0, 1.0, frames_per_segment)[:, None]
        poses.append(start + frac * (end - start))
        seg.append(np.full(frames_per_segment, s, dtype=np.int64))
    pose = np.concatenate(poses)
    return {"segment": np.concatenate(seg), "t_xyz_m": pose[:, :3], "yaw_rad": pose[:, 3]}


def synthetic_frame(
    labels: dict[str, np.ndarray], i: int, seed: int, frame_size: tuple[int, int]
) -> np.ndarray:
    """Sample ``i``'s camera frame exactly as :func:`write_synthetic_dataset` drew it."""
    return render(
        labels["t_xyz_m"][i], float(labels["yaw_rad"][i]), frame_size, noise_seed=seed * 1_000_003 + i
    )


def synthetic_meta(
    seed: int, samples: int, object_name: str = "cube", family: str = "synthetic"
) -> dict[str, Any]:
    return {
        "object": object_name,
        "family": family,
        "run_id": f"synthetic-{seed}",
        "profile_name": "synthetic",
        "profile_hash": "synthetic",
        "p0_pose_in_base": [0.0, -0.45, DEPTH_M, 3.14159265, 0.0, 0.0],
        "family_params": {"generator": "app.learn.synthetic"},
        "camera": {"source": "synthetic"},
        "seed": seed,
        "requested_samples": samples,
    }


def write_synthetic_dataset(
    dataset_dir: str | os.PathLike,
    segments: int = 20,
    frames_per_segment: int = 20,
    seed: int = 0,
    frame_size: tuple[int, int] = (160, 120),
    **label_kwargs: Any,
) -> Path:
    """Draw a dataset through the real DatasetWriter (frames at ``frame_size``, stored at 160x120)."""
    labels = synthetic_labels(segments, frames_per_segment, seed, **label_kwargs)
    n = len(labels["segment"])
    writer = DatasetWriter.create(
        dataset_dir, synthetic_meta(seed, n), sync_every_n=max(n, 1), sync_interval_s=1e9
    )
    try:
        for i in range(n):
            t, yaw = labels["t_xyz_m"][i], float(labels["yaw_rad"][i])
            writer.append(synthetic_frame(labels, i, seed, frame_size), {
                "segment": int(labels["segment"][i]),
                "t_xyz_m": t,
                "q_wxyz": yaw_quat(yaw),
                "tcp_pose_in_base": [float(t[0]), float(t[1]), float(t[2]), 3.14159265, 0.0, yaw],
                "frame_timestamp_s": 0.05 * i,
                "state_timestamps_s": [0.05 * i - 0.001, 0.05 * i + 0.001],
            })  # fmt: skip
    finally:
        writer.close(end=True)
    return Path(dataset_dir)
