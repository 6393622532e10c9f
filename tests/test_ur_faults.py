"""The UR5e driver under faults, through the real ur_rtde client against the emulator.

The driver streams servoL in a child process (a hang there must not hang the test run); the test injects a
fault and checks that the driver stopped and raised a HardwareError with the reason within a few cycles
(the stall case: just past its stale-state limit), that it latched a Fault of the right kind, and that
reconnect() recovers once the fault is cleared.
The bound is in servo cycles (25, i.e. 50 ms at 500 Hz, for what the state shows at once; the stale limit for
a stalled stream), so a loaded machine does not make it flaky; the latency in milliseconds is printed by
bench/bench_ur_servo.py --faults.
"""

from __future__ import annotations

import time

import pytest
from ur_fixtures import DriverChild, dashboard_command, start_emulator, wait_gone

from app.hw.ur5e import STALE_AFTER_CYCLES
from app.hw.ur_faults import FaultKind

pytestmark = pytest.mark.timeout(180)

PROMPT_CYCLES = 25  # a fault the state shows at once must end the loop within this many cycles (50 ms)
# This shared 2-core VM can stall one process for 100+ ms under load; tests of other faults must not
# trip the stale-state rule on such a hiccup, so they stream with a tolerant limit. The stall test uses
# the driver's default.
TOLERANT_CYCLES = 500


@pytest.fixture(scope="module")
def emulator():
    emu = start_emulator()
    yield emu
    pid = emu.pid
    emu.close()
    assert wait_gone(pid), "the UR emulator outlived the fault tests"


@pytest.fixture(scope="module")
def driver(emulator):
    child = DriverChild(emulator.host)
    reply = child.call("connect")
    assert reply[0] == "ok", reply
    yield child
    child.close()


def _healthy(state: dict) -> bool:
    return state["connected"] and state["program_running"] and state["safety_status"] == "NORMAL"


def _inject_while_streaming(driver: DriverChild, inject, stale_after_cycles: int = TOLERANT_CYCLES) -> dict:
    reply = driver.call("state")
    if reply[0] != "ok" or reply[1]["fault"] or not _healthy(reply[1]):  # an earlier test failed early
        dashboard_command(driver.host, "unlock protective stop")
        driver.call("reconnect")
    driver.start_servo(stale_after_cycles)
    time.sleep(0.1)
    requested = time.monotonic()
    inject()
    acknowledged = time.monotonic()  # the fault is in effect by now (the ack may come late on a busy box)
    result = driver.servo_result()
    assert result[0] == "raised", f"the driver kept streaming through the fault: {result}"
    _, raised_at, message, cycle_starts, stop_s = result
    latched = driver.call("state")  # the driver's latched Fault (kind and message) until reconnect()
    assert latched[0] == "ok", latched
    return {
        "message": message,
        "fault": latched[1]["fault"],
        "cycles_since_request": sum(1 for t in cycle_starts if t > requested),
        "cycles_after": sum(1 for t in cycle_starts if t > acknowledged),
        "latency_ms": (raised_at - acknowledged) * 1000,
        "stop_s": stop_s,
    }


def _recover(driver: DriverChild) -> None:
    reply = driver.call("reconnect")
    assert reply[0] == "ok", reply
    assert _healthy(reply[1]) and reply[1]["fault"] is None, reply


def test_protective_stop_mid_servo_stops_and_raises(emulator, driver):
    outcome = _inject_while_streaming(driver, emulator.protective_stop)
    assert "PROTECTIVE_STOP" in outcome["message"] and emulator.host in outcome["message"], outcome
    assert outcome["fault"].kind is FaultKind.PROTECTIVE_STOP, outcome
    assert outcome["fault"].message in outcome["message"], outcome
    assert outcome["cycles_after"] <= PROMPT_CYCLES, outcome
    assert outcome["stop_s"] < 1.0, outcome  # stop() did not wait on a controller that takes no commands
    state = emulator.state()
    assert state["safety_mode"] == "PROTECTIVE_STOP" and state["motion"] in ("stop", "hold"), state
    reply = driver.call("reconnect")
    assert reply[0] == "error" and "PROTECTIVE_STOP" in reply[1], reply  # still stopped: a clear refusal
    assert dashboard_command(emulator.host, "unlock protective stop") == "Protective stop releasing"
    _recover(driver)


def test_program_stopped_mid_servo_stops_and_raises(emulator, driver):
    outcome = _inject_while_streaming(driver, emulator.stop_program)
    assert "control program is no longer running" in outcome["message"], outcome
    assert outcome["fault"].kind is FaultKind.PROGRAM_STOPPED, outcome
    assert outcome["cycles_after"] <= PROMPT_CYCLES, outcome
    assert emulator.state()["runtime_state"] == 1
    _recover(driver)


def test_emergency_stop_mid_servo_stops_and_raises(emulator, driver):
    outcome = _inject_while_streaming(driver, emulator.emergency_stop)
    assert "EMERGENCY_STOP" in outcome["message"] and emulator.host in outcome["message"], outcome
    assert "clear the stop on the pendant" in outcome["message"], outcome
    assert outcome["fault"].kind is FaultKind.EMERGENCY_STOP, outcome
    assert outcome["cycles_after"] <= PROMPT_CYCLES, outcome
    assert outcome["stop_s"] < 1.0, outcome
    emulator.emergency_stop(False)  # released; the e-stop powered the arm off: power on, release the brakes
    assert dashboard_command(emulator.host, "power on") == "Powering on"
    assert dashboard_command(emulator.host, "brake release") == "Brake releasing"
    _recover(driver)


def test_stalled_state_stream_is_detected(emulator, driver):
    outcome = _inject_while_streaming(driver, lambda: emulator.freeze(1500), STALE_AFTER_CYCLES)
    assert "no new robot state" in outcome["message"], outcome
    assert outcome["fault"].kind is FaultKind.STALE_STATE, outcome
    assert outcome["cycles_since_request"] >= STALE_AFTER_CYCLES - 5, outcome  # not before the stall
    assert outcome["cycles_after"] <= STALE_AFTER_CYCLES + 10, outcome
    time.sleep(1.6)  # let the stream come back, then recover
    _recover(driver)


def test_killed_controller_raises_and_reconnect_recovers(emulator, driver):
    old_pid = emulator.pid
    outcome = _inject_while_streaming(driver, emulator.kill)
    assert "connection was lost" in outcome["message"] and emulator.host in outcome["message"], outcome
    assert outcome["fault"].kind is FaultKind.CONNECTION_LOST, outcome
    assert outcome["cycles_after"] <= PROMPT_CYCLES, outcome
    assert outcome["stop_s"] < 1.0, outcome
    assert wait_gone(old_pid)
    # ur_rtde's control interface tries one reconnect of its own right after the drop; wait until it has given
    # up before the controller comes back (a successful automatic reconnect loops and deadlocks its caller).
    deadline = time.monotonic() + 10
    while driver.call("state")[1]["connected"] and time.monotonic() < deadline:
        time.sleep(0.1)
    emulator.restart()
    _recover(driver)
