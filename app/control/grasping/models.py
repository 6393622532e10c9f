"""What the coarse-to-fine controller needs of a model, and the shared records of its stages.

A :class:`StageModel` is a predictor (camera frame -> correction to P0 in the tool frame) with what the
controller checks it against: its label range (widened by the profile's margins), its measurement noise
for fusion, and where it came from (path + weights hash, for the trial log). ``load_stage_model`` builds
one from the model store; tests build one around any callable.
"""

from __future__ import annotations

import contextlib
import logging
import math
import sys
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field
from enum import StrEnum
from typing import Any, Protocol

import numpy as np

from app.control.collection import Family
from app.control.grasping.checks import LabelRange, label_range_of_model
from app.control.grasping.fusion import MeasurementNoise
from app.errors import (
    AppError,
    ConfigError,
    DatasetError,
    HardwareError,
    ModelError,
    PlanningError,
    SafetyError,
)

log = logging.getLogger(__name__)


class CorrectionLike(Protocol):
    @property
    def t_xyz_m(self) -> np.ndarray: ...

    @property
    def q_wxyz(self) -> np.ndarray: ...


Predictor = Callable[[np.ndarray], CorrectionLike]


class FailureKind(StrEnum):
    """Why a trial failed: the machine key of a trial record's ``failure_kind`` (and of a failed stage's
    ``end_reason``). One spelling per kind, snake case; the operator's sentence is the failure reason."""

    CANCELLED = "cancelled"  # the operator stopped it (the outcome is "cancelled", not a failure)
    TIMEOUT = "timeout"  # a visual stage did not finish within its timeout
    STALE_FRAMES = "stale_frames"  # the camera delivered no fresh frame for controller.stale_timeout_s
    BAD_PREDICTION = "bad_prediction"  # a correction outside the model's label range (or not finite)
    OUTSIDE_BOX = "outside_box"  # a servo target outside the servo box around P0
    NOT_HELD = "not_held"  # the grasp closed but the verifier found no object in the fingers
    DESCENT_BLOCKED = "descent_blocked"  # a grasp move did not arrive (the fingers met something) ...
    LIFT_BLOCKED = "lift_blocked"
    PLACE_BLOCKED = "place_blocked"
    RETREAT_BLOCKED = "retreat_blocked"
    APPROACH_BLOCKED = "approach_blocked"  # the blind baseline's move to the taught P0
    DESCENT_REFUSED = "descent_refused"  # ... or the safety filter / the planner refused it
    LIFT_REFUSED = "lift_refused"
    PLACE_REFUSED = "place_refused"
    RETREAT_REFUSED = "retreat_refused"
    APPROACH_REFUSED = "approach_refused"
    HARDWARE_ERROR = "hardware_error"  # an error the devices raised (app.errors), by its class
    SAFETY_ERROR = "safety_error"
    PLANNING_ERROR = "planning_error"
    CONFIG_ERROR = "config_error"
    DATASET_ERROR = "dataset_error"
    MODEL_ERROR = "model_error"
    APP_ERROR = "app_error"  # any other AppError

    @classmethod
    def of_error(cls, exc: BaseException) -> FailureKind:
        """``HardwareError`` -> ``hardware_error``: the kind of an error the devices or the motion core
        raised (a subclass counts as its base in app.errors, e.g. a StaleFrameError as hardware_error)."""
        for error_type, kind in _ERROR_KINDS:
            if isinstance(exc, error_type):
                return kind
        return cls.APP_ERROR

    @classmethod
    def parse(cls, value: str) -> FailureKind:
        """The kind of a stored value. Trial logs written before this enum existed spelled the errors the
        runner caught by their class name ("HardwareError", "SafetyError", ...) while the stages wrote
        "hardware_error": those old spellings read back as the one kind. ValueError for anything else."""
        try:
            return cls(value)
        except ValueError:
            if value in _LEGACY_KINDS:
                return _LEGACY_KINDS[value]
            raise ValueError(f"{value!r} is not a failure kind ({', '.join(cls)})") from None


_ERROR_KINDS: tuple[tuple[type[AppError], FailureKind], ...] = (
    (HardwareError, FailureKind.HARDWARE_ERROR),
    (SafetyError, FailureKind.SAFETY_ERROR),
    (PlanningError, FailureKind.PLANNING_ERROR),
    (ConfigError, FailureKind.CONFIG_ERROR),
    (DatasetError, FailureKind.DATASET_ERROR),
    (ModelError, FailureKind.MODEL_ERROR),
)
# Old trial logs: the runner wrote type(exc).__name__ for an error outside the stages ("HardwareError"
# where a stage wrote "hardware_error"); those spellings read back as today's kind.
_LEGACY_KINDS: dict[str, FailureKind] = {
    "HardwareError": FailureKind.HARDWARE_ERROR,
    "SafetyError": FailureKind.SAFETY_ERROR,
    "PlanningError": FailureKind.PLANNING_ERROR,
    "ConfigError": FailureKind.CONFIG_ERROR,
    "DatasetError": FailureKind.DATASET_ERROR,
    "ModelError": FailureKind.MODEL_ERROR,
    "AppError": FailureKind.APP_ERROR,
}


