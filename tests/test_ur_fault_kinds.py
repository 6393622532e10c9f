"""The UR5e driver's fault path without a controller: fake RTDE interfaces in each state the driver tells
apart, checked for the latched Fault's kind and for the exact text of the HardwareError it raises (the text
the substring-keyed advice table gave before faults had a kind). The emulator-driven cases, through the real
ur_rtde client, are in test_ur_faults.py."""

from __future__ import annotations

import threading

import pytest

from app.config.schema import ArmConfig, MotionConfig
from app.errors import HardwareError
from app.hw import ur5e_probe as probe
from app.hw.ur5e import UR5eArm
from app.hw.ur_faults import Fault, FaultKind, safety_fault_kind

HOST = "192.0.2.10"
NETWORK = "Check the network and the controller, then reconnect()"
CLEAR_STOP = "Inspect the cell and clear the stop on the pendant, then reconnect()"
CABLE = "Check the robot and the cable, then reconnect()"
GENERIC = "Then reconnect()"


class FakeReceive:
    def __init__(self):
        self.connected, self.timestamp = True, 1.0
        self.safety_bits, self.runtime, self.mode = 1, probe.RUNTIME_PLAYING, probe.ROBOT_RUNNING

    def isConnected(self):  # ur_rtde's names
        return self.connected

    def getTimestamp(self):
        return self.timestamp

    def getSafetyStatusBits(self):
        return self.safety_bits

    def getRuntimeState(self):
        return self.runtime

    def getRobotMode(self):
        return self.mode


class FakeControl:
    def __init__(self):
        self.connected, self.servo_reply, self.stops = True, True, []

    def isConnected(self):
        return self.connected

    def initPeriod(self):
        return 0

    def waitPeriod(self, _start):
        pass

    def servoL(self, *_args):
        if isinstance(self.servo_reply, Exception):
            raise self.servo_reply
        return self.servo_reply

    def servoStop(self, _decel):
        self.stops.append("servoStop")
        return True

    def stopL(self, _decel, _asynchronous):
        self.stops.append("stopL")
        return True

    def getAsyncOperationProgressEx(self):
        class Progress:
            def operationId(self):
                return 0

        return Progress()


@pytest.fixture
def arm():
    driver = UR5eArm(ArmConfig(host=HOST), MotionConfig(), stale_after_cycles=3)
    driver._receive, driver._control = FakeReceive(), FakeControl()
    driver._last_timestamp = driver._receive.getTimestamp()
    return driver


def _raised(arm: UR5eArm) -> str:
    with pytest.raises(HardwareError) as info:
        for _ in range(10):
            arm.servo_tcp([0.3, 0.1, 0.4, 0.0, 3.14, 0.0])
            arm.wait_period()
    return str(info.value)


