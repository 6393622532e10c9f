"""Integration: jerk-limited moves through the safety gate on the MuJoCo twin arm."""

from __future__ import annotations

import importlib.util
import os

os.environ.setdefault("MUJOCO_GL", "egl")

import numpy as np
import pytest

from app.config.loader import load_profile
from app.control.motion.cartesian import CartesianMotion, ServoStream
from app.control.motion.safety import SafeArm, SafetyFilter
from app.geometry import matrix_to_rotvec, rotation_angle_between, rotvec_to_matrix

if importlib.util.find_spec("app.sim.cell") is None:  # the twin is built in parallel
    pytest.skip("the twin (app/sim/cell.py, build_twin_cell) is not available yet", allow_module_level=True)

from app.sim import build_twin_cell  # after the skip: a broken twin must fail, not skip

SETTLE_CYCLES = 250  # 0.5 s of holding the goal at 500 Hz


@pytest.fixture(scope="module")
def twin():
    profile = load_profile("sim")
    cell = build_twin_cell(profile, image_size_px=(64, 48))  # the camera is not under test: keep it cheap
    try:
        yield profile, cell
    finally:
        cell.close()


def hold_and_measure(safe_arm: SafeArm, goal: np.ndarray, cycles: int) -> np.ndarray:
    for _ in range(cycles):
        safe_arm.servo(goal)
        safe_arm.wait_period()
    return np.array(safe_arm.read_state().tcp_pose_in_base)


@pytest.mark.parametrize(
    "offset",
    [
        np.array([0.03, -0.04, 0.0, 0.0, 0.0, 0.0]),  # 5 cm in the horizontal plane
        np.array([0.0, 0.03, -0.04, 0.0, 0.0, 0.25]),  # 5 cm down and sideways, 0.25 rad about base z
    ],
    ids=["planar-5cm", "descend-5cm-yaw"],
)
def test_move_to_a_pose_5cm_away_arrives_on_the_twin(twin, offset):
    profile, cell = twin
    cell.reset()
    safe_arm = SafeArm(cell.arm, SafetyFilter(profile.safety))
    start = np.array(safe_arm.read_state().tcp_pose_in_base)
    rotation = rotvec_to_matrix(offset[3:]) @ rotvec_to_matrix(start[3:])
    goal = np.concatenate([start[:3] + offset[:3], matrix_to_rotvec(rotation)])
    result = CartesianMotion(safe_arm, profile.motion).move_to(goal)
    assert result.arrived and not result.cancelled
    assert np.linalg.norm(result.commanded_pose[:3] - goal[:3]) < 1e-4
    assert result.position_error_m <= profile.motion.arrive_tolerance_m
    assert safe_arm.refusal_count == 0 and result.clamps == 0
    actual = hold_and_measure(safe_arm, goal, SETTLE_CYCLES)
    assert np.linalg.norm(actual[:3] - goal[:3]) < 1e-3
    assert rotation_angle_between(rotvec_to_matrix(actual[3:]), rotation) < 1e-2
    safe_arm.stop()


def test_a_stream_follows_a_moving_target_on_the_twin_and_stops_at_rest(twin):
    profile, cell = twin
    cell.reset()
    safe_arm = SafeArm(cell.arm, SafetyFilter(profile.safety))
    start = np.array(safe_arm.read_state().tcp_pose_in_base)
    stream = ServoStream(safe_arm, profile.motion)
    for k in range(400):  # a target circling 2 cm around the start at 1 Hz
        phase = 2 * np.pi * k * safe_arm.period_s
        stream.set_target(start + 0.02 * np.array([np.cos(phase) - 1, np.sin(phase), 0, 0, 0, 0]))
        stream.step()
    commanded = stream.setpoint_pose
    state = safe_arm.read_state()
    assert np.linalg.norm(np.array(state.tcp_pose_in_base[:3]) - commanded[:3]) < 1e-3
    stream.stop()
    for _ in range(SETTLE_CYCLES):
        safe_arm.wait_period()
    state = safe_arm.read_state()
    assert np.linalg.norm(state.tcp_speed_in_base[:3]) < 1e-3
    assert safe_arm.refusal_count == 0
