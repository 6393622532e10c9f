"""Blocking jerk-limited Cartesian moves through the safety gate (``CartesianMotion.move_to``).

The trajectory comes from :mod:`app.control.motion.core` (straight line, phase-synchronised Ruckig,
rotation-vector offset from the start orientation); this module streams it at the arm's period through
:class:`~app.control.motion.safety.SafeArm`, waits for the TCP to settle, honours a cancel event every cycle
and stops the arm in ``finally`` whenever the move did not complete. A completed move does not stop the
arm: it holds the last setpoint, and the next move or stream continues from it without a restart.
"""

from __future__ import annotations

import functools
import logging
import threading
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from app.config.schema import MotionConfig
from app.control.motion.core import (
    CartesianOtg,
    CartesianSamples,
    RotvecChart,
    plan_cartesian,
    point_to_point,
    sample_cartesian,
)
from app.control.motion.loop import DEFAULT_WATCHDOG_PERIODS, LoopStats, LoopTimer, watchdog_periods_for
from app.control.motion.safety import SafeArm
from app.control.motion.stream import ServoStream, brake_to_rest
from app.errors import HardwareError, PlanningError
from app.geometry import rotation_angle_between, rotvec_to_matrix
from app.hw.contracts import ArmState

__all__ = [
    "CartesianMotion",
    "CartesianSamples",
    "MoveResult",
    "RotvecChart",
    "ServoStream",
    "plan_cartesian",
    "sample_cartesian",
]

log = logging.getLogger(__name__)

DEFAULT_SETTLE_S = 2.0  # after the trajectory ends, how long the TCP may take to come within tolerance


@dataclass(frozen=True)
class MoveResult:
    arrived: bool  # the TCP came within arrive_tolerance_m of the goal
    cancelled: bool  # the cancel event stopped the move (the arm braked to rest and was stopped)
    goal_pose: np.ndarray
    commanded_pose: np.ndarray  # the last setpoint sent
    actual_pose: np.ndarray  # the last measured TCP pose
    position_error_m: float  # |actual - goal| (position)
    rotation_error_rad: float  # geodesic angle actual -> goal
    trajectory_duration_s: float
    cycles: int
    settle_cycles: int  # cycles spent holding the goal until the TCP arrived
    clamps: int  # setpoints the safety filter clamped during this move
    loop: LoopStats


def _errors(actual_pose: np.ndarray, goal_pose: np.ndarray) -> tuple[float, float]:
    position_m = float(np.linalg.norm(actual_pose[:3] - goal_pose[:3]))
    angle = rotation_angle_between(rotvec_to_matrix(actual_pose[3:]), rotvec_to_matrix(goal_pose[3:]))
    return position_m, angle


