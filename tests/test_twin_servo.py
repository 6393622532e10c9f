"""The twin with its physics in the servo process (app/control/rt/twin_cell.py, twin_driver.py): the same
servo loop as the real cell's, fed through the same link; this side mirrors every tick for the camera and
the ground truth. It keeps its period while this interpreter is busy, moves and grasps as the in-process
twin does, shows world edits, and latches a refused setpoint without dying."""

from __future__ import annotations

import asyncio
import dataclasses
import time

import numpy as np
import pytest

from app.cell_factory import build_twin, guard_arm, open_cell
from app.config import load_profile
from app.control.motion.cartesian import CartesianMotion
from app.control.rt import shared as m
from app.control.rt.twin_cell import ServoTwinCell
from app.errors import HardwareError

pytestmark = [pytest.mark.slow, pytest.mark.timeout(180)]


def _profile(**changes):
    base = {"sim": {"clock": "realtime"}, "arm": {"servo_process": True}}
    for key, value in changes.items():
        base.setdefault(key, {}).update(value)
    return load_profile("sim").with_overrides(base, reason="test: the twin in the servo process")


@pytest.fixture()
def cell():
    twin = build_twin(_profile(), image_size_px=(160, 120))
    yield twin
    twin.close()


def _burn(seconds: float) -> None:
    """Hold this interpreter: a pure-Python loop (no sleep, no I/O), as a render or a decode would."""
    end, x = time.monotonic() + seconds, 0
    while time.monotonic() < end:
        x += 1


def test_the_twin_servo_loop_keeps_stepping_while_this_interpreter_is_busy(cell):
    assert isinstance(cell, ServoTwinCell)
    before = cell.arm.state_block()[m.S_CYCLE]
    sim_before = cell.arm.read_state().timestamp_s
    _burn(1.0)
    cycles = cell.arm.state_block()[m.S_CYCLE] - before
    sim_s = cell.arm.read_state().timestamp_s - sim_before
    # in one interpreter the physics thread would have waited for the GIL through the burn
    assert cycles > 400, cycles
    assert sim_s == pytest.approx(cycles * cell.arm.period_s, abs=0.02)
    cell.clock.wait_period()  # the mirror catches up with the ring once the burn is over
    assert cell.physics.time_s == pytest.approx(cell.arm.read_state().timestamp_s, abs=0.05)


def test_a_move_arrives_and_the_mirror_and_the_camera_show_it(cell):
    profile = cell.profile
    guard = guard_arm(cell.arm, profile)
    start = guard.read_state().tcp_pose_in_base.copy()
    goal = start.copy()
    goal[:2] += (0.03, -0.02)
    cell.camera.set_streaming(True)
    first = cell.camera.wait_newer(0, 3.0)
    result = CartesianMotion(guard, profile.motion).move_to(goal)
    assert result.arrived and result.position_error_m < 1e-3
    cell.clock.wait_period()
    state = cell.arm.read_state()
    with cell.physics.lock:
        mirrored = cell.physics.arm_joints()
    assert np.allclose(mirrored, state.joints_rad, atol=2e-3)  # this side's copy shows the child's arm
    frame = cell.camera.wait_newer(first.seq, 3.0)
    assert frame.timestamp_s > first.timestamp_s and frame.timestamp_s <= cell.clock.now() + 1e-6
    assert not np.array_equal(frame.image, first.image)  # the camera moved with the arm
    stats = cell.arm.stats()
    assert stats.cycles > 100 and stats.late_over_5ms <= 2, stats