class StageFailure(Exception):
    """A stage ended the trial: ``kind`` is the machine key, ``reason`` the operator's sentence."""

    def __init__(self, kind: FailureKind, reason: str, immediate_stop: bool = False) -> None:
        super().__init__(reason)
        self.kind = kind
        self.reason = reason
        self.immediate_stop = immediate_stop  # stop the arm now instead of braking along the stream
        self.record: StageRecord | None = None  # the stage's record, attached where it ended


@dataclass
class StageModel:
    family: Family  # a family name (str) is taken too
    predict: Predictor
    label_range: LabelRange  # margins included: a correction outside stops the trial
    noise: MeasurementNoise
    model_dir: str = ""
    weights_sha256: str = ""

    def __post_init__(self) -> None:
        self.family = Family.parse(self.family)

    @property
    def with_yaw(self) -> bool:
        return self.family.has_yaw

    def info(self) -> dict[str, Any]:
        return {
            "family": self.family,
            "path": self.model_dir,
            "weights_sha256": self.weights_sha256,
            "label_range": self.label_range.to_dict(),
            "noise": {"sigma_m": self.noise.sigma_m, "sigma_rad": self.noise.sigma_rad},
        }


@contextlib.contextmanager
def inference_threads(threads: int) -> Iterator[None]:
    """Torch's intra-op threads for the loop's batch-of-one inference, restored afterwards.

    On a 2-core machine under load, two threads made a 32 px prediction 5-20x slower than one (thread
    hand-offs dominate such small tensors). ``threads = 0`` or a process without torch: no change.
    """
    torch = sys.modules.get("torch")
    if torch is None or threads <= 0:
        yield
        return
    before = torch.get_num_threads()
    torch.set_num_threads(threads)
    try:
        yield
    finally:
        torch.set_num_threads(before)


def widen_for_controller(label_range: LabelRange, controller_cfg: Any) -> LabelRange:
    return label_range.widened(
        controller_cfg.label_margin_fraction,
        controller_cfg.label_margin_m,
        math.radians(controller_cfg.label_margin_deg),
    )


def load_stage_model(store: Any, object_name: str, family: str, controller_cfg: Any) -> StageModel:
    """The (object, family) model of a :class:`~app.learn.store.ModelStore`, ready for the loop."""
    from app.learn.inference import PoseCorrector

    loaded = store.get(object_name, family)
    meta = loaded.metadata
    limits = label_range_of_model(meta, loaded.model_dir)
    corrector = PoseCorrector(loaded)
    return StageModel(
        family=Family.parse(family),
        predict=corrector.predict,
        label_range=widen_for_controller(limits, controller_cfg),
        noise=MeasurementNoise.from_metadata(meta, corrector.yaw_period_rad),
        model_dir=str(loaded.model_dir),
        weights_sha256=str(meta.get("weights_sha256", "")),
    )


@dataclass
class PredictionEvent:
    """One frame's prediction as the loop used it (the TUI's per-frame callback gets these)."""

    stage: str
    frame_seq: int
    frame_timestamp_s: float
    t_xyz_m: np.ndarray  # the correction, tool frame at the frame's instant
    q_wxyz: np.ndarray
    measured_target_in_base: np.ndarray  # the correction composed with the TCP pose at the frame
    target_in_base: np.ndarray  # what the servo was told to follow (fused, clamped)
    latency_s: float


@dataclass
class StageRecord:
    """How a stage ended: the trial log keeps one per stage."""

    name: str
    ok: bool
    end_reason: str  # converged / safety_height / timeout / ... or the failure kind
    message: str = ""
    predictions: int = 0
    cycles: int = 0
    duration_s: float = 0.0  # cell clock
    final_tcp_pose_in_base: list[float] = field(default_factory=list)
    final_target_in_base: list[float] = field(default_factory=list)
    last_t_xyz_m: list[float] = field(default_factory=list)
    last_q_wxyz: list[float] = field(default_factory=list)
    extra: dict[str, Any] = field(default_factory=dict)

    def to_dict(self) -> dict[str, Any]:
        return {**{key: getattr(self, key) for key in STAGE_KEYS}, **self.extra}


# A stage's own fields, in the order its dict and the trial log have always listed them (``extra``
# follows). The trial log's ``TrialStage`` carries the same fields.
STAGE_KEYS = (
    "name", "ok", "end_reason", "message", "predictions", "cycles", "duration_s",
    "final_tcp_pose_in_base", "final_target_in_base", "last_t_xyz_m", "last_q_wxyz",
)  # fmt: skip
