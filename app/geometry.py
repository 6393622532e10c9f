"""Pose math, numpy only.

Conventions used across the whole product:
- A *pose* is UR's convention: ``[x, y, z, rx, ry, rz]`` in the base frame, metres, rotation vector
  (axis * angle, radians) - exactly what RTDE's ``actual_TCP_pose`` reports.
- A *transform* is a 4x4 homogeneous matrix ``T_a_b`` mapping coordinates in frame b to frame a.
- Quaternions are **w-first** ``[w, x, y, z]``, unit norm, with the sign chosen so that ``w >= 0``.
"""

from __future__ import annotations

import numpy as np

_EPS = 1e-12


def rotvec_to_matrix(rotvec: np.ndarray) -> np.ndarray:
    r = np.asarray(rotvec, dtype=float)
    theta = float(np.linalg.norm(r))
    if theta < _EPS:
        return np.eye(3)
    k = r / theta
    kx = np.array([[0.0, -k[2], k[1]], [k[2], 0.0, -k[0]], [-k[1], k[0], 0.0]])
    return np.eye(3) + np.sin(theta) * kx + (1.0 - np.cos(theta)) * (kx @ kx)


def matrix_to_rotvec(rot: np.ndarray) -> np.ndarray:
    return quat_to_rotvec(matrix_to_quat(rot))


def matrix_to_quat(rot: np.ndarray) -> np.ndarray:
    """Rotation matrix -> unit quaternion [w, x, y, z] with w >= 0 (Shepperd's method)."""
    m = np.asarray(rot, dtype=float)
    tr = m[0, 0] + m[1, 1] + m[2, 2]
    if tr > 0:
        s = 2.0 * np.sqrt(tr + 1.0)
        q = [0.25 * s, (m[2, 1] - m[1, 2]) / s, (m[0, 2] - m[2, 0]) / s, (m[1, 0] - m[0, 1]) / s]
    elif m[0, 0] > m[1, 1] and m[0, 0] > m[2, 2]:
        s = 2.0 * np.sqrt(1.0 + m[0, 0] - m[1, 1] - m[2, 2])
        q = [(m[2, 1] - m[1, 2]) / s, 0.25 * s, (m[0, 1] + m[1, 0]) / s, (m[0, 2] + m[2, 0]) / s]
    elif m[1, 1] > m[2, 2]:
        s = 2.0 * np.sqrt(1.0 + m[1, 1] - m[0, 0] - m[2, 2])
        q = [(m[0, 2] - m[2, 0]) / s, (m[0, 1] + m[1, 0]) / s, 0.25 * s, (m[1, 2] + m[2, 1]) / s]
    else:
        s = 2.0 * np.sqrt(1.0 + m[2, 2] - m[0, 0] - m[1, 1])
        q = [(m[1, 0] - m[0, 1]) / s, (m[0, 2] + m[2, 0]) / s, (m[1, 2] + m[2, 1]) / s, 0.25 * s]
    return canonical_quat(np.array(q))


def canonical_quat(q: np.ndarray) -> np.ndarray:
    """Normalise and pick the hemisphere w >= 0 (q and -q are the same rotation)."""
    q = np.asarray(q, dtype=float)
    q = q / np.linalg.norm(q)
    return -q if q[0] < 0 else q


def quat_to_matrix(q: np.ndarray) -> np.ndarray:
    w, x, y, z = np.asarray(q, dtype=float) / np.linalg.norm(q)
    return np.array(
        [
            [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
            [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
            [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)],
        ]
    )


def quat_to_rotvec(q: np.ndarray) -> np.ndarray:
    q = canonical_quat(q)
    s = float(np.linalg.norm(q[1:]))
    if s < _EPS:
        return np.zeros(3)
    angle = 2.0 * np.arctan2(s, q[0])
    return q[1:] / s * angle


def rotvec_to_quat(rotvec: np.ndarray) -> np.ndarray:
    r = np.asarray(rotvec, dtype=float)
    theta = float(np.linalg.norm(r))
    if theta < _EPS:
        return np.array([1.0, 0.0, 0.0, 0.0])
    axis = r / theta
    return canonical_quat(np.concatenate([[np.cos(theta / 2)], np.sin(theta / 2) * axis]))


def pose_to_matrix(pose: np.ndarray) -> np.ndarray:
    p = np.asarray(pose, dtype=float)
    t = np.eye(4)
    t[:3, :3] = rotvec_to_matrix(p[3:6])
    t[:3, 3] = p[:3]
    return t


def matrix_to_pose(t: np.ndarray) -> np.ndarray:
    return np.concatenate([t[:3, 3], matrix_to_rotvec(t[:3, :3])])


def invert(t: np.ndarray) -> np.ndarray:
    out = np.eye(4)
    out[:3, :3] = t[:3, :3].T
    out[:3, 3] = -t[:3, :3].T @ t[:3, 3]
    return out


def relative_pose(tcp_pose_in_base: np.ndarray, target_pose_in_base: np.ndarray) -> np.ndarray:
    """T_tcp_target: where the target stands, seen from the current tool frame (4x4)."""
    return invert(pose_to_matrix(tcp_pose_in_base)) @ pose_to_matrix(target_pose_in_base)


def apply_relative(tcp_pose_in_base: np.ndarray, t_tcp_target: np.ndarray) -> np.ndarray:
    """Inverse of :func:`relative_pose`: the target pose in base from the tool pose and the correction."""
    return matrix_to_pose(pose_to_matrix(tcp_pose_in_base) @ t_tcp_target)


def yaw_of(rot: np.ndarray) -> float:
    """Rotation angle about the z axis of a rotation that is (close to) a pure z rotation."""
    return float(np.arctan2(rot[1, 0], rot[0, 0]))


def rot_z(angle: float) -> np.ndarray:
    c, s = np.cos(angle), np.sin(angle)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def rotation_angle_between(rot_a: np.ndarray, rot_b: np.ndarray) -> float:
    """Geodesic angle (rad) between two rotation matrices."""
    q = matrix_to_quat(rot_a.T @ rot_b)  # via the quaternion: arccos of the trace loses precision near 0
    return float(2.0 * np.arctan2(np.linalg.norm(q[1:]), abs(q[0])))
