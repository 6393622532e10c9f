"""Check, repair and describe a dataset folder.

``check_dataset`` reads everything (every label row, every image) and reports problems that make a
listed sample unusable, each naming the sample's index and file. Leftovers of a crash that readers
already ignore (a torn last line, an orphan image, a temp file) are *notes*, not problems: they are
exactly what a ``kill -9`` may leave, and ``repair_dataset`` (or resuming the writer) removes them.
"""

from __future__ import annotations

import fcntl
import json
import os
import re
from concurrent.futures import ThreadPoolExecutor
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from app.dataset.format import (
    IMAGES_DIR,
    LABELS_FILE,
    LOCK_FILE,
    META_FILE,
    META_REQUIRED,
    TMP_SUFFIX,
    fsync_dir,
    image_name,
    is_image_name,
    quat_problem,
    read_meta,
    split_lines,
    validate_label,
    write_file_atomic,
)
from app.dataset.imageproc import decode_png
from app.dataset.reader import labels_to_arrays
from app.errors import DatasetError


@dataclass
class CheckReport:
    ok: bool
    samples: int  # listed samples (complete label lines)
    problems: list[str]  # each names the sample: index and image file
    label_ranges: dict[str, list[float]]  # axis -> [min, max] over the valid samples
    notes: list[str] = field(default_factory=list)  # crash leftovers readers ignore
    dir: str = ""

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)


@dataclass
class RepairReport:
    dropped: list[str]  # what was removed, one line each, naming the sample or file
    samples: int  # samples listed after the repair
    dir: str = ""

    def to_dict(self) -> dict[str, Any]:
        return {"ok": True, **asdict(self)}


@dataclass
class _Line:
    number: int  # 1-based line number in labels.jsonl
    raw: bytes
    row: dict[str, Any] | None  # None when the line is unusable
    problem: str | None
    image: str | None = None  # the image the line names (or would name), to remove with it


def _identify(raw: bytes, parsed: Any) -> tuple[int | None, str | None]:
    """Index and image file of a line, as far as they can be read from a damaged line."""
    index = parsed.get("index") if isinstance(parsed, dict) else None
    if not isinstance(index, int) or isinstance(index, bool):
        found = re.search(rb'"index"\s*:\s*(\d+)', raw)
        index = int(found.group(1)) if found else None
    image = parsed.get("image") if isinstance(parsed, dict) else None
    if not is_image_name(image):
        image = image_name(index) if index is not None else None
    return index, image


def _sample(index: int | None, image: str | None) -> str:
    if index is None:
        return "sample with unknown index"
    return f"sample index {index} ({image or IMAGES_DIR + '/?'})"


def _scan_lines(dataset_dir: Path) -> tuple[list[_Line], int]:
    """Every complete label line judged on its own (parse, keys, finite, unit quaternion, unique)."""
    try:
        data = (dataset_dir / LABELS_FILE).read_bytes()
    except FileNotFoundError:
        return [], 0
    lines, torn = split_lines(data)
    out: list[_Line] = []
    first_line_of: dict[int, int] = {}
    for number, raw in enumerate(lines, start=1):
        try:
            parsed = json.loads(raw)
        except ValueError:
            parsed = None
        index, image = _identify(raw, parsed)
        where = f"{_sample(index, image)}, {LABELS_FILE} line {number}"
        if parsed is None:
            out.append(_Line(number, raw, None, f"{where}: label row is not valid JSON", image))
            continue
        try:
            row = validate_label(parsed)
        except ValueError as exc:
            out.append(_Line(number, raw, None, f"{where}: malformed label row ({exc})", image))
            continue
        problem = quat_problem(row["q_wxyz"])
        if problem is None and row["index"] in first_line_of:
            problem = f"listed twice (first on line {first_line_of[row['index']]})"
        first_line_of.setdefault(row["index"], number)
        line = _Line(number, raw, None if problem else row, problem and f"{where}: {problem}", image)
        out.append(line)
    return out, len(torn)


