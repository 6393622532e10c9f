"""Where a workflow reads and writes: the data root (P0 files, datasets), the model store, the trials."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any

from app.config.schema import Profile
from app.workflows.p0_store import DEFAULT_DATA_ROOT

DEFAULT_MODELS_ROOT = Path("models")


@dataclass(frozen=True)
class Paths:
    data_root: Path = DEFAULT_DATA_ROOT
    models_root: Path = DEFAULT_MODELS_ROOT
    trials_root: Path = Path("trials")

    @classmethod
    def of(
        cls, profile: Profile, data_root: Any = None, models_root: Any = None, trials_root: Any = None
    ) -> Paths:
        """The given roots; the trials root defaults to the profile's ``trials.log_dir``."""
        return cls(
            Path(DEFAULT_DATA_ROOT if data_root is None else data_root),
            Path(DEFAULT_MODELS_ROOT if models_root is None else models_root),
            Path(profile.trials.log_dir if trials_root is None else trials_root),
        )
