"""Self-supervised data collection around P0: run a trajectory family, label every frame, store it.

``collect(cell, profile, p0, family, n, writer, progress_cb, stop_event)`` drives the arm through the
motion core (jerk-limited ``CartesianMotion`` behind the safety-filtered gate), captures frames
continuously while it moves along each capture segment, labels each with the pose at the frame's own
timestamp (:mod:`app.control.collection.labels`) and appends it to a
:class:`~app.dataset.DatasetWriter` until the
dataset holds ``n`` samples. No printing: progress goes to ``progress_cb``, a set ``stop_event`` brakes
the arm to rest and returns (the dataset stays valid and resumable). Called by the CLI and the TUI.

Resuming: the writer's last complete sample names its segment and pose; the run replans the same
family (same seed), moves back to that pose and continues that segment to its end, then goes on
(``run_plan.py``).

Varying the scene (``collect.vary_every_segments = N`` > 0, the real cell): the run pauses between passes
of N segments for ``on_vary(VaryPrompt)`` (``vary.py``).
"""

from __future__ import annotations

import dataclasses
import logging
import math
import threading
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np

from app.config.schema import MotionConfig, Profile
from app.control.collection.capture import FrameCapture, RateMeter, SampleSink
from app.control.collection.run_plan import (
    RESUME_MIN_REMAINING_M,
    _near,
    capture_motion_cfg,
    plan_run,
    resume_point,
)
from app.control.collection.trajectories import (
    Segment,
    check_region_in_workspace,
    family_config,
    offset_to_pose,
    region_of,
)
from app.control.collection.vary import VaryCallback, VaryPauses, VaryPrompt, check_vary
from app.control.motion import CartesianMotion, guarded_arm
from app.control.p0 import P0
from app.control.scenes import scene_index
from app.hw.contracts import Cell
from app.kinematics.tcp import joints_for_tcp

__all__ = [
    "RESUME_MIN_REMAINING_M",
    "CollectProgress",
    "CollectResult",
    "ProgressCallback",
    "VaryCallback",
    "VaryPrompt",
    "capture_motion_cfg",
    "check_vary",
    "collect",
    "plan_run",
    "resume_point",
]

log = logging.getLogger(__name__)

TELEPORT_SETTLE_S = 0.05  # after a teleport, beyond what a frame's latency and exposure reach back
PROGRESS_INTERVAL_S = 0.1

ProgressCallback = Callable[["CollectProgress"], None]


@dataclass(frozen=True)
class CollectProgress:
    samples: int  # in the dataset, earlier runs included
    target: int
    added: int  # by this call
    segment_id: int
    elapsed_s: float  # wall clock, this call
    rate_sps: float  # labelled samples per wall second, this call
    eta_s: float | None
    paused: bool = False  # waiting for the operator to vary the scene (the arm at rest)


@dataclass(frozen=True)
class CollectResult:
    samples: int
    target: int
    added: int
    complete: bool  # the dataset holds the requested number of samples
    stopped: bool  # the stop event ended the run early
    seconds: float
    rate_sps: float
    segments_run: int
    last_segment: int | None
    skipped_frames: int
    clamps: int  # setpoints the safety filter clamped
    cell_seconds: float  # cell-clock time the run took
    pauses: int = 0  # vary-the-scene pauses the operator answered
    paused_s: float = 0.0  # wall time spent in them (left out of ``seconds`` and the rates)

    def summary(self) -> dict[str, Any]:
        return dataclasses.asdict(self)


