"""The servo process: the 500 Hz loop alone in its interpreter, owning the arm driver.

Each cycle: read the arm's state and publish it; read the parent's command block; follow the parent's
latest setpoint with Ruckig (position and the setpoint's own velocity, so the follower tracks the
parent's jerk-limited trajectory a cycle behind); pass the result through the safety filter; send it;
wait for the period. What the parent may fail to do, and what the loop does then:

- it stalls (a long render, a garbage collection, an inference): the setpoint stops moving, the follower
  comes to rest on it (a few mm ahead at most) and holds it; the parent resumes where it was;
- it stops sending for ``arm.servo_heartbeat_timeout_s`` while the arm moves, or dies: the follower
  brakes to rest within the limits, the arm is stopped and the reason latched for the parent;
- it asks to stop (the stop key, a halt): the arm is stopped at the start of the next cycle.

A driver fault (lost link, protective stop) is latched with its message; the parent raises it.
"""

from __future__ import annotations

import gc
import logging
import os
import time
import traceback
from dataclasses import dataclass
from typing import Any

import numpy as np
from ruckig import Synchronization

from app.config.schema import ArmConfig, MotionConfig, SafetyConfig
from app.control.motion.core import CartesianOtg
from app.control.motion.safety import SafetyFilter
from app.control.rt import shared as m
from app.errors import HardwareError

log = logging.getLogger(__name__)

FRESH_PERIODS = 3.0  # a setpoint older than this many periods counts as standing still (velocity 0)
REALTIME_PRIORITY = 80
STOPPING_EDITS = ("twin.place_joints", "twin.reset")


@dataclass(frozen=True)
class ServoSettings:
    """What the child needs of the profile (plain sections: a whole profile does not pickle)."""

    arm: ArmConfig
    motion: MotionConfig
    safety: SafetyConfig


def request_realtime(priority: int = REALTIME_PRIORITY) -> str:
    """Ask for SCHED_FIFO; '' when granted, else why not (the loop runs at normal priority)."""
    try:
        os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(priority))
        return ""
    except (PermissionError, OSError, AttributeError) as exc:
        return (
            f"no real-time scheduling (SCHED_FIFO {priority}): {exc}; the servo loop runs at normal "
            "priority. Grant it with `setcap cap_sys_nice+ep` on the Python binary or an rtprio limit "
            "in /etc/security/limits.conf"
        )


