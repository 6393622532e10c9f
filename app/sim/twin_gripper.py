"""The twin RG6 behind the ``Gripper`` contract: force-limited parallel fingers with grip detection.

A move ramps the finger target at the stroke speed (160 mm in ``gripper.stroke_time_s``) under a force
limit of the commanded force. The move ends (busy goes false) when the ramp has arrived and the
fingers rest, or as soon as the fingers stall against something short of the ramp, as the RG6 does.
A grip is detected when the fingers rest more than ``GRIP_MARGIN_M`` away from the target width.
"""

from __future__ import annotations

import logging

import mujoco
import numpy as np

from app.config.schema import Profile
from app.errors import HardwareError, SafetyError
from app.hw.contracts import GripperState
from app.sim import mjcf_arm

log = logging.getLogger(__name__)

GRIP_MARGIN_M = 0.002  # fingers resting this far from the target width hold something
STALL_GAP_M = 0.003  # the ramp is this far past fingers that do not move: they are blocked
REST_SPEED_MPS = 0.002  # opening speed below which the fingers count as resting
REST_PERIODS = 10  # ... for this many control periods in a row (20 ms at 500 Hz)


class TwinGripper:
    """Implements ``app.hw.contracts.Gripper`` on the twin's physics."""

    def __init__(self, physics, clock, profile: Profile) -> None:
        g = profile.gripper
        self._physics = physics
        self._clock = clock
        self.max_width_mm = float(g.max_width_mm)
        self.max_force_n = float(g.max_force_n)
        self._timeout_s = float(g.timeout_s)
        full_stroke_m = 2 * mjcf_arm.MAX_HALF_OPENING_M
        self._ramp_step_m = full_stroke_m / g.stroke_time_s * physics.period_s
        width = self._width_m()
        self._target_m = width
        self._ramp_m = width
        self._force_n = float(g.grip_force_n)
        self._busy = False
        self._rest_count = 0
        self._closed = False
        self._set_force_limit(self._force_n)
        physics.data.ctrl[physics.idx.grip_actuator] = width
        physics.add_hooks(before=self._before_period, after=self._after_period)

    # --- contract -------------------------------------------------------------------------------

    def read_state(self) -> GripperState:
        with self._physics.lock:
            width = self._width_m()
            busy = self._busy
            stamp = self._physics.time_s
            grip = not busy and abs(width - self._target_m) > GRIP_MARGIN_M
            force = self._force_n
        return GripperState(
            timestamp_s=stamp,
            width_mm=width * 1000.0,
            busy=busy,
            grip_detected=grip,
            target_force_n=force,
        )

    def move(self, width_mm: float, force_n: float, wait: bool = True) -> GripperState:
        self._check_command(width_mm, force_n)
        with self._physics.lock:
            self._target_m = float(width_mm) / 1000.0
            self._force_n = float(force_n)
            self._set_force_limit(self._force_n)
            self._ramp_m = self._width_m()  # start from where the fingers are
            self._busy = True
            self._rest_count = 0
        if not wait:
            return self.read_state()
        if not self._clock.wait_until(lambda: not self._busy, self._timeout_s):
            state = self.read_state()
            raise HardwareError(
                f"gripper still moving {self._timeout_s:.1f} s after a move to {width_mm:.1f} mm "
                f"(now at {state.width_mm:.1f} mm): check for an obstruction or raise gripper.timeout_s"
            )
        return self.read_state()

    def stop(self) -> None:
        with self._physics.lock:
            width = self._width_m()
            self._target_m = width
            self._ramp_m = width
            self._busy = False

    def close(self) -> None:
        self._closed = True

    # --- twin helpers ---------------------------------------------------------------------------

    def teleport(self, width_mm: float) -> None:
        """Put the fingers at ``width_mm`` at rest, with nothing pending (resets)."""
        p = self._physics
        half_m = float(np.clip(width_mm, 0.0, self.max_width_mm)) / 2000.0
        with p.lock:
            p.data.qpos[p.idx.finger_qpos] = half_m
            p.data.qvel[p.idx.finger_dof] = 0.0
            self._target_m = self._ramp_m = 2 * half_m
            p.data.ctrl[p.idx.grip_actuator] = 2 * half_m
            self._busy = False
            mujoco.mj_forward(p.model, p.data)

    # --- physics hooks --------------------------------------------------------------------------

    def _before_period(self) -> None:
        delta = np.clip(self._target_m - self._ramp_m, -self._ramp_step_m, self._ramp_step_m)
        self._ramp_m += float(delta)
        p = self._physics
        p.data.ctrl[p.idx.grip_actuator] = self._ramp_m

    def _after_period(self) -> None:
        if not self._busy:
            return
        p = self._physics
        resting = abs(float(p.data.qvel[p.idx.finger_dof].sum())) < REST_SPEED_MPS
        self._rest_count = self._rest_count + 1 if resting else 0
        if self._rest_count < REST_PERIODS:
            return
        width = self._width_m()
        arrived = self._ramp_m == self._target_m
        blocked = abs(self._ramp_m - width) > STALL_GAP_M
        if arrived or blocked:
            self._ramp_m = self._target_m  # keep squeezing at the force limit toward the target
            self._busy = False

    # --- helpers --------------------------------------------------------------------------------

    def _width_m(self) -> float:
        # From qpos, not ten_length: after mj_step the derived quantities lag the state by one step.
        p = self._physics
        return float(p.data.qpos[p.idx.finger_qpos].sum())

    def _set_force_limit(self, force_n: float) -> None:
        p = self._physics
        p.model.actuator_forcerange[p.idx.grip_actuator] = (-force_n, force_n)

    def _check_command(self, width_mm: float, force_n: float) -> None:
        check_command(width_mm, force_n, self.max_width_mm, self.max_force_n, self._closed)


def check_command(
    width_mm: float, force_n: float, max_width_mm: float, max_force_n: float, closed: bool
) -> None:
    """A twin gripper command within the RG6's range, on an open gripper (SafetyError / HardwareError)."""
    if closed:
        raise HardwareError("the twin gripper is closed: build the cell again to command it")
    if not np.isfinite(width_mm) or not 0.0 <= width_mm <= max_width_mm:
        raise SafetyError(
            f"gripper move to {width_mm} mm refused: the width must be within 0-{max_width_mm:.0f} mm"
        )
    if not np.isfinite(force_n) or not 0.0 < force_n <= max_force_n:
        raise SafetyError(
            f"gripper force {force_n} N refused: the force must be above 0 and at most {max_force_n:.0f} N"
        )
