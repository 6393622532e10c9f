"""The twin's UR5e chain reproduces UR's DH exactly; the TCP follows the profile's offset."""

from __future__ import annotations

import dataclasses
import os

os.environ.setdefault("MUJOCO_GL", "egl")

import mujoco
import numpy as np
import pytest

from app.geometry import pose_to_matrix, rotation_angle_between
from app.kinematics import JOINT_LIMITS_RAD, forward
from app.sim.clock import FastClock
from app.sim.twin import TwinPhysics
from app.sim.twin_arm import TwinArm


@pytest.fixture(scope="module")
def physics(sim_profile):
    return TwinPhysics(sim_profile, (64, 48), seed=0)


def random_joints(rng: np.random.Generator, n: int) -> np.ndarray:
    return rng.uniform(JOINT_LIMITS_RAD[:, 0], JOINT_LIMITS_RAD[:, 1], size=(n, 6))


def site_matrix(physics: TwinPhysics, site: int) -> np.ndarray:
    t = np.eye(4)
    t[:3, :3] = physics.data.site_xmat[site].reshape(3, 3)
    t[:3, 3] = physics.data.site_xpos[site]
    return t


def test_flange_site_equals_dh_forward_at_100_random_joint_vectors(physics):
    rng = np.random.default_rng(7)
    worst_m, worst_rad = 0.0, 0.0
    for q in random_joints(rng, 100):
        physics.data.qpos[physics.idx.arm_qpos] = q
        mujoco.mj_kinematics(physics.model, physics.data)
        twin, dh = site_matrix(physics, physics.idx.flange_site), forward(q)
        worst_m = max(worst_m, float(np.linalg.norm(twin[:3, 3] - dh[:3, 3])))
        worst_rad = max(worst_rad, rotation_angle_between(twin[:3, :3], dh[:3, :3]))
    assert worst_m <= 1e-4
    assert worst_rad <= 1e-3


def test_tcp_site_sits_at_the_profile_offset_in_the_flange_frame(physics):
    q = np.array([0.3, -1.2, 1.4, -1.9, -1.5, 0.7])
    physics.data.qpos[physics.idx.arm_qpos] = q
    mujoco.mj_kinematics(physics.model, physics.data)
    expected = forward(q) @ pose_to_matrix(np.r_[physics.profile.arm.tcp_offset_m, 0.0, 0.0, 0.0])
    tcp = site_matrix(physics, physics.idx.tcp_site)
    assert np.linalg.norm(tcp[:3, 3] - expected[:3, 3]) < 1e-9
    assert rotation_angle_between(tcp[:3, :3], expected[:3, :3]) < 1e-9


def test_read_state_reports_the_ur_tcp_pose_of_the_actual_joints(sim_profile):
    offset = (0.01, -0.02, 0.18)
    profile = dataclasses.replace(sim_profile, arm=dataclasses.replace(sim_profile.arm, tcp_offset_m=offset))
    physics = TwinPhysics(profile, (64, 48), seed=0)
    arm = TwinArm(physics, FastClock(physics), profile)
    state = arm.read_state()
    q = np.asarray(profile.arm.home_joints_rad)
    expected = forward(q) @ pose_to_matrix(np.r_[offset, 0.0, 0.0, 0.0])
    assert np.allclose(state.joints_rad, q)
    assert np.linalg.norm(state.tcp_pose_in_base[:3] - expected[:3, 3]) < 1e-9
    got = pose_to_matrix(state.tcp_pose_in_base)
    assert rotation_angle_between(got[:3, :3], expected[:3, :3]) < 1e-9
    assert state.timestamp_s == physics.time_s


def test_home_pose_puts_the_tool_down_25cm_above_the_default_object(physics):
    home = forward(np.asarray(physics.profile.arm.home_joints_rad))
    tcp = home @ pose_to_matrix(np.r_[physics.profile.arm.tcp_offset_m, 0.0, 0.0, 0.0])
    obj_xy = np.asarray(physics.profile.scene.object_xy_m)
    assert np.linalg.norm(tcp[:2, 3] - obj_xy) < 1e-3
    assert tcp[2, 3] - physics.object.rest_height_m == pytest.approx(0.25, abs=0.01)
    assert tcp[:3, 2] @ np.array([0.0, 0.0, -1.0]) > 0.999  # tool z points down
