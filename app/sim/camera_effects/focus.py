"""Focus (step 2 of the pipeline): the lens blur of a focus error in dioptres, and the twin's
contrast-detection autofocus that settles when still and hunts while the camera moves.
"""

from __future__ import annotations

import math

import cv2
import numpy as np

from app.config.schema import CameraConfig

FOCUS_DIOPTRE_PER_UNIT = 1.0 / 25.0  # the twin lens at focus f is sharp at 25 / f m (250: 10 cm)
DEFOCUS_REFERENCE_WIDTH_PX = 640.0  # defocus_blur_px is per dioptre at this image width
MIN_DEFOCUS_SIGMA_PX = 0.3  # a narrower blur leaves the frame as rendered
AF_TIME_CONSTANT_S = 0.25  # the autofocus settles on a still scene this fast
AF_HUNT_DIOPTRE = 1.5  # its focus swing while the view moves at AF_MOVING_MPS or faster
AF_HUNT_HZ = 3.0  # the swing's rate: a contrast-detection search stepping through focus
AF_MOVING_MPS = 0.02  # camera speed from which the autofocus hunts fully


def defocus_sigma_px(cfg: CameraConfig, lens_dioptre: float, scene_dioptre: float, width_px: int) -> float:
    """The lens blur's sigma (px at ``width_px``) for a focus error between lens and scene."""
    scale = width_px / DEFOCUS_REFERENCE_WIDTH_PX
    return float(cfg.defocus_blur_px) * abs(lens_dioptre - scene_dioptre) * scale


def lens_blur(image: np.ndarray, sigma_px: float) -> np.ndarray:
    """A defocused lens: a Gaussian of ``sigma_px`` (one separable pass)."""
    return cv2.GaussianBlur(image, (0, 0), sigmaX=sigma_px, borderType=cv2.BORDER_REPLICATE)


class Autofocus:
    """The twin's contrast-detection autofocus, in dioptres on the cell clock.

    Still, the lens settles on the scene (first order, ``AF_TIME_CONSTANT_S``). Moving, the view's
    contrast keeps changing, so the search swings through focus: a sine of ``AF_HUNT_HZ`` whose swing
    grows with the camera's speed (full at ``AF_MOVING_MPS``) and fades with the same time constant
    once it stops. Not thread-safe: ``CameraEffects`` holds its lock around it."""

    def __init__(self, start_dioptre: float) -> None:
        self.lens_dioptre = float(start_dioptre)
        self._track = float(start_dioptre)
        self._swing = 0.0
        self._last: tuple[float, np.ndarray] | None = None  # (stamp, camera position)

    def update(self, stamp_s: float, camera_pos: np.ndarray, scene_dioptre: float) -> float:
        """The lens's dioptre for the frame stamped ``stamp_s``; an older stamp changes nothing."""
        pos = np.asarray(camera_pos, dtype=float)
        if self._last is None:
            self._track = scene_dioptre
        elif stamp_s > self._last[0]:
            dt = stamp_s - self._last[0]
            alpha = 1.0 - math.exp(-dt / AF_TIME_CONSTANT_S)
            speed = float(np.linalg.norm(pos - self._last[1])) / dt
            self._track += alpha * (scene_dioptre - self._track)
            self._swing += alpha * (AF_HUNT_DIOPTRE * min(1.0, speed / AF_MOVING_MPS) - self._swing)
        else:
            return self.lens_dioptre
        self._last = (stamp_s, pos)
        self.lens_dioptre = self._track + self._swing * math.sin(2.0 * math.pi * AF_HUNT_HZ * stamp_s)
        return self.lens_dioptre
