"""Coarse-to-fine grasping: coarse approach -> planar refinement -> grasp -> verify -> release.

    controller = CoarseToFine(cell, profile, p0, coarse_model, refine_model)
    result = controller.run()          # from where the arm is (a trial's start pose, above P0)

- Coarse approach (cone model): closed loop on the camera, each new frame moves the streaming servo's
  target (:mod:`app.control.grasping.servo`, :class:`~app.control.grasping.stages.CoarsePolicy`).
- Planar refinement (planar / planar-rot model) at P0's height (never below the safety height).
- Grasp (:mod:`app.control.grasping.grasp`): descend ``p0.grasp_depth_m`` below the refined pose, close with
  the profile's force, lift, verify (:mod:`app.control.grasping.verify`), then put the object back and rise.

Every prediction is sanity-checked before it moves the arm; a failure ends the run with a kind and a
reason in the result (never an exception for a failed grasp). ``cancel_event`` is checked every cycle;
the arm is stopped in ``finally``. ``on_stage(name, record_or_None)`` fires at each stage start (None)
and end; ``on_prediction(PredictionEvent)`` fires for every frame used. The TUI runs this in a worker.
With ``keep_frames`` > 0 the result's ``acted_frames`` holds up to that many of the frames the visual
stages acted on, spread over the attempt (:class:`~app.control.grasping.servo.ActedFrames`): the trial
runner draws them into a failure contact sheet.
"""

from __future__ import annotations

import logging
import math
import threading
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from app.config.schema import Profile
from app.control.grasping.checks import ServoBox
from app.control.grasping.grasp import GraspStage
from app.control.grasping.models import (
    FailureKind,
    PredictionEvent,
    StageFailure,
    StageModel,
    StageRecord,
    inference_threads,
)
from app.control.grasping.servo import ActedFrame, ActedFrames, ArmWithHistory, ServoContext, VisualServo
from app.control.grasping.stages import CoarsePolicy, RefinePolicy, oriented_target, stage_motion_cfg
from app.control.grasping.verify import Confirm, GraspVerifier, Verdict, build_verifier
from app.control.motion import guarded_arm
from app.control.p0 import P0
from app.errors import ConfigError
from app.hw.contracts import Cell

log = logging.getLogger(__name__)

StageCallback = Callable[[str, StageRecord | None], None]


@dataclass
class C2FResult:
    outcome: str  # "success", "failure" or "cancelled"
    failure_kind: FailureKind | None
    failure_reason: str | None
    stages: list[StageRecord] = field(default_factory=list)
    verdict: Verdict | None = None
    pregrasp_pose_in_base: list[float] = field(default_factory=list)
    acted_frames: list[ActedFrame] = field(default_factory=list)  # not in to_dict(): images

    @property
    def success(self) -> bool:
        return self.outcome == "success"

    def stage(self, name: str) -> StageRecord | None:
        return next((s for s in self.stages if s.name == name), None)

    def verdict_dict(self) -> dict[str, Any] | None:
        """The verdict as the trial log keeps it (success, reason, verifier and its details)."""
        if self.verdict is None:
            return None
        v = self.verdict
        return {"success": v.success, "reason": v.reason, "verifier": v.verifier, **v.details}

    def to_dict(self) -> dict[str, Any]:
        return {
            "outcome": self.outcome,
            "failure_kind": self.failure_kind,
            "failure_reason": self.failure_reason,
            "stages": [s.to_dict() for s in self.stages],
            "verdict": self.verdict_dict(),
            "pregrasp_pose_in_base": self.pregrasp_pose_in_base,
        }


def ring_capacity(profile: Profile) -> int:
    """Enough arm states to reach back past the oldest frame the loop accepts."""
    return max(200, math.ceil(2.0 * profile.camera.max_frame_age_s / profile.motion.period_s) + 50)


