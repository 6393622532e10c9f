"""Frame-exact labels: the TCP pose at a frame's capture instant and the correction from there to P0.

The collector reads the arm state once per control cycle into a :class:`StateRing`. A frame is labelled
with the TCP pose *at its own timestamp*, interpolated between the two state samples that bracket it
(position: linear; rotation: slerp), never with a pose read at another time: at 20 mm/s one 2 ms
cycle of skew is already 0.04 mm of label error, a camera pipeline's 30-60 ms is a millimetre.

Label convention (stored per sample):
- ``t_xyz_m``, ``q_wxyz``: ``T_tcp_p0 = relative_pose(P_i, P0)``, where P0 stands seen from the current
  tool frame, i.e. the correction to execute, as a translation in metres (current tool frame) and a
  unit quaternion, w first, sign chosen so that w >= 0.
- ``tcp_pose_in_base``: the interpolated absolute TCP pose (UR ``[x, y, z, rx, ry, rz]``).
- ``frame_timestamp_s`` and ``state_timestamps_s`` (the bracketing pair), all on the cell clock;
  ``frame_seq``, the camera's frame number (the writer adds the sample ``index``).
"""

from __future__ import annotations

from collections import deque
from dataclasses import dataclass
from typing import Any

import numpy as np

from app.errors import HardwareError
from app.geometry import (
    apply_relative,
    canonical_quat,
    matrix_to_quat,
    pose_to_matrix,
    quat_to_matrix,
    quat_to_rotvec,
    relative_pose,
    rotation_angle_between,
    rotvec_to_quat,
)
from app.hw.contracts import ArmState


@dataclass(frozen=True)
class PoseAtTime:
    """The TCP pose interpolated at ``timestamp_s`` from the states at ``t0_s`` <= t <= ``t1_s``."""

    timestamp_s: float
    tcp_pose_in_base: np.ndarray
    t0_s: float
    t1_s: float

    @property
    def bracket_s(self) -> float:
        return self.t1_s - self.t0_s


def slerp(q0: np.ndarray, q1: np.ndarray, fraction: float) -> np.ndarray:
    """Spherical interpolation of unit quaternions (w first) along the shorter arc; result has w >= 0."""
    q0 = np.asarray(q0, dtype=float)
    q1 = np.asarray(q1, dtype=float)
    if float(np.dot(q0, q1)) < 0.0:  # q and -q are one rotation: take the short way round
        q1 = -q1
    # the angle between the two 4-vectors, accurate near 0 (arccos of the dot product is not)
    theta = 2.0 * np.arctan2(np.linalg.norm(q1 - q0), np.linalg.norm(q1 + q0))
    s = np.sin(theta)
    if s < 1e-12:  # equal to rounding: any blend is the same rotation
        return canonical_quat(q0 + (q1 - q0) * fraction)
    return canonical_quat((np.sin((1 - fraction) * theta) * q0 + np.sin(fraction * theta) * q1) / s)


def interpolate_pose(pose_a: np.ndarray, pose_b: np.ndarray, fraction: float) -> np.ndarray:
    """UR pose between two UR poses: lerp position, slerp rotation."""
    a, b = np.asarray(pose_a, dtype=float), np.asarray(pose_b, dtype=float)
    q = slerp(rotvec_to_quat(a[3:]), rotvec_to_quat(b[3:]), fraction)
    return np.concatenate([a[:3] + (b[:3] - a[:3]) * fraction, quat_to_rotvec(q)])


