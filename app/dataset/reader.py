"""Read datasets: pure and fast, no robot stack (numpy, cv2 and the stdlib only).

``open_dataset(dir)`` parses the labels and metadata; images are decoded on demand (``image(i)``) or
all at once with a thread pool (``images()``). ``load_for_training(dirs)`` joins several runs into one
set of arrays with globally unique segment ids and a content hash the model store records.
"""

from __future__ import annotations

import hashlib
import json
import logging
import os
from collections.abc import Sequence
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from app.dataset.format import (
    LABEL_VECTORS,
    LABELS_FILE,
    QUAT_UNIT_TOLERANCE,
    read_meta,
    split_lines,
    validate_label,
)
from app.dataset.imageproc import decode_png
from app.errors import DatasetError

log = logging.getLogger(__name__)


def parse_labels(dataset_dir: Path) -> tuple[list[dict[str, Any]], int]:
    """All complete label rows and the size in bytes of a torn last line (0 when none).

    Raises DatasetError naming the line when a complete line is malformed or an index repeats.
    """
    path = Path(dataset_dir) / LABELS_FILE
    try:
        data = path.read_bytes()
    except FileNotFoundError:
        return [], 0
    lines, torn = split_lines(data)
    rows: list[dict[str, Any]] = []
    seen: set[int] = set()
    for number, line in enumerate(lines, start=1):
        try:
            row = validate_label(json.loads(line))
        except ValueError as exc:
            raise DatasetError(
                f"{path} line {number} is malformed ({exc}); run `python -m app dataset repair "
                f"{dataset_dir}` to drop it"
            ) from None
        if row["index"] in seen:
            raise DatasetError(
                f"{path} line {number}: index {row['index']} appears twice; run `python -m app "
                f"dataset repair {dataset_dir}`"
            )
        seen.add(row["index"])
        rows.append(row)
    return rows, len(torn)


def labels_to_arrays(rows: Sequence[dict[str, Any]]) -> dict[str, np.ndarray]:
    """Label rows -> dict of arrays: index, segment (int64), the vectors (N, k) and timestamps (float64)."""
    out: dict[str, np.ndarray] = {
        "index": np.array([r["index"] for r in rows], dtype=np.int64),
        "segment": np.array([r["segment"] for r in rows], dtype=np.int64),
        "frame_timestamp_s": np.array([r["frame_timestamp_s"] for r in rows], dtype=np.float64),
    }
    for key, length in LABEL_VECTORS.items():
        out[key] = np.array([r[key] for r in rows], dtype=np.float64).reshape(len(rows), length)
    return out


class Dataset:
    """One dataset folder. Positions ``0..len-1`` follow the label file order (increasing index)."""

    def __init__(self, dataset_dir: Path, meta: dict[str, Any], rows: list[dict[str, Any]], torn: int):
        self.dir = Path(dataset_dir)
        self.meta = meta
        self.rows = rows
        self.torn_tail_bytes = torn
        self.labels = labels_to_arrays(rows)
        self.image_files = [r["image"] for r in rows]

    def __len__(self) -> int:
        return len(self.rows)

    def __repr__(self) -> str:
        return f"Dataset({str(self.dir)!r}, samples={len(self)})"

    def image_path(self, i: int) -> Path:
        return self.dir / self.image_files[i]

    def image(self, i: int) -> np.ndarray:
        """The stored (H, W, 3) uint8 RGB image at position ``i``."""
        return self._decode(i, self._read_bytes(i))

    def images(self, threads: int | None = None) -> np.ndarray:
        """All images as one (N, H, W, 3) uint8 array, decoded in a thread pool (cv2 frees the GIL)."""
        return self._load_all(threads, with_digests=False)[0]

    def _read_bytes(self, i: int) -> bytes:
        try:
            return self.image_path(i).read_bytes()
        except OSError:
            return b""  # reported as "does not decode", naming the sample

    def _decode(self, i: int, data: bytes) -> np.ndarray:
        image = decode_png(data)
        if image is None:
            raise DatasetError(
                f"{self.dir}: sample index {self.rows[i]['index']} ({self.image_files[i]}) does not "
                f"decode; run `python -m app dataset check {self.dir}` then `dataset repair`"
            )
        return image

    @property
    def image_shape(self) -> tuple[int, int, int]:
        """(H, W, 3) of the stored images, from meta.json."""
        width, height = self.meta["storage_size_px"]
        return (int(height), int(width), 3)

    def _load_all(
        self, threads: int | None, with_digests: bool, out: np.ndarray | None = None
    ) -> tuple[np.ndarray, list[bytes]]:
        """Decode every image into ``out`` (allocated when None), with per-file sha256 digests."""
        n = len(self)
        if out is None:
            out = np.empty((n, *self.image_shape), dtype=np.uint8)
        digests: list[bytes] = [b""] * n

        def load(i: int) -> None:
            data = self._read_bytes(i)
            image = self._decode(i, data)
            if image.shape != out.shape[1:]:
                raise DatasetError(
                    f"{self.dir}: sample index {self.rows[i]['index']} ({self.image_files[i]}) is "
                    f"{image.shape}, meta.json says {self.image_shape}; run `dataset check`"
                )
            out[i] = image
            if with_digests:
                digests[i] = hashlib.sha256(data).digest()

        workers = threads or min(8, os.cpu_count() or 1)
        with ThreadPoolExecutor(max_workers=workers) as pool:
            list(pool.map(load, range(n)))
        return out, digests


