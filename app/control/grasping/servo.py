"""The visual servo loop shared by the coarse approach and the planar refinement.

One control cycle per :meth:`ServoStream.step`. Whenever the camera has a new frame, the stage's model
predicts the correction to P0, the correction is sanity-checked (:mod:`app.control.grasping.checks`),
composed
with the TCP pose *at the frame's capture instant* (interpolated from the state ring, as the labels
were) into a measurement of P0 in the base frame, optionally fused (:mod:`app.control.grasping.fusion`),
shaped by
the stage's policy into a servo target, checked against the servo box, and handed to the jerk-limited
stream. A bad prediction or target stops the arm at once (nothing of it is sent); a cancel, a timeout or
a stage end brakes the stream to rest. Stale frames pause the servo (brake, hold) and stop the trial
after ``controller.stale_timeout_s``.

With ``ServoContext.frames`` set, every frame the loop acts on (its prediction made; kept also when that
prediction or its target stopped the stage) goes, downscaled to the dataset's storage size, into a
bounded :class:`ActedFrames` spread over the whole attempt: the failure contact sheets draw them.
"""

from __future__ import annotations

import logging
import threading
from collections.abc import Callable
from dataclasses import dataclass
from typing import Protocol

import numpy as np

from app.config.schema import MotionConfig
from app.control.collection import StateRing, correction_matrix
from app.control.grasping.checks import ServoBox, check_correction
from app.control.grasping.fusion import TargetEstimator
from app.control.grasping.models import FailureKind, PredictionEvent, StageFailure, StageModel, StageRecord
from app.control.motion import GuardedArm, ServoStream
from app.dataset import STORAGE_SIZE, to_storage
from app.errors import AppError, HardwareError
from app.geometry import apply_relative
from app.hw.contracts import ArmState, Camera, Clock, Frame

log = logging.getLogger(__name__)

REST_SPEED_MPS = 0.005  # after a stop, the arm counts as at rest below this TCP speed
REST_TIMEOUT_S = 0.5
ACTED_FRAMES = 12  # frames kept per attempt for the failure contact sheet (~58 kB each at 160x120)


class ArmWithHistory:
    """The cell's guarded arm plus a ring of recent arm states: the TCP pose at any recent instant."""

    def __init__(self, guard: GuardedArm, capacity_cycles: int = 500) -> None:
        self.ring = StateRing(capacity_cycles)
        self.tcp_lo_m: np.ndarray = np.full(3, np.inf)
        self.tcp_hi_m: np.ndarray = np.full(3, -np.inf)
        self.safe_arm = guard
        guard.add_listener(self._on_state)  # held weakly: the ring lives as long as this object
        self.reset_excursion()

    def _on_state(self, state: ArmState) -> None:
        self.ring.push(state)
        p = np.asarray(state.tcp_pose_in_base[:3], dtype=float)
        self.tcp_lo_m = np.minimum(self.tcp_lo_m, p)
        self.tcp_hi_m = np.maximum(self.tcp_hi_m, p)

    def reset_excursion(self) -> None:
        """Start a new record of the lowest/highest TCP coordinates seen (per trial)."""
        self.tcp_lo_m = np.full(3, np.inf)
        self.tcp_hi_m = np.full(3, -np.inf)

    def refresh(self) -> None:
        """Read the arm state anew. Call it after anything else advanced the cell clock (a gripper move,
        a sleep): the gate reuses a state read within one cycle, and on the twin's fast clock a whole
        gripper stroke fits in that wall-clock window."""
        self.safe_arm.read_state()

    def tcp_pose(self) -> np.ndarray:
        return np.array(self.safe_arm.cycle_state().tcp_pose_in_base, dtype=float)

    def pose_at(self, timestamp_s: float) -> np.ndarray | None:
        """The TCP pose at a frame's instant; None if the ring no longer reaches back that far."""
        try:
            at = self.ring.pose_at(timestamp_s)
        except HardwareError:
            return None
        return self.tcp_pose() if at is None else at.tcp_pose_in_base

    def stop_now(self) -> None:
        """Stop the arm where it is (no braking stream): after a refused prediction."""
        try:
            self.safe_arm.stop()
        except Exception:  # the reason we stop matters more than a failing stop call
            log.exception("stopping the arm failed")


