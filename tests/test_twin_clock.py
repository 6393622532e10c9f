"""The twin's clocks: the fast clock repeats exactly under a seed, the real-time one follows the wall."""

from __future__ import annotations

import dataclasses
import os
import time

os.environ.setdefault("MUJOCO_GL", "egl")

import numpy as np
import pytest

from app.errors import HardwareError
from app.hw.contracts import Cell, Clock
from app.sim import build_twin_cell


def scripted_run(profile, seed: int) -> tuple[np.ndarray, np.ndarray, np.ndarray, float]:
    """The same commands on a fresh fast cell: joints, object pose, last frame, clock."""
    cell = build_twin_cell(profile, seed=seed, image_size_px=(64, 48))
    try:
        start = cell.arm.read_state().tcp_pose_in_base.copy()
        cell.gripper.move(60.0, 40.0, wait=False)
        frame = cell.camera.latest()
        for k in range(1, 101):
            target = start.copy()
            target[:2] += 0.0002 * k
            cell.arm.servo_tcp(target)
            cell.arm.wait_period()
        frame = cell.camera.wait_newer(frame.seq, 1.0)
        return cell.arm.read_state().joints_rad, cell.object_pose_in_base(), frame.image, cell.clock.now()
    finally:
        cell.close()


def test_fast_clock_runs_repeat_exactly_under_a_seed(sim_profile):
    profile = dataclasses.replace(sim_profile, camera=dataclasses.replace(sim_profile.camera, noise_std=4.0))
    a, b = scripted_run(profile, 11), scripted_run(profile, 11)
    assert np.array_equal(a[0], b[0]) and np.array_equal(a[1], b[1])
    assert np.array_equal(a[2], b[2]) and a[3] == b[3]


def test_fast_clock_sleep_advances_simulated_time_only(sim_profile):
    cell = build_twin_cell(sim_profile, image_size_px=(64, 48))
    try:
        assert isinstance(cell.clock, Clock)
        t0 = cell.clock.now()
        cell.clock.sleep(0.5)
        assert cell.clock.now() - t0 == pytest.approx(0.5, abs=1e-9)
        cell.arm.wait_period()
        assert cell.clock.now() - t0 == pytest.approx(0.502, abs=1e-9)
    finally:
        cell.close()


def test_as_cell_is_a_sim_cell_and_closing_it_closes_every_device(sim_profile):
    twin = build_twin_cell(sim_profile, image_size_px=(64, 48))
    cell = twin.as_cell()
    assert isinstance(cell, Cell) and cell.kind == "sim"
    cell.close()
    with pytest.raises(HardwareError, match="closed"):
        twin.arm.wait_period()
    with pytest.raises(HardwareError, match="closed"):
        twin.gripper.move(10.0, 20.0)
    with pytest.raises(HardwareError, match="closed"):
        twin.camera.latest()
    assert not twin.arm.read_state().connected


@pytest.fixture()
def realtime_cell(sim_profile):
    profile = dataclasses.replace(sim_profile, sim=dataclasses.replace(sim_profile.sim, clock="realtime"))
    cell = build_twin_cell(profile, image_size_px=(64, 48))
    yield cell
    cell.close()


def test_realtime_clock_follows_the_wall_clock_and_ticks_per_period(realtime_cell):
    cell = realtime_cell
    t0 = cell.clock.now()
    time.sleep(0.3)
    assert cell.clock.now() - t0 > 0.05  # loose: a loaded machine may delay the stepper
    before = cell.arm.read_state().timestamp_s
    cell.arm.wait_period()
    after = cell.arm.read_state().timestamp_s
    assert after > before
    assert after == pytest.approx(round(after / cell.arm.period_s) * cell.arm.period_s, abs=1e-9)


def test_realtime_servo_stream_arrives_and_frames_come_from_the_camera_thread(realtime_cell):
    cell = realtime_cell
    start = cell.arm.read_state().tcp_pose_in_base.copy()
    target = start.copy()
    for k in range(1, 101):  # 2 cm in 100 setpoints
        target = start.copy()
        target[1] += 0.0002 * k
        cell.arm.servo_tcp(target)
        cell.arm.wait_period()
    frame = cell.camera.latest()
    newer = cell.camera.wait_newer(frame.seq, 2.0)
    assert newer.seq > frame.seq and newer.timestamp_s <= cell.clock.now()
    time.sleep(0.1)
    assert np.linalg.norm(cell.arm.read_state().tcp_pose_in_base[:3] - target[:3]) < 1e-3
    state = cell.gripper.move(30.0, 40.0)  # wait=True blocks on the wall clock
    assert state.width_mm == pytest.approx(30.0, abs=0.5) and not state.busy


def test_a_closed_realtime_clock_refuses_to_wait(realtime_cell):
    realtime_cell.clock.close()
    with pytest.raises(HardwareError, match="closed"):
        realtime_cell.arm.wait_period()
