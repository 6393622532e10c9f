"""Evaluate stored models on datasets and lay results out as the paper's Table 2."""

from __future__ import annotations

import json
import logging
import os
from collections.abc import Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any

from app.dataset.format import write_file_atomic
from app.errors import ModelError
from app.learn.inference import predict_stored
from app.learn.metrics import label_spread, pose_metrics
from app.learn.store import META_FILE, LoadedModel, ModelStore, load_model, read_metadata

if TYPE_CHECKING:
    from app.dataset.reader import TrainingData

log = logging.getLogger(__name__)


def evaluate_model(loaded: LoadedModel, data: TrainingData) -> dict[str, Any]:
    """Metrics of ``loaded`` on every sample of ``data`` (an ``app.dataset.TrainingData``)."""
    t_pred, q_pred = predict_stored(loaded, data.images)
    report = pose_metrics(t_pred, q_pred, data.t_xyz_m, data.q_wxyz, loaded.spec.rotation)
    trained_on = loaded.metadata.get("datasets", {}).get("content_hash")
    report.update(
        {
            "model_dir": str(loaded.model_dir),
            "datasets": list(data.source_dirs),
            "content_hash": data.content_hash,
            "label_spread_m": label_spread(data.t_xyz_m),
            # the same data the model trained on: the numbers include training samples
            "includes_training_data": trained_on == data.content_hash,
        }
    )
    if report["includes_training_data"]:
        log.warning(
            "%s: evaluating on the training data; use a held-out run for honest numbers", loaded.model_dir
        )
    return report


def evaluate_dirs(model_dir: str | os.PathLike, dataset_dirs: Sequence[str | os.PathLike]) -> dict[str, Any]:
    from app.dataset import load_for_training

    loaded = load_model(model_dir)
    return evaluate_model(loaded, load_for_training([str(d) for d in dataset_dirs]))


def record_evaluation(model_dir: str | os.PathLike, report: dict[str, Any]) -> None:
    """Append ``report`` to the model's metadata (``evaluations``); the weights are untouched."""
    folder = Path(model_dir)
    meta = read_metadata(folder)
    meta.setdefault("evaluations", []).append(report)
    write_file_atomic(folder / META_FILE, (json.dumps(meta, indent=2) + "\n").encode())


def results_table(models_root: str | os.PathLike = "models") -> dict[str, Any]:
    """Objects x families: the latest recorded evaluation of each model, else its validation split."""
    models = ModelStore(models_root).list_models()
    if not models:
        raise ModelError(
            f"no models under {models_root}; train one with `python -m app train --dataset DIR` "
            f"or point --models-root at the store"
        )
    cells: dict[str, dict[str, dict[str, Any]]] = {}
    for entry in models:
        meta = entry["metadata"]
        evaluations = [e for e in meta.get("evaluations", []) if not e.get("includes_training_data")]
        if evaluations:
            source, metrics = "evaluation", evaluations[-1]
        else:
            source, metrics = "validation", meta.get("eval", {}).get("validation", {})
        cells.setdefault(entry["object"], {})[entry["family"]] = {
            "translation_error_m": metrics.get("translation_error_m", {}).get("mean"),
            "rotation_error_rad": metrics.get("rotation_error_rad", {}).get("mean"),
            "accuracy": metrics.get("accuracy"),
            "samples": metrics.get("samples"),
            "source": source,
            "arch": meta.get("arch", {}).get("name"),
            "path": entry["path"],
        }
    families = sorted({f for row in cells.values() for f in row})
    return {"objects": sorted(cells), "families": families, "cells": cells}


def format_table(table: dict[str, Any]) -> str:
    """Rows: objects; columns: families; each cell 'mean translation error m / mean rotation error rad'."""
    families = table["families"]
    head = ["object", *[f"{f} (m / rad)" for f in families]]
    rows = [head]
    for obj in table["objects"]:
        row = [obj]
        for fam in families:
            cell = table["cells"][obj].get(fam)
            if cell is None or cell["translation_error_m"] is None:
                row.append("-")
            else:
                mark = "" if cell["source"] == "evaluation" else " v"
                row.append(f"{cell['translation_error_m']:.4f} / {cell['rotation_error_rad']:.3f}{mark}")
        rows.append(row)
    widths = [max(len(r[i]) for r in rows) for i in range(len(head))]
    lines = ["  ".join(c.ljust(w) for c, w in zip(r, widths, strict=True)).rstrip() for r in rows]
    lines.insert(1, "  ".join("-" * w for w in widths))
    lines.append("mean errors; v = on the model's validation split (no separate evaluation recorded)")
    return "\n".join(lines)
