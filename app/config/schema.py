"""The profile schema: one frozen dataclass per section, units in the field names.

A field's metadata carries its allowed range or choices (see ``fields.py``); the loader enforces them.
The sections live in ``app/config/sections/`` by what they configure (hardware, motion, scene, train,
collect, grasping); this module assembles them into ``Profile`` and re-exports every section class, so
``from app.config.schema import CameraConfig`` is the way to reach one.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any

from app.config.fields import choice, section, text
from app.config.sections.collect import (
    CollectConfig,
    ConeFamilyConfig,
    ConeRotFamilyConfig,
    PlanarFamilyConfig,
    PlanarRotFamilyConfig,
)
from app.config.sections.grasping import ControllerConfig, TeachConfig, TrialsConfig
from app.config.sections.hardware import ArmConfig, CameraConfig, GripperConfig
from app.config.sections.motion import MotionConfig, SafetyConfig
from app.config.sections.scene import RandomizeConfig, SceneConfig, SimConfig
from app.config.sections.train import FamilyTrainConfig, TrainConfig, TrainOverrides

__all__ = [
    "ArmConfig",
    "CameraConfig",
    "CollectConfig",
    "ConeFamilyConfig",
    "ConeRotFamilyConfig",
    "ControllerConfig",
    "FamilyTrainConfig",
    "GripperConfig",
    "MotionConfig",
    "Override",
    "PlanarFamilyConfig",
    "PlanarRotFamilyConfig",
    "Profile",
    "RandomizeConfig",
    "SafetyConfig",
    "SceneConfig",
    "SimConfig",
    "TeachConfig",
    "TrainConfig",
    "TrainOverrides",
    "TrialsConfig",
    "train_config_for",
]


@dataclass(frozen=True)
class Override:
    """One value a profile has from code, not from its files: ``key`` as the TOML names it
    ("collect.planar.samples"), the validated value, and why (recorded in the profile's provenance; like
    the hash, equality leaves the reason out)."""

    key: str
    value: Any
    reason: str = field(compare=False)

    def to_json(self) -> dict[str, Any]:
        value = list(self.value) if isinstance(self.value, tuple) else self.value
        return {"key": self.key, "value": value, "reason": self.reason}


@dataclass(frozen=True)
class Profile:
    name: str = text("sim")
    kind: str = choice("sim", ("sim", "real"))
    description: str = text("")
    arm: ArmConfig = section(ArmConfig)
    gripper: GripperConfig = section(GripperConfig)
    camera: CameraConfig = section(CameraConfig)
    motion: MotionConfig = section(MotionConfig)
    safety: SafetyConfig = section(SafetyConfig)
    scene: SceneConfig = section(SceneConfig)
    sim: SimConfig = section(SimConfig)
    train: TrainConfig = section(TrainConfig)
    family_train: FamilyTrainConfig = section(FamilyTrainConfig)
    teach: TeachConfig = section(TeachConfig)
    collect: CollectConfig = section(CollectConfig)
    controller: ControllerConfig = section(ControllerConfig)
    trials: TrialsConfig = section(TrialsConfig)
    randomize: RandomizeConfig = section(RandomizeConfig)
    # provenance (set by the loader and by with_overrides, never by a TOML file): the file loaded, the
    # hash of its files (and of the overrides on top, in turn), and those overrides
    source_path: str = ""
    source_hash: str = ""
    source_overrides: tuple[Override, ...] = ()

    def with_overrides(self, changes: Mapping[str, Mapping[str, Any]], reason: str) -> Profile:
        """This profile with ``changes`` on top: TOML table name -> key -> value, e.g.
        ``{"scene": {"object": "prism"}, "collect.planar": {"samples": 300}}``. The values pass the
        loader's checks (an unknown section or key, a wrong type, a value out of range or not among the
        choices: ConfigError naming ``section.key``, the value and what is allowed, and ``reason``). Each
        value that differs from this profile's is recorded in ``source_overrides`` with ``reason``, and
        ``source_hash`` then covers the files and those values; a change to nothing returns ``self``."""
        from app.config.loader import apply_overrides

        return apply_overrides(self, changes, reason)


def train_config_for(profile: Profile, family: str | None) -> TrainConfig:
    """[train] with the family's [family_train.<family>] keys on top (``family`` as datasets name it:
    "cone-rot"; None or an unknown family: [train] as it is)."""
    overrides = getattr(profile.family_train, (family or "").replace("-", "_"), None)
    if overrides is None:
        return profile.train
    changed = {k: v for k, v in dataclasses.asdict(overrides).items() if v is not None}
    return dataclasses.replace(profile.train, **changed)
