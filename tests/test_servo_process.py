"""The servo process (app/control/rt) through the real ur_rtde client against the UR emulator: it keeps
its period while the parent's interpreter is busy, stops within a cycle, brakes to rest when the vision
side dies, relays a protective stop, and moves the arm as the in-process driver does."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time

import numpy as np
import pytest
from ur_fixtures import (
    REPO_ENV,
    REPO_ROOT,
    dashboard_command,
    emulator_lifetime,
    pid_alive,
    start_emulator,
    wait_gone,
)

from app.cell_factory import guard_arm
from app.config import load_profile
from app.control.motion.cartesian import CartesianMotion
from app.control.rt import ServoLink
from app.control.rt import shared as m
from app.errors import HardwareError

pytestmark = pytest.mark.timeout(180)


@pytest.fixture(scope="module")
def ur_emulator():
    yield from emulator_lifetime()


def _profile(host: str, **arm):
    return load_profile("emulated").with_overrides(
        {"arm": {"host": host, "servo_process": True, **arm}}, reason="test"
    )


@pytest.fixture()
def link(ur_emulator):
    servo = ServoLink(_profile(ur_emulator.host)).start()
    yield servo
    servo.close()


def _burn(seconds: float) -> None:
    """Hold this interpreter: a pure-Python loop (no sleep, no I/O), as a render or a decode would."""
    end, x = time.monotonic() + seconds, 0
    while time.monotonic() < end:
        x += 1


def test_a_move_through_the_servo_process_arrives(link, ur_emulator):
    profile = _profile(ur_emulator.host)
    guard = guard_arm(link, profile)
    start = guard.read_state().tcp_pose_in_base.copy()
    goal = start.copy()
    goal[0] += 0.03
    result = CartesianMotion(guard, profile.motion).move_to(goal)
    assert result.arrived and result.position_error_m < 1e-3
    emulated = np.array(ur_emulator.state()["tcp_pose"])
    assert np.linalg.norm(emulated[:3] - goal[:3]) < 1e-3  # the controller itself is there
    back = CartesianMotion(guard, profile.motion).move_to(start)
    assert back.arrived


def test_the_servo_loop_keeps_its_period_while_the_parent_is_busy(link):
    link.reset_stats()
    before = link.state_block()[m.S_CYCLE]
    _burn(1.0)
    cycles = link.state_block()[m.S_CYCLE] - before
    stats = link.stats()
    # in one interpreter the loop would have run no cycle at all during the burn
    assert cycles >= 0.8 * 1.0 / link.period_s, cycles
    assert stats.cycles > 0 and stats.late_over_5ms <= 2, stats


def test_the_stop_key_stops_the_arm_within_one_cycle(link, ur_emulator):
    profile = _profile(ur_emulator.host)
    guard = guard_arm(link, profile)
    start = guard.read_state().tcp_pose_in_base.copy()
    target = start.copy()
    for k in range(150):  # stream 0.3 s of a 5 cm/s move, then press stop
        target[1] = start[1] + 0.05 * (k + 1) * link.period_s
        guard.cycle_state()
        guard.servo(target)
        guard.wait_period()
    guard.halt()
    block = link.state_block()
    # done at the start of the next cycle after the request was written (the cycle read right after the
    # write: a loaded machine may delay this side, which then reads a later cycle, never an earlier one)
    assert block[m.S_STOP_CYCLE] <= link.stop_requested_at_cycle + 1
    assert ur_emulator.state()["motion"] != "servo"
    guard.servo(guard.read_state().tcp_pose_in_base)  # latched: dropped, nothing moves
    assert guard.commands_dropped >= 1
    guard.stop_event.clear()
    guard.stop()
    CartesianMotion(guard, profile.motion).move_to(start)


def test_a_protective_stop_reaches_the_parent_as_an_error(link, ur_emulator):
    profile = _profile(ur_emulator.host)
    guard = guard_arm(link, profile)
    pose = guard.read_state().tcp_pose_in_base.copy()
    guard.cycle_state()
    guard.servo(pose)
    guard.wait_period()
    ur_emulator.protective_stop()
    with pytest.raises(HardwareError, match=r"(?i)protective"):
        for _ in range(500):
            guard.cycle_state()
            guard.servo(pose)
            guard.wait_period()
    assert "PROTECTIVE" in link.read_state().safety_status or "protective" in link.fault_text.lower()
    assert dashboard_command(ur_emulator.host, "unlock protective stop") == "Protective stop releasing"
    link.reconnect()
    guard.stop()
    assert link.read_state().motion_allowed


def test_killing_the_vision_side_brakes_the_arm_to_rest(ur_emulator):
    vision = subprocess.Popen(
        [sys.executable, str(REPO_ROOT / "tests" / "helpers_servo_vision.py"), ur_emulator.host],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=REPO_ENV,
    )  # fmt: skip
    try:
        line = vision.stdout.readline() if vision.stdout else ""
        assert line.startswith("servo_pid"), (line, vision.stderr.read() if vision.stderr else "")
        servo_pid = int(line.split()[1])
        moving = [np.array(ur_emulator.state()["tcp_pose"]) for _ in range(2)]
        time.sleep(0.05)
        moving.append(np.array(ur_emulator.state()["tcp_pose"]))
        assert np.linalg.norm(moving[-1][:3] - moving[0][:3]) > 1e-4  # it was moving
        os.kill(vision.pid, signal.SIGKILL)
        vision.wait(timeout=5)
        killed_at = time.monotonic()
        assert wait_gone(servo_pid, timeout_s=5.0), "the orphaned servo process should stop and exit"
        gone_after_s = time.monotonic() - killed_at
        rest = [np.array(ur_emulator.state()["tcp_pose"]) for _ in range(2)]
        time.sleep(0.2)
        rest.append(np.array(ur_emulator.state()["tcp_pose"]))
        assert np.linalg.norm(rest[-1][:3] - rest[0][:3]) < 1e-5  # at rest
        assert ur_emulator.state()["motion"] != "servo"
        assert gone_after_s < 3.0
    finally:
        if vision.poll() is None:
            vision.kill()
        assert not pid_alive(vision.pid)


def test_a_servo_process_that_cannot_reach_the_robot_says_why():
    profile = _profile("127.0.0.254", connect_timeout_s=0.3)
    with pytest.raises(HardwareError, match=r"servo process could not start the arm.*127\.0\.0\.254"):
        ServoLink(profile).start()


def _cpu_s(pid: int) -> float:
    with open(f"/proc/{pid}/stat") as stat:
        fields = stat.read().rsplit(")", 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")  # utime + stime


def test_a_lost_controller_reaches_the_parent_and_the_loop_does_not_spin():
    emulator = start_emulator()
    link = ServoLink(_profile(emulator.host)).start()
    try:
        pose = link.read_state().tcp_pose_in_base.copy()
        link.servo_tcp(pose)
        emulator.kill()  # the controller vanishes: a pulled plug
        deadline = time.monotonic() + 5.0
        with pytest.raises(HardwareError, match=r"(?i)connection|stalled|no new robot state"):
            while time.monotonic() < deadline:
                link.servo_tcp(pose)
                link.wait_period()
        with pytest.raises(HardwareError, match=r"sent the stop, but the arm's link is down \(.*\S"):
            link.stop()  # served and confirmed even with the link down, which it names
        assert link.pid is not None
        before = _cpu_s(link.pid)
        time.sleep(1.0)
        assert _cpu_s(link.pid) - before < 0.5  # a faulted real-time loop sleeps, it does not spin
    finally:
        link.close()
        emulator.close()


def test_a_listener_hears_every_cycle_of_the_servo_process_even_when_the_parent_reads_late(link, ur_emulator):
    guard = guard_arm(link, _profile(ur_emulator.host))
    heard: list = []
    with guard.listening(heard.append):
        guard.read_state()
        time.sleep(0.05)  # the parent is late by 25 cycles
        guard.read_state()
    gaps = np.diff([s.timestamp_s for s in heard])
    assert len(heard) >= 20 and np.all(gaps > 0)  # in order, none twice
    assert gaps.max() < 4 * link.period_s, gaps.max()  # no cycle missed: the ring filled the gap
