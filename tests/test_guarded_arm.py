"""The one guarded arm (stop latch + safety filter + state listeners) and where it is built."""

from __future__ import annotations

import gc
import threading

import numpy as np
import pytest

from app.cell_factory import guard_arm, open_cell
from app.config.schema import SafetyConfig
from app.control.motion import GuardedArm, guarded_arm
from app.errors import ConfigError, SafetyError
from app.hw.contracts import Cell
from app.workflows.cells import cell_for
from tests.test_safety import HOME, RecordingArm


def step(pose, dx_m: float) -> np.ndarray:
    moved = np.array(pose, dtype=float)
    moved[0] += dx_m
    return moved


def test_a_stop_event_set_elsewhere_stops_the_arm_once_and_drops_every_setpoint():
    arm, stop = RecordingArm(), threading.Event()
    guard = GuardedArm(arm, SafetyConfig(), stop)
    guard.servo(step(HOME, 0.001))
    stop.set()  # a Ctrl-C handler or a UI key: it cannot reach the arm itself
    for i in range(3):
        guard.wait_period()
        guard.servo(step(HOME, 0.002 * (i + 2)))
    assert len(arm.sent) == 1 and arm.stops == 1  # stopped on the first dropped setpoint, once
    assert (guard.commands_sent, guard.commands_dropped) == (1, 3)
    stop.clear()  # the operator's next start
    guard.stop()
    guard.wait_period()
    guard.servo(step(arm.pose, 0.001))
    assert len(arm.sent) == 2


def test_halt_sets_the_event_stops_the_arm_and_a_new_stream_starts_from_the_measured_pose():
    arm = RecordingArm()
    guard = GuardedArm(arm, SafetyConfig())
    guard.servo(step(HOME, 0.002))
    guard.halt()
    assert guard.stop_event.is_set() and arm.stops == 1 and guard.halts == 1
    assert not guard.streaming and guard.last_halt_state is not None


def test_the_arm_contract_servo_passes_the_safety_filter():
    guard = GuardedArm(RecordingArm(), SafetyConfig(on_violation="refuse"))
    with pytest.raises(SafetyError, match="safety filter"):
        guard.servo_tcp(step(HOME, 0.05))  # 50 mm in one cycle: beyond max_step_m


def test_listeners_see_every_state_read_and_are_held_weakly():
    guard = GuardedArm(RecordingArm(), SafetyConfig())
    seen: list[float] = []

    class Ring:
        def push(self, state) -> None:
            seen.append(state.timestamp_s)

    with guard.listening(seen.append):
        guard.read_state()
    guard.read_state()  # after the block: not heard
    ring = Ring()
    guard.add_listener(ring.push)
    guard.read_state()
    assert len(seen) == 2
    del ring
    gc.collect()
    guard.read_state()  # a trial's ring that is gone is not kept alive by the session's guard
    assert len(seen) == 2 and guard._live() == ()


def test_control_refuses_a_cell_whose_arm_is_not_guarded(cell):
    with pytest.raises(ConfigError, match=r"no safety guard.*open_cell"):
        guarded_arm(cell.as_cell())
    with pytest.raises(ConfigError, match="guarded already"):
        guard_arm(GuardedArm(RecordingArm(), SafetyConfig()), cell.profile)


def test_every_front_end_gets_the_stop_latch_of_its_cancel_event(sim_profile):
    """The CLI and the demo open their cells through cell_for: the run's cancel event is the latch."""
    cancel = threading.Event()
    with cell_for(sim_profile, None, (64, 48), cancel) as c:
        guard = guarded_arm(c)
        assert guard.stop_event is cancel
        start = guard.stream_start_pose()
        guard.servo(start)
        cancel.set()
        guard.wait_period()
        guard.servo(start)
        assert (guard.commands_sent, guard.commands_dropped) == (1, 1)
    opened = open_cell(sim_profile, (64, 48))
    try:
        assert isinstance(opened.arm, GuardedArm) and isinstance(opened, Cell)
        assert opened.guard is opened.arm and opened.twin is not None
    finally:
        opened.close()