def follower_limits(profile: ServoSettings) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Per-coordinate limits of the follower: the full norm limits on every axis (the parent's
    trajectory already keeps the norms; the follower must not fall behind a straight move along one
    axis), a little over so that tracking never saturates."""
    c = profile.motion
    v = np.array([c.max_speed_mps] * 3 + [c.max_rot_speed_radps] * 3) * 1.1
    a = np.array([c.max_accel_mps2] * 3 + [c.max_rot_accel_radps2] * 3) * 1.5
    j = np.array([c.max_jerk_mps3] * 3 + [c.max_rot_jerk_radps3] * 3) * 3.0
    return v, a, j


class ServoLoop:
    """The loop's state between cycles; :meth:`run` until the parent says close (or dies)."""

    def __init__(
        self, arm: Any, profile: ServoSettings, mem: m.ServoMemory, conn: Any, parent_pid: int
    ) -> None:
        self.arm, self.profile, self.mem, self.conn, self.parent_pid = arm, profile, mem, conn, parent_pid
        self.period_s = float(arm.period_s)
        self.filter = SafetyFilter(profile.safety)
        self.limits = follower_limits(profile)
        self.heartbeat_timeout_s = float(profile.arm.servo_heartbeat_timeout_s)
        self.otg: CartesianOtg | None = None
        self.braking = ""  # why the follower brakes to rest ('' while following)
        self.latched = ""  # a fault or a brake the parent has not cleared (by a stop)
        self.stops_seen = 0.0
        self.last_sent: np.ndarray | None = None
        self.target_seq = -1.0
        self.prev_target: tuple[np.ndarray, float] | None = None  # coords, parent stamp
        self.velocity = np.zeros(6)
        self.cycle = 0
        self.faults = 0
        self.stops_done = 0
        self.brakes = 0
        self.errors_s: list[float] = []
        self.late_1ms = self.late_5ms = 0
        self.max_late_s = 0.0
        self.closing = False
        self.worst_s: dict[str, float] = {}
        self.last_cmd = np.zeros(m.COMMAND_SIZE)
        self.untimed = False  # this cycle stopped the arm: not counted as a servo period
        self.published = 0  # states published (the history ring's count)

    # --- the cycle -----------------------------------------------------------------------------------

    def run(self) -> None:
        last_end = time.monotonic()
        while not self.closing:
            try:
                self._cycle()
            except HardwareError as exc:
                if self.latched != str(exc):
                    self._latch(str(exc), stop=True)
                time.sleep(
                    self.period_s
                )  # the cycle did not reach its wait: never spin at real-time priority
            end = time.monotonic()
            if self.cycle > 1 and not self.untimed:
                self._time(end - last_end)
            self.untimed = False
            last_end = end
            t0 = time.perf_counter()
            self._serve_requests()
            self._worst("requests", t0)
        self._shutdown()

    def _cycle(self) -> None:
        self.cycle += 1
        self.mem.state.write([(m.S_BEGUN, float(self.cycle))])
        cmd = self.mem.command.try_read()
        if cmd is None:  # the parent is inside a write (preempted there, perhaps): last cycle's command
            cmd = self.last_cmd
        self.last_cmd = cmd
        t0 = time.perf_counter()
        try:
            state = self.arm.read_state()
        except HardwareError:
            if cmd[m.C_STOPS] != self.stops_seen:  # a stop is served even while the link is down
                self._serve_stop(cmd, None)
            raise
        self._worst("read_state", t0)
        if cmd[m.C_STOPS] != self.stops_seen:  # a stop request comes before anything else in the cycle
            self._serve_stop(cmd, state)
        elif os.getppid() != self.parent_pid and not self.braking:  # orphaned: brake, stop, leave
            if self.otg is None:
                self.closing = True
            else:
                self._brake("the parent process (vision, control) died")
            self._publish(state)
        else:
            t0 = time.perf_counter()
            self._follow(state, cmd)
            self._worst("follow", t0)
            t0 = time.perf_counter()
            self._publish(state)
            self._worst("publish", t0)
        t0 = time.perf_counter()
        self.arm.wait_period()
        self._worst("wait_period", t0, self.period_s)

    def _serve_stop(self, cmd: np.ndarray, state: Any | None) -> None:
        """Stop the arm and confirm it to the parent. Without a state (the link is down) the stop is
        still sent and confirmed; the link's fault stays latched for the parent to read."""
        self.stops_seen = cmd[m.C_STOPS]
        t0 = time.perf_counter()
        self._stop(state_ok=state is not None and state.motion_allowed)
        self._worst("stop", t0)
        # servoStop waits for the controller, which brakes the arm itself meanwhile: this cycle is
        # not a late servo period (its length is in worst_call_s["stop"])
        self.untimed = True
        self.stops_done += 1
        if state is None:
            self.mem.state.write(
                [
                    (m.S_STOPS_DONE, float(self.stops_done)), (m.S_STOP_CYCLE, float(self.cycle)),
                    (m.S_CONNECTED, 0.0),
                ]
            )  # fmt: skip
            return
        self.latched = ""
        self._publish(state, stop_cycle=True)

    def _follow(self, state: Any, cmd: np.ndarray) -> None:
        if self.latched:
            return
        streaming = cmd[m.C_MODE] == m.STREAM
        if not streaming and self.otg is None:
            return
        if not state.motion_allowed:
            self._stop(state_ok=False)
            return
        age_s = time.monotonic() - cmd[m.C_HEARTBEAT]
        if self.otg is None:
            self.otg = CartesianOtg(self.period_s, state.tcp_pose_in_base)
            self.otg.set_limits(self.limits)
            self.prev_target, self.velocity, self.braking = None, np.zeros(6), ""
        otg = self.otg
        if self.braking:
            pass
        elif not streaming:
            self._brake("")  # the parent went idle without a stop: come to rest
        elif age_s > self.heartbeat_timeout_s and np.linalg.norm(otg.velocity) > 1e-6:
            self._brake(
                f"no setpoint from the control side for {age_s * 1e3:.0f} ms while the arm moved "
                f"(arm.servo_heartbeat_timeout_s = {self.heartbeat_timeout_s} s)"
            )
        else:
            self._aim(cmd, age_s)
        otg.update()
        self._send(otg.pose, state)
        if self.braking and otg.finished:
            why = self.braking
            self._stop(state_ok=True)
            if why.strip():
                self._latch(f"the servo process braked the arm to rest: {why}", stop=False)

    def _aim(self, cmd: np.ndarray, age_s: float) -> None:
        otg = self.otg
        assert otg is not None
        coords = otg.chart.to_coords(cmd[m.C_POSE], near=otg.position[3:])
        stamp = float(cmd[m.C_HEARTBEAT])
        if cmd[m.C_TARGET_SEQ] != self.target_seq:
            self.target_seq = cmd[m.C_TARGET_SEQ]
            if self.prev_target is not None and stamp > self.prev_target[1]:
                dt = stamp - self.prev_target[1]
                self.velocity = (coords - self.prev_target[0]) / max(dt, self.period_s)
            self.prev_target = (coords, stamp)
        velocity = self.velocity if age_s < FRESH_PERIODS * self.period_s else np.zeros(6)
        velocity = np.clip(velocity, -self.limits[0] * 0.95, self.limits[0] * 0.95)
        otg.target_state(coords, velocity, Synchronization.No)

    def _send(self, pose: np.ndarray, state: Any) -> None:
        reference = self.last_sent if self.last_sent is not None else state.tcp_pose_in_base
        decision = self.filter.check(pose, reference)
        if decision.action == "refuse" or decision.pose_to_send is None:
            self._latch(f"the safety filter refused the servo setpoint: {decision.reason}", stop=True)
            return
        t0 = time.perf_counter()
        self.arm.servo_tcp(decision.pose_to_send)
        self._worst("servo_tcp", t0)
        self.last_sent = decision.pose_to_send

    def _brake(self, why: str) -> None:
        if self.otg is None:
            return
        self.braking = why or " "
        self.otg.target_rest()
        if why:
            log.warning("servo process: braking to rest: %s", why)

    def _stop(self, state_ok: bool) -> None:
        self.otg, self.braking, self.last_sent, self.prev_target = None, "", None, None
        try:
            self.arm.stop()
        except HardwareError as exc:
            if state_ok:
                self._latch(str(exc), stop=False)

    def _latch(self, text: str, stop: bool) -> None:
        self.latched = text
        self.faults += 1
        self.mem.set_fault_text(text)
        if stop:
            self._stop(state_ok=False)
        try:
            self._publish(self.arm.read_state())
        except HardwareError:
            self.mem.state.write([(m.S_FAULTS, float(self.faults)), (m.S_CONNECTED, 0.0)])

    def warm_up(self, state: Any) -> None:
        """Build one follower and check one setpoint without sending it: the first stream must not pay
        for first-call costs (imports, allocations) inside a cycle."""
        otg = CartesianOtg(self.period_s, state.tcp_pose_in_base)
        otg.set_limits(self.limits)
        otg.target_state(otg.chart.to_coords(state.tcp_pose_in_base), np.zeros(6), Synchronization.No)
        otg.update()
        self.filter.check(otg.pose, state.tcp_pose_in_base)
        self._publish(state)

    # --- reporting -----------------------------------------------------------------------------------

    def _publish(self, state: Any, stop_cycle: bool = False) -> None:
        values = m.state_values(state)
        values += [
            (m.S_CYCLE, float(self.cycle)), (m.S_FAULTS, float(self.faults)),
            (m.S_STREAMING, float(self.otg is not None)), (m.S_STOPS_DONE, float(self.stops_done)),
            (m.S_LATE_1MS, float(self.late_1ms)), (m.S_LATE_5MS, float(self.late_5ms)),
            (m.S_MAX_LATE, self.max_late_s), (m.S_BRAKES, float(self.brakes)),
        ]  # fmt: skip
        if stop_cycle:
            values.append((m.S_STOP_CYCLE, float(self.cycle)))
        values += m.history_values(self.published, m.state_values(state))
        self.published += 1
        self.mem.state.write(values)

    def _time(self, cycle_s: float) -> None:
        error = abs(cycle_s - self.period_s)
        self.errors_s.append(error)
        if len(self.errors_s) > 120_000:
            del self.errors_s[:60_000]
        late = cycle_s - self.period_s
        self.late_1ms += late > 1e-3
        self.late_5ms += late > 5e-3
        self.max_late_s = max(self.max_late_s, late)

    def _worst(self, call: str, t0: float, expected_s: float = 0.0) -> None:
        """The longest each driver call took beyond what it should (where a late cycle's time went)."""
        over = time.perf_counter() - t0 - expected_s
        if over > self.worst_s.get(call, 0.0):
            self.worst_s[call] = over

    def stats(self) -> dict[str, Any]:
        errors = np.asarray(self.errors_s) if self.errors_s else np.zeros(1)
        return {
            "cycles": self.cycle,
            "p50_error_s": float(np.percentile(errors, 50)),
            "p99_error_s": float(np.percentile(errors, 99)),
            "max_late_s": self.max_late_s,
            "late_over_1ms": self.late_1ms,
            "late_over_5ms": self.late_5ms,
            "brakes": self.brakes,
            "worst_call_s": dict(self.worst_s),
        }

    # --- requests over the pipe (between cycles; none is time-critical) ------------------------------

    def _serve_requests(self) -> None:
        while self.conn.poll():
            try:
                name, args = self.conn.recv()
            except (EOFError, OSError):  # the parent is gone: brake and leave
                self.closing = True
                return
            try:
                self.conn.send(("ok", self._request(name, args)))
            except Exception as exc:  # the parent gets the error text; the loop goes on
                self.conn.send(("error", f"{type(exc).__name__}: {exc}"))

    def _request(self, name: str, args: tuple) -> Any:
        if name == "stats":
            return self.stats()
        if name == "reset_stats":
            self.errors_s, self.late_1ms, self.late_5ms, self.max_late_s = [], 0, 0, 0.0
            self.worst_s = {}
            return None
        if name == "free_drive":
            self._stop(state_ok=True)
            return self.arm.set_free_drive(bool(args[0]))
        if name == "reconnect":
            self._stop(state_ok=False)
            self.arm.reconnect()
            self.latched = ""
            return None
        if name == "close":
            self.closing = True
            return None
        if name.startswith("twin.") and hasattr(self.arm, "handle"):  # the twin's world edits
            if name in STOPPING_EDITS:  # the arm jumps: no follower may chase it
                self._stop(state_ok=True)
            return self.arm.handle(name.removeprefix("twin."), args)
        raise ValueError(f"unknown servo request {name!r}")

    def _shutdown(self) -> None:
        if self.otg is not None:  # come to rest before letting go of the arm
            self._brake("the servo process is closing")
            for _ in range(int(10.0 / self.period_s)):
                self.otg.update()
                self._send(self.otg.pose, self.arm.read_state())
                self.arm.wait_period()
                if self.otg.finished:
                    break
        self._stop(state_ok=False)