class CartesianMotion:
    """Blocking point-to-point moves with the ``[motion]`` limits, streamed through a SafeArm."""

    def __init__(
        self,
        safe_arm: SafeArm,
        motion_cfg: MotionConfig,
        cancel_event: threading.Event | None = None,
        watchdog_periods: float | None = DEFAULT_WATCHDOG_PERIODS,
        settle_timeout_s: float = DEFAULT_SETTLE_S,
    ) -> None:
        self.safe_arm = safe_arm
        self.cfg = motion_cfg
        self.cancel_event = cancel_event or threading.Event()
        self.watchdog_periods = watchdog_periods
        self.settle_timeout_s = settle_timeout_s
        if abs(safe_arm.period_s - motion_cfg.period_s) > 1e-9:
            log.info(
                "arm period %.4f s differs from motion.period_s %.4f s: streaming at the arm's period",
                safe_arm.period_s,
                motion_cfg.period_s,
            )

    def move_to(
        self,
        tcp_pose_in_base: np.ndarray,
        timeout_s: float | None = None,
        cancel_event: threading.Event | None = None,
    ) -> MoveResult:
        """Move the TCP in a straight line to ``tcp_pose_in_base`` and wait until it arrives.

        The move starts at rest from ``safe_arm.stream_start_pose()`` (the last setpoint while
        streaming, else the measured pose) and returns once Ruckig has finished and the measured TCP is
        within ``motion.arrive_tolerance_m``. ``timeout_s`` bounds the whole move (default: trajectory
        time + ``settle_timeout_s``). The cancel event is checked every cycle; a set event brakes to
        rest and returns ``cancelled=True`` (clear it before the next move).

        Raises PlanningError before anything is sent (invalid goal, no trajectory, or it cannot finish
        in ``timeout_s``); once streaming, SafetyError (a setpoint was refused) or HardwareError (the arm
        stopped, the loop stalled, or the TCP did not settle), after stopping the arm.
        """
        cancel = cancel_event or self.cancel_event
        period = self.safe_arm.period_s
        otg = point_to_point(self.safe_arm.stream_start_pose(), tcp_pose_in_base, self.cfg, period)
        goal = np.asarray(tcp_pose_in_base, dtype=float).copy()
        duration_s = otg.planned_duration_s()
        if timeout_s is not None and duration_s > timeout_s:
            raise PlanningError(
                f"the move needs {duration_s:.2f} s under the [motion] limits but timeout_s is "
                f"{timeout_s:.2f} s: raise the timeout or the limits, or move a shorter distance"
            )
        budget_s = duration_s + self.settle_timeout_s if timeout_s is None else timeout_s
        timer = LoopTimer(period, watchdog_periods=watchdog_periods_for(self.safe_arm, self.watchdog_periods))
        done = functools.partial(self._result, goal, duration_s, timer, self.safe_arm.clamp_count)
        completed = False
        try:
            result = self._stream(otg, goal, timer, cancel, int(np.ceil(budget_s / period)), done)
            completed = not result.cancelled
            return result
        finally:
            if not completed:
                self.safe_arm.stop()

    def _stream(
        self,
        otg: CartesianOtg,
        goal: np.ndarray,
        timer: LoopTimer,
        cancel: threading.Event,
        budget: int,
        done: Callable[..., MoveResult],
    ) -> MoveResult:
        cycles, settle_cycles, trajectory_done = 0, 0, False
        while True:
            state = self.safe_arm.cycle_state()  # one read per cycle (stream_start_pose may have read it)
            timer.tick(state.timestamp_s)
            actual = np.asarray(state.tcp_pose_in_base, dtype=float)
            if cancel.is_set():
                log.info("move cancelled after %d cycles: braking to rest", cycles)
                cycles += brake_to_rest(self.safe_arm, otg, timer, state_read=True)
                return done(self.safe_arm.cycle_state(), cycles, settle_cycles, cancelled=True)
            if trajectory_done and _errors(actual, goal)[0] <= self.cfg.arrive_tolerance_m:
                return done(state, cycles, settle_cycles, cancelled=False)
            if cycles >= budget:
                raise HardwareError(self._not_settled(actual, goal, budget))
            if trajectory_done:
                settle_cycles += 1
            else:
                trajectory_done = otg.update()
            # Once finished, hold the exact goal (Ruckig's last output equals it to rounding).
            self.safe_arm.servo(goal if trajectory_done else otg.pose)
            self.safe_arm.wait_period()
            cycles += 1

    def _result(
        self,
        goal: np.ndarray,
        duration_s: float,
        timer: LoopTimer,
        clamps_before: int,
        state: ArmState,
        cycles: int,
        settle_cycles: int,
        cancelled: bool,
    ) -> MoveResult:
        actual = np.array(state.tcp_pose_in_base, dtype=float)
        position_m, angle = _errors(actual, goal)
        sent = self.safe_arm.last_sent_pose
        return MoveResult(
            arrived=not cancelled,
            cancelled=cancelled,
            goal_pose=goal,
            commanded_pose=actual.copy() if sent is None else np.array(sent),
            actual_pose=actual.copy(),
            position_error_m=position_m,
            rotation_error_rad=angle,
            trajectory_duration_s=duration_s,
            cycles=cycles,
            settle_cycles=settle_cycles,
            clamps=self.safe_arm.clamp_count - clamps_before,
            loop=timer.stats(),
        )

    def _not_settled(self, actual: np.ndarray, goal: np.ndarray, budget: int) -> str:
        position_m, _ = _errors(actual, goal)
        return (
            f"the TCP did not arrive: still {position_m * 1e3:.3f} mm from the goal after {budget} cycles "
            f"({budget * self.safe_arm.period_s:.2f} s; "
            f"tolerance {self.cfg.arrive_tolerance_m * 1e3:.3f} mm). "
            "Check the arm's tracking (payload, servo gain) or raise motion.arrive_tolerance_m / the timeout"
        )
