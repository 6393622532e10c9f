"""Pose math: UR rotation vectors, w-first quaternions, relative poses."""

import numpy as np

from app import geometry as g


def random_rotvec(rng):
    axis = rng.normal(size=3)
    axis /= np.linalg.norm(axis)
    return axis * rng.uniform(0, np.pi)


def test_rotvec_matrix_quat_round_trips():
    rng = np.random.default_rng(1)
    for _ in range(200):
        rv = random_rotvec(rng)
        rot = g.rotvec_to_matrix(rv)
        assert np.allclose(rot @ rot.T, np.eye(3), atol=1e-12)
        assert np.allclose(g.rotvec_to_matrix(g.matrix_to_rotvec(rot)), rot, atol=1e-9)
        q = g.rotvec_to_quat(rv)
        assert q[0] >= 0 and abs(np.linalg.norm(q) - 1) < 1e-12
        assert np.allclose(g.quat_to_matrix(q), rot, atol=1e-9)
        assert np.allclose(g.matrix_to_quat(rot), q, atol=1e-9)


def test_quaternion_sign_is_canonical():
    q = np.array([-0.5, 0.5, 0.5, 0.5])
    assert np.allclose(g.canonical_quat(q), -q)
    assert np.allclose(g.quat_to_matrix(q), g.quat_to_matrix(-q))


def test_relative_pose_then_apply_gives_target():
    rng = np.random.default_rng(2)
    for _ in range(100):
        a = np.concatenate([rng.uniform(-1, 1, 3), random_rotvec(rng)])
        b = np.concatenate([rng.uniform(-1, 1, 3), random_rotvec(rng)])
        rel = g.relative_pose(a, b)
        back = g.apply_relative(a, rel)
        assert np.allclose(back[:3], b[:3], atol=1e-12)
        assert g.rotation_angle_between(g.rotvec_to_matrix(back[3:]), g.rotvec_to_matrix(b[3:])) < 1e-9


def test_relative_pose_is_in_the_tool_frame():
    # Tool pointing down (rotated pi about x): a target 1 cm further along base -z is +z in the tool frame.
    tool = np.array([0.3, 0.0, 0.2, np.pi, 0.0, 0.0])
    target = np.array([0.3, 0.0, 0.19, np.pi, 0.0, 0.0])
    rel = g.relative_pose(tool, target)
    assert np.allclose(rel[:3, 3], [0, 0, 0.01], atol=1e-12)


def test_yaw_and_rot_z():
    assert abs(g.yaw_of(g.rot_z(0.3)) - 0.3) < 1e-12
