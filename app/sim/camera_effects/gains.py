"""Exposure and white balance (step 1 of the pipeline): one gain per channel, and the auto exposure and
grey-world white balance loops that move them.
"""

from __future__ import annotations

import math

import cv2
import numpy as np

from app.config.schema import CameraConfig
from app.sim.colour import balance_gains
from app.sim.randomize import REFERENCE_K

GAIN_RANGE = (0.05, 20.0)  # camera.exposure_gain's range: auto exposure stays inside it
REFERENCE_EXPOSURE = 156.0  # camera.exposure's default: the twin's render is exposed for it
GAIN_DOUBLING = 64.0  # camera.gain units per doubling of the signal (and of the noise)


def apply_gains(image: np.ndarray, gains_rgb: np.ndarray) -> np.ndarray:
    """``image`` times a gain per channel, rounded and saturated (cv2.transform with a diagonal
    matrix: a quarter of the cost of a look-up table at 640x480)."""
    return cv2.transform(image, np.diag(np.asarray(gains_rgb, dtype=np.float64)))


def adapt(
    gain: float, wb: np.ndarray, means_rgb: np.ndarray, dt_s: float, cfg: CameraConfig
) -> tuple[float, np.ndarray]:
    """One step of the auto loops from the produced frame's channel means: log-gain moves toward the
    gain that puts the mean at ``ae_target``, the WB gains toward equal channel means (grey world)."""
    alpha = 1.0 - math.exp(-max(0.0, dt_s) / cfg.auto_time_constant_s)
    means = np.maximum(np.asarray(means_rgb, dtype=float), 0.5)  # a black frame: no log(0)
    if cfg.auto_exposure:
        step = alpha * math.log(cfg.ae_target / float(means.mean()))
        gain = float(np.clip(gain * math.exp(step), *GAIN_RANGE))
    if cfg.auto_white_balance:
        target = wb / means
        target = target / target.mean()
        wb = np.exp((1.0 - alpha) * np.log(wb) + alpha * np.log(target))
        wb = wb / wb.mean()
    return gain, wb


def locked_wb_gains(light_k: float, balance_k: float) -> np.ndarray:
    """The camera's own white-balance gains on the render (mean 1).

    The render already shows each light tinted as a camera balanced for ``REFERENCE_K`` sees it
    (``randomize.light_rgb``), so the camera multiplies by the rest of the cast
    ``balance_gains(light_k, balance_k)``: the light's temperature cancels, and a balance at the
    reference (5500 K) gives gains of exactly 1 under any light.
    """
    ratio = balance_gains(light_k, balance_k) / balance_gains(light_k, REFERENCE_K)
    return ratio / ratio.mean()


def sensor_gain(cfg: CameraConfig) -> float:
    """The analog gain ``camera.gain`` sets: x2 per ``GAIN_DOUBLING`` units (signal and noise alike)."""
    return 2.0 ** (float(cfg.gain) / GAIN_DOUBLING)


def manual_brightness(cfg: CameraConfig) -> float:
    """The image gain of the manual exposure and sensor gain relative to the defaults (1 at them); with
    auto exposure on the loop picks the brightness and these hold no sway."""
    if cfg.auto_exposure:
        return 1.0
    return float(cfg.exposure) / REFERENCE_EXPOSURE * sensor_gain(cfg)
