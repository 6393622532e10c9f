"""The ``rtde_control`` program ur_rtde uploads, emulated as its register-level command loop.

Registers are relative to the offsets read from the uploaded script (0, or 24 for the upper range):
in int 0 = command, in int 1.. / in double 0.. = parameters; out int 0 = handshake (1 READY, 2 DONE),
out int 1 = integer result, out int 2 = async progress word, out double 0..5 = vector results.
Real-time commands (servo/speed) are applied every cycle while they stay in the command register and
answer READY; any other command runs once (a blocking motion holds DONE back until it has finished)
and the loop then waits for the client's clear (command 0).

Not emulated: path moves (command 45: a runtime error stops the program, so the client's call fails
instead of hanging), force mode (the arm just holds), the watchdog, contact detection and jogging
(answered DONE without effect). ``triggerProtectiveStop()`` returns False: the stop ends the program
before it can answer DONE.
"""

from __future__ import annotations

import logging
from collections.abc import Callable
from typing import TYPE_CHECKING

import numpy as np

from app.errors import PlanningError
from app.geometry import matrix_to_pose, pose_to_matrix
from app.kinematics import ur5e
from app.sim.emulators.ur_motion import (
    Hold,
    JointMove,
    LinearMove,
    Motion,
    ServoTracker,
    SpeedJoint,
    SpeedLinear,
    Stop,
)

if TYPE_CHECKING:
    from app.sim.emulators.ur_controller import URController

log = logging.getLogger(__name__)

READY, DONE = 1, 2
STOP_SCRIPT = 255
RT_COMMANDS = {6, 9, 10, 11, 24, 25, 26, 27, 38, 58, 66, 67, 68, 69, 70, 71}
STEADY_SPEED_RADPS = 1e-4

Wait = Callable[[], bool]