def _image_problems(
    dataset_dir: Path, rows: list[dict[str, Any]], shape: tuple[int, ...]
) -> list[str | None]:
    """Per row: why its image is unusable (missing, does not decode, wrong size), or None."""

    def judge(row: dict[str, Any]) -> str | None:
        path = dataset_dir / row["image"]
        try:
            data = path.read_bytes()
        except OSError:
            return f"{_sample(row['index'], row['image'])}: image file is missing"
        image = decode_png(data)
        name = _sample(row["index"], row["image"])
        if image is None:
            return f"{name}: image does not decode ({len(data)} bytes; truncated or corrupt)"
        if image.shape != shape:
            return f"{name}: image is {image.shape}, meta says {shape}"
        return None

    with ThreadPoolExecutor(max_workers=min(8, os.cpu_count() or 1)) as pool:
        return list(pool.map(judge, rows))


def _leftovers(dataset_dir: Path, rows: list[dict[str, Any]]) -> tuple[list[Path], list[Path]]:
    """Orphan images (no label row lists them) and temp files from an interrupted write."""
    listed = {r["image"] for r in rows}
    images = sorted((dataset_dir / IMAGES_DIR).glob("*.png"))
    orphans = [p for p in images if f"{IMAGES_DIR}/{p.name}" not in listed]
    temps = sorted([*dataset_dir.glob("*" + TMP_SUFFIX), *(dataset_dir / IMAGES_DIR).glob("*" + TMP_SUFFIX)])
    return orphans, temps


def label_ranges(labels: dict[str, np.ndarray]) -> dict[str, list[float]]:
    """[min, max] of t_x/t_y/t_z (m) and of the rotation as yaw/pitch/roll (Z-Y-X) and angle (deg)."""
    t, q = labels["t_xyz_m"], labels["q_wxyz"]
    if len(t) == 0:
        return {}
    w, x, y, z = (q / np.linalg.norm(q, axis=1, keepdims=True)).T
    axes = {
        "t_x_m": t[:, 0],
        "t_y_m": t[:, 1],
        "t_z_m": t[:, 2],
        "yaw_deg": np.degrees(np.arctan2(2 * (w * z + x * y), 1 - 2 * (y * y + z * z))),
        "pitch_deg": np.degrees(np.arcsin(np.clip(2 * (w * y - x * z), -1.0, 1.0))),
        "roll_deg": np.degrees(np.arctan2(2 * (w * x + y * z), 1 - 2 * (x * x + y * y))),
        "angle_deg": np.degrees(2 * np.arctan2(np.sqrt(x * x + y * y + z * z), np.abs(w))),
    }
    return {k: [float(v.min()), float(v.max())] for k, v in axes.items()}


def check_dataset(dataset_dir: str | os.PathLike) -> CheckReport:
    """Read every label and image; ``ok`` is True when every listed sample is complete and valid."""
    path = Path(dataset_dir)
    try:
        meta = read_meta(path)
    except DatasetError as exc:
        return CheckReport(False, 0, [str(exc)], {}, [], str(path))
    problems = [f"{META_FILE} lacks {k}" for k in META_REQUIRED if k not in meta]
    lines, torn = _scan_lines(path)
    problems += [ln.problem for ln in lines if ln.problem]
    rows = [ln.row for ln in lines if ln.row is not None]
    width, height = meta.get("storage_size_px", (0, 0))
    image_problems = _image_problems(path, rows, (height, width, 3))
    problems += [p for p in image_problems if p]
    valid = [r for r, p in zip(rows, image_problems, strict=True) if p is None]
    orphans, temps = _leftovers(path, rows)
    notes = [f"{LABELS_FILE}: incomplete last line ({torn} bytes) from an interrupted write"] if torn else []
    notes += [f"orphan image {IMAGES_DIR}/{p.name}: no label row lists it" for p in orphans]
    notes += [f"temp file {p.relative_to(path)} from an interrupted write" for p in temps]
    return CheckReport(
        not problems, len(lines), problems, label_ranges(labels_to_arrays(valid)), notes, str(path)
    )


