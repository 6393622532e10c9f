"""Temporal fusion of the pose predictions (Johns 2021's filtering with a constant prior).

The object does not move while the arm approaches it, so the target pose (P0 in the base frame) is a
constant. Each prediction, composed with the TCP pose at the frame's instant, is one noisy measurement
of it. A Kalman filter with zero process noise on that constant keeps, per axis, the precision-weighted
mean of every measurement so far; its measurement noise is the model's own validation error.

The filtered state is the target's position (base frame, m) and its yaw about the tool axis relative to
a reference orientation (the first measurement's), so the tool's tilt never enters the average. With
fusion off, :class:`TargetEstimator` passes the latest measurement through unchanged: one code path for
both arms of the benchmark.
"""

from __future__ import annotations

import logging
import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from app.geometry import matrix_to_pose, pose_to_matrix, rot_z, yaw_of

log = logging.getLogger(__name__)

# Mean of the Euclidean norm of a 3-D isotropic Gaussian error is 2*sqrt(2/pi)*sigma; of one axis'
# absolute error sqrt(2/pi)*sigma. They turn the model's mean validation errors into per-axis sigmas.
_MEAN_NORM_3D = 2.0 * math.sqrt(2.0 / math.pi)
_MEAN_ABS_1D = math.sqrt(2.0 / math.pi)
DEFAULT_SIGMA_M = 0.005  # a model without recorded validation error: 5 mm per axis
DEFAULT_SIGMA_RAD = 0.05
MIN_SIGMA_M = 1e-4  # a perfect validation score must not make one measurement final
MIN_SIGMA_RAD = 1e-3


@dataclass(frozen=True)
class MeasurementNoise:
    """Per-axis standard deviations of one prediction's target measurement."""

    sigma_m: float  # x, y and z alike (the label error is isotropic to first order)
    sigma_rad: float  # yaw
    # the turn after which the model's yaw repeats: 2 pi, or the object's symmetry for a yaw/k head (a
    # cube's +44 and -46 deg are one measurement, and must not average to -1)
    yaw_period_rad: float = 2.0 * math.pi

    @classmethod
    def from_metadata(
        cls, metadata: dict[str, Any], yaw_period_rad: float = 2.0 * math.pi
    ) -> MeasurementNoise:
        """From the model's recorded validation errors (``eval.validation``), defaults when absent."""
        validation = (metadata.get("eval") or {}).get("validation") or {}
        t_mean = _mean_of(validation.get("translation_error_m"))
        r_mean = _mean_of(validation.get("rotation_error_rad"))
        if t_mean is None or r_mean is None:
            log.warning(
                "model %s has no validation error in its metadata: fusion assumes %.1f mm / %.3f rad",
                metadata.get("family", "?"), DEFAULT_SIGMA_M * 1e3, DEFAULT_SIGMA_RAD,
            )  # fmt: skip
        sigma_m = DEFAULT_SIGMA_M if t_mean is None else t_mean / _MEAN_NORM_3D
        sigma_rad = DEFAULT_SIGMA_RAD if r_mean is None else r_mean / _MEAN_ABS_1D
        return cls(max(sigma_m, MIN_SIGMA_M), max(sigma_rad, MIN_SIGMA_RAD), float(yaw_period_rad))


def _mean_of(summary: Any) -> float | None:
    if isinstance(summary, dict) and isinstance(summary.get("mean"), int | float):
        value = float(summary["mean"])
        return value if math.isfinite(value) and value >= 0 else None
    return None


def _wrap(angle: float, period: float = 2.0 * math.pi) -> float:
    """``angle`` into [-period / 2, period / 2)."""
    return float((angle + period / 2) % period - period / 2)


class ConstantTargetFilter:
    """Kalman filter, zero process noise, on [x, y, z, yaw] of a constant target (base frame)."""

    def __init__(self, noise: MeasurementNoise) -> None:
        self.noise = noise
        self._r = np.array([noise.sigma_m**2] * 3 + [noise.sigma_rad**2])
        self.reset()

    def reset(self) -> None:
        self.count = 0
        self._mean = np.zeros(4)
        self._var = np.full(4, np.inf)  # no prior: the first measurement is taken as it is
        self._reference_rot: np.ndarray | None = None

    @property
    def std(self) -> np.ndarray:
        """Posterior standard deviations [x, y, z (m), yaw (rad)]."""
        return np.sqrt(self._var)

    def update(self, target_pose_in_base: np.ndarray) -> np.ndarray:
        """Fold in one measured target pose; returns the fused target pose (UR pose)."""
        t = pose_to_matrix(np.asarray(target_pose_in_base, dtype=float))
        if self._reference_rot is None:
            self._reference_rot = t[:3, :3].copy()
        yaw = yaw_of(self._reference_rot.T @ t[:3, :3])
        z = np.concatenate([t[:3, 3], [yaw]])
        if self.count == 0:
            self._mean, self._var = z, self._r.copy()
        else:
            innovation = z - self._mean
            innovation[3] = _wrap(innovation[3], self.noise.yaw_period_rad)  # on a circle (of a symmetry)
            gain = self._var / (self._var + self._r)
            self._mean = self._mean + gain * innovation
            self._mean[3] = _wrap(self._mean[3])  # the estimate keeps the turn of the first branch
            self._var = (1.0 - gain) * self._var
        self.count += 1
        return self.estimate()

    def estimate(self) -> np.ndarray:
        if self._reference_rot is None:
            raise ValueError("the filter has no measurement yet")
        out = np.eye(4)
        out[:3, :3] = self._reference_rot @ rot_z(float(self._mean[3]))
        out[:3, 3] = self._mean[:3]
        return matrix_to_pose(out)


class TargetEstimator:
    """The target the servo follows: fused (``fusion=True``) or the latest measurement."""

    def __init__(self, fusion: bool, noise: MeasurementNoise) -> None:
        self.fusion = bool(fusion)
        self._filter = ConstantTargetFilter(noise)
        self._latest: np.ndarray | None = None

    @property
    def count(self) -> int:
        return self._filter.count

    def reset(self) -> None:
        self._filter.reset()
        self._latest = None

    def update(self, measured_target_in_base: np.ndarray) -> np.ndarray:
        measured = np.asarray(measured_target_in_base, dtype=float).copy()
        fused = self._filter.update(measured)
        self._latest = measured
        return fused if self.fusion else measured

    def std(self) -> np.ndarray:
        return self._filter.std
