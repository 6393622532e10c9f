"""The two visual stages as policies of the servo loop (:mod:`app.control.grasping.servo`).

- Coarse approach (cone model): the target is the estimate of P0, never below the safety height. The
  stage ends when the predicted vertical correction |dz| (tool axis) drops below
  ``controller.coarse_dz_tolerance_m`` or the TCP reaches the safety height.
- Planar refinement (planar / planar-rot model): x, y (and yaw) follow the estimate at a fixed height,
  P0's; the stage ends when the predicted planar correction (and yaw) stays below the tolerance for
  ``controller.refine_consecutive`` frames in a row.

Orientation: the tool keeps the orientation it had when the stage started; only a *-rot model turns it,
and only about the tool axis (the yaw of the estimate), so a noisy tilt prediction never tilts the tool.
"""

from __future__ import annotations

import dataclasses
import math
from typing import Any

import numpy as np

from app.config.schema import Profile
from app.geometry import matrix_to_pose, pose_to_matrix, quat_to_matrix, rot_z, yaw_of

SAFETY_HEIGHT_REACHED_M = 5e-4  # the TCP within this of the safety height has reached it
STEP_MARGIN = 0.8  # stay this far under the safety filter's per-cycle step limits


def stage_motion_cfg(profile: Profile, period_s: float, speed_mps: float, rot_speed_radps: float) -> Any:
    """The profile's ``[motion]`` limits with the speed capped for one stage, and under the safety
    filter's per-cycle steps at the arm's period (a clamped stream would no longer be jerk-limited)."""
    motion, safety = profile.motion, profile.safety
    return dataclasses.replace(
        motion,
        max_speed_mps=min(motion.max_speed_mps, speed_mps, STEP_MARGIN * safety.max_step_m / period_s),
        max_rot_speed_radps=min(
            motion.max_rot_speed_radps, rot_speed_radps, STEP_MARGIN * safety.max_step_rad / period_s
        ),
    )


def oriented_target(
    position_m: np.ndarray, estimate_in_base: np.ndarray, start_pose_in_base: np.ndarray, with_yaw: bool
) -> np.ndarray:
    """A pose at ``position_m`` with the start orientation, turned about the tool axis by the estimate's
    yaw relative to it when ``with_yaw``."""
    r_start = pose_to_matrix(start_pose_in_base)[:3, :3]
    rotation = r_start
    if with_yaw:
        r_est = pose_to_matrix(estimate_in_base)[:3, :3]
        rotation = r_start @ rot_z(yaw_of(r_start.T @ r_est))
    out = np.eye(4)
    out[:3, :3] = rotation
    out[:3, 3] = position_m
    return matrix_to_pose(out)


def correction_yaw_rad(q_wxyz: np.ndarray) -> float:
    return yaw_of(quat_to_matrix(np.asarray(q_wxyz, dtype=float)))


class CoarsePolicy:
    name = "coarse"

    def __init__(self, controller_cfg: Any, with_yaw: bool) -> None:
        self.safety_height_m = float(controller_cfg.safety_height_m)
        self.dz_tolerance_m = float(controller_cfg.coarse_dz_tolerance_m)
        self.with_yaw = with_yaw

    def command(self, estimate_in_base: np.ndarray, start_pose_in_base: np.ndarray) -> np.ndarray:
        position = np.array(estimate_in_base[:3], dtype=float)
        position[2] = max(position[2], self.safety_height_m)
        return oriented_target(position, estimate_in_base, start_pose_in_base, self.with_yaw)

    def converged(
        self, t_xyz_m: np.ndarray, q_wxyz: np.ndarray, frame_pose_in_base: np.ndarray
    ) -> str | None:
        return "converged" if abs(float(t_xyz_m[2])) < self.dz_tolerance_m else None

    def reached(self, tcp_pose_in_base: np.ndarray) -> str | None:
        if float(tcp_pose_in_base[2]) <= self.safety_height_m + SAFETY_HEIGHT_REACHED_M:
            return "safety_height"
        return None


class RefinePolicy:
    name = "refine"

    def __init__(self, controller_cfg: Any, height_m: float, with_yaw: bool) -> None:
        self.height_m = float(height_m)
        self.tolerance_m = float(controller_cfg.refine_tolerance_m)
        self.tolerance_rad = math.radians(controller_cfg.refine_tolerance_deg)
        self.needed = int(controller_cfg.refine_consecutive)
        self.with_yaw = with_yaw
        self.in_a_row = 0

    def command(self, estimate_in_base: np.ndarray, start_pose_in_base: np.ndarray) -> np.ndarray:
        position = np.array([estimate_in_base[0], estimate_in_base[1], self.height_m], dtype=float)
        return oriented_target(position, estimate_in_base, start_pose_in_base, self.with_yaw)

    def converged(
        self, t_xyz_m: np.ndarray, q_wxyz: np.ndarray, frame_pose_in_base: np.ndarray
    ) -> str | None:
        # a frame from off the training height (still moving there) does not count
        at_height = abs(float(frame_pose_in_base[2]) - self.height_m) < self.tolerance_m
        small = at_height and float(np.hypot(t_xyz_m[0], t_xyz_m[1])) < self.tolerance_m
        if self.with_yaw:
            small = small and abs(correction_yaw_rad(q_wxyz)) < self.tolerance_rad
        self.in_a_row = self.in_a_row + 1 if small else 0
        return "converged" if self.in_a_row >= self.needed else None

    def reached(self, tcp_pose_in_base: np.ndarray) -> str | None:
        return None