@dataclass
class ActedFrame:
    """One frame the servo acted on: its image, the prediction made from it
    (the correction to P0 in the tool frame at the frame's instant) and the TCP pose at that instant
    (None only where the state ring no longer reached back that far)."""

    stage: str
    frame_seq: int
    frame_timestamp_s: float
    image: np.ndarray  # (H, W, 3) uint8 RGB; once kept by ActedFrames a copy at most STORAGE_SIZE
    t_xyz_m: np.ndarray
    q_wxyz: np.ndarray
    tcp_pose_in_base: np.ndarray | None
    refused: str = ""  # the failure kind when this frame's prediction or target stopped the stage


class ActedFrames:
    """``capacity`` acted-on frames (all, when fewer) spread evenly over an attempt, the newest among them.

    Frame ``i`` (counted over the attempt, all stages) is held while ``i`` is a multiple of the stride;
    when more than ``2 * (capacity - 1)`` are held every other is dropped and the stride doubles, so at
    most ``2 * capacity - 1`` images are held (1.3 MB at 160 x 120 for 12). :meth:`frames` picks
    ``capacity - 1`` of them evenly and adds the newest, so the frame that ended the attempt is always
    there. Only a held frame is downscaled and copied at once (:func:`thumbnail`: 3 us at 160 x 120, 0.6
    ms from 640 x 480), ever fewer as the stride grows; the newest is held by reference (the camera's
    frames are shared read-only, never refilled) and downscaled when :meth:`frames` is read."""

    def __init__(self, capacity: int = ACTED_FRAMES) -> None:
        if capacity < 1:
            raise ValueError(f"keep at least 1 acted-on frame, got {capacity}")
        self.capacity = capacity
        self.count = 0  # frames offered
        self._held: list[ActedFrame] = []
        self._stride = 1
        self._last: ActedFrame | None = None
        self._last_copied = False  # the newest frame's image is its own copy (not the camera's array)

    def add(self, frame: ActedFrame) -> None:
        held = self.capacity > 1 and self.count % self._stride == 0
        if held:
            frame.image = thumbnail(frame.image)
            self._held.append(frame)
            if len(self._held) > 2 * (self.capacity - 1):
                self._held = self._held[::2]
                self._stride *= 2
        self.count += 1
        self._last, self._last_copied = frame, held

    def frames(self) -> list[ActedFrame]:
        """``min(capacity, count)`` frames in the order the servo used them, the newest last."""
        if self._last is None:
            return []
        last = self._last
        earlier = [f for f in self._held if f is not last]
        n = self.capacity - 1
        if len(earlier) > n:
            picks = np.unique(np.round(np.linspace(0, len(earlier) - 1, n)).astype(int))
            earlier = [earlier[i] for i in picks]
        if not self._last_copied:
            last.image = thumbnail(last.image)  # held by reference until now
            self._last_copied = True
        return [*earlier, last]


def thumbnail(image: np.ndarray) -> np.ndarray:
    """A copy of a camera image no larger than the dataset's storage size (what the model input came from)."""
    image = np.asarray(image)
    if image.shape[1] > STORAGE_SIZE[0] or image.shape[0] > STORAGE_SIZE[1]:
        return to_storage(image)
    return np.array(image, dtype=np.uint8, copy=True)


@dataclass
class ServoContext:
    history: ArmWithHistory
    camera: Camera
    clock: Clock
    box: ServoBox
    max_frame_age_s: float
    stale_timeout_s: float
    cancel: threading.Event
    on_prediction: Callable[[PredictionEvent], None] | None = None
    frames: ActedFrames | None = None  # where the acted-on frames go (None: none kept)


class StagePolicy(Protocol):
    name: str

    def command(self, estimate_in_base: np.ndarray, start_pose_in_base: np.ndarray) -> np.ndarray:
        """The servo target for the current estimate of P0."""

    def converged(
        self, t_xyz_m: np.ndarray, q_wxyz: np.ndarray, frame_pose_in_base: np.ndarray
    ) -> str | None:
        """An end reason when this prediction (made at ``frame_pose_in_base``) completes the stage."""

    def reached(self, tcp_pose_in_base: np.ndarray) -> str | None:
        """An end reason when the TCP itself completes the stage (checked every cycle)."""


