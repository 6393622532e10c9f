"""P0, the taught pre-grasp pose of one object: the value, how it is made and read from its JSON form,
and the geometry that puts it above an object. Its files are storage: :mod:`app.workflows.p0_store`.

Datasets and models refer to a P0 by object name and its ``taught_at`` stamp, and copy the pose itself,
so a dataset stays meaningful after P0 is taught again.
"""

from __future__ import annotations

import math
import re
from dataclasses import dataclass, field
from datetime import UTC, datetime
from typing import Any

import numpy as np

from app.errors import ConfigError, DatasetError
from app.geometry import invert, matrix_to_pose, pose_to_matrix, rot_z, yaw_of
from app.kinematics import inverse

P0_FORMAT = "p0/1"
_OBJECT_NAME = re.compile(r"^[A-Za-z0-9][A-Za-z0-9_.-]{0,63}$")
# Tool pointing down: the tool z axis is the base -z axis.
_TOOL_DOWN = np.diag([1.0, -1.0, -1.0])


@dataclass(frozen=True)
class P0:
    object_name: str
    pose_in_base: tuple[float, ...]  # UR pose [x, y, z, rx, ry, rz], m and rad
    grasp_depth_m: float  # how far to descend below P0 (along the tool z axis) before closing
    gripper_open_mm: float  # finger opening for the approach
    taught_at: str  # ISO 8601 UTC, also the P0's identity
    method: str = "current-pose"  # or "from-object" (twin ground truth)
    profile_name: str = ""
    profile_hash: str = ""
    joints_rad: tuple[float, ...] = ()  # the arm's joints when taught: a known-good IK branch
    extra: dict[str, Any] = field(default_factory=dict)

    @property
    def pose(self) -> np.ndarray:
        return np.array(self.pose_in_base, dtype=float)

    def to_json(self) -> dict[str, Any]:
        return {
            "format": P0_FORMAT,
            "object": self.object_name,
            "pose_in_base": [float(v) for v in self.pose_in_base],
            "grasp_depth_m": float(self.grasp_depth_m),
            "gripper_open_mm": float(self.gripper_open_mm),
            "taught_at": self.taught_at,
            "method": self.method,
            "profile_name": self.profile_name,
            "profile_hash": self.profile_hash,
            "joints_rad": [float(v) for v in self.joints_rad],
            "extra": self.extra,
            "conventions": "pose_in_base: UR [x, y, z, rx, ry, rz] in the robot base frame, metres, "
            "rotation vector in radians (the TCP, i.e. the fingertip centre)",
        }


def check_object_name(name: str) -> str:
    """Object names become folder names: letters, digits, '_', '.', '-' only."""
    if not _OBJECT_NAME.match(name or ""):
        raise ConfigError(
            f"object name {name!r} is not allowed: use 1-64 letters, digits, '_', '.' or '-' "
            f"(it becomes a folder name), e.g. 'cube' or 'red_mug'"
        )
    return name


def now_stamp() -> str:
    return datetime.now(UTC).isoformat(timespec="microseconds").replace("+00:00", "Z")


def make_p0(
    object_name: str,
    pose_in_base: np.ndarray,
    grasp_depth_m: float,
    gripper_open_mm: float,
    **details: Any,
) -> P0:
    """A validated P0 stamped now (``details``: method, profile_name, profile_hash, joints_rad, extra)."""
    pose = np.asarray(pose_in_base, dtype=float)
    if pose.shape != (6,) or not np.all(np.isfinite(pose)):
        raise ConfigError(f"P0 pose {pose.tolist()} must be 6 finite numbers [x, y, z, rx, ry, rz]")
    if not (0.0 <= grasp_depth_m <= 0.5):
        raise ConfigError(f"grasp depth {grasp_depth_m} m is out of range: allowed [0, 0.5] m below P0")
    if not (0.0 <= gripper_open_mm <= 160.0):
        raise ConfigError(f"gripper opening {gripper_open_mm} mm is out of range: allowed [0, 160] mm")
    joints = tuple(float(v) for v in details.pop("joints_rad", ()))
    return P0(
        object_name=check_object_name(object_name),
        pose_in_base=tuple(float(v) for v in pose),
        grasp_depth_m=float(grasp_depth_m),
        gripper_open_mm=float(gripper_open_mm),
        taught_at=now_stamp(),
        joints_rad=joints,
        **details,
    )


