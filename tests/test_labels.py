"""Frame-exact labels: interpolation between bracketing states, the correction convention, closure."""

import numpy as np
import pytest

from app.control.collection.labels import (
    PoseAtTime,
    StateRing,
    correction_to_p0,
    frame_label,
    interpolate_pose,
    label_closure_error,
    label_error_against,
    pose_error,
    slerp,
)
from app.errors import HardwareError
from app.geometry import apply_relative, pose_to_matrix, rot_z, rotvec_to_quat
from app.hw.contracts import ArmState

P0 = np.array([0.01, -0.45, 0.145, np.pi, 0.0, 0.0])


def state(t, pose):
    return ArmState(timestamp_s=t, tcp_pose_in_base=pose, joints_rad=np.zeros(6))


def pose_with_yaw(xyz, yaw):
    rot = rot_z(yaw) @ np.diag([1.0, -1.0, -1.0])
    from app.geometry import matrix_to_rotvec

    return np.concatenate([xyz, matrix_to_rotvec(rot)])


def test_slerp_hits_the_ends_and_halves_the_angle():
    qa, qb = rotvec_to_quat([0, 0, 0.2]), rotvec_to_quat([0, 0, 1.0])
    assert np.allclose(slerp(qa, qb, 0.0), qa) and np.allclose(slerp(qa, qb, 1.0), qb)
    assert np.allclose(slerp(qa, qb, 0.5), rotvec_to_quat([0, 0, 0.6]))
    assert np.allclose(slerp(qa, -qb, 0.25), rotvec_to_quat([0, 0, 0.4]))  # sign-flipped input, short arc


def test_interpolated_pose_is_linear_in_position_and_yaw():
    a = pose_with_yaw([0.0, -0.4, 0.2], -0.3)
    b = pose_with_yaw([0.04, -0.42, 0.21], 0.5)
    mid = interpolate_pose(a, b, 0.25)
    want = pose_with_yaw([0.01, -0.405, 0.2025], -0.1)
    err_m, err_rad = pose_error(mid, want)
    assert err_m < 1e-12 and err_rad < 1e-9


def test_ring_brackets_a_frame_between_two_cycles():
    ring = StateRing(capacity=50)
    poses = [pose_with_yaw([0.001 * k, -0.45, 0.2], 0.01 * k) for k in range(20)]
    for k, pose in enumerate(poses):
        ring.push(state(0.002 * k, pose))
    ring.push(state(0.002 * 19, poses[19]))  # the same instant read twice is ignored
    assert len(ring) == 20
    got = ring.pose_at(0.0131)  # between cycles 6 and 7, 55 % of the way
    assert got.t0_s == pytest.approx(0.012) and got.t1_s == pytest.approx(0.014)
    err_m, err_rad = pose_error(got.tcp_pose_in_base, pose_with_yaw([0.00655, -0.45, 0.2], 0.0655))
    assert err_m < 1e-12 and err_rad < 1e-9
    exact = ring.pose_at(0.010)
    assert exact.t0_s == exact.t1_s == pytest.approx(0.010)
    assert np.allclose(exact.tcp_pose_in_base, poses[5])
    assert ring.pose_at(0.0385) is None  # after the newest state: wait for the next read


def test_ring_refuses_frames_older_than_it_holds_and_time_going_back():
    ring = StateRing(capacity=4)
    for k in range(10):
        ring.push(state(0.002 * k, P0))
    with pytest.raises(HardwareError, match="state_buffer_cycles"):
        ring.pose_at(0.001)
    with pytest.raises(HardwareError, match="went backwards"):
        ring.push(state(0.0, P0))


def test_correction_is_p0_in_the_current_tool_frame_with_w_positive():
    tcp = pose_with_yaw([0.03, -0.43, 0.2], 0.4)
    t_xyz, q = correction_to_p0(tcp, P0)
    assert q[0] >= 0 and np.linalg.norm(q) == pytest.approx(1.0)
    # tool pointing down, yawed 0.4 rad: P0 lies 5.5 cm *below* along the tool z axis (+z tool)
    assert t_xyz[2] == pytest.approx(0.055)
    # the tool is yawed +0.4 rad about base z; its own z axis points down, so the correction is a
    # pure rotation of +0.4 rad about the *tool* z axis
    assert np.allclose(q, rotvec_to_quat([0, 0, 0.4]))
    t_tool_p0 = np.eye(4)
    t_tool_p0[:3, 3] = t_xyz
    from app.geometry import quat_to_matrix

    t_tool_p0[:3, :3] = quat_to_matrix(q)
    assert np.allclose(pose_to_matrix(apply_relative(tcp, t_tool_p0)), pose_to_matrix(P0), atol=1e-12)


def test_a_stored_label_closes_on_p0_and_a_shifted_one_does_not():
    tcp = pose_with_yaw([-0.02, -0.47, 0.18], -0.2)
    label = frame_label(PoseAtTime(1.0, tcp, 0.999, 1.001), P0, segment_id=4)
    assert label["segment"] == 4 and label["state_timestamps_s"] == [0.999, 1.001]
    err_m, err_rad = label_closure_error(label, P0)
    assert err_m < 1e-12 and err_rad < 1e-9
    assert label_error_against(label, tcp, P0) == pytest.approx((0.0, 0.0), abs=1e-9)
    moved = tcp.copy()
    moved[0] += 1e-4  # the pose one 2 ms cycle later at 50 mm/s
    assert label_error_against(label, moved, P0)[0] == pytest.approx(1e-4, rel=1e-6)