class _Run(VaryPauses):
    """One call of :func:`collect`: the gate, the capture, the motions and the bookkeeping (its pauses to
    vary the scene: ``VaryPauses``, vary.py)."""

    def __init__(
        self, cell, profile, p0: P0, family: str, n: int, writer, progress_cb, stop_event,
        on_vary: VaryCallback | None = None,
    ) -> None:  # fmt: skip
        self.cell, self.profile, self.p0, self.family = cell, profile, p0, family
        self.target, self.writer = int(n), writer
        self.cfg = family_config(profile.collect, family)
        self.progress_cb = progress_cb
        self.stop_event = stop_event or threading.Event()
        self.halt = threading.Event()  # set on stop or quota: the current move brakes to rest
        self.meter = RateMeter()
        self.start_count = writer.count
        self.sink = SampleSink(writer)
        c = profile.collect
        self.capture = FrameCapture(
            cell.camera, p0.pose, self.sink, c.state_buffer_cycles, c.frame_timeout_s,
            c.max_state_gap_s, self.halt, self.stop_event, self._on_sample, c.camera_fps,
        )  # fmt: skip
        self.capture.quota = self.target - self.start_count
        self.safe_arm = guarded_arm(cell)
        transit = self._limits(c.transit_speed_mps, c.transit_rot_speed_radps)
        self.transit = CartesianMotion(self.safe_arm, transit, cancel_event=self.halt)
        self._motions: dict[tuple[float, float], CartesianMotion] = {}
        self._last_progress_s = -1.0
        self.segment_id: int | None = None
        self.segments_run = 0
        self.vary_every = int(c.vary_every_segments)
        self.on_vary = on_vary
        self.pauses = 0
        self.paused_s = 0.0
        self._paused = False

    def _limits(self, speed_mps: float, rot_speed_radps: float) -> MotionConfig:
        p = self.profile
        return capture_motion_cfg(p.motion, p.safety, self.cell.arm.period_s, speed_mps, rot_speed_radps)

    def motion_for(self, seg: Segment) -> CartesianMotion:
        key = (seg.speed_mps, seg.rot_speed_radps)
        if key not in self._motions:
            cfg = self._limits(*key)
            self._motions[key] = CartesianMotion(self.safe_arm, cfg, cancel_event=self.halt)
        return self._motions[key]

    def run(self, resume: tuple[int, np.ndarray] | None, seed: int) -> None:
        p0_pose = self.p0.pose
        check_region_in_workspace(p0_pose, region_of(self.family, self.cfg), self.profile.safety)
        if self.capture.quota <= 0:
            return
        self._open_gripper()
        for seg in plan_run(self.family, self.cfg, p0_pose, seed, resume):
            if self.halt.is_set() or self.stop_event.is_set():
                break
            if self._pass_starts(seg.segment_id) and not self._vary(seg.segment_id):
                break
            if not self.run_segment(seg, p0_pose, seed):
                break

    def run_segment(self, seg: Segment, p0_pose: np.ndarray, seed: int) -> bool:
        """Transit to the segment's start (in its scene), then capture along it; False when a halt
        came during the transit (nothing was captured)."""
        start_pose = offset_to_pose(p0_pose, seg.start)
        self._show_segment_scene(seed, seg.segment_id)
        if not _near(self.safe_arm.stream_start_pose(), start_pose):
            if self.teleport:
                self._teleport_to(start_pose)
            else:
                self.transit.move_to(start_pose)
            if self.halt.is_set():
                return False
        self.segment_id = seg.segment_id
        self.capture.start_segment(seg.segment_id)
        try:
            self.motion_for(seg).move_to(offset_to_pose(p0_pose, seg.end))
        finally:
            self.capture.stop_segment()
        self.segments_run += 1
        self.sink.raise_if_failed()
        self.report(force=False)
        return True

    @property
    def teleport(self) -> bool:
        """``collect.twin_transit = "teleport"`` on the twin's fast clock (never on a real-time clock,
        where the arm is watched as it moves, nor on the real cell)."""
        return (
            self.profile.collect.twin_transit == "teleport"
            and self.cell.truth is not None
            and not self.cell.clock.realtime
        )

    def _teleport_to(self, pose: np.ndarray) -> None:
        """The arm put at ``pose`` at rest (its joints on the branch nearest the present ones), then the
        scene settles longer than a frame's latency and exposure reach back: no kept frame shows the jump."""
        self._stop_arm()
        state = self.safe_arm.read_state()
        q = joints_for_tcp(pose, state.joints_rad, self.profile.arm.tcp_offset_m)
        cam = self.profile.camera
        reach_back_s = cam.sim_latency_s + cam.exposure_time_s + 1.0 / cam.fps
        self.cell.truth.set_joints(q, settle_s=0.0)
        # settle reading a state every period, as a move would: the capture's ring has no gap for the
        # segment's first frames to fall into (a frame between states far apart is skipped)
        period = self.safe_arm.period_s
        for _ in range(math.ceil((TELEPORT_SETTLE_S + reach_back_s) / period)):
            self.cell.clock.sleep(period)
            self.safe_arm.read_state()

    # --- scenes, shutdown, progress --------------------------------------------------------------------

    def _show_segment_scene(self, seed: int, segment_id: int) -> None:
        """With ``randomize.per = "segment"`` on the twin: each segment in its own scene, drawn before
        the move to its start (never while frames are captured)."""
        truth = self.cell.truth
        if truth is None or self.profile.randomize.per != "segment":
            return
        truth.show_scene(scene_index(seed, segment_id))

    def shutdown(self, quiet: bool) -> None:
        """Leave the arm at rest and write every queued sample; ``quiet``: log errors, do not raise."""
        errors = []
        for step in (self._stop_arm, self.sink.close):  # both, whatever the first does
            try:
                step()
            except Exception as exc:
                errors.append(exc)
                if quiet:
                    log.exception("shutting the collection down after an error failed too")
        if errors and not quiet:
            raise errors[0]

    def _stop_arm(self) -> None:
        if self.safe_arm.streaming:
            self.safe_arm.stop()

    def _open_gripper(self) -> None:
        gripper = self.cell.gripper
        force = min(self.profile.gripper.grip_force_n, gripper.max_force_n)
        gripper.move(min(self.p0.gripper_open_mm, gripper.max_width_mm), force, wait=True)

    def _on_sample(self) -> None:
        self.report(force=False)

    def report(self, force: bool) -> None:
        if self.progress_cb is None:
            return
        elapsed = self.meter.elapsed_s()
        if not force and elapsed - self._last_progress_s < PROGRESS_INTERVAL_S:
            return
        self._last_progress_s = elapsed
        self.progress_cb(self.progress())

    def progress(self) -> CollectProgress:
        added = self.capture.labelled
        rate = self.meter.rate(added)
        left = self.target - self.start_count - added
        return CollectProgress(
            samples=self.start_count + added,
            target=self.target,
            added=added,
            segment_id=-1 if self.segment_id is None else self.segment_id,
            elapsed_s=self.meter.elapsed_s(),
            rate_sps=rate,
            eta_s=left / rate if rate > 0 else None,
            paused=self._paused,
        )

    def finish(self, cell_start_s: float) -> CollectResult:
        added = self.writer.count - self.start_count
        seconds = self.meter.elapsed_s()
        return CollectResult(
            samples=self.writer.count,
            target=self.target,
            added=added,
            complete=self.writer.count >= self.target,
            stopped=self.stop_event.is_set(),
            seconds=seconds,
            rate_sps=added / seconds if seconds > 0 else 0.0,
            segments_run=self.segments_run,
            last_segment=self.segment_id,
            skipped_frames=self.capture.skipped,
            clamps=self.safe_arm.clamp_count,
            cell_seconds=self.cell.clock.now() - cell_start_s,
            pauses=self.pauses,
            paused_s=self.paused_s,
        )


