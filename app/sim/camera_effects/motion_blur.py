"""Motion blur (step 3 of the pipeline): the scene's image motion during the exposure, from the camera's
own motion over the table plane, and the line blur along it.
"""

from __future__ import annotations

import functools
import math

import cv2
import numpy as np

from app.sim.camera_effects.lens import focal_px

MIN_BLUR_PX = 0.5  # a shorter motion leaves the frame as rendered
MAX_BLUR_FRACTION = 0.25  # blur length cap, share of the image width: a teleport is not a motion
BLUR_POINTS = ((0.0, 0.0), (-0.25, 0.0), (0.25, 0.0), (0.0, -0.25), (0.0, 0.25))  # share of (W, H)
FALLBACK_DEPTH_M = 0.3  # rays that miss the table plane: a scene point this far along the ray


def scene_motion_px(
    start: tuple[np.ndarray, np.ndarray],
    end: tuple[np.ndarray, np.ndarray],
    size_px: tuple[int, int],
    fovy_deg: float,
    plane_z_m: float,
) -> np.ndarray:
    """Mean image displacement (end minus start, px) of the scene during the exposure.

    ``start``/``end`` are the camera (position, 3x3 world-from-camera matrix; MuJoCo cameras look along
    -z with y up). The scene is approximated by the table plane z = ``plane_z_m``: the points seen at
    five image points at the end are projected into the start camera. Their mean motion is one blur
    vector for the whole frame: translation (scaled by the table's depth) and pan/tilt are kept, roll
    about the optical axis and depth differences (the object stands above the table) are left out.
    """
    f = focal_px(size_px[1], fovy_deg)
    cx, cy = (size_px[0] - 1) / 2.0, (size_px[1] - 1) / 2.0
    pos0, mat0 = np.asarray(start[0], float), np.asarray(start[1], float).reshape(3, 3)
    pos1, mat1 = np.asarray(end[0], float), np.asarray(end[1], float).reshape(3, 3)
    pix1, rays_cam = _blur_rays(size_px[0], size_px[1], f)
    rays = rays_cam @ mat1.T
    depth = np.full(len(rays), FALLBACK_DEPTH_M)
    down = rays[:, 2] < -1e-6
    hit = (plane_z_m - pos1[2]) / np.where(down, rays[:, 2], -1.0)
    use = down & (hit > 0) & (hit < 10.0)
    depth[use] = hit[use]
    points = pos1 + rays * depth[:, None]
    local = (points - pos0) @ mat0  # into the start camera's frame
    ahead = local[:, 2] < -1e-6
    if not np.any(ahead):
        return np.zeros(2)
    z = -local[ahead, 2]
    pix0 = np.stack([cx + f * local[ahead, 0] / z, cy - f * local[ahead, 1] / z], axis=1)
    return (pix1[ahead] - pix0).mean(axis=0)


@functools.lru_cache(maxsize=8)
def _blur_rays(w: int, h: int, f: float) -> tuple[np.ndarray, np.ndarray]:
    """The BLUR_POINTS pixels and their rays in the camera frame (depth 1 along the optical axis)."""
    cx, cy = (w - 1) / 2.0, (h - 1) / 2.0
    pix = np.array([(cx + fx * w, cy + fy * h) for fx, fy in BLUR_POINTS])
    rays = np.stack([(pix[:, 0] - cx) / f, -(pix[:, 1] - cy) / f, -np.ones(len(pix))], axis=1)
    pix.setflags(write=False)  # shared by every call through the cache
    rays.setflags(write=False)
    return pix, rays


def motion_blur(image: np.ndarray, motion_px: np.ndarray) -> np.ndarray:
    """Average of the frame over a linear motion of ``motion_px`` (dx, dy) during the exposure.

    A scene point at p at the end of the exposure was at p - motion at its start, so the output is the
    mean of the image shifted by s * motion, s in [0, 1] (a one-sided line kernel, one tap per pixel of
    length). Cost independent of the length: the image is sheared by whole pixels per column (rows
    for steep motions) so the line becomes an image row, box-filtered along it, and sheared back.
    """
    h, w = image.shape[:2]
    motion = np.asarray(motion_px, dtype=float)
    major = 0 if abs(motion[0]) >= abs(motion[1]) else 1  # the line runs along rows (0) or columns (1)
    along, across = motion[major], motion[1 - major]
    taps = round(abs(along)) + 1
    slope = across / along
    length = (w, h)[major] - 1  # the shear moves the far end of a row (column) by slope * length
    lo = math.floor(min(0.0, slope * length)) - 1
    grown = math.ceil(abs(slope) * length) + 3
    shear, unshear = np.zeros((2, 3)), np.zeros((2, 3))
    shear[:, :2] = unshear[:, :2] = np.eye(2)
    shear[1 - major, major], shear[1 - major, 2] = slope, lo  # across += slope * along + lo
    unshear[1 - major, major], unshear[1 - major, 2] = -slope, -lo
    sheared_size = (w, h + grown) if major == 0 else (w + grown, h)
    box = (taps, 1) if major == 0 else (1, taps)
    anchor = [0, 0]
    anchor[major] = 0 if along > 0 else taps - 1
    nearest, keep = cv2.INTER_NEAREST | cv2.WARP_INVERSE_MAP, cv2.BORDER_REPLICATE
    sheared = cv2.warpAffine(image, shear, sheared_size, flags=nearest, borderMode=keep)
    blurred = cv2.boxFilter(sheared, -1, box, anchor=tuple(anchor), borderType=keep)
    return cv2.warpAffine(blurred, unshear, (w, h), flags=nearest, borderMode=keep)
