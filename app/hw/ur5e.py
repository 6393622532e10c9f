"""The UR5e driver: the ``Arm`` contract over ur_rtde (RTDE receive + control interfaces).

- ``connect()`` is separate from the constructor: socket probes with a timeout first (ur_rtde waits
  forever on a silent peer), then the two interfaces, then the TCP offset from the profile.
- ``servo_tcp`` streams ``servoL`` with the profile's lookahead and gain inside ``initPeriod``/``waitPeriod``.
- Every cycle the driver checks the link and the robot: a lost connection, a state that stops advancing
  (ur_rtde keeps returning the last values), a protective or emergency stop, or a stopped program ends
  motion and raises ``HardwareError`` with the reason. The fault (a ``ur_faults.Fault``: kind and message) is
  latched until ``reconnect()``; the advice in the error is chosen by its kind.
- Blocking ur_rtde calls that could wait on a dead controller (ur_rtde then blocks for minutes) are only made
  while the link is fresh, and always with a bounded wait.
"""

from __future__ import annotations

import logging
import sys
import threading
import time
from collections.abc import Callable
from typing import Any, NoReturn

import numpy as np

from app.config.schema import ArmConfig, MotionConfig
from app.errors import HardwareError
from app.geometry import rotation_angle_between, rotvec_to_matrix
from app.hw import ur5e_probe as probe
from app.hw.contracts import ArmState
from app.hw.ur_faults import Fault, FaultKind, safety_fault_kind

log = logging.getLogger(__name__)

STATE_FIELDS = [
    "timestamp",
    "actual_q",
    "actual_TCP_pose",
    "actual_TCP_speed",
    "robot_mode",
    "safety_mode",
    "safety_status_bits",
    "runtime_state",
    "robot_status_bits",
]
STALE_AFTER_CYCLES = 40  # 80 ms at 500 Hz: detection stays inside 100 ms, a loaded PC's hiccups stay below
COMMAND_TIMEOUT_S = 2.0  # longest a stop/teach command may take before the controller counts as unresponsive
MOVE_POLL_S = 0.004
REFUSAL_DIAGNOSIS_S = 0.1  # only spent when a command was refused and the state shows no reason yet


