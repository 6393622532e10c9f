"""Sanity checks every prediction passes before it may move the arm.

- :class:`LabelRange`: the range of the labels a model was trained on (from its metadata, or from the
  datasets the metadata names). A correction outside it, widened by a margin, means the camera sees
  something unlike the training data: the trial stops rather than follow it.
- :class:`ServoBox`: where the visual servo's target may lie, the profile's safety workspace cut down
  to a box around P0 (``controller.box_half_side_m`` in x and y, from ``controller.safety_height_m``
  up to ``controller.box_above_p0_m`` above P0). A target outside stops the trial.
"""

from __future__ import annotations

import logging
import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from app.errors import ConfigError, ModelError

log = logging.getLogger(__name__)

_AXES = ("t_x_m", "t_y_m", "t_z_m")
UNIT_QUAT_TOL = 1e-3


@dataclass(frozen=True)
class LabelRange:
    """Per-axis translation range (tool frame, m) and the largest rotation angle (rad) of the labels."""

    t_min_m: np.ndarray
    t_max_m: np.ndarray
    angle_max_rad: float

    @classmethod
    def from_ranges(cls, ranges: dict[str, Any]) -> LabelRange:
        """From a ``label_ranges`` dict as ``app.dataset`` reports it ({"t_x_m": [min, max], ...})."""
        try:
            t = np.array([[float(v) for v in ranges[k]] for k in _AXES])
            angle = math.radians(float(ranges.get("angle_deg", [0.0, 180.0])[1]))
        except (KeyError, TypeError, ValueError, IndexError) as exc:
            raise ModelError(f"label_ranges {ranges!r} lack t_x_m/t_y_m/t_z_m [min, max]: {exc}") from exc
        return cls(t[:, 0], t[:, 1], angle)

    def union(self, other: LabelRange) -> LabelRange:
        return LabelRange(
            np.minimum(self.t_min_m, other.t_min_m),
            np.maximum(self.t_max_m, other.t_max_m),
            max(self.angle_max_rad, other.angle_max_rad),
        )

    def widened(self, fraction: float, margin_m: float, margin_rad: float) -> LabelRange:
        """Each axis grows by ``max(margin_m, fraction * span)`` on both sides."""
        grow = np.maximum(margin_m, fraction * (self.t_max_m - self.t_min_m))
        angle = min(math.pi, self.angle_max_rad * (1.0 + fraction) + margin_rad)
        return LabelRange(self.t_min_m - grow, self.t_max_m + grow, angle)

    def to_dict(self) -> dict[str, Any]:
        return {
            "t_min_m": self.t_min_m.tolist(),
            "t_max_m": self.t_max_m.tolist(),
            "angle_max_rad": self.angle_max_rad,
        }


def _ranges_in_metadata(metadata: dict[str, Any]) -> dict[str, Any] | None:
    for holder in (metadata, metadata.get("datasets") or {}):
        ranges = holder.get("label_ranges") if isinstance(holder, dict) else None
        if isinstance(ranges, dict) and all(k in ranges for k in _AXES):
            return ranges
    return None


def label_range_of_model(metadata: dict[str, Any], model_dir: str | Path = "") -> LabelRange:
    """The model's label range: recorded in its metadata, else read from the datasets it names.

    Raises ModelError when neither is available (the controller will not run a model it cannot check).
    """
    ranges = _ranges_in_metadata(metadata)
    if ranges is not None:
        return LabelRange.from_ranges(ranges)
    paths = [Path(p) for p in (metadata.get("datasets") or {}).get("paths", [])]
    present = [p for p in paths if p.is_dir()]
    if not paths or len(present) != len(paths):
        missing = ", ".join(str(p) for p in paths if p not in present) or "none recorded"
        raise ModelError(
            f"model {model_dir} records no label range and its datasets are not readable ({missing}): "
            "the controller cannot sanity-check its predictions. Retrain it (the store records the range) "
            "or restore the datasets at the recorded paths"
        )
    from app.dataset import open_dataset
    from app.dataset.check import label_ranges

    combined: LabelRange | None = None
    for path in present:
        this = LabelRange.from_ranges(label_ranges(open_dataset(path).labels))
        combined = this if combined is None else combined.union(this)
    assert combined is not None  # ``present`` is not empty (checked above)
    log.info("label range of %s read from its datasets: %s", model_dir, combined.to_dict())
    return combined