def test_edits_reach_the_childs_physics_and_a_grasp_lifts_the_object(cell):
    profile = cell.profile
    guard = guard_arm(cell.arm, profile)
    tcp = guard.read_state().tcp_pose_in_base.copy()
    cell.place_object(tcp[:2], 0.0)  # right under the open fingers
    assert np.allclose(cell.object_pose_in_base()[:2], tcp[:2], atol=1e-3)
    motion = CartesianMotion(guard, profile.motion)
    down = tcp.copy()
    down[2] = cell.object_pose_in_base()[2]  # the TCP (fingertip centre) at the object's centre
    assert motion.move_to(down).arrived
    grip = cell.gripper.move(0.0, profile.gripper.grip_force_n)
    assert grip.grip_detected and grip.width_mm > 20.0, grip
    lifted = down.copy()
    lifted[2] += 0.05
    assert motion.move_to(lifted).arrived
    cell.clock.wait_period()
    assert cell.object_pose_in_base()[2] > 0.04  # the child's physics carried it up
    cell.reset()
    assert cell.gripper.read_state().width_mm == pytest.approx(profile.gripper.open_width_mm, abs=1.0)
    assert cell.object_pose_in_base()[2] < 0.03


def test_a_refused_setpoint_is_latched_and_raised_and_the_servo_process_lives_on(cell):
    state = cell.arm.read_state()
    far = state.tcp_pose_in_base.copy()
    far[0] += 2.0  # far out of reach and out of the workspace box
    deadline = time.monotonic() + 10.0
    with pytest.raises(HardwareError):
        while time.monotonic() < deadline:
            cell.arm.servo_tcp(far)
            cell.arm.wait_period()
    assert cell.arm.fault_text
    cell.arm.stop()  # clears the latch; the loop goes on
    before = cell.arm.state_block()[m.S_CYCLE]
    time.sleep(0.1)
    assert cell.arm.state_block()[m.S_CYCLE] > before + 20


def test_open_cell_builds_the_servo_twin_and_closing_it_ends_the_child():
    opened = open_cell(_profile(), image_size_px=(96, 72))
    twin = opened.twin
    assert isinstance(twin, ServoTwinCell)
    pid = twin.arm.pid
    assert pid is not None
    opened.close()
    deadline = time.monotonic() + 5.0
    while twin.arm.pid is not None and time.monotonic() < deadline:
        time.sleep(0.05)
    assert twin.arm.pid is None
    with pytest.raises(HardwareError):
        twin.clock.wait_period()


def test_the_tuis_stop_key_halts_a_jog_on_the_servo_twin(tmp_path):
    asyncio.run(_tui_stop(tmp_path))


async def _tui_stop(tmp_path):
    from helpers_tui import make_session, running_app, wait_for

    session = make_session(load_profile("sim-servo"), tmp_path)
    async with running_app(session) as (_, pilot):
        twin, gate = session.twin, session.gate
        assert isinstance(twin, ServoTwinCell)
        await pilot.press("right_square_bracket", "right_square_bracket")  # the largest jog step
        session.jog_motion_cfg = dataclasses.replace(session.jog_motion_cfg, max_speed_mps=0.025)
        for _ in range(3):  # a loaded machine's watchdog may stop a jog before it streams: press again
            sent_before, done_before = gate.commands_sent, len(session.jobs.finished)
            start = twin.arm.read_state().tcp_pose_in_base[:3].copy()
            await pilot.press("y")

            def streaming_or_ended(sent: int = sent_before, done: int = done_before) -> bool:
                return gate.commands_sent > sent + 200 or len(session.jobs.finished) > done

            await wait_for(pilot, streaming_or_ended, 10, "the jog to stream")
            if len(session.jobs.finished) == done_before:
                break
        assert session.jobs.current() is not None, session.jobs.last()
        await pilot.press("space")
        sent_at_stop = gate.commands_sent
        await pilot.pause(0.3)
        assert gate.halts == 1 and session.stop_event.is_set()
        link = twin.arm
        halt = link.read_state().tcp_pose_in_base[:3]
        assert np.linalg.norm(halt - start) > 0.004  # the jog had moved the arm when the key came
        assert gate.commands_sent == sent_at_stop, "a setpoint reached the arm after the stop key"
        # the child stopped the arm at the start of its next cycle after the request
        assert link.state_block()[m.S_STOP_CYCLE] <= link.stop_requested_at_cycle + 1
        speed = np.linalg.norm(link.read_state().tcp_speed_in_base[:3])
        assert speed < 0.005, speed  # at rest 0.3 s later
