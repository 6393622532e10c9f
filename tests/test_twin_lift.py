"""Every twin object, gripped and lifted 5 cm, stays between the fingers for 1 s."""

from __future__ import annotations

import dataclasses
import os

os.environ.setdefault("MUJOCO_GL", "egl")

import numpy as np
import pytest

from app.geometry import pose_to_matrix
from app.kinematics import inverse
from app.sim import OBJECT_NAMES, build_twin_cell

LIFT_M = 0.05
LIFT_SPEED_MPS = 0.1


def tcp_at_object_joints(cell) -> np.ndarray:
    home = cell.arm.read_state()
    tcp = pose_to_matrix(home.tcp_pose_in_base)
    tcp[:3, 3] = cell.object_pose_in_base()[:3]
    t_flange_tcp = pose_to_matrix(np.r_[cell.profile.arm.tcp_offset_m, 0.0, 0.0, 0.0])
    return inverse(tcp @ np.linalg.inv(t_flange_tcp), home.joints_rad)


@pytest.mark.parametrize("name", OBJECT_NAMES)
def test_a_gripped_object_lifted_5cm_stays_between_the_fingers_for_1s(sim_profile, name):
    profile = dataclasses.replace(sim_profile, scene=dataclasses.replace(sim_profile.scene, object=name))
    cell = build_twin_cell(profile, image_size_px=(64, 48))
    try:
        cell.set_joints(tcp_at_object_joints(cell))
        grip = cell.gripper.move(0.0, profile.gripper.grip_force_n)
        assert grip.grip_detected, f"{name}: no grip detected at {grip.width_mm:.1f} mm"
        start = cell.arm.read_state().tcp_pose_in_base.copy()
        object_start = cell.object_pose_in_base()[:3]
        steps = round(LIFT_M / (LIFT_SPEED_MPS * cell.arm.period_s))
        for k in range(1, steps + 1):
            target = start.copy()
            target[2] += LIFT_M * k / steps
            cell.arm.servo_tcp(target)
            cell.arm.wait_period()
        offset_lifted = cell.object_pose_in_base()[:3] - cell.arm.read_state().tcp_pose_in_base[:3]
        cell.clock.sleep(1.0)
        offset_held = cell.object_pose_in_base()[:3] - cell.arm.read_state().tcp_pose_in_base[:3]
        assert cell.object_pose_in_base()[2] - object_start[2] == pytest.approx(LIFT_M, abs=0.003)
        assert np.linalg.norm(offset_held - offset_lifted) < 0.002  # slipped less than 2 mm in 1 s
        assert np.linalg.norm(offset_held) < 0.005  # still centred between the fingertips
        assert cell.gripper.read_state().grip_detected
    finally:
        cell.close()