def repair_dataset(dataset_dir: str | os.PathLike) -> RepairReport:
    """Drop unusable samples, a torn last line, orphan images and temp files; says what went."""
    path = Path(dataset_dir)
    if not path.is_dir():
        raise DatasetError(f"{path} is not a dataset folder (it does not exist); check the path")
    fd = os.open(path / LOCK_FILE, os.O_RDWR | os.O_CREAT, 0o644)
    try:
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            raise DatasetError(f"{path} is being written right now; stop the writer, then repair") from None
        return repair_unlocked(path)
    finally:
        os.close(fd)


def repair_unlocked(dataset_dir: Path) -> RepairReport:
    """The repair itself; the caller holds the writer lock. Safe to interrupt and rerun."""
    path = Path(dataset_dir)
    meta = read_meta(path)  # without metadata there is nothing trustworthy to repair towards
    lines, torn = _scan_lines(path)
    bad = [(ln.problem, ln.image) for ln in lines if ln.problem]
    kept = [ln for ln in lines if ln.row is not None]
    width, height = meta["storage_size_px"]
    image_problems = _image_problems(path, [ln.row for ln in kept if ln.row is not None], (height, width, 3))
    bad += [(p, ln.image) for ln, p in zip(kept, image_problems, strict=True) if p]
    kept = [ln for ln, p in zip(kept, image_problems, strict=True) if p is None]
    if len(kept) != len(lines) or torn:
        # rewrite the kept lines byte for byte (atomic), so their values stay exactly as written
        write_file_atomic(path / LABELS_FILE, b"".join(ln.raw + b"\n" for ln in kept))
    listed = {ln.row["image"] for ln in kept if ln.row is not None}
    dropped = []
    for problem, image in bad:
        removed = False
        if image is not None and image not in listed and (path / image).is_file():
            (path / image).unlink()
            removed = True
        dropped.append(f"{problem}: dropped{' with its image' if removed else ''}")
    if torn:
        dropped.append(
            f"{LABELS_FILE}: incomplete last line ({torn} bytes) from an interrupted write: dropped"
        )
    orphans, temps = _leftovers(path, [ln.row for ln in kept if ln.row is not None])
    for p in orphans:
        p.unlink(missing_ok=True)
        dropped.append(f"orphan image {IMAGES_DIR}/{p.name} (no label row lists it): removed")
    for p in temps:
        p.unlink(missing_ok=True)
        dropped.append(f"temp file {p.relative_to(path)}: removed")
    if bad or orphans or temps:
        fsync_dir(path / IMAGES_DIR)
    return RepairReport(dropped, len(kept), str(path))


def dataset_info(dataset_dir: str | os.PathLike) -> dict[str, Any]:
    """Metadata and counts without decoding images (fast)."""
    path = Path(dataset_dir)
    meta = read_meta(path)
    lines, torn = _scan_lines(path)
    rows = [ln.row for ln in lines if ln.row is not None]
    arrays = labels_to_arrays(rows)
    image_bytes = sum(p.stat().st_size for p in (path / IMAGES_DIR).glob("*.png"))
    label_bytes = (path / LABELS_FILE).stat().st_size if (path / LABELS_FILE).exists() else 0
    keys = (*META_REQUIRED, "storage_size_px", "software_version", "start_time", "end_time", "resumed_at")
    return {
        "ok": True,
        "dir": str(path),
        "samples": len(lines),
        "requested_samples": meta.get("requested_samples"),
        "ended": meta.get("end_time") is not None,
        "segments": len(np.unique(arrays["segment"])),
        "index_range": [int(arrays["index"].min()), int(arrays["index"].max())] if rows else [],
        "bytes": image_bytes + label_bytes,
        "bytes_per_sample": round((image_bytes + label_bytes) / len(rows)) if rows else 0,
        "torn_tail_bytes": torn,
        "unusable_rows": len(lines) - len(rows),
        "label_ranges": label_ranges(arrays),
        "meta": {k: meta.get(k) for k in keys},
    }
