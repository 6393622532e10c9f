"""Grasping: the coarse-to-fine controller (cone approach, planar refine, grasp), its stage models,
the correction checks, measurement fusion, the twin scene of a trial and the grasp verifiers."""

from app.control.grasping.checks import ServoBox
from app.control.grasping.controller import C2FResult, CoarseToFine, ring_capacity
from app.control.grasping.models import (
    STAGE_KEYS,
    FailureKind,
    PredictionEvent,
    StageModel,
    StageRecord,
    load_stage_model,
)
from app.control.grasping.scene import TwinScene, close_accuracy, stage_errors
from app.control.grasping.servo import ArmWithHistory
from app.control.grasping.stages import stage_motion_cfg
from app.control.grasping.verify import Confirm

__all__ = [
    "STAGE_KEYS",
    "ArmWithHistory",
    "C2FResult",
    "CoarseToFine",
    "Confirm",
    "FailureKind",
    "PredictionEvent",
    "ServoBox",
    "StageModel",
    "StageRecord",
    "TwinScene",
    "close_accuracy",
    "load_stage_model",
    "ring_capacity",
    "stage_errors",
    "stage_motion_cfg",
]
