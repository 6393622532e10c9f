"""Evaluate: a stored model on datasets (the paper's Table 2 figures), optionally recorded in the model's
metadata, and the model store's objects x families table."""

from __future__ import annotations

import os
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from app.errors import ConfigError
from app.workflows.paths import Paths


def model_dir_of(
    paths: Paths, model: str | os.PathLike | None, object_name: str | None, family: str | None
) -> Path:
    """``model`` itself, or the store's folder of ``object_name`` and ``family`` (one of the two)."""
    if model and (object_name or family):
        raise ConfigError("give either --model MODEL_DIR or --object NAME --family F, not both")
    if model:
        return Path(model)
    if object_name and family:
        return paths.models_root / object_name / family
    raise ConfigError("eval needs --model MODEL_DIR (or --object NAME --family F)")


def evaluate(
    model_dir: Path, dataset_dirs: Sequence[str | os.PathLike], record: bool = False
) -> dict[str, Any]:
    """The model's errors on the datasets; ``record`` appends them to its metadata."""
    from app.learn.evaluate import evaluate_dirs, record_evaluation

    if not dataset_dirs:
        raise ConfigError("eval needs --dataset DIR [DIR ...] (or --table for the model store's table)")
    report = evaluate_dirs(model_dir, [str(d) for d in dataset_dirs])
    if record:
        record_evaluation(model_dir, report)
    return report


def store_table(paths: Paths) -> dict[str, Any]:
    """Every (object, family) model of the store with its recorded figures."""
    from app.learn.evaluate import results_table

    return results_table(paths.models_root)
