"""The on-disk dataset format, shared by the writer, the reader and check/repair.

A dataset is one folder per (object, family, run)::

    meta.json        run metadata (written atomically: temp file + os.replace)
    labels.jsonl     one JSON object per sample, appended with a single write per line
    images/NNNNNN.png  the sample's image, lossless PNG at the storage size

A line without its trailing newline is a torn write from a crash: readers ignore it, repair drops it.
An image that no label line lists is an orphan (a crash between the image and its label): harmless.
"""

from __future__ import annotations

import datetime as dt
import json
import math
import os
import re
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np

from app.errors import DatasetError

FORMAT_VERSION = 1
META_FILE = "meta.json"
LABELS_FILE = "labels.jsonl"
IMAGES_DIR = "images"
LOCK_FILE = ".writer.lock"
TMP_SUFFIX = ".tmp"

# label key -> number of floats (None: one int)
LABEL_VECTORS = {
    "t_xyz_m": 3,  # translation of the correction P_i -> P0, current tool frame, metres
    "q_wxyz": 4,  # rotation of that correction, unit quaternion, w >= 0
    "tcp_pose_in_base": 6,  # UR pose [x, y, z, rx, ry, rz] at the frame's instant
    "state_timestamps_s": 2,  # the two robot-state samples that bracket the frame, cell clock
}
LABEL_SCALARS = {"frame_timestamp_s": float, "index": int, "segment": int}
LABEL_KEYS = ("index", "segment", "image", *LABEL_VECTORS, "frame_timestamp_s")

# meta keys the caller supplies at create time; the writer fills the rest
META_REQUIRED = (
    "object",
    "family",
    "run_id",
    "profile_name",
    "profile_hash",
    "p0_pose_in_base",
    "family_params",
    "camera",
    "seed",
    "requested_samples",
)
# keys resume compares: a different value means a different experiment
RESUME_KEYS = ("profile_hash", "p0_pose_in_base", "camera", "family", "object")
P0_TOLERANCE = 1e-6
QUAT_UNIT_TOLERANCE = 1e-4
_IMAGE_NAME = re.compile(rf"{IMAGES_DIR}/[A-Za-z0-9_-][A-Za-z0-9_.-]*\.png")


def utc_now_iso() -> str:
    return dt.datetime.now(dt.UTC).isoformat(timespec="milliseconds")


def image_name(index: int) -> str:
    """The image path of a sample, relative to the dataset folder."""
    return f"{IMAGES_DIR}/{index:06d}.png"


def is_image_name(name: Any) -> bool:
    """``images/<name>.png`` and nothing else: a damaged row must never point outside the folder."""
    return isinstance(name, str) and _IMAGE_NAME.fullmatch(name) is not None


def validate_label(row: Any) -> dict[str, Any]:
    """Check one parsed label row; returns it, raises ValueError naming the first bad key."""
    if not isinstance(row, dict):
        raise ValueError(f"row is a {type(row).__name__}, not a JSON object")
    missing = [k for k in LABEL_KEYS if k not in row]
    if missing:
        raise ValueError(f"missing key(s) {', '.join(missing)}")
    for key in ("index", "segment"):
        if not isinstance(row[key], int) or isinstance(row[key], bool) or row[key] < 0:
            raise ValueError(f"{key}={row[key]!r} is not a non-negative integer")
    if not is_image_name(row["image"]):
        raise ValueError(f"image={row['image']!r} is not a PNG file directly under {IMAGES_DIR}/")
    for key, length in LABEL_VECTORS.items():
        value = row[key]
        if not isinstance(value, list) or len(value) != length:
            raise ValueError(f"{key} is not a list of {length} numbers")
        if not all(_finite(v) for v in value):
            raise ValueError(f"{key}={value!r} holds a non-finite or non-numeric value")
    if not _finite(row["frame_timestamp_s"]):
        raise ValueError(f"frame_timestamp_s={row['frame_timestamp_s']!r} is not a finite number")
    return row


def quat_problem(q_wxyz: list[float]) -> str | None:
    """Why a quaternion is not a valid label (unit, w >= 0), or None."""
    norm = math.sqrt(sum(v * v for v in q_wxyz))
    if abs(norm - 1.0) >= QUAT_UNIT_TOLERANCE:
        return f"q_wxyz is not unit (|q| = {norm:.6f}, allowed 1 +- {QUAT_UNIT_TOLERANCE:g})"
    if q_wxyz[0] < 0:
        return f"q_wxyz has w = {q_wxyz[0]:.6f} < 0 (the convention is w >= 0)"
    return None


def _finite(v: Any) -> bool:
    return isinstance(v, int | float) and not isinstance(v, bool) and math.isfinite(v)


def encode_line(row: dict[str, Any]) -> bytes:
    """One label row as one JSON line (floats keep their exact value: repr round-trips)."""
    return (json.dumps(row, separators=(",", ":"), allow_nan=False) + "\n").encode()


def split_lines(data: bytes) -> tuple[list[bytes], bytes]:
    """Complete lines and the torn tail (bytes after the last newline, b'' if none)."""
    end = data.rfind(b"\n") + 1
    return data[:end].splitlines(), data[end:]