def check_correction(t_xyz_m: np.ndarray, q_wxyz: np.ndarray, limits: LabelRange) -> str | None:
    """None if the correction is usable, else the reason it is not (for the trial's failure)."""
    t = np.asarray(t_xyz_m, dtype=float).reshape(-1)
    q = np.asarray(q_wxyz, dtype=float).reshape(-1)
    if t.shape != (3,) or q.shape != (4,):
        return f"the model returned a malformed correction (t {t.shape}, q {q.shape}); check the model"
    if not (np.all(np.isfinite(t)) and np.all(np.isfinite(q))):
        return (
            f"the model predicted a non-finite correction (t = {t.tolist()}, q = {q.tolist()}); "
            "nothing was sent. Check the camera image and the model"
        )
    if abs(float(np.linalg.norm(q)) - 1.0) > UNIT_QUAT_TOL:
        return f"the model's rotation {q.tolist()} is not a unit quaternion; check the model"
    for axis, name in enumerate("xyz"):
        lo, hi = float(limits.t_min_m[axis]), float(limits.t_max_m[axis])
        if not lo <= t[axis] <= hi:
            return (
                f"predicted correction t_{name} = {t[axis] * 1e3:.1f} mm is outside the model's label range "
                f"[{lo * 1e3:.1f}, {hi * 1e3:.1f}] mm (margin included): the view is unlike the training "
                "data (object outside the trained region, or occluded)"
            )
    angle = 2.0 * math.atan2(float(np.linalg.norm(q[1:])), abs(float(q[0])))
    if angle > limits.angle_max_rad:
        return (
            f"predicted rotation {math.degrees(angle):.1f} deg exceeds the model's label range "
            f"{math.degrees(limits.angle_max_rad):.1f} deg (margin included): the view is unlike the "
            "training data"
        )
    return None


@dataclass(frozen=True)
class ServoBox:
    """An axis-aligned box in the base frame (m) that the servo's targets must stay inside."""

    lo_m: np.ndarray
    hi_m: np.ndarray

    @classmethod
    def around_p0(cls, p0_pose_in_base: np.ndarray, controller_cfg: Any, safety_cfg: Any) -> ServoBox:
        p0 = np.asarray(p0_pose_in_base, dtype=float)[:3]
        half = controller_cfg.box_half_side_m
        lo = np.array([p0[0] - half, p0[1] - half, controller_cfg.safety_height_m])
        hi = np.array([p0[0] + half, p0[1] + half, p0[2] + controller_cfg.box_above_p0_m])
        ws_lo = np.array(safety_cfg.workspace_min_m, dtype=float)
        ws_hi = np.array(safety_cfg.workspace_max_m, dtype=float)
        ws_lo[2] = max(ws_lo[2], safety_cfg.min_tcp_height_m)
        lo, hi = np.maximum(lo, ws_lo), np.minimum(hi, ws_hi)
        if np.any(lo >= hi):
            raise ConfigError(
                f"the servo box around P0 {np.round(p0, 4).tolist()} is empty ({lo.round(4).tolist()} .. "
                f"{hi.round(4).tolist()} m): P0 lies outside the [safety] workspace or below "
                "controller.safety_height_m; teach P0 again or fix the profile"
            )
        return cls(lo, hi)

    def contains(self, position_m: np.ndarray, tol_m: float = 1e-9) -> bool:
        p = np.asarray(position_m, dtype=float)[:3]
        return bool(np.all(p >= self.lo_m - tol_m) and np.all(p <= self.hi_m + tol_m))

    def why_outside(self, position_m: np.ndarray) -> str | None:
        p = np.asarray(position_m, dtype=float)[:3]
        if not np.all(np.isfinite(p)):
            return f"the servo target {p.tolist()} is not finite"
        for axis, name in enumerate("xyz"):
            if not self.lo_m[axis] - 1e-9 <= p[axis] <= self.hi_m[axis] + 1e-9:
                return (
                    f"the servo target {name} = {p[axis]:.4f} m is outside the safety box "
                    f"[{self.lo_m[axis]:.4f}, {self.hi_m[axis]:.4f}] m around P0 (controller."
                    "box_half_side_m, safety_height_m, box_above_p0_m): the prediction points away from the "
                    "trained region"
                )
        return None

    def to_dict(self) -> dict[str, Any]:
        return {"lo_m": self.lo_m.tolist(), "hi_m": self.hi_m.tolist()}
