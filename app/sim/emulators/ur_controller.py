"""The emulated UR controller: registers, robot/safety/runtime state and the 500 Hz cycle.

Every period the cycle runs the control program's register loop, advances the active motion, lets the
backend follow it and publishes one snapshot that the RTDE connections stream. All state sits behind one
lock: the RTDE, dashboard and script-port threads only write inputs or call the methods below.

Safety, as modelled here: a protective stop halts the arm and ends the running program (so a client must
re-upload it, as ur_rtde users do with ``reuploadScript()`` after the unlock); ``unlock protective stop`` is
refused for ``unlock_delay_s`` after the stop (5 s on a UR); no program starts while the robot is
stopped or not RUNNING. An emergency stop also powers the arm off (``power on`` + ``brake release``).
"""

from __future__ import annotations

import logging
import threading
import time
from typing import SupportsFloat, SupportsInt, cast

import numpy as np

from app.errors import AppError, PlanningError
from app.geometry import matrix_to_pose, matrix_to_rotvec, pose_to_matrix
from app.kinematics import ur5e
from app.sim.emulators.ur_backend import ArmBackend
from app.sim.emulators.ur_motion import Hold, Motion, Stop
from app.sim.emulators.ur_snapshot import static_snapshot, update_snapshot

log = logging.getLogger(__name__)

CONTROLLER_VERSION = (5, 15, 0, 115233)
POLYSCOPE_VERSION = "URSoftware 5.15.0.115233 (Feb 07 2024)"
SERIAL_NUMBER = "20235500001"

ROBOT_MODES = {3: "POWER_OFF", 4: "POWER_ON", 5: "IDLE", 7: "RUNNING"}
SAFETY_MODES = {1: "NORMAL", 3: "PROTECTIVE_STOP", 7: "ROBOT_EMERGENCY_STOP"}
RUNTIME_STOPPED, RUNTIME_PLAYING = 1, 2
ROBOT_POWER_OFF, ROBOT_IDLE, ROBOT_RUNNING = 3, 5, 7
SAFETY_NORMAL, SAFETY_PROTECTIVE, SAFETY_ESTOP = 1, 3, 7
SAFETY_STOP_DECEL_RADPS2 = 20.0


class Registers:
    """The RTDE general-purpose registers (0-47) plus every other input field by name."""

    def __init__(self) -> None:
        self.in_int = [0] * 48
        self.in_double = [0.0] * 48
        self.out_int = [0] * 48
        self.out_double = [0.0] * 48
        self.in_other: dict[str, object] = {}

    def write_input(self, name: str, value: object) -> None:
        if name.startswith("input_int_register_"):
            # an INT32 / DOUBLE register field: the wire decodes it to a number
            self.in_int[int(name.rsplit("_", 1)[1])] = int(cast(SupportsInt, value))
        elif name.startswith("input_double_register_"):
            self.in_double[int(name.rsplit("_", 1)[1])] = float(cast(SupportsFloat, value))
        else:
            self.in_other[name] = value


