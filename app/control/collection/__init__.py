"""Collection: the scripted trajectory families around P0, the labels (the pose at a frame's instant
back to P0), frame capture beside the motion, and the collection loop."""

from app.control.collection.collect import (
    CollectProgress,
    CollectResult,
    VaryCallback,
    VaryPrompt,
    check_vary,
    collect,
)
from app.control.collection.labels import StateRing, correction_matrix
from app.control.collection.trajectories import FAMILIES, FAMILY_FIELDS, Family, family_config, offset_to_pose

__all__ = [
    "FAMILIES",
    "FAMILY_FIELDS",
    "CollectProgress",
    "CollectResult",
    "Family",
    "StateRing",
    "VaryCallback",
    "VaryPrompt",
    "check_vary",
    "collect",
    "correction_matrix",
    "family_config",
    "offset_to_pose",
]
