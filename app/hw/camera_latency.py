"""Capture latency from a known arm motion: how long after a scene instant the camera stamps its frame.

The arm sways (``app.doctor.measure_camera_latency``); each frame's image position relative to the first
(phase correlation, ``image_positions``) and the TCP's path from the arm states lie on the same clock.
If the frames run ``L`` late, the frame stamped t shows the TCP where it was at t - L, through a fixed
linear map for a small sway. ``estimate_latency`` tries every candidate lag L, fits that map by least
squares, and keeps the lag whose fit explains the most of the image motion (R^2, the quality figure);
a parabola through the best lag and its neighbours gives the lag between grid steps, well below a
frame period: the TCP path is sampled every control cycle.

This is the cross-correlation of the image motion with the TCP motion, done on positions (the
integrals of the velocities) rather than on frame-to-frame shifts: a shift of a fraction of a pixel
per frame drowns in the pixel steps of an aliased render (the twin's) or in sensor noise, while each
frame's position against one reference carries the whole swing.

Everything here is a pure function of arrays: image positions (px), frame and state timestamps (s), TCP
positions (m). A sway that repeats with period T gives equal fits at L and L + T/2 (the sign of the
map is free): keep the lag window narrower than T/2.
"""

from __future__ import annotations

import itertools
from dataclasses import dataclass

import cv2
import numpy as np

LAG_STEP_S = 0.001
MIN_LAG_S = -0.1  # a latency_s set too large shows as a negative residual lag
MAX_LAG_S = 0.3
MIN_FRAMES = 12


@dataclass(frozen=True)
class LatencyEstimate:
    lag_s: float  # the frames' delay behind the arm states at the best fit
    quality: float  # R^2 of the image motion explained by the TCP motion at that lag (1 = all of it)
    frames: int  # frames used
    px_per_m: float  # image shift per metre of TCP displacement at the best lag
    lags_s: np.ndarray  # the candidate lags tried
    scores: np.ndarray  # R^2 at each