class URController:
    def __init__(
        self,
        backend: ArmBackend,
        tcp_offset_pose: np.ndarray,
        period_s: float = 0.002,
        unlock_delay_s: float = 5.0,
    ):
        self.lock = threading.RLock()
        self.backend = backend
        self.period_s = period_s
        self.unlock_delay_s = unlock_delay_s
        self.regs = Registers()
        self.motion: Motion = Hold()
        self.program = None  # the running program (ControlScript or a one-shot program), or None
        self.last_program = None
        self.runtime_state = RUNTIME_STOPPED
        self.robot_mode = ROBOT_RUNNING
        self.safety_mode = SAFETY_NORMAL
        self.protective_stop_at: float | None = None
        self.remote_control = True
        self.teach_mode = False
        self._last_refusal = ""
        self.stream_frozen_until = 0.0
        self.payload_kg, self.payload_cog_m = 0.0, [0.0, 0.0, 0.0]
        self.set_tcp(tcp_offset_pose)
        q, _ = backend.actual()
        self.q_target, self.qd_target = q.copy(), np.zeros(6)
        self.tick_count = 0
        self.time_s = 0.0
        self.cycle_stats = {"late_cycles": 0, "max_late_ms": 0.0}  # written by the cycle loop
        self._last_tcp = ur5e.forward(q) @ self.t_flange_tcp
        self.snapshot: dict[str, object] = static_snapshot()
        self._publish(q, np.zeros(6))

    # ----- state used by the program and the dashboard -------------------------------------------------
    def set_tcp(self, tcp_offset_pose) -> None:
        self.tcp_offset_pose = [float(v) for v in tcp_offset_pose]
        self.t_flange_tcp = pose_to_matrix(np.asarray(self.tcp_offset_pose))

    def tcp_matrix(self, q: np.ndarray) -> np.ndarray:
        return ur5e.forward(q) @ self.t_flange_tcp

    @property
    def safety_stopped(self) -> bool:
        return self.safety_mode != SAFETY_NORMAL

    @property
    def motion_allowed(self) -> bool:
        return self.robot_mode == ROBOT_RUNNING and not self.safety_stopped and not self.teach_mode

    def start_motion(self, motion: Motion) -> bool:
        if not self.motion_allowed:
            reason = (
                f"{motion.name} refused: robot mode {ROBOT_MODES.get(self.robot_mode)}, safety "
                f"{SAFETY_MODES.get(self.safety_mode)}, teach mode {self.teach_mode}"
            )
            if reason != self._last_refusal:  # a servo stream repeats it 500 times a second
                log.warning(reason)
                self._last_refusal = reason
            return False
        self._last_refusal = ""
        self.motion = motion
        return True

    def halt(self, decel_radps2: float = SAFETY_STOP_DECEL_RADPS2) -> None:
        self.motion = Stop(decel_radps2)

    # ----- programs ------------------------------------------------------------------------------------
    def load_program(self, program) -> None:
        """A program arrived on the script port: it replaces the running one (if the robot may run it)."""
        with self.lock:
            if self.program is not None:
                self.stop_program(f"replaced by {program.name}")
            if self.robot_mode != ROBOT_RUNNING or self.safety_stopped:
                log.warning(
                    "program %s not started: robot mode %s, safety %s",
                    program.name,
                    ROBOT_MODES.get(self.robot_mode),
                    SAFETY_MODES.get(self.safety_mode),
                )
                return
            self.program = program
            self.last_program = program
            self.runtime_state = RUNTIME_PLAYING
            program.begin(self)
            log.info("program %s started", program.name)

    def stop_program(self, reason: str) -> None:
        with self.lock:
            if self.program is None:
                return
            log.info("program %s stopped: %s", self.program.name, reason)
            self.program.end(self)
            self.program = None
            self.runtime_state = RUNTIME_STOPPED
            if self.teach_mode:
                self.teach_mode = False
                self.backend.set_free_drive(False)
            self.halt()

    def runtime_error(self, reason: str) -> None:
        """What a URScript runtime exception does: log it and stop the program."""
        log.error("runtime error in %s: %s", getattr(self.program, "name", "?"), reason)
        self.stop_program(f"runtime error: {reason}")

    # ----- safety --------------------------------------------------------------------------------------
    def protective_stop(self, reason: str) -> None:
        with self.lock:
            if self.safety_mode == SAFETY_PROTECTIVE:
                return
            log.warning("protective stop: %s", reason)
            self.safety_mode = SAFETY_PROTECTIVE
            self.protective_stop_at = time.monotonic()
            self.halt()
            self.stop_program("protective stop")

    def unlock_protective_stop(self) -> str:
        with self.lock:
            if self.safety_mode != SAFETY_PROTECTIVE:
                return "Protective stop releasing"  # a real controller answers this too when not stopped
            waited = time.monotonic() - (self.protective_stop_at or 0.0)
            if waited < self.unlock_delay_s:
                return (
                    f"Cannot unlock protective stop until {self.unlock_delay_s:g}s after occurrence. "
                    "Always inspect cause of protective stop before unlocking"
                )
            self.safety_mode = SAFETY_NORMAL
            self.protective_stop_at = None
            return "Protective stop releasing"

    def emergency_stop(self, pressed: bool) -> None:
        with self.lock:
            if pressed:
                log.warning("emergency stop pressed")
                self.safety_mode = SAFETY_ESTOP
                self.motion = Hold()  # category 1 in reality; a kinematic arm just stops where it is
                self.qd_target = np.zeros(6)
                self.stop_program("emergency stop")
                self.robot_mode = ROBOT_POWER_OFF  # an e-stop removes arm power
            elif self.safety_mode == SAFETY_ESTOP:
                self.safety_mode = SAFETY_NORMAL

    def set_power(self, on: bool) -> None:
        with self.lock:
            if not on:
                self.stop_program("power off")
                self.robot_mode = ROBOT_POWER_OFF
            elif self.robot_mode == ROBOT_POWER_OFF:
                self.robot_mode = ROBOT_IDLE

    def release_brakes(self) -> None:
        with self.lock:
            if self.robot_mode == ROBOT_IDLE and self.safety_mode == SAFETY_NORMAL:
                self.robot_mode = ROBOT_RUNNING

    # ----- the cycle -----------------------------------------------------------------------------------
    def write_inputs(self, values: dict[str, object]) -> None:
        with self.lock:
            for name, value in values.items():
                self.regs.write_input(name, value)

    def tick(self) -> None:
        with self.lock:
            if self.program is not None:
                self.program.step(self)
            q_next = self.q_target
            try:
                q_next = self.motion.advance(self.q_target, self.qd_target, self.period_s)
            except PlanningError as exc:
                self.runtime_error(f"{self.motion.name}: {exc}")
            if self.motion.finished and isinstance(self.motion, Stop):
                self.motion = Hold()
            self.qd_target = (q_next - self.q_target) / self.period_s
            self.q_target = np.asarray(q_next, dtype=float)
            try:
                self.backend.follow(self.q_target, self.period_s)
            except AppError as exc:  # the twin refused a setpoint: a real arm would protective-stop
                self.protective_stop(f"the arm could not follow the target: {exc}")
            q, qd = self.backend.actual()
            if self.teach_mode:  # a hand-guided arm: the target is wherever the arm is
                self.q_target, self.qd_target = q.copy(), np.zeros(6)
            self.tick_count += 1
            self.time_s = self.tick_count * self.period_s
            self._publish(q, qd)

    def place(self, joints_rad: np.ndarray) -> None:
        with self.lock:
            self.backend.place(joints_rad)
            q, _ = self.backend.actual()
            self.q_target, self.qd_target = q.copy(), np.zeros(6)
            self.motion = Hold()
            self._last_tcp = self.tcp_matrix(q)

    def _publish(self, q: np.ndarray, qd: np.ndarray) -> None:
        t_tcp = self.tcp_matrix(q)
        tcp_speed = np.concatenate(
            [
                (t_tcp[:3, 3] - self._last_tcp[:3, 3]) / self.period_s,
                matrix_to_rotvec(t_tcp[:3, :3] @ self._last_tcp[:3, :3].T) / self.period_s,
            ]
        )
        self._last_tcp = t_tcp
        tcp_pose = matrix_to_pose(t_tcp)
        # the kinematic backend tracks exactly: no second FK for the target then
        same = np.array_equal(q, self.q_target)
        target_pose = tcp_pose if same else matrix_to_pose(self.tcp_matrix(self.q_target))
        robot_bits, safety_bits = self.status_bits()
        update_snapshot(
            self.snapshot,
            {
                "timestamp": self.time_s,
                "target_q": self.q_target.tolist(),
                "target_qd": self.qd_target.tolist(),
                "actual_q": q.tolist(),
                "actual_qd": qd.tolist(),
                "actual_TCP_pose": tcp_pose.tolist(),
                "actual_TCP_speed": tcp_speed.tolist(),
                "target_TCP_pose": target_pose.tolist(),
                "target_TCP_speed": tcp_speed.tolist(),
                "robot_mode": self.robot_mode,
                "safety_mode": self.safety_mode,
                "runtime_state": self.runtime_state,
                "robot_status_bits": robot_bits,
                "safety_status_bits": safety_bits,
                "payload": self.payload_kg,
                "payload_cog": list(self.payload_cog_m),
            },
        )

    def status_bits(self) -> tuple[int, int]:
        """(robot_status_bits, safety_status_bits) as RTDE publishes them."""
        robot = (1 if self.robot_mode >= 4 else 0) | (2 if self.runtime_state == RUNTIME_PLAYING else 0)
        safety = {SAFETY_NORMAL: 1, SAFETY_PROTECTIVE: 1 << 2, SAFETY_ESTOP: (1 << 6) | (1 << 7)}[
            self.safety_mode
        ]
        return robot, safety

    def state_report(self) -> dict[str, object]:
        """A plain summary for the emulator's control channel (tests assert on it)."""
        with self.lock:
            q, _ = self.backend.actual()
            return {
                "joints_rad": q.tolist(),
                "tcp_pose": matrix_to_pose(self.tcp_matrix(q)).tolist(),
                "tcp_offset": list(self.tcp_offset_pose),
                "runtime_state": self.runtime_state,
                "robot_mode": ROBOT_MODES.get(self.robot_mode, str(self.robot_mode)),
                "safety_mode": SAFETY_MODES.get(self.safety_mode, str(self.safety_mode)),
                "program": getattr(self.program, "name", None),
                "motion": self.motion.name,
                "teach_mode": self.teach_mode,
                "remote_control": self.remote_control,
                "time_s": self.time_s,
                **self.cycle_stats,
            }
