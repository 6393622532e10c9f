"""The twin UR5e behind the ``Arm`` contract: servoL-like TCP streaming onto stiff joint servos.

``servo_tcp`` solves the analytic IK nearest the current command (refusing branch jumps) and sets
the joint goal; before every period the servo target moves toward that goal at no more than the
joint speed limit, with the matching joint velocity fed forward so the arm tracks a 500 Hz stream
without lag. Gravity is compensated in the model, as the UR controller does.
"""

from __future__ import annotations

import logging
from collections.abc import Callable

import numpy as np

from app.config.schema import Profile
from app.errors import HardwareError, PlanningError, SafetyError
from app.geometry import invert, matrix_to_pose, pose_to_matrix
from app.hw.contracts import ArmState
from app.kinematics import forward, inverse
from app.sim import mjcf_arm

log = logging.getLogger(__name__)

# A single setpoint may not need more than this joint change (rad): a larger one is a branch change
# or a pass near a singularity, which a real servoL would turn into a violent motion.
MAX_SERVO_JUMP_RAD = 0.3


class TwinArm:
    """Implements ``app.hw.contracts.Arm`` on the twin's physics."""

    def __init__(self, physics, clock, profile: Profile, on_close: Callable[[], None] | None = None) -> None:
        self._physics = physics
        self._on_close = on_close  # the cell closes the arm last: it stops the clock too
        self._clock = clock
        self.period_s = physics.period_s
        t_flange_tcp = np.eye(4)
        t_flange_tcp[:3, 3] = profile.arm.tcp_offset_m
        self._t_flange_tcp = t_flange_tcp
        self._t_tcp_flange = invert(t_flange_tcp)
        self._max_step_rad = float(profile.arm.joint_speed_limit_radps) * self.period_s
        self._kv_over_kp = np.array(mjcf_arm.SERVO_KV) / np.array(mjcf_arm.SERVO_KP)
        q = physics.arm_joints()
        self._q_cmd = q.copy()  # servo target this period
        self._q_goal = q.copy()  # where the latest setpoint asks the joints to be
        self._last_setpoint: np.ndarray | None = None
        self._closed = False
        physics.add_hooks(before=self._before_period)

    # --- contract -------------------------------------------------------------------------------

    def read_state(self) -> ArmState:
        p = self._physics
        with p.lock:
            q = p.arm_joints()
            speed = p.tcp_speed_in_base()
            stamp = p.time_s
        return ArmState(
            timestamp_s=stamp,
            tcp_pose_in_base=self.tcp_pose_from_joints(q),
            joints_rad=q,
            tcp_speed_in_base=speed,
            connected=not self._closed,
            program_running=not self._closed,
        )

    def servo_tcp(self, tcp_pose_in_base: np.ndarray) -> None:
        self._check_open()
        pose = np.asarray(tcp_pose_in_base, dtype=float)
        if pose.shape != (6,) or not np.all(np.isfinite(pose)):
            raise SafetyError(
                f"servo_tcp got {pose.tolist()}: a TCP pose is 6 finite numbers [x, y, z, rx, ry, rz] "
                "(m, rotation vector in rad); fix the caller"
            )
        if self._last_setpoint is not None and np.array_equal(pose, self._last_setpoint):
            return  # holding a pose: the goal stands (IK is the dearest part of a period)
        t_base_flange = pose_to_matrix(pose) @ self._t_tcp_flange
        try:
            q = inverse(t_base_flange, self._q_goal, max_jump_rad=MAX_SERVO_JUMP_RAD)
        except PlanningError as exc:
            raise PlanningError(f"servo_tcp to TCP pose {np.round(pose, 4).tolist()} refused: {exc}") from exc
        with self._physics.lock:
            self._q_goal = q
            self._last_setpoint = pose.copy()

    def wait_period(self) -> None:
        self._check_open()
        self._clock.wait_period()

    def stop(self) -> None:
        """Hold where the servo target is now (the arm tracks it within a fraction of a mm)."""
        with self._physics.lock:
            self._q_goal = self._q_cmd.copy()
            self._last_setpoint = None

    def set_free_drive(self, enabled: bool) -> None:
        log.info(
            "free drive %s requested: the twin has no hand guiding, the arm holds its pose",
            "on" if enabled else "off",
        )
        self.stop()

    def close(self) -> None:
        if not self._closed:
            self.stop()
            self._closed = True
            if self._on_close is not None:
                self._on_close()

    # --- twin helpers ---------------------------------------------------------------------------

    def tcp_pose_from_joints(self, q: np.ndarray) -> np.ndarray:
        """UR-convention TCP pose (base frame) for joints q, with the profile's TCP offset."""
        return matrix_to_pose(forward(q) @ self._t_flange_tcp)

    def hold_joints(self, q: np.ndarray) -> None:
        """Point the servo at q with no motion pending (after a teleport)."""
        with self._physics.lock:
            self._q_cmd = np.array(q, dtype=float)
            self._q_goal = self._q_cmd.copy()
            self._last_setpoint = None

    def place_joints(self, joints_rad: np.ndarray) -> None:
        """Teleport the arm to ``joints_rad`` at rest and hold it there (no settling time)."""
        q = np.asarray(joints_rad, dtype=float)
        with self._physics.lock:
            self._physics.set_arm_joints(q)
            self.hold_joints(q)

    @property
    def joint_goal_rad(self) -> np.ndarray:
        return self._q_goal.copy()

    def _before_period(self) -> None:
        step = np.clip(self._q_goal - self._q_cmd, -self._max_step_rad, self._max_step_rad)
        self._q_cmd = self._q_cmd + step
        qd_ff = step / self.period_s
        p = self._physics
        # The spring acts on the joints at the start of the step and the damping (implicit) on the
        # speed at its end, so the target is last period's point plus kv/kp of the feed-forward speed:
        # kp (q_prev + kv/kp qd_ff - q) - kv qd = kp (q_prev - q) + kv (qd_ff - qd).
        p.data.ctrl[p.idx.arm_actuators] = (self._q_cmd - step) + self._kv_over_kp * qd_ff

    def _check_open(self) -> None:
        if self._closed:
            raise HardwareError("the twin arm is closed: build the cell again to command it")
