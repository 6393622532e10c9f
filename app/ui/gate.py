"""The operator's stop latch between every motion loop and the arm.

``HaltableArm`` wraps any ``Arm`` (twin or real, contract only). ``halt()`` sets the session's shared
stop event and stops the arm under one lock, so no setpoint can slip in between: from that instant
every ``servo_tcp`` is dropped until the next operator action clears the event. A motion loop that sees
the event brakes to rest through its own jerk-limited ramp; without the latch that ramp would push the
arm on for a few hundred milliseconds after the stop key. With it, the arm holds where it was stopped.
"""

from __future__ import annotations

import logging
import threading

import numpy as np

from app.hw.contracts import Arm, ArmState

log = logging.getLogger(__name__)


class HaltableArm:
    """Implements ``app.hw.contracts.Arm``: forwards to ``arm`` unless the stop event is set."""

    def __init__(self, arm: Arm, stop_event: threading.Event) -> None:
        self._arm = arm
        self.stop_event = stop_event
        self._lock = threading.Lock()
        self.commands_sent = 0  # setpoints that reached the arm
        self.commands_dropped = 0  # setpoints refused because the operator stopped motion
        self.halts = 0
        self.last_halt_state: ArmState | None = None  # read right after the last halt's stop

    @property
    def inner(self) -> Arm:
        return self._arm

    @property
    def period_s(self) -> float:
        return float(self._arm.period_s)

    def read_state(self) -> ArmState:
        return self._arm.read_state()

    def servo_tcp(self, tcp_pose_in_base: np.ndarray) -> None:
        with self._lock:
            if self.stop_event.is_set():
                if self.commands_dropped == 0 or self.commands_dropped % 500 == 0:
                    log.debug("setpoint dropped: motion is stopped by the operator")
                self.commands_dropped += 1
                return
            self._arm.servo_tcp(tcp_pose_in_base)
            self.commands_sent += 1

    def wait_period(self) -> None:
        self._arm.wait_period()

    def stop(self) -> None:
        with self._lock:
            self._arm.stop()

    def halt(self) -> None:
        """Set the stop event and stop the arm, atomically with respect to ``servo_tcp``."""
        with self._lock:
            self.stop_event.set()
            self.halts += 1
            self._arm.stop()
            try:
                self.last_halt_state = self._arm.read_state()
            except Exception:  # an arm that cannot report is still stopped; the report is optional
                self.last_halt_state = None
        if self.last_halt_state is not None:
            speed = float(np.linalg.norm(self.last_halt_state.tcp_speed_in_base[:3]))
            log.warning("halt: arm stopped at a TCP speed of %.1f mm/s", speed * 1e3)

    def set_free_drive(self, enabled: bool) -> None:
        with self._lock:
            self._arm.set_free_drive(enabled)

    def close(self) -> None:
        self._arm.close()
