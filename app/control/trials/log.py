"""The trial log: one JSON line per finished trial, written so that a crash never corrupts a line.

The file is opened with ``O_APPEND``; each record is serialised first and written with a single
``os.write`` of the whole line, then fsynced. A kill can at most leave the line in progress incomplete:
every line before it is complete and parseable, and the readers skip a torn last line.
Several batches may share one log; each line carries its batch id. A line is one
:class:`~app.control.trials.record.TrialRecord`: :func:`read_trial_records` reads them back checked,
:func:`read_trial_log` the lines' JSON objects as they are (for tools and tests).

The batch summary (success rate with its Wilson 95 % interval, per-stage errors) is computed from the
records, so the summary printed by ``trials --json`` and one recomputed from the log always agree.
"""

from __future__ import annotations

import csv
import io
import json
import logging
import math
import os
from collections.abc import Callable, Iterable, Iterator, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from app.control.trials.record import TrialRecord, TrialStage
from app.errors import DatasetError

log = logging.getLogger(__name__)

Z_95 = 1.959963984540054  # two-sided 95 % normal quantile


def _json_default(o: Any) -> Any:
    if isinstance(o, np.ndarray):
        return o.tolist()
    if isinstance(o, np.generic):
        return o.item()
    if isinstance(o, Path):
        return str(o)
    raise TypeError(f"{type(o).__name__} is not JSON serialisable")


