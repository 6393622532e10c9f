"""Fit (or refit) a stored model's output calibration on its own validation split: the frames its
training held back, found again from the datasets, seed and split fraction its metadata records.

Training does this itself (``[train] calibrate_outputs``); this is for models made before. The weights
are not touched, so their sha256 still matches. Earlier evaluations, made without the calibration,
move to ``evaluations_uncalibrated``.
"""

from __future__ import annotations

import datetime as dt
import json
import os
from pathlib import Path
from typing import Any

from app.dataset.format import write_file_atomic
from app.errors import ModelError
from app.learn.calibration import calibrated, fit_output_calibration, uncalibrated
from app.learn.inference import predict_stored
from app.learn.metrics import pose_metrics
from app.learn.store import META_FILE, load_model
from app.learn.trainset import split_by_segment


def recalibrate(model_dir: str | os.PathLike) -> dict[str, Any]:
    """Refit the calibration of the model in ``model_dir``; returns its new ``calibration`` record."""
    from app.dataset import load_for_training

    folder = Path(model_dir)
    loaded = load_model(folder, check_calibration=False)  # a broken calibration is what this mends
    meta = loaded.metadata
    recorded = meta.get("datasets", {})
    paths, content_hash = recorded.get("paths") or [], recorded.get("content_hash")
    missing = [p for p in paths if not Path(p).is_dir()]
    if not paths or missing:
        raise ModelError(
            f"{folder} was trained on {', '.join(paths) or 'no recorded datasets'}"
            f"{f' ({missing[0]} is missing)' if missing else ''}: its validation split cannot be found "
            "again; restore the datasets or retrain the model"
        )
    data = load_for_training(paths)
    if data.content_hash != content_hash:
        raise ModelError(
            f"{', '.join(paths)} changed since {folder} was trained (content hash "
            f"{data.content_hash[:12]}..., recorded {str(content_hash)[:12]}...): its validation split is "
            "gone; retrain the model"
        )
    config = meta["training"]["config"]
    _, val_idx = split_by_segment(data.segment, float(config["val_fraction"]), int(config["seed"]))
    loaded.norm = uncalibrated(loaded.norm)
    t_raw, q_raw = predict_stored(loaded, data.images[val_idx])
    t_true, q_true = data.t_xyz_m[val_idx], data.q_wxyz[val_idx]
    cal = fit_output_calibration(t_raw, q_raw, t_true, q_true, loaded.spec.rotation)
    loaded.norm = calibrated(loaded.norm, cal)
    # predicted again rather than rescaled here: the recorded figures go through the one decode
    t_cal, q_cal = predict_stored(loaded, data.images[val_idx])
    record = {
        "fit": cal.to_dict(),
        "fitted_on": "validation split",
        "by": "python -m app calibrate",
        "date_utc": dt.datetime.now(dt.UTC).isoformat(timespec="seconds"),
        "validation_before": pose_metrics(t_raw, q_raw, t_true, q_true, loaded.spec.rotation),
    }
    meta["normalisation"] = loaded.norm.to_dict()
    meta["calibration"] = record
    meta.setdefault("eval", {})["validation"] = pose_metrics(
        t_cal, q_cal, t_true, q_true, loaded.spec.rotation
    )
    if meta.get("evaluations"):
        meta.setdefault("evaluations_uncalibrated", []).extend(meta.pop("evaluations"))
    write_file_atomic(folder / META_FILE, (json.dumps(meta, indent=2) + "\n").encode())
    return record
