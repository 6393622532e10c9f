"""``ServoLink``: the parent's side of the servo process, as an ``Arm``.

``servo_tcp`` writes the setpoint (the follower in the child tracks it), ``read_state`` returns the
child's newest state, ``wait_period`` waits for the child's next cycle and ``stop`` is done by the child
at the start of its next cycle (``stop`` returns once it was). The child's latched fault (a lost link, a
protective stop, a brake because this side went quiet) is raised here as ``HardwareError`` by the next
``servo_tcp``; a ``stop`` clears it. Start with :meth:`ServoLink.start`.
"""

from __future__ import annotations

import contextlib
import logging
import multiprocessing
import os
import sys
import threading
import time
from collections.abc import Iterator
from dataclasses import dataclass
from typing import Any

import numpy as np

from app.config.schema import Profile
from app.control.rt import shared as m
from app.control.rt.child import ServoSettings, servo_main
from app.errors import HardwareError
from app.hw.contracts import ArmState

log = logging.getLogger(__name__)

START_TIMEOUT_S = 30.0  # spawning imports numpy, ruckig and ur_rtde; connecting probes the robot
REQUEST_TIMEOUT_S = 10.0
STOP_ACK_PERIODS = 50  # the child confirms a stop within a cycle; this is the give-up bound


@contextlib.contextmanager
def std_streams_with_fds() -> Iterator[None]:
    """Spawning passes ``sys.stderr``'s file descriptor to multiprocessing's resource tracker; a TUI
    that captures output replaces it with an object whose ``fileno()`` is -1, and the spawn fails ("bad
    value(s) in fds_to_keep"). The process's own stderr stands in while the child starts."""
    saved = sys.stderr
    try:
        fd = saved.fileno()
    except (AttributeError, OSError, ValueError):
        fd = -1
    if fd < 0 and sys.__stderr__ is not None:
        sys.stderr = sys.__stderr__
    try:
        yield
    finally:
        sys.stderr = saved


@dataclass(frozen=True)
class ServoStats:
    cycles: int
    p50_error_s: float
    p99_error_s: float
    max_late_s: float
    late_over_1ms: int
    late_over_5ms: int
    brakes: int
    worst_call_s: dict[str, float]  # the longest read_state / servo_tcp / wait_period took beyond its due


