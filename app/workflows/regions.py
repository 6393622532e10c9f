"""Collection regions sized from the task, not by hand.

- The coarse families (cone, cone-rot) must cover where the object can be at trial time, seen from
  where the arm starts: the trial condition's placement region (``trials.placement``: ``near`` is a
  +-``object_offset_m`` square; ``view`` is everywhere the object lies fully inside the camera's view from
  the start pose, computed from the profile's camera mount and field of view), moved by the random start
  offset, plus a margin; their start heights reach the trial's start height plus a margin.
- The planar families cover what the coarse stage leaves: its measured planar residual (the p99 of a
  trial log's coarse errors) plus a margin.
- The rotation families turn through the condition's yaw range plus a margin.

``derive_region`` returns the ``[collect.<family>]`` values and a sentence saying why; the workflow puts
them on the profile through ``Profile.with_overrides`` (so the loader's range checks run and the dataset
records them) unless the profile keeps its own (``collect.derive_region = false``).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from app.config.schema import Profile
from app.control.collection import Family, family_config, offset_to_pose
from app.control.grasping.view import object_corners, view_from_tcp
from app.control.p0 import P0
from app.errors import ConfigError

MARGIN_M = 0.01  # beyond the farthest placement
HEIGHT_MARGIN_M = 0.02  # above the trial's start height
YAW_MARGIN_DEG = 5.0
RESIDUAL_MARGIN_M = 0.005
MAX_GRID = 25  # start poses per side of the cone grid (25 x 25 x heights segments at most)
GRID_STEP_M = 0.005  # the view region is sampled on this grid


@dataclass(frozen=True)
class DerivedRegion:
    family: str
    changes: dict[str, Any]  # key of [collect.<family>] -> value
    why: str

    @property
    def section(self) -> str:
        return f"collect.{Family.parse(self.family).field}"


def placement_offsets_m(profile: Profile, p0: P0, object_size_m: np.ndarray) -> np.ndarray:
    """(N, 2) object displacements from its taught place that the condition's placement can draw: the
    corners of the ``near`` square, or the ``view`` region sampled on a grid (the start offset at 0)."""
    t = profile.trials
    if t.placement == "near":
        h = t.object_offset_m
        return np.array([[sx * h, sy * h] for sx in (-1, 1) for sy in (-1, 1)])
    start = offset_to_pose(p0.pose, np.array([0.0, 0.0, t.start_height_m, 0.0]))
    view = view_from_tcp(profile, start)
    lo, hi = view.footprint_box(0.0)
    taught = _taught_object_xy(p0, profile)
    inside = [
        (x, y)
        for x in np.arange(lo[0], hi[0] + GRID_STEP_M, GRID_STEP_M)
        for y in np.arange(lo[1], hi[1] + GRID_STEP_M, GRID_STEP_M)
        if view.sees_all(object_corners(np.array([x, y]), 0.0, object_size_m, t.view_margin_m))
    ]
    if not inside:
        raise ConfigError(
            "no place keeps the object fully inside the camera's view from the trial's start pose: raise "
            "trials.start_height_m or set trials.placement = 'near'"
        )
    return np.array(inside) - taught


def residual_p99_m(trial_log: Path) -> float:
    """The p99 of the coarse stage's planar error (m) in a trial log: what the refinement must cover."""
    from app.control.trials.log import read_trial_records

    errors = [
        s.planar_error_m
        for r in read_trial_records(trial_log)
        for s in r.stages
        if s.name == "coarse" and s.planar_error_m is not None and math.isfinite(s.planar_error_m)
    ]
    if not errors:
        raise ConfigError(
            f"{trial_log} has no coarse-stage errors (a twin trial log records them): run trials on the twin "
            "first, or keep the profile's planar region (collect.derive_region = false)"
        )
    return float(np.percentile(errors, 99))


def derive_region(
    profile: Profile, family: str, p0: P0, object_size_m: np.ndarray, residual_log: Path | None = None
) -> DerivedRegion:
    """The ``[collect.<family>]`` region the trial condition needs (module docstring)."""
    fam = Family.parse(family)
    cfg = family_config(profile.collect, family)
    t = profile.trials
    changes: dict[str, Any] = {}
    if fam.is_cone:
        offsets = placement_offsets_m(profile, p0, object_size_m)
        # the grid is a square along the base axes, as the start offsets are (offset_to_pose): the
        # placements' extent along them, widened by the start offset that moves the arm against them
        reach = float(np.max(np.abs(offsets))) + t.start_offset_m
        half = reach + MARGIN_M
        spacing = cfg.side_m / max(cfg.grid - 1, 1)
        grid = min(MAX_GRID, max(cfg.grid, math.ceil(2 * half / spacing) + 1))
        changes.update(side_m=round(2 * half, 4), grid=grid)
        changes["height_max_m"] = round(max(cfg.height_max_m, t.start_height_m + HEIGHT_MARGIN_M), 4)
        why = (
            f"{family}: the object may stand up to {1e3 * reach:.0f} mm from its taught place along x or "
            f"y, seen from the start pose ({t.placement} placement, start offset "
            f"+-{1e3 * t.start_offset_m:.0f} mm), "
            f"and the trials start {1e3 * t.start_height_m:.0f} mm above P0: start grid {2e3 * half:.0f} mm "
            f"({grid} x {grid}), heights up to {1e3 * changes['height_max_m']:.0f} mm"
        )
    elif residual_log is not None:
        p99 = residual_p99_m(residual_log)
        changes["side_m"] = round(2 * (p99 + RESIDUAL_MARGIN_M), 4)
        why = (
            f"{family}: the coarse stage leaves p99 {1e3 * p99:.1f} mm ({residual_log.name}): square "
            f"{1e3 * changes['side_m']:.0f} mm"
        )
    else:
        side_mm = 1e3 * cfg.side_m
        why = (
            f"{family}: no coarse residual given (--residuals-from LOG): the profile's {side_mm:.0f} mm side"
        )
    if fam.has_yaw:
        yaw = max(cfg.yaw_range_deg, t.yaw_range_deg + YAW_MARGIN_DEG)
        changes["yaw_range_deg"] = round(min(yaw, 90.0), 2)  # the families' limit
        why += f"; yaw +-{changes['yaw_range_deg']:g} deg (trials +-{t.yaw_range_deg:g})"
    return DerivedRegion(family, changes, why)


def _taught_object_xy(p0: P0, profile: Profile) -> np.ndarray:
    taught = p0.extra.get("object_pose_in_base") if isinstance(p0.extra, dict) else None
    if taught is not None:
        return np.asarray(taught, dtype=float)[:2]
    return np.asarray(profile.scene.object_xy_m, dtype=float)