@pytest.mark.parametrize(
    ("setup", "kind", "message", "hint"),
    [
        (
            lambda r, c: setattr(r, "connected", False),
            FaultKind.CONNECTION_LOST,
            "the RTDE connection was lost (the controller closed it or is gone)",
            CABLE,
        ),
        (
            lambda r, c: setattr(c, "servo_reply", RuntimeError("write failed")),
            FaultKind.CONNECTION_LOST,
            "the RTDE connection was lost (ur_rtde tried to reconnect: write failed)",
            CABLE,
        ),
        (
            lambda r, c: setattr(r, "safety_bits", 1 << 2),
            FaultKind.PROTECTIVE_STOP,
            "the robot is in PROTECTIVE_STOP",
            CLEAR_STOP,
        ),
        (
            lambda r, c: setattr(r, "safety_bits", (1 << 6) | (1 << 7)),
            FaultKind.EMERGENCY_STOP,
            "the robot is in EMERGENCY_STOP",
            CLEAR_STOP,
        ),
        (
            lambda r, c: setattr(r, "safety_bits", 1 << 4),
            FaultKind.SAFEGUARD_STOP,
            "the robot is in SAFEGUARD_STOP",
            CLEAR_STOP,
        ),
        (
            lambda r, c: setattr(r, "safety_bits", 1 << 9),
            FaultKind.SAFETY_FAULT,
            "the robot is in FAULT",
            GENERIC,
        ),
        (
            lambda r, c: setattr(r, "safety_bits", 1 << 8),
            FaultKind.SAFETY_FAULT,
            "the robot is in VIOLATION",
            GENERIC,
        ),
        (
            lambda r, c: setattr(r, "runtime", 1),
            FaultKind.PROGRAM_STOPPED,
            "the control program is no longer running (runtime state STOPPED)",
            NETWORK,
        ),
        (
            lambda r, c: setattr(r, "mode", 3),
            FaultKind.NOT_RUNNING,
            "the robot left RUNNING mode (POWER_OFF)",
            GENERIC,
        ),
        (
            lambda r, c: setattr(c, "servo_reply", False),
            FaultKind.REFUSED,
            "the controller refused servoL (the robot state shows no reason)",
            NETWORK,
        ),
    ],
    ids=[
        "interface-dropped",
        "write-failed",
        "protective-stop",
        "emergency-stop",
        "safeguard-stop",
        "safety-fault",
        "violation",
        "program-stopped",
        "power-off",
        "servoL-refused",
    ],
)
def test_each_state_latches_its_kind_and_raises_the_same_text(arm, setup, kind, message, hint):
    setup(arm._receive, arm._control)
    raised = _raised(arm)
    assert arm.fault == Fault(kind, message) and str(arm.fault) == message
    assert raised == f"UR5e at {HOST}: {message}; motion stopped. {hint}"
    assert _raised(arm) == raised  # latched: the next call raises the same until reconnect()


def test_a_stalled_state_stream_is_stale_state(arm):
    raised = _raised(arm)  # the fake's timestamp never advances
    assert arm.fault.kind is FaultKind.STALE_STATE
    assert raised == (
        f"UR5e at {HOST}: no new robot state for 4 cycles (controller time stuck at 1.000 s): the link or "
        f"the controller stalled; motion stopped. {NETWORK}"
    )


def test_an_unanswered_command_is_a_timeout(arm):
    release = threading.Event()
    try:
        assert arm._bounded(lambda: release.wait(5), "stopL", timeout_s=0.1) is False
    finally:
        release.set()
    assert arm.fault == Fault(FaultKind.TIMEOUT, "the controller did not answer stopL within 0.1 s")
    with pytest.raises(HardwareError) as info:
        arm.servo_tcp([0.3, 0.1, 0.4, 0.0, 3.14, 0.0])
    assert str(info.value) == (
        f"UR5e at {HOST}: the controller did not answer stopL within 0.1 s; motion stopped. {GENERIC}"
    )


def test_a_refused_move_with_no_reason_is_not_latched(arm):
    with pytest.raises(
        HardwareError, match=rf"^UR5e at {HOST} refused moveL: check the target is reachable$"
    ):
        arm._move("moveL", lambda _c: False, expected_s=1.0)
    assert arm.fault is None


def test_a_refused_move_in_a_stop_latches_the_stop(arm):
    arm._receive.safety_bits = 1 << 2
    with pytest.raises(HardwareError, match="the robot is in PROTECTIVE_STOP"):
        arm._move("moveL", lambda _c: False, expected_s=1.0)
    assert arm.fault.kind is FaultKind.PROTECTIVE_STOP


@pytest.mark.parametrize(
    ("status", "kind"),
    [
        ("PROTECTIVE_STOP", FaultKind.PROTECTIVE_STOP),
        ("EMERGENCY_STOP", FaultKind.EMERGENCY_STOP),
        ("SAFEGUARD_STOP", FaultKind.SAFEGUARD_STOP),
        ("FAULT", FaultKind.SAFETY_FAULT),
        ("VIOLATION", FaultKind.SAFETY_FAULT),
        ("RECOVERY", FaultKind.SAFETY_FAULT),
        ("UNKNOWN", FaultKind.SAFETY_FAULT),
    ],
)
def test_safety_status_kinds(status, kind):
    assert safety_fault_kind(status) is kind