def servo_main(
    profile: ServoSettings, shm_name: str, conn: Any, parent_pid: int, arm_kind: str, arm_args: Any = None
) -> None:
    """The child's entry point (spawned): build and connect the arm, then run the loop."""
    logging.basicConfig(level=logging.WARNING, format="%(asctime)s servo %(levelname)s %(message)s")
    mem = m.ServoMemory(shm_name)
    try:
        arm = build_arm(profile, arm_kind, arm_args)
    except Exception as exc:  # the parent's start() raises this text
        mem.set_fault_text(f"{exc}")
        mem.state.write([(m.S_READY, -1.0)])
        conn.close()
        mem.close()
        return
    realtime = request_realtime()  # after the build: compiling a model at real-time priority starves the rest
    loop = ServoLoop(arm, profile, mem, conn, parent_pid)
    gc.freeze()  # what is alive now (the imports, the driver) is never traversed again by a collection
    try:
        loop.warm_up(arm.read_state())
        mem.state.write([(m.S_READY, 1.0), (m.S_REALTIME, 0.0 if realtime else 1.0)])
        conn.send(("ready", realtime))
        loop.run()
    except Exception:
        mem.set_fault_text(f"the servo process failed: {traceback.format_exc(limit=3)}")
        mem.state.write([(m.S_READY, -1.0), (m.S_CONNECTED, 0.0)])
        raise
    finally:
        try:
            arm.close()
        finally:
            mem.close()


def build_arm(profile: ServoSettings, arm_kind: str, arm_args: Any = None) -> Any:
    """The driver the loop owns: ``ur5e`` (ur_rtde; connected here, in this process) or ``twin`` (the
    twin's physics, built here from ``arm_args``, a ``TwinServoSpec``)."""
    if arm_kind == "twin":
        from app.control.rt.twin_driver import TwinServoDriver

        return TwinServoDriver(arm_args)
    if arm_kind == "ur5e":
        from app.hw.ur5e import UR5eArm

        arm = UR5eArm(profile.arm, profile.motion)
        arm.pace_by_sleep = True
        arm.connect()
        return arm
    raise ValueError(f"unknown servo arm kind {arm_kind!r}")