class ControlScript:
    name = "rtde_control"

    def __init__(self, int_offset: int = 0, double_offset: int = 0):
        self.oi, self.od = int_offset, double_offset
        self.executing = False
        self.waiting: Wait | None = None
        self.async_motion: Motion | None = None
        self.async_op_id = 0
        self.async_writes = 0
        self._servo_pose_key: tuple | None = None

    def fresh(self) -> ControlScript:
        """The same program, not yet started (dashboard ``play`` restarts the last program)."""
        return ControlScript(self.oi, self.od)

    # ----- registers -----------------------------------------------------------------------------------
    def in_int(self, ctrl, index: int) -> int:
        return ctrl.regs.in_int[self.oi + index]

    def in_doubles(self, ctrl, index: int, count: int = 1) -> np.ndarray:
        return np.array(ctrl.regs.in_double[self.od + index : self.od + index + count], dtype=float)

    def in_double(self, ctrl, index: int) -> float:
        return float(ctrl.regs.in_double[self.od + index])

    def out_int(self, ctrl, index: int, value: int) -> None:
        ctrl.regs.out_int[self.oi + index] = int(value)

    def out_doubles(self, ctrl, values) -> None:
        for k, v in enumerate(values):
            ctrl.regs.out_double[self.od + k] = float(v)

    # ----- program lifecycle ---------------------------------------------------------------------------
    def begin(self, ctrl: URController) -> None:
        self.out_int(ctrl, 0, READY)

    def end(self, ctrl: URController) -> None:
        if self.async_motion is not None:
            self._write_async(ctrl, running=False)
            self.async_motion = None

    def step(self, ctrl: URController) -> None:
        self._update_async(ctrl)
        if self.waiting is not None:
            if not self.waiting():
                return
            self.waiting = None
            self.out_int(ctrl, 0, DONE)
            self.executing = True
            return
        cmd = self.in_int(ctrl, 0)
        if cmd in RT_COMMANDS:
            REALTIME[cmd](self, ctrl)
            if ctrl.program is self:
                self.out_int(ctrl, 0, READY)
        elif cmd == 0:
            self.executing = False
            self.out_int(ctrl, 0, READY)
        elif not self.executing:
            self._run(ctrl, cmd)

    def _run(self, ctrl, cmd: int) -> None:
        handler = COMMANDS.get(cmd)
        if handler is None:
            log.warning("command %d is not emulated: answering DONE without doing anything", cmd)
            result = None
        else:
            try:
                result = handler(self, ctrl)
            except PlanningError as exc:
                ctrl.runtime_error(f"command {cmd}: {exc}")
                return
        if ctrl.program is not self:  # the command ended the program (stopScript, protective stop)
            return
        if result is None:
            self.out_int(ctrl, 0, DONE)
            self.executing = True
        else:
            self.waiting = result

    # ----- async progress ------------------------------------------------------------------------------
    def _write_async(self, ctrl, running: bool, progress: int = 0) -> None:
        self.async_writes += 1
        word = (progress & 0x7FFF) | (0x8000 if running else 0)
        word |= (self.async_writes & 0x7F) << 16 | (self.async_op_id & 0x7F) << 24
        self.out_int(ctrl, 2, word)

    def _begin_async(self, ctrl, motion: Motion) -> None:
        self.async_op_id += 1
        self.async_motion = motion
        self._write_async(ctrl, running=True)

    def _update_async(self, ctrl) -> None:
        motion = self.async_motion
        if motion is not None and (ctrl.motion is not motion or motion.finished):
            self.async_motion = None
            self._write_async(ctrl, running=False)

    # ----- helpers for the handlers --------------------------------------------------------------------
    def start_move(self, ctrl, motion: Motion) -> Wait | None:
        if not ctrl.start_motion(motion):
            return None
        if self.in_int(ctrl, 1) == 1:
            self._begin_async(ctrl, motion)
            return None
        return lambda: ctrl.motion is not motion or motion.finished

    def stop_motion(self, ctrl, decel: float, wait: bool = True) -> Wait | None:
        stop = Stop(decel)
        ctrl.motion = stop
        return (lambda: ctrl.motion is not stop or stop.finished) if wait else None

    def servo_to(self, ctrl, q_setpoint: np.ndarray, lookahead_s: float, gain: float) -> None:
        motion = ctrl.motion
        if isinstance(motion, ServoTracker):
            motion.q_setpoint = q_setpoint
            motion.set_params(lookahead_s, gain)
        else:
            ctrl.start_motion(ServoTracker(q_setpoint, lookahead_s, gain))

    def ik_nearest(self, ctrl, tcp_pose: np.ndarray, q_near: np.ndarray | None = None) -> np.ndarray:
        t_flange = pose_to_matrix(tcp_pose) @ np.linalg.inv(ctrl.t_flange_tcp)
        return ur5e.inverse(t_flange, ctrl.q_target if q_near is None else q_near)


# ----- command handlers: each returns None (answer DONE now) or a Wait (DONE once it is true) -----------
def _move_j(sc: ControlScript, ctrl) -> Wait | None:
    v, a = sc.in_doubles(ctrl, 6, 2)
    return sc.start_move(ctrl, JointMove(ctrl.q_target, sc.in_doubles(ctrl, 0, 6), v, a))


def _move_j_ik(sc: ControlScript, ctrl) -> Wait | None:
    v, a = sc.in_doubles(ctrl, 6, 2)
    q_goal = sc.ik_nearest(ctrl, sc.in_doubles(ctrl, 0, 6))
    return sc.start_move(ctrl, JointMove(ctrl.q_target, q_goal, v, a))


def _move_l(sc: ControlScript, ctrl) -> Wait | None:
    v, a = sc.in_doubles(ctrl, 6, 2)
    goal = pose_to_matrix(sc.in_doubles(ctrl, 0, 6))
    return sc.start_move(ctrl, LinearMove(ctrl.tcp_matrix(ctrl.q_target), goal, ctrl.t_flange_tcp, v, a))


def _move_l_fk(sc: ControlScript, ctrl) -> Wait | None:
    v, a = sc.in_doubles(ctrl, 6, 2)
    goal = ctrl.tcp_matrix(sc.in_doubles(ctrl, 0, 6))
    return sc.start_move(ctrl, LinearMove(ctrl.tcp_matrix(ctrl.q_target), goal, ctrl.t_flange_tcp, v, a))