def _stale_reason(frame: Frame | None, now_s: float, max_age_s: float) -> str | None:
    if frame is None:
        return "the camera has delivered no frame yet"
    age = frame.age_s(now_s)
    if age > max_age_s:
        return f"the newest camera frame is {age * 1e3:.0f} ms old (camera.max_frame_age_s = {max_age_s} s)"
    return None


class VisualServo:
    """Runs one stage: ``run()`` returns its record or raises :class:`StageFailure` (record attached)."""

    def __init__(
        self, ctx: ServoContext, policy: StagePolicy, model: StageModel, motion_cfg: MotionConfig,
        timeout_s: float, fusion: bool,
    ) -> None:  # fmt: skip
        self.ctx, self.policy, self.model = ctx, policy, model
        self.stream = ServoStream(ctx.history.safe_arm, motion_cfg)
        self.estimator = TargetEstimator(fusion, model.noise)
        self.timeout_s = timeout_s
        self.record = StageRecord(policy.name, ok=False, end_reason="")
        self.estimate: np.ndarray | None = None

    def run(self) -> StageRecord:
        ctx, record = self.ctx, self.record
        start_s = ctx.clock.now()
        ctx.history.refresh()
        self.start_pose = ctx.history.safe_arm.stream_start_pose()
        try:
            end = self._loop(start_s)
        except StageFailure as failure:
            self._halt(failure.immediate_stop)
            self._finish(start_s, ok=False, end_reason=failure.kind, message=failure.reason)
            failure.record = record
            raise
        except AppError as exc:  # the arm, camera or model failed mid-stage: keep the stage's record
            ctx.history.stop_now()
            kind = FailureKind.of_error(exc)
            self._finish(start_s, ok=False, end_reason=kind, message=str(exc))
            stage_failure = StageFailure(kind, f"{self.policy.name}: {exc}", immediate_stop=True)
            stage_failure.record = record
            raise stage_failure from exc
        except BaseException:
            ctx.history.stop_now()
            raise
        self._halt(immediate=False)
        return self._finish(start_s, ok=True, end_reason=end)

    def _loop(self, start_s: float) -> str:
        ctx, stale_since = self.ctx, None
        # only frames captured after the stage began count (the last one may predate a brake)
        first = ctx.camera.latest()
        last_seq = None if first is None else first.seq
        while True:
            if ctx.cancel.is_set():
                raise StageFailure(FailureKind.CANCELLED, f"{self.policy.name}: cancelled by the operator")
            now = ctx.clock.now()
            if now - start_s > self.timeout_s:
                raise StageFailure(
                    FailureKind.TIMEOUT, f"{self.policy.name} did not finish within {self.timeout_s:.1f} s "
                    f"({self.record.predictions} predictions): the object may be outside the trained region",
                )  # fmt: skip
            frame = ctx.camera.latest()
            stale = _stale_reason(frame, now, ctx.max_frame_age_s)
            if stale is not None:
                stale_since = self._pause(stale, now if stale_since is None else stale_since, now)
                continue
            stale_since = None
            assert frame is not None  # a missing frame is stale (above)
            if frame.seq != last_seq:
                last_seq = frame.seq
                end = self._use_frame(frame)
                if end is not None:
                    return end
            end = self.policy.reached(ctx.history.tcp_pose())
            if end is not None:
                return end
            self.stream.step()
            self.record.cycles += 1

    def _pause(self, why: str, since_s: float, now_s: float) -> float:
        """Hold still while frames are stale; stop the trial when it lasts too long."""
        if since_s == now_s:
            log.warning("%s: %s; the servo pauses", self.policy.name, why)
        if self.stream.active:
            self.stream.stop()  # brake to rest and hold
        if now_s - since_s > self.ctx.stale_timeout_s:
            raise StageFailure(
                FailureKind.STALE_FRAMES, f"{why} for {now_s - since_s:.2f} s (controller.stale_timeout_s = "
                f"{self.ctx.stale_timeout_s} s): check the camera connection and its frame rate",
            )  # fmt: skip
        self.ctx.clock.sleep(self.ctx.history.safe_arm.period_s)
        self.ctx.history.refresh()
        return since_s

    def _use_frame(self, frame: Frame) -> str | None:
        ctx, record = self.ctx, self.record
        correction = self.model.predict(frame.image)
        t, q = np.asarray(correction.t_xyz_m, dtype=float), np.asarray(correction.q_wxyz, dtype=float)
        record.predictions += 1
        record.last_t_xyz_m, record.last_q_wxyz = t.tolist(), q.tolist()
        reason = check_correction(t, q, self.model.label_range)
        pose = ctx.history.pose_at(frame.timestamp_s)
        acted = None
        if ctx.frames is not None and (pose is not None or reason is not None):
            acted = ActedFrame(
                self.policy.name, frame.seq, frame.timestamp_s, frame.image, t.copy(), q.copy(),
                None if pose is None else np.array(pose, dtype=float),
            )  # fmt: skip
            ctx.frames.add(acted)
        if reason is not None:
            if acted is not None:
                acted.refused = FailureKind.BAD_PREDICTION
            raise StageFailure(
                FailureKind.BAD_PREDICTION, f"{self.policy.name}: {reason}", immediate_stop=True
            )
        if pose is None:
            log.debug("frame %d is older than the state ring: skipped", frame.seq)
            return None
        measured = apply_relative(pose, correction_matrix(t, q))
        self.estimate = self.estimator.update(measured)
        target = self.policy.command(self.estimate, self.start_pose)
        outside = ctx.box.why_outside(target)
        if outside is not None:
            if acted is not None:
                acted.refused = FailureKind.OUTSIDE_BOX
            raise StageFailure(FailureKind.OUTSIDE_BOX, f"{self.policy.name}: {outside}", immediate_stop=True)
        self.stream.set_target(target)
        record.final_target_in_base = target.tolist()
        if ctx.on_prediction is not None:
            latency = float(getattr(correction, "latency_s", 0.0))
            ctx.on_prediction(
                PredictionEvent(
                    self.policy.name, frame.seq, frame.timestamp_s, t, q, measured, target, latency
                )
            )
        return self.policy.converged(t, q, pose)

    def _wait_until_at_rest(self) -> None:
        """After a stop, let the arm come to rest before the stage reports: what follows (a release,
        the next trial, the operator's next command) starts from a standing arm."""
        clock, history = self.ctx.clock, self.ctx.history
        deadline, speed = clock.now() + REST_TIMEOUT_S, float("inf")
        try:
            while clock.now() < deadline:
                history.refresh()
                speed = float(np.linalg.norm(history.safe_arm.cycle_state().tcp_speed_in_base[:3]))
                if speed < REST_SPEED_MPS:
                    return
                clock.sleep(history.safe_arm.period_s)
        except AppError as exc:  # the stop was sent; a state that cannot be read is reported upstream
            log.warning("could not read the arm while it stopped: %s", exc)
            return
        log.warning("the arm still moves at %.3f m/s %.1f s after the stop", speed, REST_TIMEOUT_S)

    def _halt(self, immediate: bool) -> None:
        if immediate or not self.stream.active:
            self.ctx.history.stop_now()
            self._wait_until_at_rest()
            return
        try:
            self.stream.stop()
        except Exception:
            self.ctx.history.stop_now()
            raise

    def _finish(self, start_s: float, ok: bool, end_reason: str, message: str = "") -> StageRecord:
        r = self.record
        r.ok, r.end_reason, r.message = ok, end_reason, message
        r.duration_s = self.ctx.clock.now() - start_s
        r.final_tcp_pose_in_base = self.ctx.history.tcp_pose().tolist()
        if self.estimate is not None:
            r.extra["estimate_in_base"] = self.estimate.tolist()
            r.extra["estimate_std"] = self.estimator.std().tolist()
        r.extra["fusion"] = self.estimator.fusion
        return r
