"""The run's plan: its segments (resumed mid-segment after a stop), where a resume starts, and the
speed limits of each kind of move.

Resuming: the writer's last complete sample names its segment and pose; ``plan_run`` replans the same
family (same seed) and continues that segment from that pose to its end, then goes on. Apart from
``collect.py`` because none of it moves the arm: these are pure functions of the profile and the dataset.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Iterator
from typing import Any

import numpy as np

from app.config.schema import MotionConfig
from app.control.collection.trajectories import Segment, iter_segments, pose_to_offset
from app.dataset.reader import open_dataset
from app.geometry import pose_to_matrix, rotation_angle_between

AT_START_M = 2e-4  # closer than this to a segment's start: no transit move needed
AT_START_RAD = 2e-3
RESUME_MIN_REMAINING_M = 1e-3  # a resumed segment with less left than this is skipped
RESUME_MIN_REMAINING_RAD = 0.01
STEP_MARGIN = 0.9  # speeds stay this far under the safety filter's per-cycle step limits


def capture_motion_cfg(
    motion: MotionConfig, safety: Any, period_s: float, speed_mps: float, rot_speed_radps: float
) -> MotionConfig:
    """The profile's motion limits with the speed capped for one kind of move, and below the safety
    filter's per-cycle step limits at the arm's period (a longer period allows less speed)."""
    step_speed = STEP_MARGIN * safety.max_step_m / period_s
    step_rot_speed = STEP_MARGIN * safety.max_step_rad / period_s
    return dataclasses.replace(
        motion,
        max_speed_mps=min(motion.max_speed_mps, speed_mps, step_speed),
        max_rot_speed_radps=min(motion.max_rot_speed_radps, rot_speed_radps, step_rot_speed),
    )


def resume_point(writer: Any) -> tuple[int, np.ndarray] | None:
    """(segment id, TCP pose) of the writer's last complete sample, None for an empty dataset."""
    if writer.count == 0:
        return None
    last = open_dataset(writer.dir).rows[-1]
    return int(last["segment"]), np.array(last["tcp_pose_in_base"], dtype=float)


def plan_run(
    family: str, cfg: Any, p0_pose: np.ndarray, seed: int, resume: tuple[int, np.ndarray] | None
) -> Iterator[Segment]:
    """The run's segments; after a stop, the interrupted segment continues from the last sample."""
    if resume is None:
        yield from iter_segments(family, cfg, seed)
        return
    segment_id, pose = resume
    segments = iter_segments(family, cfg, seed, from_id=segment_id)
    first = next(segments)
    rest = dataclasses.replace(first, start=pose_to_offset(p0_pose, pose))
    remaining_m = rest.length_m()
    remaining_rad = abs(float(rest.end[3] - rest.start[3]))
    if remaining_m >= RESUME_MIN_REMAINING_M or remaining_rad >= RESUME_MIN_REMAINING_RAD:
        yield rest
    yield from segments


def _near(pose_a: np.ndarray, pose_b: np.ndarray) -> bool:
    ta, tb = pose_to_matrix(pose_a), pose_to_matrix(pose_b)
    return (
        float(np.linalg.norm(ta[:3, 3] - tb[:3, 3])) <= AT_START_M
        and rotation_angle_between(ta[:3, :3], tb[:3, :3]) <= AT_START_RAD
    )
