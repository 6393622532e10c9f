"""Streaming servo: a target that may change every cycle, followed within the ``[motion]`` limits.

Each :meth:`ServoStream.step` is one control cycle: Ruckig's online update from its own previous output
state (never from the measured pose, so the setpoints stay smooth whatever the arm does), the new
setpoint through the :class:`~app.control.motion.safety.SafeArm`, then ``wait_period``. Per-coordinate limits
are the norm limits / sqrt(3) (see :mod:`app.control.motion.core`), so with any sequence of targets the
translational and rotational speed, acceleration and jerk stay within the configured norms.
The rotation offset is taken from the orientation where the stream started.
"""

from __future__ import annotations

import logging
import threading
from collections.abc import Callable

import numpy as np
from ruckig import Synchronization

from app.config.schema import MotionConfig
from app.control.motion.core import CartesianOtg, box_limits
from app.control.motion.loop import DEFAULT_WATCHDOG_PERIODS, LoopTimer, watchdog_periods_for
from app.control.motion.safety import SafeArm
from app.errors import PlanningError

log = logging.getLogger(__name__)

MAX_BRAKE_S = 10.0  # a brake from the largest allowed speed takes well under a second


def brake_to_rest(safe_arm: SafeArm, otg: CartesianOtg, timer: LoopTimer, state_read: bool = False) -> int:
    """Stream a jerk-limited stop from the OTG's current state; returns the cycles it took.

    ``state_read``: the caller already read (and timed) the state of the current cycle.
    """
    otg.target_rest()
    for cycle in range(int(np.ceil(MAX_BRAKE_S / otg.period_s))):
        if cycle > 0 or not state_read:
            timer.tick(safe_arm.cycle_state().timestamp_s)
        finished = otg.update()
        safe_arm.servo(otg.pose)
        safe_arm.wait_period()
        if finished:
            return cycle + 1
    raise PlanningError(f"braking did not reach rest within {MAX_BRAKE_S:.0f} s: check the [motion] limits")


class ServoStream:
    """Follow a moving target with jerk-limited setpoints, one cycle per :meth:`step`.

    Call :meth:`step` every cycle while the stream is active (it paces itself on ``wait_period``);
    a gap longer than the watchdog (cell clock) raises HardwareError and stops the arm.
    """

    def __init__(
        self,
        safe_arm: SafeArm,
        motion_cfg: MotionConfig,
        watchdog_periods: float | None = DEFAULT_WATCHDOG_PERIODS,
    ) -> None:
        self.safe_arm = safe_arm
        self.cfg = motion_cfg
        self.timer = LoopTimer(
            safe_arm.period_s, watchdog_periods=watchdog_periods_for(safe_arm, watchdog_periods)
        )
        self._limits = box_limits(motion_cfg)
        self._otg: CartesianOtg | None = None
        self._target_pose: np.ndarray | None = None

    @property
    def active(self) -> bool:
        """True from the first step until :meth:`stop` (or an error, which also stops the arm)."""
        return self._otg is not None

    @property
    def at_target(self) -> bool:
        """The last setpoint is the target, at rest."""
        return self._otg is not None and self._otg.finished

    @property
    def setpoint_pose(self) -> np.ndarray | None:
        return None if self._otg is None else self._otg.pose

    def kinematics(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Velocity, acceleration and jerk of the last setpoint (d/dt of [x, y, z, w])."""
        if self._otg is None:
            return np.zeros(6), np.zeros(6), np.zeros(6)
        return self._otg.velocity, self._otg.acceleration, self._otg.jerk

    def set_target(self, tcp_pose_in_base: np.ndarray) -> None:
        pose = np.asarray(tcp_pose_in_base, dtype=float).reshape(-1)
        if pose.shape != (6,) or not np.all(np.isfinite(pose)):
            raise PlanningError(
                f"a stream target must be 6 finite numbers [x, y, z, rx, ry, rz], got {tcp_pose_in_base!r}"
            )
        self._target_pose = pose.copy()
        if self._otg is not None:
            self._aim()

    def step(self) -> np.ndarray:
        """One control cycle; returns the pose sent. Any error stops the arm and ends the stream."""
        try:
            otg = self._otg if self._otg is not None else self._begin()
            self.timer.tick(self.safe_arm.cycle_state().timestamp_s)
            otg.update()
            sent = self.safe_arm.servo(otg.pose)
            self.safe_arm.wait_period()
            return sent
        except BaseException:
            self._abort()
            raise

    def run_until(
        self, predicate: Callable[[], bool], timeout_s: float, cancel_event: threading.Event | None = None
    ) -> bool:
        """Step until ``predicate()`` holds (True) or ``cancel_event`` is set (brake, stop, False).

        Raises PlanningError, after braking to rest, when ``timeout_s`` passes first.
        """
        budget = int(np.ceil(timeout_s / self.safe_arm.period_s))
        for _ in range(budget):
            if predicate():
                return True
            if cancel_event is not None and cancel_event.is_set():
                log.info("stream cancelled: braking to rest")
                self.stop()
                return False
            self.step()
        if predicate():
            return True
        self.stop()
        raise PlanningError(
            f"the stream did not meet its condition within {timeout_s:.2f} s ({budget} cycles); it braked to "
            "rest. The target may be out of reach under the [motion] limits, or the condition never holds"
        )

    def stop(self) -> None:
        """Decelerate to rest within the limits, then stop the arm; the target is dropped and the next
        step starts afresh from the measured pose (holding it until a new target is set)."""
        otg, self._otg, self._target_pose = self._otg, None, None
        try:
            if otg is not None:
                brake_to_rest(self.safe_arm, otg, self.timer)
        finally:
            self.safe_arm.stop()

    def _begin(self) -> CartesianOtg:
        start = self.safe_arm.stream_start_pose()
        self._otg = otg = CartesianOtg(self.safe_arm.period_s, start)
        otg.set_limits(self._limits)
        if self._target_pose is None:
            self._target_pose = start
        self.timer.reset()
        self._aim()
        return otg

    def _aim(self) -> None:
        otg, target = self._otg, self._target_pose
        assert otg is not None and target is not None  # set by _begin before any aim
        coords = otg.chart.to_coords(target, near=otg.position[3:])
        otg.target_position(coords, Synchronization.Phase)

    def _abort(self) -> None:
        self._otg, self._target_pose = None, None
        try:
            self.safe_arm.stop()
        except Exception:  # keep the original error; the stop failure is logged
            log.exception("stopping the arm after a stream error failed")