def _servo_j(sc: ControlScript, ctrl) -> None:
    sc.servo_to(ctrl, sc.in_doubles(ctrl, 0, 6), sc.in_double(ctrl, 9), sc.in_double(ctrl, 10))


def _servo_l(sc: ControlScript, ctrl) -> None:
    pose = sc.in_doubles(ctrl, 0, 6)
    key = tuple(pose)
    motion = ctrl.motion
    if key == sc._servo_pose_key and isinstance(motion, ServoTracker):
        motion.set_params(sc.in_double(ctrl, 9), sc.in_double(ctrl, 10))
        return  # the same setpoint again (the loop re-reads it every cycle): no new IK
    q_near = motion.q_setpoint if isinstance(motion, ServoTracker) else ctrl.q_target
    try:
        q_setpoint = sc.ik_nearest(ctrl, pose, q_near)
    except PlanningError as exc:
        ctrl.runtime_error(f"servoL: {exc}")
        return
    sc._servo_pose_key = key
    sc.servo_to(ctrl, q_setpoint, sc.in_double(ctrl, 9), sc.in_double(ctrl, 10))


def _speed_j(sc: ControlScript, ctrl) -> None:
    qd, accel = sc.in_doubles(ctrl, 0, 6), sc.in_double(ctrl, 6)
    if isinstance(ctrl.motion, SpeedJoint):
        ctrl.motion.qd_goal, ctrl.motion.accel = qd, max(accel, 1e-6)
    else:
        ctrl.start_motion(SpeedJoint(qd, accel))


def _speed_l(sc: ControlScript, ctrl) -> None:
    xd, accel = sc.in_doubles(ctrl, 0, 6), sc.in_double(ctrl, 6)
    if isinstance(ctrl.motion, SpeedLinear):
        ctrl.motion.xd_goal, ctrl.motion.accel = xd, max(accel, 1e-6)
    else:
        ctrl.start_motion(SpeedLinear(xd, accel, ctrl.t_flange_tcp, ctrl.q_target))


def _hold(sc: ControlScript, ctrl) -> None:
    if not isinstance(ctrl.motion, Hold):
        ctrl.motion = Hold()


def _out_flange_pose(sc: ControlScript, ctrl) -> None:
    sc.out_doubles(ctrl, matrix_to_pose(ur5e.forward(ctrl.backend.actual()[0])))


def _teach(enabled: bool) -> Callable[[ControlScript, object], None]:
    def handler(sc: ControlScript, ctrl) -> None:
        ctrl.motion = Hold()
        ctrl.teach_mode = enabled
        ctrl.backend.set_free_drive(enabled)

    return handler


def _set_payload(sc: ControlScript, ctrl) -> None:
    ctrl.payload_kg = sc.in_double(ctrl, 0)
    ctrl.payload_cog_m = sc.in_doubles(ctrl, 1, 3).tolist()


def _ik_default(sc: ControlScript, ctrl) -> None:
    sc.out_doubles(ctrl, sc.ik_nearest(ctrl, sc.in_doubles(ctrl, 0, 6)))


def _ik_args(sc: ControlScript, ctrl) -> None:
    sc.out_doubles(ctrl, sc.ik_nearest(ctrl, sc.in_doubles(ctrl, 0, 6), sc.in_doubles(ctrl, 6, 6)))


def _ik_has_solution(sc: ControlScript, ctrl) -> None:
    try:
        sc.ik_nearest(ctrl, sc.in_doubles(ctrl, 0, 6))
        sc.out_int(ctrl, 1, 1)
    except PlanningError:
        sc.out_int(ctrl, 1, 0)


def _fk_default(sc: ControlScript, ctrl) -> None:
    sc.out_doubles(ctrl, matrix_to_pose(ctrl.tcp_matrix(ctrl.backend.actual()[0])))


def _fk_args(sc: ControlScript, ctrl) -> None:
    t_flange_tcp = pose_to_matrix(sc.in_doubles(ctrl, 6, 6))
    sc.out_doubles(ctrl, matrix_to_pose(ur5e.forward(sc.in_doubles(ctrl, 0, 6)) @ t_flange_tcp))