class ServoLink:
    """Implements ``Arm`` over the servo process (see the module docstring)."""

    def __init__(self, profile: Profile, arm_kind: str = "ur5e", arm_args: Any = None) -> None:
        self.period_s = float(profile.motion.period_s)
        self.host = profile.arm.host if arm_kind == "ur5e" else arm_kind
        self.profile, self.arm_kind, self.arm_args = profile, arm_kind, arm_args
        # a parent cycle may last this long before the motion loop's watchdog trips: the child keeps the
        # arm on its last setpoint meanwhile, and brakes it after the heartbeat timeout
        self.tolerated_gap_s = float(profile.arm.servo_heartbeat_timeout_s)
        self.realtime_note = ""
        self._mem: m.ServoMemory | None = None
        self._conn: Any = None
        self._proc: Any = None
        self._lock = threading.Lock()  # one writer of the command block: the control loop or the stop key
        self._request_lock = threading.Lock()
        self._target_seq = 0.0
        self._stops = 0.0
        self._faults_seen = 0.0
        self._last_cycle = 0.0
        self.stop_requested_at_cycle = 0.0

    # --- life ----------------------------------------------------------------------------------------

    def start(self) -> ServoLink:
        """Spawn the child, which connects the arm; HardwareError with its reason when it cannot."""
        ctx = multiprocessing.get_context("spawn")  # fork would copy the parent's threads (EGL, torch)
        with std_streams_with_fds():
            return self._start(ctx)

    def _start(self, ctx: Any) -> ServoLink:
        self._mem = mem = m.ServoMemory()  # its resource tracker starts here, with our stderr
        parent_conn, child_conn = ctx.Pipe()
        self._conn = parent_conn
        settings = ServoSettings(self.profile.arm, self.profile.motion, self.profile.safety)
        self._proc = ctx.Process(
            target=servo_main,
            args=(settings, mem.name, child_conn, os.getpid(), self.arm_kind, self.arm_args),
            name="servo",
            daemon=True,
        )
        try:
            self._proc.start()
        except BaseException:
            self._proc = None
            self._release()
            raise
        finally:
            child_conn.close()
        deadline = time.monotonic() + START_TIMEOUT_S
        while time.monotonic() < deadline:
            ready = mem.state.read()[m.S_READY]
            if ready < 0 or not self._proc.is_alive():
                why = mem.fault_text() or f"it exited with code {self._proc.exitcode}"
                self._release()
                raise HardwareError(f"the servo process could not start the arm: {why}")
            if ready > 0 and parent_conn.poll(0.01):
                _, self.realtime_note = parent_conn.recv()
                if self.realtime_note:
                    log.warning("%s", self.realtime_note)
                self._faults_seen = mem.state.read()[m.S_FAULTS]
                return self
            time.sleep(0.01)
        self._release()
        raise HardwareError(f"the servo process did not start within {START_TIMEOUT_S:.0f} s")

    def close(self) -> None:
        if self._proc is None:
            return
        try:
            if self._proc.is_alive():
                self._request("close", timeout_s=3.0)
        except HardwareError as exc:
            log.warning("closing the servo process: %s", exc)
        finally:
            self._proc.join(timeout=5.0)
            if self._proc.is_alive():
                self._proc.kill()
                self._proc.join(timeout=2.0)
            self._release()

    def _release(self) -> None:
        if self._conn is not None:
            self._conn.close()
        if self._mem is not None:
            self._mem.close()
        self._mem = self._conn = self._proc = None

    @property
    def pid(self) -> int | None:
        return None if self._proc is None else self._proc.pid

    # --- the Arm contract ----------------------------------------------------------------------------

    def read_state(self) -> ArmState:
        block = self._memory().state.read()
        self._raise_if_dead()
        return m.state_of(block)

    def states_between(self, after_s: float, before_s: float) -> list[ArmState]:
        """The child's states stamped strictly between the two times, oldest first (at most the last
        ``shared.HISTORY`` cycles): what a reader that came late missed."""
        return m.history_states(self._memory().state.read(), after_s, before_s)

    def servo_tcp(self, tcp_pose_in_base: np.ndarray) -> None:
        mem = self._memory()
        self._raise_new_fault(mem)
        pose = np.asarray(tcp_pose_in_base, dtype=float)
        with self._lock:
            self._target_seq += 1.0
            mem.command.write(
                [
                    (m.C_MODE, m.STREAM), (m.C_POSE, pose), (m.C_TARGET_SEQ, self._target_seq),
                    (m.C_HEARTBEAT, time.monotonic()),
                ]
            )  # fmt: skip

    def wait_period(self) -> None:
        """Until the child's next cycle (at most a few periods: a stalled child is reported by states)."""
        mem = self._memory()
        deadline = time.monotonic() + 5 * self.period_s
        while mem.state.read()[m.S_CYCLE] <= self._last_cycle and time.monotonic() < deadline:
            time.sleep(self.period_s / 8)
        self._last_cycle = mem.state.read()[m.S_CYCLE]
        self._raise_if_dead()

    def stop(self) -> None:
        """The child stops the arm at the start of its next cycle; returns once it has (or raises)."""
        mem = self._memory()
        with self._lock:
            self._stops += 1.0
            mem.command.write([(m.C_STOPS, self._stops), (m.C_MODE, m.IDLE)])
            # the child's cycle under way once the request is written (read after the write: a
            # preemption here makes it later, never earlier); the stop lands in it or the next one
            self.stop_requested_at_cycle = float(mem.state.read()[m.S_BEGUN])
        deadline = time.monotonic() + STOP_ACK_PERIODS * self.period_s + 0.05
        while mem.state.read()[m.S_STOPS_DONE] < self._stops:
            self._raise_if_dead()
            if time.monotonic() > deadline:
                why = f" ({self.fault_text})" if self.fault_text else ""
                raise HardwareError(f"the servo process did not confirm the stop{why}: check the robot")
            time.sleep(self.period_s / 8)
        block = mem.state.read()
        self._faults_seen = block[m.S_FAULTS]  # a stop clears the latched fault
        if not block[m.S_CONNECTED]:
            raise HardwareError(
                f"the servo process sent the stop, but the arm's link is down ({self.fault_text}): "
                "check the robot and open the cell again"
            )

    def set_free_drive(self, enabled: bool) -> None:
        self._request("free_drive", enabled)

    # --- beyond the contract -------------------------------------------------------------------------

    def request(self, name: str, *args: Any) -> Any:
        """A request the child serves between cycles (the twin's world edits: ``twin.<edit>``)."""
        return self._request(name, *args)

    def reconnect(self) -> None:
        self._request("reconnect")
        self._faults_seen = self._memory().state.read()[m.S_FAULTS]

    @property
    def fault_text(self) -> str:
        return "" if self._mem is None else self._mem.fault_text()

    def stats(self) -> ServoStats:
        return ServoStats(**self._request("stats"))

    def reset_stats(self) -> None:
        self._request("reset_stats")

    def state_block(self) -> np.ndarray:
        """The raw state block (tests and benchmarks: cycle, stop cycle, counters)."""
        return self._memory().state.read()

    # --- internals -----------------------------------------------------------------------------------

    def _memory(self) -> m.ServoMemory:
        if self._mem is None:
            raise HardwareError("the servo process is not running: start() it (or open the cell again)")
        return self._mem

    def _raise_if_dead(self) -> None:
        if self._proc is not None and not self._proc.is_alive():
            why = self.fault_text or f"exit code {self._proc.exitcode}"
            raise HardwareError(
                f"the servo process has died ({why}); the arm is stopped: open the cell again"
            )

    def _raise_new_fault(self, mem: m.ServoMemory) -> None:
        faults = mem.state.read()[m.S_FAULTS]
        if faults != self._faults_seen:
            raise HardwareError(mem.fault_text() or "the servo process stopped the arm")

    def _request(self, name: str, *args: Any, timeout_s: float = REQUEST_TIMEOUT_S) -> Any:
        with self._request_lock:
            if self._conn is None:
                raise HardwareError("the servo process is not running")
            self._conn.send((name, args))
            if not self._conn.poll(timeout_s):
                raise HardwareError(f"the servo process did not answer {name!r} within {timeout_s:.0f} s")
            status, value = self._conn.recv()
        if status != "ok":
            raise HardwareError(f"the servo process refused {name!r}: {value}")
        return value
