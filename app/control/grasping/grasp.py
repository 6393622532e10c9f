"""The grasp: descend the taught depth below the refined pre-grasp pose, close, lift, verify; release.

Moves are blocking jerk-limited ``CartesianMotion`` moves through the same safety gate as the servo,
capped at ``controller.descend_speed_mps``. A descent that cannot arrive (the fingers land on the object)
or a refused move ends the trial with that reason; the motion core has already stopped the arm.
Verification holds the lifted pose for ``controller.hold_s`` and samples the verifier
(:mod:`app.control.grasping.verify`) every few cycles.
"""

from __future__ import annotations

import logging
import math
import threading

import numpy as np

from app.config.schema import Profile
from app.control.grasping.models import FailureKind, StageFailure, StageRecord
from app.control.grasping.servo import ArmWithHistory
from app.control.grasping.stages import stage_motion_cfg
from app.control.grasping.verify import Confirm, GraspVerifier, Verdict, with_operator_confirm
from app.control.motion import CartesianMotion
from app.errors import AppError, HardwareError, PlanningError, SafetyError
from app.hw.contracts import Clock, Gripper

log = logging.getLogger(__name__)

HOLD_SAMPLE_CYCLES = 10  # sample the verifier every 20 ms at 500 Hz
PLACE_CLEARANCE_M = 0.002  # put a held object down this far above where it was picked
# a move of the grasp -> how it fails: it did not arrive (HardwareError), or it was refused
MOVE_FAILURES = {
    "descent": (FailureKind.DESCENT_BLOCKED, FailureKind.DESCENT_REFUSED),
    "lift": (FailureKind.LIFT_BLOCKED, FailureKind.LIFT_REFUSED),
    "place": (FailureKind.PLACE_BLOCKED, FailureKind.PLACE_REFUSED),
    "retreat": (FailureKind.RETREAT_BLOCKED, FailureKind.RETREAT_REFUSED),
    "blind approach": (FailureKind.APPROACH_BLOCKED, FailureKind.APPROACH_REFUSED),
}


def shifted_z(pose: np.ndarray, dz_m: float) -> np.ndarray:
    out = np.array(pose, dtype=float)
    out[2] += dz_m
    return out


