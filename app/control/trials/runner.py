"""Grasp trials, the paper's protocol: a batch of coarse-to-fine attempts, one log line per trial.

Each trial: open the gripper, move to a start pose ``trials.start_height_m`` above P0 with a random
offset (+- ``trials.start_offset_m`` in x and y); on the twin place the object anew (+-
``trials.object_offset_m`` from its taught place, and a yaw within +- ``yaw_range_deg``); then coarse ->
refine -> grasp -> release (:class:`~app.control.grasping.controller.CoarseToFine`) -> return to the start
pose. The record (a :class:`~app.control.trials.record.TrialRecord`, :mod:`app.control.trials.log`) is
on disk before the next trial begins. Trial ``i`` of a batch draws its randomness from ``(seed, i)``
alone, so any trial can be re-run by itself.

On the twin the planar error of each stage is measured against the true P0 of the placed object (P0
moved with the object); on the real cell it is unknown (null).

A failed trial (outcome "failure") with a log gets a contact sheet of the frames its controller acted on
(:mod:`app.control.trials.failure_sheet`), written beside the log before its record, which names it in
``failure_sheet`` (``{"file": name beside the log, "frames": [[stage, frame_seq], ...]}``; a key the
record keeps among its ``extra`` ones). ``TrialOptions.failure_sheets = False`` writes none.
"""

from __future__ import annotations

import datetime as dt
import logging
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from app.config.schema import Profile
from app.control.collection import offset_to_pose
from app.control.grasping import (
    ArmWithHistory,
    C2FResult,
    CoarseToFine,
    Confirm,
    FailureKind,
    PredictionEvent,
    ServoBox,
    StageModel,
    StageRecord,
    TwinScene,
    close_accuracy,
    ring_capacity,
    stage_errors,
    stage_motion_cfg,
)
from app.control.motion import CartesianMotion, guarded_arm
from app.control.p0 import P0
from app.control.trials.failure_sheet import SHEET_FRAMES, render_failure_sheet, sheet_file_name, write_sheet
from app.control.trials.log import TrialLog, summarise
from app.control.trials.record import TrialRecord, TrialStage
from app.errors import AppError, ConfigError, PlanningError, SafetyError
from app.hw.contracts import Cell

log = logging.getLogger(__name__)

PLACE_SETTLE_S = 0.1  # after placing the object, let it come to rest


TRIAL_MODES = ("vision", "blind")


@dataclass
class TrialOptions:
    n: int
    seed: int = 0
    yaw_range_deg: float = 0.0
    fusion: bool = False
    refine: bool = True
    batch_id: str = ""
    mode: str = "vision"  # "blind": the baseline that should fail (no camera: grasp at the taught P0)
    failure_sheets: bool = True  # a failed trial's contact sheet beside the log (only with a log)

    def __post_init__(self) -> None:
        if self.mode not in TRIAL_MODES:
            raise ConfigError(f"trial mode {self.mode!r} is unknown: choose one of {', '.join(TRIAL_MODES)}")
        if not self.batch_id:
            self.batch_id = dt.datetime.now(dt.UTC).strftime("%Y%m%dT%H%M%S.%fZ")


@dataclass(frozen=True)
class TrialProgress:
    index: int  # 0-based, the trial just finished
    n: int
    outcome: str
    failure_kind: FailureKind | None
    successes: int
    planar_error_m: dict[str, float | None]


@dataclass
class BatchResult:
    batch_id: str
    records: list[TrialRecord] = field(default_factory=list)
    cancelled: bool = False

    def summary(self) -> dict[str, Any]:
        return {"batch_id": self.batch_id, **summarise(self.records)}