def _clean(value: Any) -> Any:
    """NaN and infinity are not JSON: they become null (a missing number, never a wrong one)."""
    if isinstance(value, float | np.floating):
        return float(value) if math.isfinite(value) else None
    if isinstance(value, dict):
        return {k: _clean(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [_clean(v) for v in value]
    if isinstance(value, np.ndarray):
        return _clean(value.tolist())
    return value


def encode_record(record: dict[str, Any]) -> bytes:
    line = json.dumps(_clean(record), default=_json_default, separators=(",", ":"), allow_nan=False)
    if "\n" in line:  # json.dumps escapes newlines inside strings; this guards the one-line contract
        raise ValueError("a trial record must serialise to one line")
    return (line + "\n").encode()


class TrialLog:
    """Append-only JSON-lines log; ``append`` returns once the line is on disk."""

    def __init__(self, path: str | os.PathLike) -> None:
        self.path = Path(path)
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self._fd: int | None = os.open(self.path, os.O_WRONLY | os.O_APPEND | os.O_CREAT, 0o644)
        self._ensure_line_start()

    def _ensure_line_start(self) -> None:
        # A torn line from a killed run would glue onto our first record: start on a fresh line.
        size = self.path.stat().st_size
        if size == 0:
            return
        with open(self.path, "rb") as fh:
            fh.seek(size - 1)
            if fh.read(1) != b"\n":
                log.warning(
                    "%s ends in an incomplete line (an interrupted run); it is left as it is", self.path
                )
                assert self._fd is not None  # called from __init__, right after the open
                os.write(self._fd, b"\n")

    def append(self, record: TrialRecord) -> None:
        if self._fd is None:
            raise DatasetError(f"trial log {self.path} is closed: open it again to append")
        data = encode_record(record.to_json())
        written = os.write(self._fd, data)  # one write: a crash tears at most this line
        if written != len(data):
            raise DatasetError(
                f"short write to {self.path} ({written} of {len(data)} bytes): the disk may be full"
            )
        os.fsync(self._fd)

    def close(self) -> None:
        if self._fd is not None:
            os.close(self._fd)
            self._fd = None

    def __enter__(self) -> TrialLog:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def _json_lines(path: str | os.PathLike) -> Iterator[tuple[int, Any]]:
    """(line number, parsed JSON) of every complete line; a torn or blank line is skipped (a warning)."""
    path = Path(path)
    if not path.is_file():
        raise DatasetError(f"trial log {path} does not exist: run `python -m app trials` first")
    for number, raw in enumerate(path.read_bytes().split(b"\n"), start=1):
        if not raw.strip():
            continue
        try:
            yield number, json.loads(raw)
        except ValueError:
            log.warning("%s line %d is incomplete (an interrupted write); skipped", path, number)


def _of_batch(line: Any, batch_id: str | None) -> bool:
    return batch_id is None or (
        isinstance(line, dict) and "batch_id" in line and line["batch_id"] == batch_id
    )


def read_trial_log(path: str | os.PathLike, batch_id: str | None = None) -> list[dict[str, Any]]:
    """Every complete line's JSON object as written (optionally of one batch), unchecked."""
    return [line for _, line in _json_lines(path) if _of_batch(line, batch_id)]


def read_trial_records(path: str | os.PathLike, batch_id: str | None = None) -> list[TrialRecord]:
    """Every complete record (optionally of one batch: the other batches' lines are not checked), each
    checked; DatasetError naming the file, the line and the field of a malformed one."""
    return [
        TrialRecord.from_json(line, f"trial log {path} line {number}")
        for number, line in _json_lines(path)
        if _of_batch(line, batch_id)
    ]


def wilson_interval(successes: int, trials: int, z: float = Z_95) -> tuple[float, float]:
    """Wilson score interval for a binomial proportion; (0, 1) when there are no trials."""
    if trials <= 0:
        return 0.0, 1.0
    if not 0 <= successes <= trials:
        raise ValueError(f"successes {successes} must lie within 0..{trials}")
    p = successes / trials
    z2 = z * z
    centre = (p + z2 / (2 * trials)) / (1 + z2 / trials)
    half = z * math.sqrt(p * (1 - p) / trials + z2 / (4 * trials * trials)) / (1 + z2 / trials)
    lo = 0.0 if successes == 0 else max(0.0, centre - half)  # exact ends, not rounding residue
    hi = 1.0 if successes == trials else min(1.0, centre + half)
    return lo, hi


def _stats(values: Iterable[float | None], unit: str, convert: Callable[[np.ndarray], np.ndarray]) -> dict:
    """n, mean and median of the finite values after ``convert``, keys ``mean_<unit>`` / ``median_<unit>``."""
    v = np.array([x for x in values if x is not None and math.isfinite(x)], dtype=float)
    if v.size == 0:
        return {"n": 0, f"mean_{unit}": None, f"median_{unit}": None}
    v = convert(v)
    return {"n": int(v.size), f"mean_{unit}": float(v.mean()), f"median_{unit}": float(np.median(v))}


def _stats_mm(values_m: Iterable[float | None]) -> dict[str, float | None]:
    return _stats(values_m, "mm", lambda v: v * 1e3)


def _stats_deg(values_rad: Iterable[float | None]) -> dict[str, float | None]:
    return _stats(values_rad, "deg", lambda v: np.degrees(np.abs(v)))  # the size of a signed yaw error


def _planar_error(record: TrialRecord, stage: str) -> float | None:
    s = record.stage(stage)
    return None if s is None else s.planar_error_m


def _yaw_error(record: TrialRecord, stage: str) -> float | None:
    s = record.stage(stage)
    return None if s is None else s.yaw_error_rad


def summarise(records: Sequence[TrialRecord]) -> dict[str, Any]:
    """Success rate, Wilson 95 % interval, failure reasons and per-stage planar errors (mm).

    A cancelled trial (the operator stopped it) is no attempt: it is counted apart, not as a failure.
    Failures count by kind (one spelling each: an old log's "HardwareError" reads as hardware_error).
    """
    cancelled = sum(1 for r in records if r.outcome == "cancelled")
    records = [r for r in records if r.outcome != "cancelled"]
    n = len(records)
    successes = sum(1 for r in records if r.outcome == "success")
    lo, hi = wilson_interval(successes, n)
    reasons: dict[str, int] = {}
    for r in records:
        if r.outcome != "success":
            key = "unknown" if r.failure_kind is None else r.failure_kind.value
            reasons[key] = reasons.get(key, 0) + 1
    # accurate counts on the twin only (ground truth); a trial that never closed the gripper is not
    truth_known = any(r.true_p0_pose_in_base is not None for r in records)
    accurate = sum(1 for r in records if r.accurate)
    grasped_and_accurate = sum(1 for r in records if r.grasped and r.accurate)
    return {
        "trials": n,
        "successes": successes,  # grasped: lifted, held, centred (the verifier)
        "success_rate": successes / n if n else None,
        "ci95": [lo, hi],
        "grasped": successes,
        "grasped_rate": successes / n if n else None,
        "accurate": accurate if truth_known else None,
        "accurate_rate": accurate / n if n and truth_known else None,
        "accurate_ci95": list(wilson_interval(accurate, n)) if truth_known else None,
        "grasped_and_accurate": grasped_and_accurate,
        "close_position_error": _stats(
            (r.accuracy["position_error_mm"] for r in records if r.accuracy), "mm", lambda v: v
        ),
        "close_yaw_error": _stats(
            (r.accuracy["yaw_error_deg"] for r in records if r.accuracy), "deg", lambda v: v
        ),
        "modes": sorted({r.mode for r in records}),
        "failures": reasons,
        "cancelled": cancelled,
        "planar_error_after_coarse": _stats_mm(_planar_error(r, "coarse") for r in records),
        "planar_error_after_refine": _stats_mm(_planar_error(r, "refine") for r in records),
        "yaw_error_after_refine": _stats_deg(_yaw_error(r, "refine") for r in records),
    }


def _fmt(value: Any, digits: int = 2) -> str:
    if value is None:
        return "-"
    if isinstance(value, float):
        return f"{value:.{digits}f}"
    return str(value)


def summary_markdown(summary: dict[str, Any], title: str = "") -> str:
    """A markdown table of one batch summary."""
    lo, hi = summary["ci95"]
    rate = summary["success_rate"]
    rows = [
        ("trials", summary["trials"]),
        ("successes", summary["successes"]),
        ("success rate", "-" if rate is None else f"{rate:.3f} (95 % CI {lo:.3f} - {hi:.3f}, Wilson)"),
    ]
    if summary.get("accurate_rate") is not None:
        a_lo, a_hi = summary["accurate_ci95"]
        rows.append(
            (
                "accurate (TCP at close within the tolerance of the true pre-grasp pose)",
                f"{summary['accurate_rate']:.3f} (95 % CI {a_lo:.3f} - {a_hi:.3f}, Wilson)",
            )
        )
    for stage in ("coarse", "refine"):
        s = summary[f"planar_error_after_{stage}"]
        rows.append(
            (
                f"planar error after {stage} (mm)",
                f"mean {_fmt(s['mean_mm'])}, median {_fmt(s['median_mm'])} (n={s['n']})",
            )
        )
    yaw = summary.get("yaw_error_after_refine") or {"n": 0}
    if yaw["n"]:
        rows.append(
            (
                "|yaw error| after refine (deg)",
                f"mean {_fmt(yaw['mean_deg'])}, median {_fmt(yaw['median_deg'])} (n={yaw['n']})",
            )
        )
    for kind, count in sorted(summary["failures"].items()):
        rows.append((f"failures: {kind}", count))
    lines = [f"## {title}", ""] if title else []
    lines += ["| quantity | value |", "|---|---|", *(f"| {k} | {v} |" for k, v in rows)]
    return "\n".join(lines) + "\n"


def _error_mm(stage: TrialStage | None) -> str:
    value = None if stage is None else stage.planar_error_m
    return "" if value is None else f"{value * 1e3:.3f}"


def _yaw_deg(stage: TrialStage | None) -> str:
    value = None if stage is None else stage.yaw_error_rad
    return "" if value is None else f"{math.degrees(value):.3f}"


def _frames(stage: TrialStage | None) -> int | str:
    return "" if stage is None else stage.predictions


def records_csv(records: Sequence[TrialRecord]) -> str:
    """One CSV row per trial: the columns a spreadsheet needs to redo the summary."""
    out = io.StringIO()
    writer = csv.writer(out)
    writer.writerow(
        ["trial_id", "batch_id", "outcome", "failure_kind", "failure_reason", "duration_s",
         "coarse_planar_error_mm", "refine_planar_error_mm", "refine_yaw_error_deg", "coarse_frames",
         "refine_frames", "mode", "accurate", "close_position_error_mm", "close_yaw_error_deg"]
    )  # fmt: skip
    for r in records:
        coarse, refine = r.stage("coarse"), r.stage("refine")
        writer.writerow([
            r.trial_id, r.batch_id, r.outcome, r.failure_kind or "", r.failure_reason or "",
            _fmt(r.duration_s, 3), _error_mm(coarse), _error_mm(refine), _yaw_deg(refine),
            _frames(coarse), _frames(refine), r.mode, "" if r.accurate is None else r.accurate,
            "" if r.accuracy is None else _fmt(r.accuracy["position_error_mm"], 3),
            "" if r.accuracy is None else _fmt(r.accuracy["yaw_error_deg"], 3),
        ])  # fmt: skip
    return out.getvalue()