def _pose_trans(sc: ControlScript, ctrl) -> None:
    t = pose_to_matrix(sc.in_doubles(ctrl, 0, 6)) @ pose_to_matrix(sc.in_doubles(ctrl, 6, 6))
    sc.out_doubles(ctrl, matrix_to_pose(t))


def _is_steady(sc: ControlScript, ctrl) -> None:
    steady = float(np.max(np.abs(ctrl.backend.actual()[1]))) < STEADY_SPEED_RADPS
    sc.out_int(ctrl, 1, 1 if steady else 0)


def _stop_async_aware(sc: ControlScript, ctrl) -> Wait | None:
    return sc.stop_motion(ctrl, sc.in_double(ctrl, 0), wait=sc.in_int(ctrl, 1) != 1)


def _protective_stop(sc: ControlScript, ctrl) -> None:
    ctrl.protective_stop("triggerProtectiveStop() from the control script")


def _stop_script(sc: ControlScript, ctrl) -> None:
    ctrl.stop_program("stopScript() (command 255)")


def _move_path(sc: ControlScript, ctrl) -> None:
    ctrl.runtime_error("path moves (command 45) are not emulated: use single moveL/moveJ calls")


REALTIME: dict[int, Callable[[ControlScript, URController], None]] = {
    6: _hold,  # forceMode: the emulator just holds the pose
    9: _speed_j,
    10: _speed_l,
    11: _servo_j,
    24: _servo_l,
    25: lambda sc, ctrl: sc.out_int(ctrl, 1, 0),  # toolContact: never in contact
    26: lambda sc, ctrl: sc.out_doubles(ctrl, [ctrl.period_s]),  # getStepTime
    27: lambda sc, ctrl: sc.out_doubles(ctrl, ctrl.backend.actual()[0]),  # joint position history
    38: lambda sc, ctrl: sc.out_doubles(ctrl, np.zeros(6)),  # getJointTorques
    58: _out_flange_pose,  # getActualToolFlangePose
    **{cmd: lambda sc, ctrl: None for cmd in range(66, 72)},  # mass matrix, Jacobian...: no-ops on 5.15
}

COMMANDS: dict[int, Callable[[ControlScript, URController], Wait | None]] = {
    1: _move_j,
    2: _move_j_ik,
    3: _move_l,
    4: _move_l_fk,
    7: lambda sc, ctrl: None,  # forceModeStop
    15: lambda sc, ctrl: sc.stop_motion(ctrl, sc.in_double(ctrl, 0)),  # speedStop
    16: lambda sc, ctrl: sc.stop_motion(ctrl, sc.in_double(ctrl, 0)),  # servoStop
    17: _set_payload,
    18: _teach(True),
    19: _teach(False),
    28: lambda sc, ctrl: sc.out_doubles(ctrl, matrix_to_pose(ctrl.tcp_matrix(ctrl.q_target))),
    29: lambda sc, ctrl: ctrl.set_tcp(sc.in_doubles(ctrl, 0, 6)),
    30: _ik_args,
    31: _protective_stop,
    33: _stop_async_aware,  # stopL
    34: _stop_async_aware,  # stopJ
    36: _ik_has_solution,  # isPoseWithinSafetyLimits: reachable counts as within
    37: lambda sc, ctrl: sc.out_int(ctrl, 1, 1),  # isJointsWithinSafetyLimits
    39: _pose_trans,
    40: lambda sc, ctrl: sc.out_doubles(ctrl, ctrl.tcp_offset_pose),
    43: _fk_default,
    44: _fk_args,
    45: _move_path,
    46: _ik_default,
    47: _is_steady,
    52: _teach(True),  # freedriveMode
    53: _teach(False),  # endFreedriveMode
    54: lambda sc, ctrl: sc.out_int(ctrl, 1, 1 if ctrl.teach_mode else 0),  # getFreedriveStatus
    60: _ik_has_solution,
    65: _set_payload,  # setTargetPayload
    STOP_SCRIPT: _stop_script,
}
