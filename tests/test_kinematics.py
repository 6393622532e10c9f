"""UR5e DH kinematics: the closed-form IK inverts FK on every branch and keeps the current branch."""

import numpy as np
import pytest

from app.errors import PlanningError
from app.kinematics import forward, inverse, inverse_all


def test_every_ik_branch_reproduces_the_pose():
    rng = np.random.default_rng(3)
    checked = 0
    for _ in range(300):
        q = rng.uniform(-np.pi, np.pi, 6)
        if abs(np.sin(q[4])) < 0.05:
            continue
        target = forward(q)
        try:
            solutions = inverse_all(target)
        except PlanningError:  # a random q can sit at the shoulder singularity
            continue
        for solution in solutions:
            assert np.abs(forward(solution) - target).max() < 1e-9
        assert np.allclose(inverse(target, q), q, atol=1e-9)
        checked += 1
    assert checked > 250


def test_branch_continuity_along_a_path():
    q = np.array([-0.0747, -1.6899, 1.7151, -1.596, -1.5708, -0.0747])
    start = forward(q)
    for k in range(200):  # a 20 cm line in x: every step stays on the starting branch, no jumps
        target = start.copy()
        target[0, 3] += 0.001 * k
        q_next = inverse(target, q, max_jump_rad=0.05)
        assert np.abs(q_next - q).max() < 0.05
        assert np.sign(q_next[2]) == np.sign(q[2]) and np.sign(q_next[4]) == np.sign(q[4])
        q = q_next


def test_unreachable_pose_names_the_problem():
    target = np.eye(4)
    target[:3, 3] = [1.5, 0.0, 0.3]
    with pytest.raises(PlanningError, match="out of reach"):
        inverse(target, np.zeros(6))


def test_shoulder_singularity_is_refused():
    target = np.diag([1.0, -1.0, -1.0, 1.0])
    target[:3, 3] = [0.0, 0.0, 0.5]
    with pytest.raises(PlanningError, match="shoulder singularity"):
        inverse(target, np.zeros(6))


def test_large_jump_is_refused():
    q = np.array([0.0, -1.57, 1.57, -1.57, -1.57, 0.0])
    flipped = q.copy()
    flipped[2] = -flipped[2]  # elbow down: same flange pose family, another branch
    target = forward(flipped)
    with pytest.raises(PlanningError, match="joint jump"):
        inverse(target, q, max_jump_rad=0.3)