class StateRing:
    """The last ``capacity`` arm states (one per control cycle), strictly increasing in time."""

    def __init__(self, capacity: int = 200) -> None:
        if capacity < 2:
            raise ValueError(f"a state ring needs at least 2 entries, got {capacity}")
        self._times: deque[float] = deque(maxlen=capacity)
        self._poses: deque[np.ndarray] = deque(maxlen=capacity)

    def __len__(self) -> int:
        return len(self._times)

    @property
    def newest_s(self) -> float | None:
        return self._times[-1] if self._times else None

    @property
    def oldest_s(self) -> float | None:
        return self._times[0] if self._times else None

    def clear(self) -> None:
        self._times.clear()
        self._poses.clear()

    def push(self, state: ArmState) -> None:
        """Add one state read; a repeated read of the same instant is ignored."""
        t = float(state.timestamp_s)
        if self._times and t <= self._times[-1]:
            if t == self._times[-1]:
                return
            raise HardwareError(
                f"arm state time went backwards ({t:.6f} s after {self._times[-1]:.6f} s): the cell clock "
                "is not monotonic; restart the arm connection"
            )
        self._times.append(t)
        self._poses.append(state.tcp_pose_in_base)

    def pose_at(self, timestamp_s: float) -> PoseAtTime | None:
        """The TCP pose at ``timestamp_s``; None while no state at or after it has been read yet.

        Raises HardwareError when the instant is older than the buffer holds.
        """
        t = float(timestamp_s)
        if not self._times or t > self._times[-1]:
            return None
        if t < self._times[0]:
            raise HardwareError(
                f"frame at {t:.4f} s is older than the arm-state buffer (oldest {self._times[0]:.4f} s): "
                "frames arrive too late to label; raise collect.state_buffer_cycles"
            )
        i1 = len(self._times) - 1
        while i1 > 0 and self._times[i1 - 1] >= t:
            i1 -= 1  # newest-first scan: frames are labelled within a few cycles of their capture
        t1, p1 = self._times[i1], self._poses[i1]
        if t1 == t or i1 == 0:
            return PoseAtTime(t, np.array(p1, dtype=float), t1, t1)
        t0, p0 = self._times[i1 - 1], self._poses[i1 - 1]
        return PoseAtTime(t, interpolate_pose(p0, p1, (t - t0) / (t1 - t0)), t0, t1)


def correction_to_p0(
    tcp_pose_in_base: np.ndarray, p0_pose_in_base: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """(t_xyz_m, q_wxyz): P0 seen from the current tool frame, w >= 0."""
    t = relative_pose(tcp_pose_in_base, p0_pose_in_base)
    return t[:3, 3].copy(), matrix_to_quat(t[:3, :3])


def frame_label(
    pose: PoseAtTime, p0_pose_in_base: np.ndarray, segment_id: int, frame_seq: int | None = None
) -> dict[str, Any]:
    """The label row of one frame (the writer adds ``index`` and ``image``; ``frame_seq`` is the
    camera's frame number, so dropped frames show as gaps)."""
    t_xyz, q_wxyz = correction_to_p0(pose.tcp_pose_in_base, p0_pose_in_base)
    extra = {} if frame_seq is None else {"frame_seq": int(frame_seq)}
    return {
        "segment": int(segment_id),
        "t_xyz_m": t_xyz.tolist(),
        "q_wxyz": q_wxyz.tolist(),
        "tcp_pose_in_base": [float(v) for v in pose.tcp_pose_in_base],
        "frame_timestamp_s": float(pose.timestamp_s),
        "state_timestamps_s": [float(pose.t0_s), float(pose.t1_s)],
        **extra,
    }


def correction_matrix(t_xyz_m: Any, q_wxyz: Any) -> np.ndarray:
    out = np.eye(4)
    out[:3, :3] = quat_to_matrix(np.asarray(q_wxyz, dtype=float))
    out[:3, 3] = np.asarray(t_xyz_m, dtype=float)
    return out


def pose_error(pose_a: np.ndarray, pose_b: np.ndarray) -> tuple[float, float]:
    """(translation m, rotation rad) between two UR poses."""
    ta, tb = pose_to_matrix(pose_a), pose_to_matrix(pose_b)
    return float(np.linalg.norm(ta[:3, 3] - tb[:3, 3])), rotation_angle_between(ta[:3, :3], tb[:3, :3])


def label_closure_error(label: dict[str, Any], p0_pose_in_base: np.ndarray) -> tuple[float, float]:
    """How far applying the stored correction to the stored absolute pose lands from P0 (m, rad)."""
    reached = apply_relative(
        np.asarray(label["tcp_pose_in_base"], dtype=float),
        correction_matrix(label["t_xyz_m"], label["q_wxyz"]),
    )
    return pose_error(reached, p0_pose_in_base)


def label_error_against(
    label: dict[str, Any], true_tcp_pose_in_base: np.ndarray, p0_pose_in_base: np.ndarray
) -> tuple[float, float]:
    """How far a stored correction is from the one computed from a ground-truth TCP pose (m, rad)."""
    truth = relative_pose(true_tcp_pose_in_base, p0_pose_in_base)
    stored = correction_matrix(label["t_xyz_m"], label["q_wxyz"])
    return (
        float(np.linalg.norm(truth[:3, 3] - stored[:3, 3])),
        rotation_angle_between(truth[:3, :3], stored[:3, :3]),
    )
