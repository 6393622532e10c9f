"""Joints for a TCP pose: the flange pose from the TCP offset, then the IK branch nearest given joints."""

from __future__ import annotations

from typing import Any

import numpy as np

from app.geometry import invert, pose_to_matrix
from app.kinematics.ur5e import inverse


def joints_for_tcp(pose: np.ndarray, q_near: Any, tcp_offset_m: Any) -> np.ndarray:
    """The arm's joints for TCP ``pose`` [x, y, z, rx, ry, rz] (base frame), on the IK branch nearest
    ``q_near``; PlanningError when none reaches it."""
    t_flange_tcp = np.eye(4)
    t_flange_tcp[:3, 3] = np.asarray(tcp_offset_m, dtype=float)
    t_base_flange = pose_to_matrix(np.asarray(pose, dtype=float)) @ invert(t_flange_tcp)
    return inverse(t_base_flange, np.asarray(q_near, dtype=float))