class TrialRunner:
    """Runs trials on one cell; the CLI and the TUI both drive it."""

    def __init__(
        self, cell: Cell, profile: Profile, p0: P0, coarse: StageModel | None, refine: StageModel | None,
        trial_log: TrialLog | None, *, confirm: Confirm | None = None,
        cancel_event: threading.Event | None = None,
        on_stage: Callable[[str, StageRecord | None], None] | None = None,
        on_prediction: Callable[[PredictionEvent], None] | None = None,
    ) -> None:  # fmt: skip
        self.cell, self.profile, self.p0 = cell, profile, p0
        self.coarse, self.refine = coarse, refine
        self.log = trial_log
        self.confirm, self.on_stage, self.on_prediction = confirm, on_stage, on_prediction
        self.cancel = cancel_event or threading.Event()
        self.history = ArmWithHistory(guarded_arm(cell), ring_capacity(profile))
        t = profile.trials
        period = cell.arm.period_s
        transit_cfg = stage_motion_cfg(
            profile, period, t.transit_speed_mps, profile.controller.rot_speed_radps
        )
        self.transit = CartesianMotion(self.history.safe_arm, transit_cfg, cancel_event=self.cancel)
        self.scene = TwinScene.of(cell.truth, p0, profile)  # None on the real cell

    def run(
        self, options: TrialOptions, progress_cb: Callable[[TrialProgress], None] | None = None
    ) -> BatchResult:
        batch = BatchResult(options.batch_id)
        for index in range(options.n):
            if self.cancel.is_set():
                batch.cancelled = True
                break
            record = self.run_one(index, options)
            batch.records.append(record)
            if record.outcome == "cancelled":
                batch.cancelled = True
            if progress_cb is not None:
                progress_cb(self._progress(index, options.n, batch.records))
            if record.abort_batch:
                raise AppError(f"trial {record.trial_id} stopped the batch: {record.failure_reason}")
        return batch

    def run_one(self, index: int, options: TrialOptions) -> TrialRecord:
        """One trial, logged before it returns (a failure is a record, not an exception)."""
        rng = np.random.default_rng([options.seed, index])
        t = self.profile.trials
        start_offset = rng.uniform(-t.start_offset_m, t.start_offset_m, size=2)
        start_pose = offset_to_pose(self.p0.pose, np.array([*start_offset, t.start_height_m, 0.0]))
        wall_start, cell_start = time.monotonic(), self.cell.clock.now()
        started_utc = dt.datetime.now(dt.UTC).isoformat(timespec="milliseconds")
        self._to_start(start_pose)
        placement = None
        if self.scene is not None:
            placement = self.scene.place(rng, t.object_offset_m, options.yaw_range_deg)
            placement["scene"] = self.scene.show_trial_scene(options.seed, index)
            self.cell.clock.sleep(PLACE_SETTLE_S)
            self.history.refresh()
        self.history.reset_excursion()
        result = self._attempt(options)
        returned = self._return(start_pose, result)
        record = self._record(
            index, options, start_pose, start_offset, placement, result,
            started_utc=started_utc, returned=returned, cell_start=cell_start, wall_start=wall_start,
        )  # fmt: skip
        if self.log is not None:  # None: a runner used only for its moves
            self._failure_sheet(record, result)  # on disk before the record that names it
            self.log.append(record)
        log.info(
            "trial %d/%d: %s%s", index + 1, options.n, record.outcome,
            f" ({record.failure_kind}: {record.failure_reason})" if record.failure_kind else "",
        )  # fmt: skip
        return record

    def _attempt(self, options: TrialOptions) -> C2FResult:
        controller = CoarseToFine(
            self.cell, self.profile, self.p0, self.coarse, self.refine if options.refine else None,
            history=self.history, fusion=options.fusion, blind=options.mode == "blind", confirm=self.confirm,
            cancel_event=self.cancel,
            on_stage=self.on_stage, on_prediction=self.on_prediction,
            keep_frames=SHEET_FRAMES if options.failure_sheets and self.log is not None else 0,
        )  # fmt: skip
        try:
            return controller.run()
        except AppError as exc:  # the arm or the motion core failed, not the grasp: the arm is stopped
            log.error("trial error: %s", exc)
            # the kind as the stages spell it (older logs wrote the class name here: "HardwareError")
            return C2FResult("failure", FailureKind.of_error(exc), str(exc))

    def _failure_sheet(self, record: TrialRecord, result: C2FResult) -> None:
        """Draw a failed trial's acted-on frames beside the log and name the sheet in the record."""
        if record.outcome != "failure" or not result.acted_frames or self.log is None:
            return
        name = sheet_file_name(self.log.path, record.trial_id)
        predictions = sum(s.predictions for s in record.stages if s.name in ("coarse", "refine"))
        title = [
            f"trial {record.trial_id} ({record.index + 1}/{record.n}), {record.object_name}: FAILED, "
            f"{record.failure_kind}: {record.failure_reason}",
            f"{len(result.acted_frames)} of the {predictions} predictions, spread over the attempt (the last "
            "one included)" + ("" if record.true_p0_pose_in_base is not None else "; no ground truth here"),
        ]
        try:
            image = render_failure_sheet(result.acted_frames, record.true_p0_pose_in_base, title)
            write_sheet(self.log.path.parent / name, image)
        except Exception:  # a diagnostic never stops the batch: the record then names no sheet
            log.exception("the failure sheet of trial %s could not be written", record.trial_id)
            return
        record.extra["failure_sheet"] = {
            "file": name,
            "frames": [[f.stage, int(f.frame_seq)] for f in result.acted_frames],
        }

    def _return(self, start_pose: np.ndarray, result: C2FResult) -> bool:
        if result.outcome == "cancelled" or self.cancel.is_set():
            return False
        try:
            self._open_gripper()
            self.move_to(start_pose)
            return True
        except AppError as exc:
            log.error("return to the start pose failed: %s", exc)
            result.failure_reason = (result.failure_reason or "") + f" [return failed: {exc}]"
            return False

    def _to_start(self, start_pose: np.ndarray) -> None:
        """Open the gripper and move to the trial's start. On the twin, an arm a failed grasp left where no
        Cartesian path leads back (a wrist near a singularity after the fingers hit something) is put
        back at its home joints first, as an operator would recover it; on the real cell the error
        stands (the operator recovers the arm with the pendant)."""
        try:
            self._open_gripper()
            self.move_to(start_pose)
        except (PlanningError, SafetyError) as exc:
            if self.scene is None:
                raise
            log.warning("the arm cannot move back to the start (%s): the twin puts it at home first", exc)
            self.history.stop_now()
            self.scene.cell.reset_arm()
            self.history.refresh()
            self._open_gripper()
            self.move_to(start_pose)

    def move_to(self, pose: np.ndarray) -> None:
        """A transit move (trial start, return); from low down it rises first, so it never drags
        through the object after a failed grasp."""
        self.history.refresh()
        here = self.history.tcp_pose()
        if here[2] < pose[2] - 1e-3:
            up = here.copy()
            up[2] = pose[2]
            self.transit.move_to(up)
        self.transit.move_to(pose)

    def _open_gripper(self) -> None:
        g = self.cell.gripper
        g.move(
            min(self.p0.gripper_open_mm, g.max_width_mm),
            min(self.profile.gripper.grip_force_n, g.max_force_n),
        )

    def _record(
        self, index: int, options: TrialOptions, start_pose: np.ndarray, start_offset: np.ndarray,
        placement: dict[str, Any] | None, result: C2FResult, *, started_utc: str, returned: bool,
        cell_start: float, wall_start: float,
    ) -> TrialRecord:  # fmt: skip
        """The trial's record, timed up to now (cell clock and wall clock)."""
        true_p0 = None if placement is None else np.array(placement["true_p0_pose_in_base"])
        stages = [TrialStage.of(s, stage_errors(s.to_dict(), true_p0)) for s in result.stages]
        blind = options.mode == "blind"
        grasp = next((s.to_dict() for s in result.stages if s.name == "grasp"), None)
        t = self.profile.trials
        symmetry = self.cell.truth.grasp_yaw_symmetry_deg if self.cell.truth is not None else 360.0
        accuracy = close_accuracy(grasp, true_p0, t.accuracy_mm, t.accuracy_deg, symmetry)
        arm_ok = self.cell.arm.read_state().motion_allowed
        return TrialRecord(
            batch_id=options.batch_id,
            trial_id=f"{options.batch_id}-{index:04d}",
            index=index,
            n=options.n,
            time_utc=dt.datetime.now(dt.UTC).isoformat(timespec="milliseconds"),
            cell_kind=self.cell.kind,
            profile={
                "name": self.profile.name,
                "hash": self.profile.source_hash,
                "path": self.profile.source_path,
            },
            object_name=self.p0.object_name,
            p0={
                "pose_in_base": list(self.p0.pose_in_base),
                "taught_at": self.p0.taught_at,
                "grasp_depth_m": self.p0.grasp_depth_m,
            },
            models={
                "coarse": None if blind or self.coarse is None else self.coarse.info(),
                "refine": self.refine.info() if options.refine and self.refine and not blind else None,
            },
            fusion=options.fusion,
            refine_enabled=options.refine and self.refine is not None and not blind,
            seed=options.seed,
            trial_seed=[options.seed, index],
            yaw_range_deg=options.yaw_range_deg,
            start_pose_in_base=start_pose.tolist(),
            start_offset_m=start_offset.tolist(),
            placement=placement,
            outcome=result.outcome,
            failure_kind=result.failure_kind,
            failure_reason=result.failure_reason,
            stages=stages,
            verdict=result.verdict_dict(),
            pregrasp_pose_in_base=result.pregrasp_pose_in_base,
            tcp_range_m={"lo": self.history.tcp_lo_m.tolist(), "hi": self.history.tcp_hi_m.tolist()},
            servo_box_m=ServoBox.around_p0(
                self.p0.pose, self.profile.controller, self.profile.safety
            ).to_dict(),
            abort_batch=not arm_ok,  # a protective stop, a lost connection: no further trial can run
            started_utc=started_utc,
            return_ok=returned,
            duration_s=self.cell.clock.now() - cell_start,
            wall_s=time.monotonic() - wall_start,
            mode=options.mode,
            accuracy=accuracy,
        )

    @staticmethod
    def _progress(index: int, n: int, records: list[TrialRecord]) -> TrialProgress:
        last = records[-1]
        errors = {s.name: s.planar_error_m for s in last.stages if s.name in ("coarse", "refine")}
        successes = sum(1 for r in records if r.outcome == "success")
        return TrialProgress(index, n, last.outcome, last.failure_kind, successes, errors)
