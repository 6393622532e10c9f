"""The twin lens's geometry: the pinhole focal length and the radial lens distortion (step 4 of the
pipeline, a remap precomputed per image size).
"""

from __future__ import annotations

import math

import cv2
import numpy as np


def focal_px(height_px: int, fovy_deg: float) -> float:
    """Pinhole focal length in pixels for MuJoCo's vertical field of view."""
    return 0.5 * height_px / math.tan(math.radians(fovy_deg) / 2.0)


def distort_points(
    points_px: np.ndarray, size_px: tuple[int, int], fovy_deg: float, k1: float, k2: float
) -> np.ndarray:
    """Where the lens puts pinhole pixels: r' = r (1 + k1 r^2 + k2 r^4), r normalised by the focal
    length (OpenCV's convention, so k1, k2 read like a calibration's), centred on the image centre."""
    w, h = size_px
    f = focal_px(h, fovy_deg)
    centre = np.array([(w - 1) / 2.0, (h - 1) / 2.0])
    xy = (np.asarray(points_px, dtype=float) - centre) / f
    r2 = (xy**2).sum(axis=-1, keepdims=True)
    return centre + f * xy * (1.0 + k1 * r2 + k2 * r2 * r2)


def distortion_maps(
    size_px: tuple[int, int], fovy_deg: float, k1: float, k2: float
) -> tuple[np.ndarray, np.ndarray]:
    """cv2.remap maps (fixed point) for the distorted image: each output pixel samples the pinhole
    render at the undistorted radius (Newton on r (1 + k1 r^2 + k2 r^4) = r'). Past a fold of the
    model (strong barrel at the corners) the radius is held at the fold."""
    w, h = size_px
    f = focal_px(h, fovy_deg)
    cx, cy = (w - 1) / 2.0, (h - 1) / 2.0
    xd, yd = np.meshgrid((np.arange(w) - cx) / f, (np.arange(h) - cy) / f)
    rd = np.hypot(xd, yd)
    r = rd.copy()
    for _ in range(12):
        r2 = r * r
        value = r * (1.0 + k1 * r2 + k2 * r2 * r2) - rd
        slope = 1.0 + 3.0 * k1 * r2 + 5.0 * k2 * r2 * r2
        r = np.where(slope > 0.05, np.maximum(r - value / np.maximum(slope, 0.05), 0.0), r)
    scale = np.divide(r, rd, out=np.ones_like(rd), where=rd > 1e-12)
    # Samples past the render's edge take the edge pixel: clamped here, so the remap can use its
    # constant border (its fast path) with the same result as a replicated border
    map_x = np.clip(cx + f * xd * scale, 0, w - 1).astype(np.float32)
    map_y = np.clip(cy + f * yd * scale, 0, h - 1).astype(np.float32)
    return cv2.convertMaps(map_x, map_y, cv2.CV_16SC2)