class GraspStage:
    def __init__(
        self, history: ArmWithHistory, gripper: Gripper, clock: Clock, profile: Profile,
        cancel: threading.Event, verifier: GraspVerifier, confirm: Confirm | None = None,
    ) -> None:  # fmt: skip
        self.history, self.gripper, self.clock = history, gripper, clock
        self.cfg = profile.controller
        self.force_n = min(profile.gripper.grip_force_n, gripper.max_force_n)
        self.cancel, self.verifier, self.confirm = cancel, verifier, confirm
        motion_cfg = stage_motion_cfg(
            profile, history.safe_arm.period_s, self.cfg.descend_speed_mps, self.cfg.rot_speed_radps
        )
        self.motion = CartesianMotion(history.safe_arm, motion_cfg, cancel_event=cancel)

    def move(self, pose: np.ndarray, what: str) -> None:
        """A blocking move (``what``: a key of MOVE_FAILURES); every way it can fail becomes the trial's
        failure reason."""
        blocked, refused = MOVE_FAILURES[what]
        self.history.refresh()  # a gripper move may have advanced the clock since the last read
        try:
            result = self.motion.move_to(pose)
        except HardwareError as exc:
            raise StageFailure(blocked, f"{what}: {exc}") from exc
        except (SafetyError, PlanningError) as exc:
            raise StageFailure(refused, f"{what}: {exc}") from exc
        if result.cancelled:
            raise StageFailure(FailureKind.CANCELLED, f"{what}: cancelled by the operator")

    def grasp(self, pregrasp_pose: np.ndarray, grasp_depth_m: float) -> tuple[StageRecord, Verdict]:
        """From the refined pre-grasp pose: descend, close, lift, verify. Raises StageFailure."""
        start_s = self.clock.now()
        record = StageRecord("grasp", ok=False, end_reason="")
        grasp_pose = shifted_z(pregrasp_pose, -grasp_depth_m)
        record.extra["grasp_pose_in_base"] = grasp_pose.tolist()
        try:
            self.move(grasp_pose, "descent")
            self.verifier.before_grasp()
            closed = self.gripper.move(self.cfg.close_width_mm, self.force_n, wait=True)
            self.history.refresh()  # the closing took cell time: where the TCP is as the fingers close
            record.extra["close_tcp_pose_in_base"] = self.history.tcp_pose().tolist()
            record.extra["gripper_after_close"] = {
                "width_mm": closed.width_mm,
                "grip_detected": closed.grip_detected,
            }
            self.move(shifted_z(grasp_pose, self.cfg.lift_m), "lift")
            verdict = with_operator_confirm(self.hold_and_verify(), self.confirm)
        except AppError as exc:  # the gripper or the arm failed: the grasp fails with that reason
            self.history.stop_now()
            failure = StageFailure(FailureKind.of_error(exc), f"grasp: {exc}")
            self._close_record(record, failure, start_s)
            raise failure from exc
        except StageFailure as failure:
            self._close_record(record, failure, start_s)
            raise
        record.ok = verdict.success
        record.end_reason = "verified" if verdict.success else FailureKind.NOT_HELD
        record.message = verdict.reason
        record.extra["verdict"] = {"verifier": verdict.verifier, **verdict.details}
        record.duration_s = self.clock.now() - start_s
        record.final_tcp_pose_in_base = self.history.tcp_pose().tolist()
        return record, verdict

    def _close_record(self, record: StageRecord, failure: StageFailure, start_s: float) -> None:
        record.end_reason, record.message = failure.kind, failure.reason
        record.duration_s = self.clock.now() - start_s
        record.final_tcp_pose_in_base = self.history.tcp_pose().tolist()
        failure.record = record

    def hold_and_verify(self) -> Verdict:
        """Hold the lifted pose for ``hold_s``; the first failing sample is the verdict."""
        safe_arm = self.history.safe_arm
        hold_pose = safe_arm.stream_start_pose()
        cycles = max(1, math.ceil(self.cfg.hold_s / safe_arm.period_s))
        for cycle in range(cycles):
            if self.cancel.is_set():
                raise StageFailure(FailureKind.CANCELLED, "verification: cancelled by the operator")
            if cycle % HOLD_SAMPLE_CYCLES == 0 or cycle == cycles - 1:
                reason = self.verifier.check_now()
                if reason is not None:
                    return Verdict(False, reason, self.verifier.name, self.verifier.details())
            safe_arm.servo(hold_pose)
            safe_arm.wait_period()
        reason = self.verifier.check_now()
        return Verdict(reason is None, reason or "", self.verifier.name, self.verifier.details())

    def release(
        self, pregrasp_pose: np.ndarray, grasp_depth_m: float, held: bool, open_width_mm: float
    ) -> StageRecord:
        """Put a held object back down (or just open where the gripper is), then rise to the pre-grasp."""
        start_s = self.clock.now()
        record = StageRecord("release", ok=False, end_reason="")
        try:
            if held:
                self.move(shifted_z(pregrasp_pose, -grasp_depth_m + PLACE_CLEARANCE_M), "place")
            opening = min(open_width_mm, self.gripper.max_width_mm)
            self.gripper.move(opening, self.force_n, wait=True)
            self.move(pregrasp_pose, "retreat")
            record.ok, record.end_reason = True, "released"
        except StageFailure as failure:
            record.end_reason, record.message = failure.kind, failure.reason
            log.warning("release failed: %s", failure.reason)
        except AppError as exc:  # e.g. the gripper did not open: recorded, the arm stopped
            self.history.stop_now()
            record.end_reason, record.message = FailureKind.of_error(exc), str(exc)
            log.warning("release failed: %s", exc)
        record.duration_s = self.clock.now() - start_s
        record.final_tcp_pose_in_base = self.history.tcp_pose().tolist()
        return record
