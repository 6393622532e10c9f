"""The UR5e driver (app.hw.ur5e) through the real ur_rtde client against the UR emulator."""

from __future__ import annotations

import socket
import threading
import time

import numpy as np
import pytest
from ur_fixtures import arm_config, emulator_lifetime, ports_free

from app.config.schema import ArmConfig, MotionConfig
from app.errors import HardwareError
from app.geometry import matrix_to_pose, pose_to_matrix, rotation_angle_between
from app.hw.contracts import Arm
from app.hw.ur5e import UR5eArm
from app.kinematics import ur5e

pytestmark = pytest.mark.timeout(120)


@pytest.fixture(scope="module")
def ur_emulator():
    yield from emulator_lifetime()


@pytest.fixture(scope="module")
def arm(ur_emulator):
    # A loaded shared VM can stall the emulator for 100+ ms; these tests are about motion, so they
    # tolerate that (the stale-state rule has its own test in test_ur_faults.py).
    driver = UR5eArm(arm_config(ur_emulator.host), MotionConfig(), stale_after_cycles=500)
    driver.connect()
    yield driver
    driver.close()


def _expected_tcp_pose(joints: np.ndarray) -> np.ndarray:
    t_flange_tcp = np.eye(4)
    t_flange_tcp[:3, 3] = ArmConfig().tcp_offset_m
    return matrix_to_pose(ur5e.forward(joints) @ t_flange_tcp)


def test_connect_reads_a_consistent_state(arm):
    assert isinstance(arm, Arm)
    before = time.monotonic()
    state = arm.read_state()
    assert before <= state.timestamp_s <= time.monotonic()
    assert state.connected and state.program_running and state.motion_allowed
    assert state.robot_mode == "RUNNING" and state.safety_status == "NORMAL"
    np.testing.assert_allclose(state.tcp_pose_in_base, _expected_tcp_pose(state.joints_rad), atol=1e-9)


def test_move_l_5cm_arrives(arm):
    start = arm.read_state().tcp_pose_in_base
    target = start.copy()
    target[2] -= 0.05
    arrived = arm.move_l(target, speed_mps=0.25, accel_mps2=1.2)
    assert np.linalg.norm(arrived.tcp_pose_in_base[:3] - target[:3]) < 0.5e-3
    r_arrived, r_target = pose_to_matrix(arrived.tcp_pose_in_base)[:3, :3], pose_to_matrix(target)[:3, :3]
    assert rotation_angle_between(r_arrived, r_target) < 1e-3


def test_move_j_arrives(arm):
    goal = arm.read_state().joints_rad + np.array([0.05, -0.03, 0.04, 0.0, 0.0, 0.1])
    arrived = arm.move_j(goal, speed_radps=1.0, accel_radps2=2.0)
    np.testing.assert_allclose(arrived.joints_rad, goal, atol=1e-4)


def test_servo_stream_tracks_for_2_s(arm):
    start = arm.read_state().tcp_pose_in_base.copy()
    n_cycles, move_cycles, travel_m = 1000, 750, 0.03
    worst_m, final_pose = 0.0, start
    t0 = time.monotonic()
    try:
        for k in range(n_cycles):
            s = min(1.0, k / move_cycles)
            final_pose = start.copy()
            final_pose[0] += travel_m * (10 * s**3 - 15 * s**4 + 6 * s**5)  # min-jerk, ends at rest
            arm.servo_tcp(final_pose)
            arm.wait_period()
            worst_m = max(
                worst_m, float(np.linalg.norm(arm.read_state().tcp_pose_in_base[:3] - final_pose[:3]))
            )
    finally:
        arm.stop()
    elapsed = time.monotonic() - t0
    error_m = np.linalg.norm(arm.read_state().tcp_pose_in_base[:3] - final_pose[:3])
    assert error_m < 0.2e-3, f"final tracking error {error_m * 1000:.3f} mm"
    assert worst_m < 0.01, f"worst lag {worst_m * 1000:.1f} mm"
    # loose on purpose (a shared CI box stalls): 1000 cycles of 2 ms must not take three times as long
    assert elapsed < 3 * n_cycles * arm.period_s, f"servo loop fell behind: {elapsed:.2f} s"


def test_free_drive_follows_the_hand(arm, ur_emulator):
    arm.set_free_drive(True)
    try:
        assert ur_emulator.state()["teach_mode"] is True
        guided = arm.read_state().joints_rad + np.array([0.0, 0.0, 0.0, 0.0, 0.0, 0.2])
        ur_emulator.place(guided)  # the operator turns the wrist
        deadline = time.monotonic() + 2.0
        while np.max(np.abs(arm.read_state().joints_rad - guided)) > 1e-6 and time.monotonic() < deadline:
            time.sleep(0.01)
        np.testing.assert_allclose(arm.read_state().joints_rad, guided, atol=1e-6)
    finally:
        arm.set_free_drive(False)
    assert ur_emulator.state()["teach_mode"] is False
    assert arm.read_state().motion_allowed


def test_servo_before_connect_says_so():
    driver = UR5eArm(ArmConfig(host="127.0.0.1"), MotionConfig())
    with pytest.raises(HardwareError, match="not connected: call connect"):
        driver.servo_tcp(np.zeros(6))


def test_unreachable_robot_names_the_ip():
    host = next(f"127.0.99.{n}" for n in range(2, 250) if ports_free(f"127.0.99.{n}"))
    driver = UR5eArm(ArmConfig(host=host, connect_timeout_s=0.5), MotionConfig())
    with pytest.raises(HardwareError, match=rf"{host}.*unreachable"):
        driver.connect()


def test_silent_peer_times_out_naming_the_ip():
    """A host that accepts TCP but never answers RTDE would hang ur_rtde's constructor forever."""
    host = next(f"127.0.98.{n}" for n in range(2, 250) if ports_free(f"127.0.98.{n}"))
    listener = socket.create_server((host, 30004))
    accepted: list[socket.socket] = []
    threading.Thread(target=lambda: accepted.append(listener.accept()[0]), daemon=True).start()
    try:
        driver = UR5eArm(ArmConfig(host=host, connect_timeout_s=0.3), MotionConfig())
        with pytest.raises(HardwareError, match=rf"{host}:30004 accepts connections but did not answer"):
            driver.connect()
    finally:
        listener.close()
        for sock in accepted:
            sock.close()


def test_not_in_remote_control_is_a_clear_error(ur_emulator):
    ur_emulator.set_remote_control(False)
    try:
        driver = UR5eArm(arm_config(ur_emulator.host), MotionConfig())
        with pytest.raises(HardwareError, match=rf"{ur_emulator.host} is not in remote control"):
            driver.connect()
    finally:
        ur_emulator.set_remote_control(True)