class UR5eArm:
    """A UR5e e-Series behind RTDE. Construct from the profile, then ``connect()``."""

    def __init__(
        self, arm_cfg: ArmConfig, motion_cfg: MotionConfig, stale_after_cycles: int = STALE_AFTER_CYCLES
    ):
        self.period_s = float(motion_cfg.period_s)
        self.host = arm_cfg.host
        self._arm_cfg, self._motion_cfg = arm_cfg, motion_cfg
        self._tcp_offset = [*arm_cfg.tcp_offset_m, 0.0, 0.0, 0.0]
        self._stop_decel = max(2.0 * motion_cfg.max_accel_mps2, 1.0)
        self.stale_after_cycles = int(stale_after_cycles)  # a state older than this many cycles: link lost
        # ur_rtde's waitPeriod spins the CPU to the deadline; at real-time priority (the servo process)
        # that spin would run into the kernel's real-time throttling, so there the cycle sleeps instead
        self.pace_by_sleep = False
        self._sleep_deadline = 0.0
        self._receive: Any = None
        self._control: Any = None
        self._reset_watch()

    def _reset_watch(self) -> None:
        self._fault: Fault | None = None
        self._cycle_start = None
        self._streaming = False
        self._last_timestamp: float | None = None
        self._stale_cycles = 0

    # ----- connection ----------------------------------------------------------------------------------
    @property
    def fault(self) -> Fault | None:
        """The latched reason motion stopped (cleared by ``reconnect()``), or None; str() is its message."""
        return self._fault

    @property
    def connected(self) -> bool:
        return self._receive is not None and self._control is not None

    def connect(self) -> None:
        """Probe the controller, open the RTDE interfaces and set the TCP; HardwareError naming the IP."""
        if self.connected:
            return
        probe.probe_controller(self.host, self._arm_cfg.connect_timeout_s)
        import rtde_control
        import rtde_receive

        frequency = 1.0 / self.period_s
        try:
            self._receive = rtde_receive.RTDEReceiveInterface(self.host, frequency, STATE_FIELDS)
            self._control = rtde_control.RTDEControlInterface(self.host, frequency)
        except RuntimeError as exc:
            self._release()
            raise HardwareError(
                f"ur_rtde could not open the UR5e at {self.host}: {exc}; check remote control on the "
                f"pendant and that no other program holds the robot's RTDE registers"
            ) from exc
        self._reset_watch()
        self._wait_fresh_state(packages=2)  # the receive stream may trail the control interface's
        self._last_timestamp = self._receive.getTimestamp()
        if not self._control.setTcp(self._tcp_offset):
            self._check()
            self._fault = Fault(FaultKind.REFUSED, "the controller refused setTcp")
            self._raise_fault(self._fault)
        log.info("connected to the UR5e at %s (TCP offset %s m)", self.host, self._tcp_offset[:3])

    def reconnect(self) -> None:
        """Explicit recovery after a fault: drop both interfaces and connect afresh (about a second)."""
        log.info("reconnecting to the UR5e at %s", self.host)
        self._release()
        self.connect()

    def close(self) -> None:
        if not self.connected:
            return
        try:
            self.stop()
            if self._link_fresh() and self._receive.getRuntimeState() == probe.RUNTIME_PLAYING:
                self._bounded(self._control.stopScript, "stopScript")
        finally:
            self._release()

    def _release(self) -> None:
        """Disconnect both interfaces now. The control interface goes first (it owns the input registers).

        ur_rtde's destructor disconnects (0.5 s); an explicit disconnect() before it would cost that twice.
        So an interface only referenced here is simply dropped, and one still referenced elsewhere (a
        traceback's frame, a stop stuck in a bounded call) is disconnected explicitly, or its connection and
        registers would stay taken until that reference goes.
        """
        control, self._control = self._control, None
        receive, self._receive = self._receive, None
        _disconnect_if_shared(control)
        _disconnect_if_shared(receive)
        del control, receive  # the last references: the destructors disconnect here
        self._reset_watch()

    # ----- state ---------------------------------------------------------------------------------------
    def read_state(self) -> ArmState:
        r = self._require()[0]
        now = time.monotonic()
        runtime = r.getRuntimeState()
        return ArmState(
            timestamp_s=now,
            tcp_pose_in_base=np.asarray(r.getActualTCPPose()),
            joints_rad=np.asarray(r.getActualQ()),
            tcp_speed_in_base=np.asarray(r.getActualTCPSpeed()),
            robot_mode=probe.ROBOT_MODE_NAMES.get(r.getRobotMode(), "UNKNOWN"),
            safety_status=probe.safety_status_name(r.getSafetyStatusBits()),
            program_running=runtime == probe.RUNTIME_PLAYING,
            connected=self._link_fresh(),
        )

    # ----- streaming -----------------------------------------------------------------------------------
    def servo_tcp(self, tcp_pose_in_base: np.ndarray) -> None:
        _, c = self._require()
        if self._fault is not None:
            self._raise_fault(self._fault)
        if self._cycle_start is None:
            self._cycle_start = c.initPeriod()
        pose = [float(v) for v in tcp_pose_in_base]
        self._streaming = True
        try:
            ok = c.servoL(
                pose, 0.0, 0.0, self.period_s, self._arm_cfg.servo_lookahead_s, self._arm_cfg.servo_gain
            )
        except RuntimeError as exc:  # a failed write: ur_rtde tried to reconnect and gave up
            self._latch(_connection_lost(exc))
        if not ok:  # ur_rtde refuses at once in a safety stop or without a running program
            self._latch(self._reason_for_refusal("servoL"))

    def wait_period(self) -> None:
        _, c = self._require()
        if self.pace_by_sleep:
            now = time.monotonic()
            self._sleep_deadline = max(self._sleep_deadline + self.period_s, now)  # late: no catch-up burst
            time.sleep(max(0.0, self._sleep_deadline - now))
        elif self._cycle_start is None:
            time.sleep(self.period_s)
        else:
            c.waitPeriod(self._cycle_start)
        self._cycle_start = c.initPeriod()
        self._check(count_cycle=True)

    def stop(self) -> None:
        """servoStop after streaming, stopL otherwise; skipped when the controller cannot take commands."""
        if not self.connected:
            return
        streaming, self._streaming, self._cycle_start = self._streaming, False, None
        if not self._commandable():
            log.info(
                "stop: the controller is not taking commands (%s); it has stopped the arm itself",
                self._fault.message if self._fault else "program or safety state",
            )
            return
        c = self._control
        if streaming:
            self._bounded(lambda: c.servoStop(self._stop_decel), "servoStop")
        else:
            self._bounded(lambda: c.stopL(self._stop_decel, False), "stopL")

    def set_free_drive(self, enabled: bool) -> None:
        _, c = self._require()
        self._check()
        ok = self._bounded(
            c.teachMode if enabled else c.endTeachMode, "teachMode" if enabled else "endTeachMode"
        )
        if not ok:
            self._check()
            raise HardwareError(f"UR5e at {self.host} refused {'teachMode' if enabled else 'endTeachMode'}")

    # ----- blocking moves (doctor, homing) -------------------------------------------------------------
    def move_l(
        self, tcp_pose_in_base: np.ndarray, speed_mps: float | None = None, accel_mps2: float | None = None
    ) -> ArmState:
        """Straight-line move of the TCP; returns the state on arrival. Watches the robot the whole way."""
        v = speed_mps or self._motion_cfg.max_speed_mps
        a = accel_mps2 or self._motion_cfg.max_accel_mps2
        target = [float(x) for x in tcp_pose_in_base]
        start = self.read_state().tcp_pose_in_base
        distance = max(
            float(np.linalg.norm(np.asarray(target[:3]) - start[:3])),
            rotation_angle_between(rotvec_to_matrix(start[3:]), rotvec_to_matrix(np.asarray(target[3:]))),
        )
        return self._move(
            "moveL", lambda c: c.moveL(target, v, a, True), _expected_duration(max(distance, 0.3), v, a)
        )

    def move_j(self, joints_rad: np.ndarray, speed_radps: float = 1.0, accel_radps2: float = 1.4) -> ArmState:
        """Joint-space move; returns the state on arrival."""
        start = self.read_state().joints_rad
        distance = float(np.max(np.abs(np.asarray(joints_rad) - start)))
        return self._move(
            "moveJ",
            lambda c: c.moveJ([float(q) for q in joints_rad], speed_radps, accel_radps2, True),
            _expected_duration(max(distance, 0.5), speed_radps, accel_radps2),
        )

    def _move(self, name: str, send: Callable[[Any], bool], expected_s: float) -> ArmState:
        _, c = self._require()
        self._check()
        op_before = c.getAsyncOperationProgressEx().operationId()
        try:
            sent = send(c)
        except RuntimeError as exc:
            self._latch(_connection_lost(exc))
        if not sent:
            fault = self._reason_for_refusal(name)
            if fault.kind is not FaultKind.REFUSED:
                self._latch(fault)
            raise HardwareError(f"UR5e at {self.host} refused {name}: check the target is reachable")
        deadline = time.monotonic() + 2.0 * expected_s + 1.0
        try:
            while True:
                self._check(count_cycle=True)
                status = c.getAsyncOperationProgressEx()
                if status.operationId() != op_before and not status.isAsyncOperationRunning():
                    self._wait_fresh_state(packages=2)
                    return self.read_state()
                if time.monotonic() > deadline:
                    raise HardwareError(
                        f"{name} on the UR5e at {self.host} did not finish within "
                        f"{2.0 * expected_s + 1.0:.1f} s; it was stopped: check the pendant's speed slider"
                    )
                time.sleep(MOVE_POLL_S)
        except BaseException:
            self.stop()
            raise

    def _wait_fresh_state(self, packages: int, timeout_s: float = 0.1) -> None:
        """The receive interface can trail the control interface by a package: wait for newer ones."""
        r = self._receive
        seen, last = 0, r.getTimestamp()
        deadline = time.monotonic() + timeout_s
        while seen < packages and time.monotonic() < deadline:
            time.sleep(0.0005)
            stamp = r.getTimestamp()
            if stamp != last:
                seen, last = seen + 1, stamp

    # ----- the watch -----------------------------------------------------------------------------------
    def _require(self) -> tuple[Any, Any]:
        if not self.connected:
            raise HardwareError(f"the UR5e at {self.host} is not connected: call connect() first")
        return self._receive, self._control

    def _link_fresh(self) -> bool:
        """Both interfaces up and the state advancing (a stalled stream that moves again is fresh again)."""
        r, c = self._receive, self._control
        if r is None or c is None or not (r.isConnected() and c.isConnected()):
            return False
        return self._stale_cycles <= self.stale_after_cycles or r.getTimestamp() != self._last_timestamp

    def _commandable(self) -> bool:
        r = self._receive
        return (
            self._link_fresh()
            and r.getRuntimeState() == probe.RUNTIME_PLAYING
            and probe.safety_status_name(r.getSafetyStatusBits()) in probe.MOTION_SAFETY_STATES
        )

    def _diagnose(self, count_cycle: bool) -> Fault | None:
        r, c = self._receive, self._control
        if not r.isConnected() or not c.isConnected():
            return Fault(
                FaultKind.CONNECTION_LOST,
                "the RTDE connection was lost (the controller closed it or is gone)",
            )
        if count_cycle:
            timestamp = r.getTimestamp()
            self._stale_cycles = self._stale_cycles + 1 if timestamp == self._last_timestamp else 0
            self._last_timestamp = timestamp
            if self._stale_cycles > self.stale_after_cycles:
                return Fault(
                    FaultKind.STALE_STATE,
                    f"no new robot state for {self._stale_cycles} cycles (controller time stuck at "
                    f"{timestamp:.3f} s): the link or the controller stalled",
                )
        safety = probe.safety_status_name(r.getSafetyStatusBits())
        if safety not in probe.MOTION_SAFETY_STATES:
            return Fault(safety_fault_kind(safety), f"the robot is in {safety}")
        runtime = r.getRuntimeState()
        if runtime != probe.RUNTIME_PLAYING:
            return Fault(
                FaultKind.PROGRAM_STOPPED,
                f"the control program is no longer running (runtime state "
                f"{probe.RUNTIME_STATE_NAMES.get(runtime, runtime)})",
            )
        mode = r.getRobotMode()
        if mode != probe.ROBOT_RUNNING:
            return Fault(
                FaultKind.NOT_RUNNING,
                f"the robot left RUNNING mode ({probe.ROBOT_MODE_NAMES.get(mode, mode)})",
            )
        return None

    def _check(self, count_cycle: bool = False) -> None:
        """Raise the latched fault, or find a new one (then stop motion where possible and raise)."""
        if self._fault is not None:
            self._raise_fault(self._fault)
        fault = self._diagnose(count_cycle)
        if fault is not None:
            self._latch(fault)

    def _reason_for_refusal(self, command: str) -> Fault:
        """Why a command was refused: the control interface can see a stop a cycle or two before the receive
        interface does, so give the state stream a moment to show it."""
        deadline = time.monotonic() + REFUSAL_DIAGNOSIS_S
        while True:
            fault = self._diagnose(count_cycle=False)
            if fault is not None or time.monotonic() > deadline:
                return fault or Fault(
                    FaultKind.REFUSED, f"the controller refused {command} (the robot state shows no reason)"
                )
            time.sleep(0.001)

    def _latch(self, fault: Fault) -> None:
        self._fault = fault
        log.error("UR5e at %s: %s", self.host, fault.message)
        self.stop()
        self._raise_fault(fault)

    def _raise_fault(self, fault: Fault) -> NoReturn:
        hint = fault.advice
        raise HardwareError(
            f"UR5e at {self.host}: {fault.message}; motion stopped. {hint[0].upper()}{hint[1:]}"
        )

    def _bounded(self, call: Callable[[], Any], name: str, timeout_s: float = COMMAND_TIMEOUT_S) -> Any:
        """Run a blocking ur_rtde call (it releases the GIL) with a deadline; a miss latches a fault."""
        result: list[Any] = []

        def run() -> None:
            try:
                result.append(call())
            except RuntimeError as exc:  # ur_rtde reports socket failures as RuntimeError
                log.error("UR5e at %s: %s failed: %s", self.host, name, exc)

        worker = threading.Thread(target=run, daemon=True, name=f"ur5e-{name}")
        worker.start()
        worker.join(timeout_s)
        if worker.is_alive():
            self._fault = self._fault or Fault(
                FaultKind.TIMEOUT, f"the controller did not answer {name} within {timeout_s:.1f} s"
            )
            log.error("UR5e at %s: %s", self.host, self._fault.message)
            return False
        return result[0] if result else False


def _connection_lost(exc: RuntimeError) -> Fault:
    return Fault(
        FaultKind.CONNECTION_LOST, f"the RTDE connection was lost (ur_rtde tried to reconnect: {exc})"
    )


def _disconnect_if_shared(interface: Any) -> None:
    # references when only the caller holds it: the caller's name, this parameter, getrefcount's argument
    if interface is not None and sys.getrefcount(interface) > 3:
        interface.disconnect()


def _expected_duration(distance: float, speed: float, accel: float) -> float:
    return distance / speed + speed / accel
