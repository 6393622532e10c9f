"""Output calibration: a gain per translation axis (and an offset on the height), a gain on the yaw,
fitted on the validation split after training and applied where outputs are decoded
(``preprocess.outputs_to_pose``).

Why: a regressor trained to the MSE answers towards the middle of its training range when an image is
ambiguous, and these networks do it systematically. On the held-out sets the true offset was 5-12 %
larger than the cone models' predicted one, and the true yaw 1-13 % larger than the predicted yaw. The
straight-line fit of truth on prediction over frames the network never trained on removes that bias.
Measured on the shipped models' held-out sets (bench/RESULTS.md, "Output calibration"). The fit is
refused per axis where it cannot be trusted: the labels barely vary (a planar set's height, the yaw of
a family without rotation) or there are too few frames. A gain outside ``GAIN_RANGE`` means the model
is broken, not biased, so it is refused too. x, y and the yaw are fitted through zero: zero is P0,
where the servo converges, and a fitted offset moved the grasp point (in closed loop the cube's final
planar error went from 0.64 to 0.99 mm with offsets, 0.66 mm without). The height takes a gain and an
offset: the cone data never comes near zero height (40-130 mm above P0).
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from app.learn.preprocess import Normalisation
from app.learn.rotations import nearest_equivalent, yaw_of_quats, yaw_order

MIN_SAMPLES = 50
MIN_T_STD_M = 0.001  # an axis whose labels spread less than this is left alone (a planar set's z)
MIN_YAW_STD_RAD = math.radians(1.0)
GAIN_RANGE = (0.8, 1.25)
MAX_OFFSET_M = 0.05  # a height offset beyond this means a broken model, as a gain outside the range
THROUGH_ZERO = ("x", "y")  # the servo converges where x, y (and yaw) read zero: P0 itself, kept fixed


@dataclass(frozen=True)
class OutputCalibration:
    t_gain: tuple[float, float, float] = (1.0, 1.0, 1.0)
    t_offset_m: tuple[float, float, float] = (0.0, 0.0, 0.0)
    yaw_gain: float = 1.0
    skipped: dict[str, str] = field(default_factory=dict)  # axis -> why it was left uncalibrated

    def to_dict(self) -> dict[str, Any]:
        return dataclasses.asdict(self)


def calibrated(norm: Normalisation, cal: OutputCalibration) -> Normalisation:
    return dataclasses.replace(norm, t_gain=cal.t_gain, t_offset_m=cal.t_offset_m, yaw_gain=cal.yaw_gain)


def uncalibrated(norm: Normalisation) -> Normalisation:
    return calibrated(norm, OutputCalibration())  # the identity


def fit_output_calibration(
    t_pred_m: np.ndarray, q_pred: np.ndarray, t_true_m: np.ndarray, q_true: np.ndarray, representation: str
) -> OutputCalibration:
    """Fit on uncalibrated predictions of held-back frames (the validation split)."""
    n = len(t_pred_m)
    if n < MIN_SAMPLES:
        why = f"{n} validation frames (< {MIN_SAMPLES})"
        return OutputCalibration(skipped={axis: why for axis in ("x", "y", "z", "yaw")})
    gains, offsets, skipped = [1.0, 1.0, 1.0], [0.0, 0.0, 0.0], {}
    for k, axis in enumerate("xyz"):
        fit = _fit_axis(t_pred_m[:, k], t_true_m[:, k], axis in THROUGH_ZERO, MIN_T_STD_M, 1e3, "mm")
        if isinstance(fit, str):
            skipped[axis] = fit
        else:
            gains[k], offsets[k] = fit
    yaw_gain = 1.0
    if not yaw_order(representation):
        skipped["yaw"] = f"the {representation} head (only the yaw head is calibrated)"
    else:  # through zero: P0's yaw is 0; against the truth's turn nearest the prediction (a symmetry)
        q_near = nearest_equivalent(q_true, q_pred, representation)
        fit = _fit_axis(
            yaw_of_quats(q_pred), yaw_of_quats(q_near), True, MIN_YAW_STD_RAD, math.degrees(1), "deg"
        )
        if isinstance(fit, str):
            skipped["yaw"] = fit
        else:
            yaw_gain = fit[0]
    return OutputCalibration(tuple(gains), tuple(offsets), yaw_gain, skipped)  # type: ignore[arg-type]


def _fit_axis(
    pred: np.ndarray, true: np.ndarray, through_zero: bool, min_std: float, scale: float, unit: str
) -> tuple[float, float] | str:
    """(gain, offset) of truth on prediction for one axis, or why the axis is left alone; the bounds are
    those the store checks on load (:func:`calibration_problem`)."""
    spread = float(np.std(true))
    if spread < min_std:
        return f"labels spread {scale * spread:.2f} {unit} (< {scale * min_std:.0f} {unit})"
    if through_zero:
        gain, offset = float(pred @ true / max(float(pred @ pred), 1e-12)), 0.0
    else:
        gain, offset = (float(v) for v in np.polyfit(pred, true, 1))
    if not GAIN_RANGE[0] <= gain <= GAIN_RANGE[1]:
        return f"fitted gain {gain:.3f} outside {GAIN_RANGE}: the model, not its scale, is off"
    if abs(offset) > MAX_OFFSET_M:
        return f"fitted offset {offset:.4f} m beyond +-{MAX_OFFSET_M} m: the model, not its scale, is off"
    return gain, offset


def calibration_problem(norm: Normalisation) -> str | None:
    """What is wrong with a stored calibration (a hand-edited or corrupted model.json), or None: a
    fitted one never leaves these bounds, and one that did would throw the servo off its target."""
    values = [*norm.t_gain, norm.yaw_gain]
    if not all(math.isfinite(v) and GAIN_RANGE[0] <= v <= GAIN_RANGE[1] for v in values):
        return f"gains t {list(norm.t_gain)}, yaw {norm.yaw_gain} outside {list(GAIN_RANGE)}"
    if not all(math.isfinite(v) and abs(v) <= MAX_OFFSET_M for v in norm.t_offset_m):
        return f"offsets {list(norm.t_offset_m)} m beyond +-{MAX_OFFSET_M} m"
    return None
