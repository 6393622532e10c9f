"""The one guarded arm every motion goes through: the operator's stop latch, the safety filter and the
state listeners, built once per cell by ``app.cell_factory`` and handed to every front end.

Layers, from the driver up:
- ``StopLatch``: while the stop event is set, every ``servo_tcp`` is dropped, and the arm is told to stop
  the first time (so a stop event set from anywhere, a UI key or a Ctrl-C handler, stops the arm
  within one cycle). ``halt()`` sets the event and stops the arm under one lock, so no setpoint slips in
  between. A motion loop that sees the event brakes to rest through its own ramp; without the latch
  that ramp would push the arm on after the stop. With it, the arm holds where it was stopped.
- ``SafeArm`` (``safety.py``): the filter and the motion-allowed check on every setpoint.
- ``GuardedArm``: both, plus listeners that see every state read (one per control cycle): the trial's
  state ring, the collection's frame capture.

``GuardedArm`` also implements the ``Arm`` contract (``servo_tcp`` = a filtered ``servo``), so it can be
``Cell.arm``: whatever holds the cell moves the arm through the filter.
"""

from __future__ import annotations

import contextlib
import logging
import threading
import types
import weakref
from collections.abc import Callable, Iterator

import numpy as np

from app.config.schema import SafetyConfig
from app.control.motion.safety import SafeArm, SafetyFilter
from app.errors import ConfigError
from app.hw.contracts import Arm, ArmState, Cell

log = logging.getLogger(__name__)

StateListener = Callable[[ArmState], None]


class StopLatch:
    """Implements ``Arm``: forwards to ``arm`` unless the stop event is set."""

    def __init__(self, arm: Arm, stop_event: threading.Event) -> None:
        self._arm = arm
        self.stop_event = stop_event
        self._lock = threading.Lock()
        self._stopped_for_event = False  # the arm was stopped since the event was last set
        self.commands_sent = 0  # setpoints that reached the arm
        self.commands_dropped = 0  # setpoints refused because motion is stopped
        self.halts = 0
        self.last_halt_state: ArmState | None = None  # read right after the last halt's stop

    @property
    def inner(self) -> Arm:
        return self._arm

    @property
    def period_s(self) -> float:
        return float(self._arm.period_s)

    @property
    def tolerated_gap_s(self) -> float:
        return float(getattr(self._arm, "tolerated_gap_s", 0.0))

    def read_state(self) -> ArmState:
        return self._arm.read_state()

    def servo_tcp(self, tcp_pose_in_base: np.ndarray) -> None:
        with self._lock:
            if self.stop_event.is_set():
                if not self._stopped_for_event:  # set by someone who could not reach the arm
                    self._stopped_for_event = True
                    self._arm.stop()
                    log.warning("stop event: arm stopped, setpoints dropped until the next start")
                self.commands_dropped += 1
                return
            self._stopped_for_event = False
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
            self._stopped_for_event = True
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


class GuardedArm(SafeArm):
    """The stop latch under the safety filter, plus state listeners; implements ``Arm`` too."""

    def __init__(self, arm: Arm, safety: SafetyConfig, stop_event: threading.Event | None = None) -> None:
        self.latch = StopLatch(arm, stop_event or threading.Event())
        super().__init__(self.latch, SafetyFilter(safety))
        self._listeners: tuple[Callable[[], StateListener | None], ...] = ()
        self._last_heard_s: float | None = None  # the newest state the listeners heard

    # --- the stop latch ------------------------------------------------------------------------------

    @property
    def stop_event(self) -> threading.Event:
        return self.latch.stop_event

    @property
    def raw(self) -> Arm:
        """The driver below the guard (for devices' own reports, never for motion)."""
        return self.latch.inner

    @property
    def commands_sent(self) -> int:
        return self.latch.commands_sent

    @property
    def commands_dropped(self) -> int:
        return self.latch.commands_dropped

    @property
    def halts(self) -> int:
        return self.latch.halts

    @property
    def last_halt_state(self) -> ArmState | None:
        return self.latch.last_halt_state

    def peek_state(self) -> ArmState:
        """The arm's state for an observer in another thread (the UI's monitor): read past the guard, so
        it neither becomes the control cycle's state nor reaches the loop's listeners."""
        return self.latch.read_state()

    def halt(self) -> None:
        """The operator's stop: set the stop event and stop the arm now; a new stream starts afresh."""
        self._step_reference = None
        self._state_fresh = False
        self.latch.halt()

    # --- listeners -----------------------------------------------------------------------------------

    def add_listener(self, listener: StateListener) -> None:
        """``listener`` sees every state read from now on (keep it cheap: it runs in the control loop).

        The guard holds it weakly (a bound method through ``WeakMethod``), so the one guard of a long
        session does not keep every trial's state ring alive: keep the listener's owner referenced."""
        self._listeners = (*self._live(), _weak(listener))
        self._last_heard_s = None  # a new listener hears from the next read on, nothing older

    def remove_listener(self, listener: StateListener) -> None:
        self._listeners = tuple(r for r in self._live() if r() != listener)

    @contextlib.contextmanager
    def listening(self, listener: StateListener) -> Iterator[None]:
        """``listener`` sees every state read while the block runs."""
        self.add_listener(listener)
        try:
            yield
        finally:
            self.remove_listener(listener)

    def read_state(self) -> ArmState:
        state = super().read_state()
        if not self._listeners:
            return state
        states = [state]
        between = getattr(self.latch.inner, "states_between", None)
        if between is not None and self._last_heard_s is not None:
            # the servo process ran cycles this loop did not read: the listeners hear them too, in order
            states = [*between(self._last_heard_s, state.timestamp_s), state]
        self._last_heard_s = state.timestamp_s
        for one in states:
            for ref in self._listeners:
                listener = ref()
                if listener is not None:
                    listener(one)
        return state

    def _live(self) -> tuple[Callable[[], StateListener | None], ...]:
        return tuple(r for r in self._listeners if r() is not None)

    # --- the Arm contract ----------------------------------------------------------------------------

    def servo_tcp(self, tcp_pose_in_base: np.ndarray) -> None:
        self.servo(tcp_pose_in_base)

    def set_free_drive(self, enabled: bool) -> None:
        self.latch.set_free_drive(enabled)

    def close(self) -> None:
        self.latch.close()


def _weak(listener: StateListener) -> Callable[[], StateListener | None]:
    """A weak reference to ``listener`` (a bound method through ``WeakMethod``); a builtin that cannot be
    referenced weakly (``list.append``) is held as it is."""
    if isinstance(listener, types.MethodType):
        return weakref.WeakMethod(listener)
    try:
        return weakref.ref(listener)
    except TypeError:
        return lambda: listener


def guarded_arm(cell: Cell) -> GuardedArm:
    """The cell's one guarded arm; a cell built without it is refused (motion must pass the filter)."""
    arm = cell.arm
    if not isinstance(arm, GuardedArm):
        raise ConfigError(
            f"this cell's arm ({type(arm).__name__}) has no safety guard: build cells with "
            "app.cell_factory.open_cell (or guard_cell), which put the stop latch and the safety filter "
            "in front of the arm"
        )
    return arm
