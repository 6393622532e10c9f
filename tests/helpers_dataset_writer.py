"""A writer process the crash tests kill: writes synthetic samples through DatasetWriter until TOTAL.

Run: ``python tests/helpers_dataset_writer.py DIR TOTAL [--sync-every N]``. It creates the dataset, or
resumes it when ``meta.json`` exists, prints ``ready`` once its imports are done (so the test's kill
timer starts there), and prints ``done COUNT`` after ``close(end=True)``. Image and label of each
sample depend only on its index, so a test can recompute what every listed sample must hold.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))  # the repo root, for `app`

from app.dataset import DatasetWriter

META = {
    "object": "cube",
    "family": "xy_yaw",
    "run_id": "crash-test",
    "profile_name": "sim",
    "profile_hash": "0123abcd",
    "p0_pose_in_base": [0.1, -0.45, 0.25, 3.1416, 0.0, 0.0],
    "family_params": {"radius_m": 0.03, "yaw_deg": 20.0},
    "camera": {"source": "twin", "width_px": 640, "height_px": 480, "hfov_deg": 55.8, "mount": "wrist"},
    "seed": 7,
    "requested_samples": 0,  # set from TOTAL
}
_FULL_SIZE = (480, 640)
_yy, _xx = np.mgrid[0 : _FULL_SIZE[0], 0 : _FULL_SIZE[1]]
_BASE = np.stack([_xx * 255 // 639, _yy * 255 // 479, (_xx + _yy) % 256], axis=-1).astype(np.uint8)


def synthetic_image(index: int) -> np.ndarray:
    """A 640x480 RGB frame: a smooth background shifted by the index plus a bright square."""
    image = np.roll(_BASE, shift=(index % 97, (3 * index) % 131), axis=(0, 1)).copy()
    row, col = 40 + (index * 7) % 380, 40 + (index * 13) % 540
    image[row : row + 60, col : col + 60] = (250, 240, 30)
    return image


def synthetic_label(index: int) -> dict:
    """Exact, index-derived label values (floats chosen to need all 17 digits)."""
    yaw = 0.001 * index - 0.2
    t = 0.1 * index / 3.0
    return {
        "segment": index // 25,
        "t_xyz_m": [0.01 * np.sin(index), 0.01 * np.cos(index), 1e-4 * index / 7.0],
        "q_wxyz": [float(np.cos(yaw / 2)), 0.0, 0.0, float(np.sin(yaw / 2))],
        "tcp_pose_in_base": [0.1 + index / 3e4, -0.45, 0.25 + index / 7e4, 3.1416, 0.0, yaw],
        "frame_timestamp_s": t,
        "state_timestamps_s": [t - 0.001, t + 0.001],
    }


def main() -> int:
    parser = argparse.ArgumentParser()
    parser.add_argument("dir")
    parser.add_argument("total", type=int)
    parser.add_argument("--sync-every", type=int, default=10)
    args = parser.parse_args()
    meta = dict(META, requested_samples=args.total)
    print("ready", flush=True)
    if (Path(args.dir) / "meta.json").exists():
        writer = DatasetWriter.resume(args.dir, meta, sync_every_n=args.sync_every)
    else:
        writer = DatasetWriter.create(args.dir, meta, sync_every_n=args.sync_every)
    while writer.next_index < args.total:
        writer.append(synthetic_image(writer.next_index), synthetic_label(writer.next_index))
    writer.close(end=True)
    print(f"done {writer.count}", flush=True)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