def open_dataset(dataset_dir: str | os.PathLike) -> Dataset:
    """Open a dataset folder: metadata and labels now, images on demand. A torn last line is ignored."""
    path = Path(dataset_dir)
    meta = read_meta(path)
    rows, torn = parse_labels(path)
    if torn:
        log.info("%s: ignoring an incomplete last label line (%d bytes)", path, torn)
    return Dataset(path, meta, rows, torn)


@dataclass
class TrainingData:
    """Samples of several runs, concatenated in the order of ``source_dirs``."""

    images: np.ndarray  # (N, H, W, 3) uint8 RGB at the storage size
    t_xyz_m: np.ndarray  # (N, 3) float64, correction translation in the current tool frame
    q_wxyz: np.ndarray  # (N, 4) float64, correction rotation, unit, w >= 0
    segment: np.ndarray  # (N,) int64, unique across all source_dirs (for validation splits)
    source_dirs: list[str]
    metas: list[dict[str, Any]]
    content_hash: str  # sha256 hex of the labels and image bytes, independent of the folder paths
    index: np.ndarray = field(default_factory=lambda: np.zeros(0, dtype=np.int64))  # frame index
    source: np.ndarray = field(default_factory=lambda: np.zeros(0, dtype=np.int64))  # into source_dirs
    tcp_pose_in_base: np.ndarray = field(default_factory=lambda: np.zeros((0, 6)))

    def __len__(self) -> int:
        return len(self.images)


def load_for_training(dirs: Sequence[str | os.PathLike], threads: int | None = None) -> TrainingData:
    """Load every sample of ``dirs``; segments are renumbered so that no two runs share an id."""
    if not dirs:
        raise DatasetError("load_for_training needs at least one dataset folder")
    datasets = [open_dataset(d) for d in dirs]
    for ds in datasets:
        _check_quats(ds)
        if ds.image_shape != datasets[0].image_shape:
            raise DatasetError(
                f"{ds.dir} stores {ds.image_shape} images, {datasets[0].dir} {datasets[0].image_shape}; "
                "train on datasets of one storage size"
            )
    images = np.empty((sum(len(ds) for ds in datasets), *datasets[0].image_shape), dtype=np.uint8)
    hasher = hashlib.sha256(b"c2f-dataset-content-v1")
    segments, start, next_segment = [], 0, 0
    for ds in datasets:
        _, digests = ds._load_all(threads, with_digests=True, out=images[start : start + len(ds)])
        _hash_dataset(hasher, ds.labels, digests)
        _, local = np.unique(ds.labels["segment"], return_inverse=True)
        segments.append(local.reshape(-1).astype(np.int64) + next_segment)
        next_segment += int(local.max()) + 1 if len(ds) else 0
        start += len(ds)

    def joined(key: str) -> np.ndarray:
        return np.concatenate([ds.labels[key] for ds in datasets])

    return TrainingData(
        images=images,
        t_xyz_m=joined("t_xyz_m"),
        q_wxyz=joined("q_wxyz"),
        segment=np.concatenate(segments),
        source_dirs=[str(d) for d in dirs],
        metas=[ds.meta for ds in datasets],
        content_hash=hasher.hexdigest(),
        index=joined("index"),
        source=np.concatenate([np.full(len(ds), k, dtype=np.int64) for k, ds in enumerate(datasets)]),
        tcp_pose_in_base=joined("tcp_pose_in_base"),
    )


def _check_quats(ds: Dataset) -> None:
    q = ds.labels["q_wxyz"]
    bad = np.flatnonzero(np.abs(np.linalg.norm(q, axis=1) - 1.0) >= QUAT_UNIT_TOLERANCE)
    if bad.size:
        i = int(bad[0])
        raise DatasetError(
            f"{ds.dir}: sample index {ds.rows[i]['index']} ({ds.image_files[i]}) has a non-unit "
            f"quaternion ({bad.size} such samples); run `python -m app dataset check {ds.dir}`"
        )


def _hash_dataset(hasher: Any, labels: dict[str, np.ndarray], digests: list[bytes]) -> None:
    # fixed key order and little-endian dtypes keep the hash the same on every machine
    hasher.update(len(digests).to_bytes(8, "little"))
    for key in ("index", "segment", "frame_timestamp_s", *LABEL_VECTORS):
        arr = labels[key]
        hasher.update(key.encode())
        hasher.update(np.ascontiguousarray(arr, dtype=arr.dtype.newbyteorder("<")).tobytes())
    for digest in digests:
        hasher.update(digest)
