"""The ``Arm`` contract, one suite over the twin arm and the real UR5e driver against the UR emulator.

``real`` is ``UR5eArm`` over ur_rtde talking to the emulator process (twin backend, so the MuJoCo arm's
servo dynamics are on the wire). Each test leaves the arm where it found it.
"""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
from helpers_contract import CONTRACT_STALE_AFTER_CYCLES, SIM_PROFILE, Rig, ur_emulator_lifetime

from app.cell_factory import MonotonicClock
from app.config import load_profile
from app.geometry import matrix_to_pose, pose_to_matrix, rotation_angle_between, rotvec_to_matrix
from app.hw.contracts import Arm, ArmState
from app.kinematics import forward

pytestmark = pytest.mark.timeout(120)

ARRIVE_TOLERANCE_M = 5e-4
HOLD_TOLERANCE_M = 5e-4


@pytest.fixture(scope="module", params=["twin", "real"])
def arm_rig(request):
    profile = load_profile(SIM_PROFILE)
    if request.param == "twin":
        from app.sim import build_twin_cell

        twin = build_twin_cell(profile)
        yield Rig("twin", twin.arm, twin.clock, twin=twin)
        twin.close()
        return
    from app.hw.ur5e import UR5eArm

    for emulator in ur_emulator_lifetime(camera=False):
        arm = UR5eArm(
            dataclasses.replace(profile.arm, host=emulator.host), profile.motion, CONTRACT_STALE_AFTER_CYCLES
        )
        arm.connect()
        try:
            yield Rig("real", arm, MonotonicClock(), emulator=emulator)
        finally:
            arm.close()


def _stream_line(arm: Arm, goal: np.ndarray, seconds: float) -> None:
    """Stream a straight line from the measured pose to ``goal`` over ``seconds`` (orientation kept)."""
    start = np.array(arm.read_state().tcp_pose_in_base)
    cycles = max(1, round(seconds / arm.period_s))
    for k in range(1, cycles + 1):
        setpoint = start.copy()
        setpoint[:3] += (goal[:3] - start[:3]) * k / cycles
        arm.servo_tcp(setpoint)
        arm.wait_period()


def _hold_until_near(arm: Arm, goal: np.ndarray, max_s: float) -> ArmState:
    """Keep sending ``goal`` until the TCP is within tolerance (or ``max_s`` of cycles passed)."""
    for _ in range(round(max_s / arm.period_s)):
        state = arm.read_state()
        if np.linalg.norm(state.tcp_pose_in_base[:3] - goal[:3]) <= ARRIVE_TOLERANCE_M:
            return state
        arm.servo_tcp(goal)
        arm.wait_period()
    return arm.read_state()


def _go_to(arm: Arm, goal: np.ndarray) -> ArmState:
    _stream_line(arm, goal, 0.4)
    state = _hold_until_near(arm, goal, 2.0)
    arm.stop()
    return state


def test_read_state_is_a_timestamped_snapshot(arm_rig):
    arm = arm_rig.device
    assert isinstance(arm, Arm)
    first = arm.read_state()
    assert first.tcp_pose_in_base.shape == (6,) and first.joints_rad.shape == (6,)
    assert first.tcp_speed_in_base.shape == (6,)
    assert (first.robot_mode, first.safety_status) == ("RUNNING", "NORMAL")
    assert first.program_running and first.connected and first.motion_allowed
    with pytest.raises(ValueError):
        first.tcp_pose_in_base[0] = 1.0  # a snapshot cannot be changed by its reader
    # the TCP pose is the UR convention: flange FK of the joints plus the profile's tool offset
    t_flange_tcp = np.eye(4)
    t_flange_tcp[:3, 3] = load_profile(SIM_PROFILE).arm.tcp_offset_m
    expected = matrix_to_pose(forward(first.joints_rad) @ t_flange_tcp)
    assert np.allclose(first.tcp_pose_in_base[:3], expected[:3], atol=1e-4)
    angle = rotation_angle_between(
        pose_to_matrix(first.tcp_pose_in_base)[:3, :3], rotvec_to_matrix(expected[3:])
    )
    assert angle < 1e-3
    stamps = [first.timestamp_s]
    for _ in range(5):
        arm.wait_period()
        stamps.append(arm.read_state().timestamp_s)
    assert np.all(np.diff(stamps) > 0), stamps
    assert abs(stamps[-1] - arm_rig.clock.now()) < 0.5  # stamped on the cell clock


def test_a_short_servo_stream_moves_the_tcp_and_arrives(arm_rig):
    arm = arm_rig.device
    start = np.array(arm.read_state().tcp_pose_in_base)
    goal = start.copy()
    goal[:3] += [0.02, -0.01, 0.01]
    try:
        arrived = _go_to(arm, goal)
        assert np.linalg.norm(arrived.tcp_pose_in_base[:3] - goal[:3]) <= ARRIVE_TOLERANCE_M
        turned = rotation_angle_between(
            rotvec_to_matrix(arrived.tcp_pose_in_base[3:]), rotvec_to_matrix(start[3:])
        )
        assert turned < 2e-3  # a pure translation keeps the tool orientation
    finally:
        back = _go_to(arm, start)
    assert np.linalg.norm(back.tcp_pose_in_base[:3] - start[:3]) <= ARRIVE_TOLERANCE_M


def test_stop_holds_the_arm_where_it_stopped(arm_rig):
    arm = arm_rig.device
    start = np.array(arm.read_state().tcp_pose_in_base)
    far = start.copy()
    far[0] += 0.03
    cycles = round(0.5 / arm.period_s)  # streaming toward a goal 3 cm away at 6 cm/s ...
    for k in range(1, cycles // 2):  # ... and stopping halfway
        setpoint = start.copy()
        setpoint[0] += 0.03 * k / cycles
        arm.servo_tcp(setpoint)
        arm.wait_period()
    arm.stop()
    try:
        arm_rig.wait(0.3)  # deceleration and settling
        stopped = arm.read_state()
        arm_rig.wait(0.4)
        held = arm.read_state()
        assert np.linalg.norm(held.tcp_pose_in_base[:3] - stopped.tcp_pose_in_base[:3]) <= HOLD_TOLERANCE_M
        assert np.linalg.norm(held.tcp_speed_in_base[:3]) < 1e-3
        travelled = held.tcp_pose_in_base[0] - start[0]
        assert 0.005 < travelled < 0.025, f"stopped after {travelled * 1e3:.1f} mm of the 30 mm goal"
        assert held.motion_allowed  # a stop is not a fault: the arm takes the next command
    finally:
        _go_to(arm, start)