def p0_from_json(raw: Any, where: str) -> P0:
    """A P0 from its JSON form; ``where`` (the file) names the source in the error."""
    if not isinstance(raw, dict) or raw.get("format") != P0_FORMAT:
        raise DatasetError(f"{where} is not a P0 file (format {P0_FORMAT!r} expected): teach P0 again")
    try:
        pose = [float(v) for v in raw["pose_in_base"]]
        if len(pose) != 6 or not all(math.isfinite(v) for v in pose):
            raise ValueError("pose_in_base must be 6 finite numbers")
        return P0(
            object_name=str(raw["object"]),
            pose_in_base=tuple(pose),
            grasp_depth_m=float(raw["grasp_depth_m"]),
            gripper_open_mm=float(raw["gripper_open_mm"]),
            taught_at=str(raw["taught_at"]),
            method=str(raw.get("method", "current-pose")),
            profile_name=str(raw.get("profile_name", "")),
            profile_hash=str(raw.get("profile_hash", "")),
            joints_rad=tuple(float(v) for v in raw.get("joints_rad", ())),
            extra=dict(raw.get("extra", {})),
        )
    except (KeyError, TypeError, ValueError) as exc:
        raise DatasetError(f"{where}: P0 field missing or malformed ({exc}): teach P0 again") from exc


def pregrasp_pose_above(
    object_pose_in_base: np.ndarray,
    height_m: float,
    yaw_offset_rad: float = 0.0,
    near_tool_rot: np.ndarray | None = None,
) -> np.ndarray:
    """The TCP pose ``height_m`` above an object: tool pointing down, yaw aligned with the object.

    The parallel gripper is symmetric under a half turn, so of yaw and yaw + 180 deg the one nearest
    the current tool yaw (``near_tool_rot``) is taken, keeping the wrist from spinning for nothing.
    """
    t_obj = pose_to_matrix(np.asarray(object_pose_in_base, dtype=float))
    yaw = yaw_of(t_obj[:3, :3]) + yaw_offset_rad
    if near_tool_rot is not None:
        current = yaw_of(np.asarray(near_tool_rot) @ _TOOL_DOWN.T)
        if abs(_wrap(yaw + np.pi - current)) < abs(_wrap(yaw - current)):
            yaw += np.pi
    yaw = _wrap(yaw)
    t = np.eye(4)
    t[:3, :3] = rot_z(yaw) @ _TOOL_DOWN
    t[:3, 3] = t_obj[:3, 3] + np.array([0.0, 0.0, height_m])
    return matrix_to_pose(t)


def _wrap(angle: float) -> float:
    return float(np.arctan2(np.sin(angle), np.cos(angle)))


def p0_pose_from_object(
    object_pose_in_base: np.ndarray, tcp_pose_in_base: np.ndarray, teach: Any
) -> tuple[np.ndarray, dict[str, Any]]:
    """Twin only (``teach --from-object``, the demo): P0's pose above the object's true pose, at
    ``teach.pregrasp_height_m`` and ``teach.yaw_offset_deg`` and of the two grasp yaws the one nearest the
    current TCP's, with the fields P0 records about it (its ``extra``)."""
    object_pose = np.asarray(object_pose_in_base, dtype=float)
    pose = pregrasp_pose_above(
        object_pose,
        teach.pregrasp_height_m,
        np.radians(teach.yaw_offset_deg),
        near_tool_rot=pose_to_matrix(tcp_pose_in_base)[:3, :3],
    )
    extra = {"object_pose_in_base": object_pose.tolist(), "pregrasp_height_m": teach.pregrasp_height_m}
    return pose, extra


def check_reachable(pose_in_base: np.ndarray, joints_rad: np.ndarray, tcp_offset_m: Any) -> None:
    """Raise PlanningError (with the reason) when the arm cannot reach the TCP pose from ``joints_rad``."""
    t_flange_tcp = np.eye(4)
    t_flange_tcp[:3, 3] = tcp_offset_m
    inverse(pose_to_matrix(pose_in_base) @ invert(t_flange_tcp), np.asarray(joints_rad, dtype=float))
