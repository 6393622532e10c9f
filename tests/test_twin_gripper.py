"""The twin gripper: force-limited closing, grip detection, stroke speed and command checks."""

from __future__ import annotations

import dataclasses
import os

os.environ.setdefault("MUJOCO_GL", "egl")

import numpy as np
import pytest

from app.errors import HardwareError, SafetyError
from app.geometry import pose_to_matrix
from app.hw.contracts import Gripper
from app.kinematics import inverse
from app.sim import build_twin_cell


def grasp_joints(cell, height_above_centre_m: float = 0.0) -> np.ndarray:
    """Joints that put the TCP at the object centre (tool down, home yaw)."""
    home = cell.arm.read_state()
    tcp = pose_to_matrix(home.tcp_pose_in_base)
    tcp[:3, 3] = cell.object_pose_in_base()[:3] + np.array([0.0, 0.0, height_above_centre_m])
    t_flange_tcp = pose_to_matrix(np.r_[cell.profile.arm.tcp_offset_m, 0.0, 0.0, 0.0])
    return inverse(tcp @ np.linalg.inv(t_flange_tcp), home.joints_rad)


@pytest.fixture()
def at_object(cell):
    cell.reset()
    cell.set_joints(grasp_joints(cell))
    return cell


def test_twin_gripper_implements_the_gripper_contract(cell):
    assert isinstance(cell.gripper, Gripper)
    assert cell.gripper.max_width_mm == 160.0 and cell.gripper.max_force_n == 120.0


def test_closing_on_the_cube_detects_a_grip_at_the_cube_width(at_object):
    state = at_object.gripper.move(0.0, 40.0)
    assert not state.busy
    assert state.grip_detected
    cube_mm = at_object.object_size_m[1] * 1000.0  # the fingers close along base y at home yaw
    assert state.width_mm == pytest.approx(cube_mm, abs=2.0)


def test_the_squeeze_is_limited_to_the_commanded_force(at_object):
    at_object.gripper.move(0.0, 20.0)
    at_object.clock.sleep(0.2)
    p = at_object.physics
    assert abs(p.data.actuator_force[p.idx.grip_actuator]) == pytest.approx(20.0, rel=0.05)
    assert at_object.gripper.read_state().target_force_n == 20.0


def test_closing_with_nothing_between_the_fingers_closes_fully_without_grip(cell):
    cell.reset()  # home: 25 cm above the object
    state = cell.gripper.move(0.0, 40.0)
    assert not state.busy and not state.grip_detected
    assert state.width_mm < 1.0


def test_a_full_stroke_takes_the_profile_stroke_time(cell):
    cell.reset()
    cell.gripper.move(0.0, 40.0)
    start = cell.clock.now()
    state = cell.gripper.move(160.0, 40.0)
    assert state.width_mm == pytest.approx(160.0, abs=0.5)
    assert cell.clock.now() - start == pytest.approx(cell.profile.gripper.stroke_time_s, abs=0.1)


def test_move_without_wait_returns_busy_and_finishes_as_the_clock_runs(cell):
    cell.reset()
    state = cell.gripper.move(50.0, 40.0, wait=False)
    assert state.busy
    assert cell.clock.wait_until(lambda: not cell.gripper.read_state().busy, 2.0)
    assert cell.gripper.read_state().width_mm == pytest.approx(50.0, abs=0.5)


@pytest.mark.parametrize(
    ("width_mm", "force_n", "match"),
    [
        (170.0, 40.0, "0-160 mm"),
        (-1.0, 40.0, "0-160 mm"),
        (50.0, 0.0, "above 0"),
        (50.0, 130.0, "at most 120"),
    ],
)
def test_out_of_range_commands_are_refused(cell, width_mm, force_n, match):
    with pytest.raises(SafetyError, match=match):
        cell.gripper.move(width_mm, force_n)


def test_a_move_slower_than_the_timeout_raises_hardware_error(sim_profile):
    profile = dataclasses.replace(
        sim_profile, gripper=dataclasses.replace(sim_profile.gripper, timeout_s=0.2)
    )
    twin = build_twin_cell(profile, image_size_px=(64, 48))
    try:
        with pytest.raises(HardwareError, match=r"still moving 0\.2 s after a move to 0\.0 mm"):
            twin.gripper.move(0.0, 40.0)
    finally:
        twin.close()