def collect(
    cell: Cell,
    profile: Profile,
    p0: P0,
    family: str,
    n: int,
    writer: Any,
    progress_cb: ProgressCallback | None = None,
    stop_event: threading.Event | None = None,
    on_vary: VaryCallback | None = None,
) -> CollectResult:
    """Collect until ``writer`` holds ``n`` samples or ``stop_event`` is set; the caller closes the writer.

    ``progress_cb`` runs in the control loop (at most every 0.1 s): it must return at once.

    ``on_vary`` (needed when ``collect.vary_every_segments`` > 0, else ConfigError before anything
    moves) is called between passes with the arm at rest and the samples so far on disk, and may block
    until the operator answers: True goes on, False stops the run (``stop_event`` is set, the result
    says stopped, the dataset is resumable). It should also return once ``stop_event`` is set.

    The seed comes from the writer's meta (so a resumed run replans the same path). Raises the motion
    core's PlanningError/SafetyError/HardwareError after stopping the arm; every sample written before
    stays valid. The arm is left at rest.
    """
    check_vary(profile, on_vary)
    run = _Run(cell, profile, p0, family, n, writer, progress_cb, stop_event, on_vary)
    cell_start_s = cell.clock.now()
    resume = resume_point(writer)
    if resume is not None:
        log.info("resuming at segment %d from %d samples", resume[0], writer.count)
    try:
        with run.safe_arm.listening(run.capture):  # every state read feeds the capture's ring
            run.run(resume, int(writer.meta.get("seed", 0)))
    except BaseException:
        run.shutdown(quiet=True)  # the first error is the one to report
        raise
    run.shutdown(quiet=False)
    run.report(force=True)
    result = run.finish(cell_start_s)
    log.info(
        "collected %d samples (%d in the dataset, target %d) in %.1f s, %.1f samples/s%s%s",
        result.added, result.samples, result.target, result.seconds, result.rate_sps,
        f", {result.pauses} pauses ({result.paused_s:.0f} s)" if result.pauses else "",
        " (stopped)" if result.stopped else "",
    )  # fmt: skip
    return result
