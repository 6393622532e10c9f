"""The twin arm tracks a 500 Hz TCP stream and refuses targets it cannot reach."""

from __future__ import annotations

import os

os.environ.setdefault("MUJOCO_GL", "egl")

import numpy as np
import pytest

from app.errors import PlanningError, SafetyError
from app.geometry import matrix_to_rotvec, rotation_angle_between, rotvec_to_matrix
from app.hw.contracts import Arm


@pytest.fixture()
def arm(cell):
    cell.reset()
    return cell.arm


def line_profile(distance_m: float, speed_mps: float, accel_mps2: float, period_s: float) -> np.ndarray:
    """Arc length along a trapezoidal-speed line, one value per period (the last one is the end)."""
    t_acc = speed_mps / accel_mps2
    d_acc = 0.5 * accel_mps2 * t_acc**2
    t_flat = (distance_m - 2 * d_acc) / speed_mps
    total = 2 * t_acc + t_flat
    t = np.arange(1, int(np.ceil(total / period_s)) + 1) * period_s
    s = np.where(
        t < t_acc,
        0.5 * accel_mps2 * t**2,
        np.where(
            t < t_acc + t_flat,
            d_acc + speed_mps * (t - t_acc),
            distance_m - 0.5 * accel_mps2 * np.clip(total - t, 0, None) ** 2,
        ),
    )
    return np.minimum(s, distance_m)


def test_twin_arm_implements_the_arm_contract(arm):
    assert isinstance(arm, Arm)
    assert arm.period_s == pytest.approx(0.002)


def test_tracks_a_5cm_line_at_0_1_mps_and_ends_within_1mm(arm):
    start = arm.read_state().tcp_pose_in_base.copy()
    direction = np.array([0.6, -0.48, -0.64])
    direction /= np.linalg.norm(direction)
    lag_m = []
    for s in line_profile(0.05, 0.1, 1.0, arm.period_s):
        target = start.copy()
        target[:3] += direction * s
        arm.servo_tcp(target)
        arm.wait_period()
        lag_m.append(np.linalg.norm(arm.read_state().tcp_pose_in_base[:3] - target[:3]))
    end = arm.read_state()
    assert np.linalg.norm(end.tcp_pose_in_base[:3] - target[:3]) < 1e-3
    assert max(lag_m) < 1e-3  # tracking during the stream, not just at the end
    kept = rotation_angle_between(rotvec_to_matrix(end.tcp_pose_in_base[3:]), rotvec_to_matrix(start[3:]))
    assert kept < 1e-3  # orientation kept (compared as rotations: the rotation vector flips near pi)


def test_holds_the_goal_after_the_stream_stops(arm):
    start = arm.read_state().tcp_pose_in_base.copy()
    target = start.copy()
    target[2] += 0.002
    arm.servo_tcp(target)
    for _ in range(100):
        arm.wait_period()
    held = arm.read_state()
    assert np.linalg.norm(held.tcp_pose_in_base[:3] - target[:3]) < 1e-4
    assert np.linalg.norm(held.tcp_speed_in_base[:3]) < 1e-3


def test_tcp_speed_is_reported_in_the_base_frame(arm):
    start = arm.read_state().tcp_pose_in_base.copy()
    speeds = []
    for s in line_profile(0.03, 0.1, 1.0, arm.period_s):
        target = start.copy()
        target[0] += s
        arm.servo_tcp(target)
        arm.wait_period()
        speeds.append(arm.read_state().tcp_speed_in_base)
    cruise = np.array(speeds)[len(speeds) // 2]
    assert cruise[0] == pytest.approx(0.1, abs=0.01)
    assert np.all(np.abs(cruise[1:]) < 0.01)


def test_timestamps_are_the_cell_clock_and_advance_one_period_per_wait(cell, arm):
    first = arm.read_state().timestamp_s
    assert first == pytest.approx(cell.clock.now())
    arm.wait_period()
    assert arm.read_state().timestamp_s == pytest.approx(first + arm.period_s)


@pytest.mark.parametrize(
    ("tcp_xyz", "why"),
    [([-1.2, -0.1, 0.3], "reach"), ([0.0, 0.0, 0.5], "shoulder singularity")],
    ids=["beyond-reach", "above-the-base-axis"],
)
def test_unreachable_target_raises_planning_error_and_the_arm_holds(arm, tcp_xyz, why):
    start = arm.read_state().tcp_pose_in_base.copy()
    far = start.copy()
    far[:3] = tcp_xyz
    with pytest.raises(PlanningError, match=rf"servo_tcp to TCP pose .*{why}"):
        arm.servo_tcp(far)
    for _ in range(20):
        arm.wait_period()
    assert np.linalg.norm(arm.read_state().tcp_pose_in_base[:3] - start[:3]) < 1e-4


def test_a_setpoint_that_needs_a_branch_flip_is_refused(arm):
    start = arm.read_state().tcp_pose_in_base.copy()
    flipped = start.copy()
    turn = rotvec_to_matrix(np.array([0.0, 0.0, 2.5]))  # 143 deg about base z in one period
    flipped[3:] = matrix_to_rotvec(turn @ rotvec_to_matrix(start[3:]))
    with pytest.raises(PlanningError, match="joint jump"):
        arm.servo_tcp(flipped)


def test_non_finite_setpoint_is_a_safety_error(arm):
    pose = arm.read_state().tcp_pose_in_base.copy()
    pose[1] = np.nan
    with pytest.raises(SafetyError, match="6 finite numbers"):
        arm.servo_tcp(pose)


def test_set_joints_teleports_and_refuses_joints_outside_the_limits(cell, arm):
    q = np.array(cell.profile.arm.home_joints_rad) + np.array([0.1, 0.05, -0.05, 0.0, 0.0, 0.2])
    cell.set_joints(q)
    assert np.allclose(arm.read_state().joints_rad, q, atol=1e-4)
    bad = q.copy()
    bad[2] = 3.5  # the elbow stops at +-pi
    with pytest.raises(SafetyError, match="joint limits at joint"):
        cell.set_joints(bad)