class CoarseToFine:
    """One grasp attempt on a cell (twin or real, the device contracts only)."""

    def __init__(
        self, cell: Cell, profile: Profile, p0: P0, coarse: StageModel | None,
        refine: StageModel | None = None, *,
        history: ArmWithHistory | None = None, fusion: bool | None = None, blind: bool = False,
        verifier: GraspVerifier | None = None, confirm: Confirm | None = None,
        cancel_event: threading.Event | None = None, on_stage: StageCallback | None = None,
        on_prediction: Callable[[PredictionEvent], None] | None = None, keep_frames: int = 0,
    ) -> None:  # fmt: skip
        self.cell, self.profile, self.p0 = cell, profile, p0
        self.keep_frames = keep_frames  # acted-on frames kept in the result (0: none)
        self.cfg = profile.controller
        self.coarse, self.refine = coarse, refine
        self.history = history or ArmWithHistory(guarded_arm(cell), ring_capacity(profile))
        self.fusion = self.cfg.fusion if fusion is None else bool(fusion)
        self.blind = blind  # the baseline that should fail: no camera, grasp at the taught P0
        if coarse is None and not blind:
            raise ConfigError(
                "a coarse-to-fine attempt needs the coarse stage's model (only --blind runs without)"
            )
        self.cancel = cancel_event or threading.Event()
        self.on_stage = on_stage
        self.box = ServoBox.around_p0(p0.pose, self.cfg, profile.safety)
        self.ctx = ServoContext(
            self.history, cell.camera, cell.clock, self.box, profile.camera.max_frame_age_s,
            self.cfg.stale_timeout_s, self.cancel, on_prediction,
        )  # fmt: skip
        verifier = verifier or build_verifier(
            self.cfg.verifier, cell, self.history.tcp_pose, self.cfg, profile.trials.object_width_mm
        )
        self.grasp_stage = GraspStage(
            self.history, cell.gripper, cell.clock, profile, self.cancel, verifier, confirm
        )
        self.height_m = max(self.cfg.safety_height_m, float(p0.pose[2]))
        if p0.pose[2] < self.cfg.safety_height_m:
            log.warning(
                "P0 (z = %.3f m) lies below controller.safety_height_m = %.3f m: the refinement runs at the "
                "safety height, off the planar model's training height", p0.pose[2], self.cfg.safety_height_m,
            )  # fmt: skip

    def run(self) -> C2FResult:
        """Coarse -> refine -> grasp -> release from the current arm pose; the arm ends at rest."""
        with inference_threads(self.cfg.inference_threads):
            return self._run()

    def _run(self) -> C2FResult:
        result = C2FResult("failure", None, None)
        grasping = False
        self.ctx.frames = ActedFrames(self.keep_frames) if self.keep_frames > 0 else None
        try:
            pregrasp = self._visual_stages(result)
            result.pregrasp_pose_in_base = pregrasp.tolist()
            grasping = True
            record, verdict = self._run_stage(
                "grasp", lambda: self.grasp_stage.grasp(pregrasp, self.p0.grasp_depth_m)
            )
            result.stages.append(record)
            result.verdict = verdict
            result.stages.append(
                self._run_stage("release", lambda: self.grasp_stage.release(
                    pregrasp, self.p0.grasp_depth_m, verdict.success, self.p0.gripper_open_mm))
            )  # fmt: skip
            if verdict.success:
                result.outcome = "success"
            else:
                result.failure_kind, result.failure_reason = FailureKind.NOT_HELD, verdict.reason
        except StageFailure as failure:
            self._fail(result, failure, grasping)
        finally:
            self.history.stop_now()
            if self.ctx.frames is not None:
                result.acted_frames = self.ctx.frames.frames()
        log.info(
            "grasp attempt: %s%s",
            result.outcome,
            f" ({result.failure_reason})" if result.failure_reason else "",
        )
        return result

    def _run_stage(self, name: str, body: Callable[[], Any]) -> Any:
        if self.on_stage is not None:
            self.on_stage(name, None)
        out = body()
        if self.on_stage is not None:
            self.on_stage(name, out[0] if isinstance(out, tuple) else out)
        return out

    def _blind_stage(self, result: C2FResult) -> np.ndarray:
        """The blind baseline: straight to the taught P0 (at the refinement height), no camera, no model.
        Where it grasps as often as vision does, the condition measures the gripper, not vision."""
        start_s = self.cell.clock.now()
        pregrasp = np.array(self.p0.pose, dtype=float)
        pregrasp[2] = self.height_m
        record = StageRecord("blind", ok=False, end_reason="")
        result.stages.append(record)
        if self.on_stage is not None:
            self.on_stage("blind", None)
        try:
            self.grasp_stage.move(pregrasp, "blind approach")
        except StageFailure as failure:
            record.end_reason, record.message = failure.kind, failure.reason
            failure.record = record
            raise
        finally:
            record.duration_s = self.cell.clock.now() - start_s
            record.final_tcp_pose_in_base = self.history.tcp_pose().tolist()
        record.ok, record.end_reason = True, "at_p0"
        record.extra["pregrasp_pose_in_base"] = pregrasp.tolist()
        if self.on_stage is not None:
            self.on_stage("blind", record)
        return pregrasp

    def _visual_stages(self, result: C2FResult) -> np.ndarray:
        """Coarse approach, then refinement; returns the pre-grasp pose to descend from."""
        if self.blind:
            return self._blind_stage(result)
        period = self.history.safe_arm.period_s
        coarse_cfg = stage_motion_cfg(
            self.profile, period, self.cfg.coarse_speed_mps, self.cfg.rot_speed_radps
        )
        assert self.coarse is not None  # checked in __init__: only the blind baseline runs without
        policy = CoarsePolicy(self.cfg, self.coarse.with_yaw)
        servo = VisualServo(self.ctx, policy, self.coarse, coarse_cfg, self.cfg.coarse_timeout_s, self.fusion)
        result.stages.append(self._run_stage("coarse", servo.run))
        pregrasp = self._pregrasp_from(servo, result.stages[-1])
        if self.refine is None:
            return pregrasp
        refine_cfg = stage_motion_cfg(
            self.profile, period, self.cfg.refine_speed_mps, self.cfg.rot_speed_radps
        )
        refine_policy = RefinePolicy(self.cfg, self.height_m, self.refine.with_yaw)
        servo = VisualServo(
            self.ctx, refine_policy, self.refine, refine_cfg, self.cfg.refine_timeout_s, self.fusion
        )
        try:
            result.stages.append(self._run_stage("refine", servo.run))
        except StageFailure as failure:
            if (
                failure.kind != FailureKind.TIMEOUT
                or self.cfg.refine_on_limit != "grasp"
                or servo.estimate is None
            ):
                raise
            log.warning("refinement limit reached; grasping anyway (controller.refine_on_limit = 'grasp')")
            assert failure.record is not None  # every stage failure carries its stage's record
            result.stages.append(failure.record)
        return self._pregrasp_from(servo, result.stages[-1])

    def _pregrasp_from(self, servo: VisualServo, record: StageRecord) -> np.ndarray:
        """The estimate of P0 at the stage's end, at the refinement height, tool orientation kept."""
        estimate = servo.estimate if servo.estimate is not None else self.history.tcp_pose()
        position = np.array([estimate[0], estimate[1], self.height_m])
        pose = oriented_target(position, estimate, servo.start_pose, servo.model.with_yaw)
        record.extra["pregrasp_pose_in_base"] = pose.tolist()
        return pose

    def _fail(self, result: C2FResult, failure: StageFailure, grasping: bool) -> None:
        record = getattr(failure, "record", None)
        if record is not None and record not in result.stages:
            result.stages.append(record)
        result.outcome = "cancelled" if failure.kind == FailureKind.CANCELLED else "failure"
        result.failure_kind, result.failure_reason = failure.kind, failure.reason
        if self.on_stage is not None and record is not None:
            self.on_stage(record.name, record)
        if grasping and failure.kind != FailureKind.CANCELLED and result.pregrasp_pose_in_base:
            # open and rise, so the next attempt starts clear of the object
            pregrasp = np.array(result.pregrasp_pose_in_base)
            self.history.stop_now()
            result.stages.append(
                self.grasp_stage.release(pregrasp, self.p0.grasp_depth_m, False, self.p0.gripper_open_mm)
            )