def read_meta(dataset_dir: Path) -> dict[str, Any]:
    path = Path(dataset_dir) / META_FILE
    try:
        meta = json.loads(path.read_text())
    except FileNotFoundError:
        raise DatasetError(
            f"{dataset_dir} is not a dataset: {META_FILE} is missing (check the path)"
        ) from None
    except (OSError, ValueError) as exc:
        raise DatasetError(f"{path} is unreadable ({exc}); restore it from a copy of the run") from exc
    if not isinstance(meta, dict) or meta.get("format_version") != FORMAT_VERSION:
        version = meta.get("format_version") if isinstance(meta, dict) else None
        raise DatasetError(
            f"{path}: format_version {version!r} is not supported (this software reads {FORMAT_VERSION})"
        )
    return meta


def write_file_atomic(path: Path, data: bytes, durable: bool = True) -> None:
    """Write a file so that a crash leaves either the old or the new content, never a mix."""
    tmp = path.with_name(path.name + TMP_SUFFIX)
    fd = os.open(tmp, os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o644)
    try:
        _write_all(fd, data)
        if durable:
            os.fsync(fd)
    finally:
        os.close(fd)
    os.replace(tmp, path)
    if durable:
        fsync_dir(path.parent)


def write_json_atomic(path: Path, obj: Any) -> None:
    write_file_atomic(path, (json.dumps(obj, indent=2, allow_nan=False) + "\n").encode())


def _write_all(fd: int, data: bytes) -> None:
    view = memoryview(data)
    while view:
        written = os.write(fd, view)
        view = view[written:]


def fsync_dir(path: Path) -> None:
    fd = os.open(path, os.O_RDONLY)
    try:
        os.fsync(fd)
    finally:
        os.close(fd)


def complete_meta(
    meta: Mapping[str, Any], storage_size: tuple[int, int], software_version: str
) -> dict[str, Any]:
    """The caller's metadata checked and completed with what the writer records."""
    missing = [k for k in META_REQUIRED if k not in meta]
    if missing:
        raise DatasetError(f"dataset meta is missing {', '.join(missing)}; the collector must supply them")
    try:  # plain JSON types now, so a bad value fails here and not at close
        full = json.loads(json.dumps(dict(meta), default=_json_default, allow_nan=False))
    except (TypeError, ValueError) as exc:
        raise DatasetError(f"dataset meta is not JSON-serialisable ({exc}); pass plain values") from exc
    p0 = full["p0_pose_in_base"]
    if not (isinstance(p0, list) and len(p0) == 6 and all(isinstance(v, int | float) for v in p0)):
        raise DatasetError(f"meta p0_pose_in_base must be 6 numbers [x, y, z, rx, ry, rz], got {p0!r}")
    for key in ("camera", "family_params"):
        if not isinstance(full[key], dict):
            raise DatasetError(f"meta {key} must be a dict, got {type(full[key]).__name__}")
    full.update(format_version=FORMAT_VERSION, storage_size_px=[int(storage_size[0]), int(storage_size[1])])
    full.setdefault("image_format", "png")
    full.setdefault("software_version", software_version)
    full.setdefault("start_time", utc_now_iso())
    full["end_time"] = None
    return full


def resume_differences(meta: Mapping[str, Any], expected: Mapping[str, Any]) -> list[str]:
    """One line per :data:`RESUME_KEYS` key whose stored value differs from ``expected``."""
    wanted = json.loads(json.dumps(dict(expected), default=_json_default))
    differences = []
    for key in RESUME_KEYS:
        if key not in wanted:
            differences.append(f"{key}: the expected settings do not give it")
        elif not _same(meta.get(key), wanted[key], P0_TOLERANCE if key == "p0_pose_in_base" else 1e-9):
            differences.append(f"{key}: dataset has {meta.get(key)!r}, expected {wanted[key]!r}")
    return differences


def _same(a: Any, b: Any, tol: float) -> bool:
    """Deep equality of JSON values; numbers within ``tol``."""
    if isinstance(a, dict) and isinstance(b, dict):
        return a.keys() == b.keys() and all(_same(a[k], b[k], tol) for k in a)
    if isinstance(a, list) and isinstance(b, list):
        return len(a) == len(b) and all(_same(x, y, tol) for x, y in zip(a, b, strict=True))
    if _is_number(a) and _is_number(b):
        return abs(float(a) - float(b)) <= tol
    return a == b


def _is_number(v: Any) -> bool:
    return isinstance(v, int | float) and not isinstance(v, bool)


def build_label_row(index: int, label: Mapping[str, Any]) -> dict[str, Any]:
    """The stored row of sample ``index``: the caller's label (numpy ok) checked, plus index and image."""
    if "index" in label and int(label["index"]) != index:
        raise DatasetError(f"label index {label['index']} differs from the writer's next index {index}")
    if "image" in label:
        raise DatasetError("a label must not name its image: the writer stores it")
    try:
        row = json.loads(json.dumps(dict(label), default=_json_default, allow_nan=False))
    except (TypeError, ValueError) as exc:
        raise DatasetError(
            f"label of sample {index} is not JSON-serialisable or holds NaN/inf ({exc})"
        ) from exc
    row.update(index=index, image=image_name(index))
    ordered = {k: row[k] for k in LABEL_KEYS if k in row} | row
    try:
        validate_label(ordered)
    except ValueError as exc:
        raise DatasetError(f"label of sample {index} is invalid: {exc}") from None
    problem = quat_problem(ordered["q_wxyz"])
    if problem:
        raise DatasetError(f"label of sample {index}: {problem}; canonicalise the quaternion first")
    return ordered


def _json_default(o: Any) -> Any:
    if isinstance(o, np.ndarray):
        return o.tolist()
    if isinstance(o, np.generic):
        return o.item()
    raise TypeError(f"{type(o).__name__} is not JSON-serialisable")