def free_band(tool_mask: tuple[float, ...], height_px: int) -> tuple[int, int]:
    """Rows (y0, y1) of the widest horizontal band clear of the ``tool_mask`` rectangles (x0, y0, x1, y1
    fractions, as ``[train] tool_mask``): parts that move with the camera would pin the shift at zero."""
    edges = {0.0, 1.0}
    rects = [tool_mask[i : i + 4] for i in range(0, len(tool_mask) - 3, 4)]
    for r in rects:
        edges |= {min(max(r[1], 0.0), 1.0), min(max(r[3], 0.0), 1.0)}
    cuts = sorted(edges)
    best = (0.0, 1.0) if not rects else (0.0, 0.0)
    for lo, hi in itertools.pairwise(cuts):
        clear = all(r[3] <= lo or r[1] >= hi for r in rects)
        if clear and hi - lo > best[1] - best[0]:
            best = (lo, hi)
    y0, y1 = round(best[0] * height_px), round(best[1] * height_px)
    if y1 - y0 < max(8, height_px // 5):
        raise ValueError(
            f"the tool mask {list(tool_mask)} leaves no image band of at least a fifth of the height clear "
            "to measure the image motion in: shrink [train] tool_mask to the parts that move with the camera"
        )
    return y0, y1


def image_positions(images: list[np.ndarray], rows: tuple[int, int] | None = None) -> np.ndarray:
    """(N, 2) position (dx, dy) in px of each image's content relative to the first image, by phase
    correlation on grey levels under a Hann window (``rows`` keeps only that band of the image)."""
    if len(images) < 2:
        raise ValueError("image_positions needs at least two images")
    y0, y1 = rows if rows is not None else (0, images[0].shape[0])
    greys = [_grey(image[y0:y1]) for image in images]
    window = cv2.createHanningWindow((greys[0].shape[1], greys[0].shape[0]), cv2.CV_32F)
    return np.asarray([cv2.phaseCorrelate(greys[0], grey, window)[0] for grey in greys], dtype=float)


def _grey(image: np.ndarray) -> np.ndarray:
    grey = image if image.ndim == 2 else cv2.cvtColor(np.ascontiguousarray(image), cv2.COLOR_RGB2GRAY)
    return grey.astype(np.float32)


def sway_axis(positions: np.ndarray) -> np.ndarray:
    """The unit direction along which the TCP positions (M, 3) spread most (the sway's axis)."""
    centred = np.asarray(positions, dtype=float) - np.mean(positions, axis=0)
    return np.linalg.svd(centred, full_matrices=False)[2][0]


def lag_scores(
    frame_times_s: np.ndarray,
    image_px: np.ndarray,
    state_times_s: np.ndarray,
    positions_m: np.ndarray,
    lags_s: np.ndarray,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """R^2 and the fitted px per metre for each candidate lag, over the frames whose lagged times all
    lie inside the states' span; the third value is the mask of frames used."""
    t = np.asarray(frame_times_s, dtype=float)
    st = np.asarray(state_times_s, dtype=float)
    lags = np.asarray(lags_s, dtype=float)
    used = (t - lags.max() >= st[0]) & (t - lags.min() <= st[-1])
    if used.sum() < MIN_FRAMES:
        raise ValueError(
            f"only {int(used.sum())} frames lie inside the arm states' span for every lag (need "
            f"{MIN_FRAMES}): record states from before the first frame to after the last one"
        )
    along = np.asarray(positions_m, dtype=float) @ sway_axis(positions_m)
    tcp = np.interp(t[used][None, :] - lags[:, None], st, along)  # (lags, frames): where the TCP was
    tcp -= tcp.mean(axis=1, keepdims=True)
    image = np.asarray(image_px, dtype=float)[used]
    image = image - image.mean(axis=0)
    total = float((image**2).sum())
    power = np.maximum((tcp**2).sum(axis=1), 1e-30)
    cross = tcp @ image  # (lags, 2): the least-squares map is cross / power
    scores = (cross**2).sum(axis=1) / power / total if total > 0 else np.zeros(len(lags))
    return scores, np.sqrt((cross**2).sum(axis=1)) / power, used


def estimate_latency(
    frame_times_s: np.ndarray,
    image_px: np.ndarray,
    state_times_s: np.ndarray,
    positions_m: np.ndarray,
    min_lag_s: float = MIN_LAG_S,
    max_lag_s: float = MAX_LAG_S,
    step_s: float = LAG_STEP_S,
) -> LatencyEstimate:
    """The lag (s) by which the frames (``frame_times_s`` (N,), ``image_px`` (N, 2) from
    ``image_positions``) trail the TCP path (``state_times_s`` (M,) increasing, ``positions_m`` (M, 3))."""
    if len(image_px) != len(frame_times_s):
        raise ValueError(
            f"{len(image_px)} image positions for {len(frame_times_s)} frames: give one per frame"
        )
    if max_lag_s <= min_lag_s:
        raise ValueError(f"the lag window [{min_lag_s}, {max_lag_s}] s is empty")
    lags = np.arange(min_lag_s, max_lag_s + step_s / 2, step_s)
    scores, px_per_m, used = lag_scores(frame_times_s, image_px, state_times_s, positions_m, lags)
    k = int(np.argmax(scores))
    lag, quality = float(lags[k]), float(scores[k])
    if 0 < k < len(lags) - 1:
        offset, peak = _parabola_peak(scores[k - 1], scores[k], scores[k + 1])
        lag, quality = lag + offset * step_s, min(1.0, peak)
    return LatencyEstimate(float(lag), float(quality), int(used.sum()), float(px_per_m[k]), lags, scores)


def _parabola_peak(left: float, centre: float, right: float) -> tuple[float, float]:
    """The vertex (offset in steps from the centre, value) of the parabola through three samples."""
    curvature = left - 2.0 * centre + right
    if curvature >= 0:
        return 0.0, centre
    offset = 0.5 * (left - right) / curvature
    return offset, centre - 0.25 * (left - right) * offset
