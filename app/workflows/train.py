"""Train: a pose network on one or more datasets of one object and family, into the model store
(``MODELS_ROOT/<object>/<family>``) or a given folder; the profile's ``[train]`` with the family's
``[family_train.<family>]`` keys, then the caller's overrides, on top. A set ``cancel`` ends the run
after the current batch (the best epoch so far is stored, the checkpoint kept for ``resume``)."""

from __future__ import annotations

import dataclasses
import os
import threading
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from app.config.schema import Profile, train_config_for
from app.errors import ConfigError, DatasetError
from app.workflows.paths import Paths


@dataclass(frozen=True)
class TrainOutcome:
    result: Any  # app.learn.train.TrainResult
    model_dir: Path
    object_name: str | None
    family: str


def model_location(
    models_root: Path, metas: list[dict[str, Any]], object_name: str | None = None, family: str | None = None,
    out: str | os.PathLike | None = None,
) -> tuple[Path, dict[str, str]]:  # fmt: skip
    """Where the model goes and the names it records: ``out``, else the store's folder of the object and
    family (given, or agreed on by every dataset)."""
    given = {k: v for k, v in (("object", object_name), ("family", family)) if v}
    if out is not None:
        if given:
            raise ConfigError("give either --out MODEL_DIR or --object NAME --family F, not both")
        return Path(out), given
    names = {}
    for key in ("object", "family"):
        found = {str(m.get(key)) for m in metas}
        if key not in given and len(found) != 1:
            raise ConfigError(
                f"the datasets disagree on their {key} ({', '.join(sorted(found))}): train on runs of one "
                "object and family, or name the model with --object NAME --family F or --out MODEL_DIR"
            )
        names[key] = given.get(key) or found.pop()
    return models_root / names["object"] / names["family"], names


def train(
    profile: Profile, paths: Paths, dataset_dirs: Sequence[str | os.PathLike], *,
    object_name: str | None = None, family: str | None = None, out: str | os.PathLike | None = None,
    overrides: dict[str, Any] | None = None, resume: bool = False, cancel: threading.Event | None = None,
    progress: Callable[[Any], None] | None = None, metadata: dict[str, Any] | None = None,
) -> TrainOutcome:  # fmt: skip
    """Train on ``dataset_dirs``; ``progress`` hears each epoch (``app.learn.train.EpochStats``)."""
    from app.dataset import load_for_training
    from app.learn.train import arch_of, train_model
    from app.learn.trainstate import common_meta

    if not dataset_dirs:
        raise DatasetError("select at least one dataset to train on")
    changes = dict(overrides or {})
    cfg = dataclasses.replace(train_config_for(profile, family), **changes)
    arch_of(cfg)  # a typo fails before the data loads
    data = load_for_training([str(d) for d in dataset_dirs])
    folder, names = model_location(paths.models_root, data.metas, object_name, family, out)
    data_family = names.get("family") or common_meta(data.metas, "family")
    cfg = dataclasses.replace(train_config_for(profile, data_family), **changes)
    arch_of(cfg)
    stop = cancel or threading.Event()
    result = train_model(
        data, cfg, folder, callback=progress, stop_requested=stop.is_set, resume=resume,
        metadata={**names, **(metadata or {})},
    )  # fmt: skip
    return TrainOutcome(result, folder, names.get("object"), str(data_family))
