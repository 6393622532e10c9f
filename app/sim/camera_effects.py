"""The twin camera's sensor and lens: a C920-like image pipeline applied to each rendered frame.

The render is a perfect pinhole image, its lights tinted as a camera balanced for 5500 K
(``randomize.REFERENCE_K``) sees them. ``CameraEffects`` turns it into what a wrist webcam sends, in
this order:
1. exposure and white balance: one gain per channel, one pass over the frame (``exposure_gain`` times
   the manual ``exposure`` / 156 and sensor ``gain`` 2^(gain / 64) when auto exposure is off). They are
   linear, so they commute with the blurs and the remap below up to clipping, and on uint8 they cost
   least here;
2. lens blur (``defocus_blur_px`` > 0): a Gaussian of sigma proportional to the focus error in dioptres
   between the lens (``focus``, or the autofocus loop) and the scene under the image centre;
3. motion blur from the camera's own motion during the exposure, in the pinhole image (before the lens
   bends it);
4. radial lens distortion, a remap precomputed per image size;
5. sensor noise, fresh every frame: shot noise (std sqrt(gain * level)) and read noise (std noise_std),
   both amplified by the sensor ``gain``;
6. MJPEG compression, as the C920 streams over USB.
An effect whose key is off is skipped: it costs nothing and leaves the image byte-identical.

Auto exposure and grey-world white balance are first-order loops in cell time (time constant
``auto_time_constant_s``), metered on the frame they produce and applied from the next frame on, as a
webcam does. Autofocus (``Autofocus``) settles on the scene's distance when the camera holds still
and hunts, a focus swing that grows with the camera's speed, while it moves. Capture latency and the
exposure window are the caller's (``TwinCamera``): it renders the state at the right instant and hands
``process`` the image motion from ``scene_motion_px`` (and, for the lens blur, the scene's distance).
"""

from __future__ import annotations

import dataclasses
import functools
import math
import threading
from statistics import NormalDist

import cv2
import numpy as np

from app.config.schema import CameraConfig
from app.sim.colour import balance_gains
from app.sim.randomize import REFERENCE_K

GAIN_RANGE = (0.05, 20.0)  # camera.exposure_gain's range: auto exposure stays inside it
MIN_BLUR_PX = 0.5  # a shorter motion leaves the frame as rendered
MAX_BLUR_FRACTION = 0.25  # blur length cap, share of the image width: a teleport is not a motion
BLUR_POINTS = ((0.0, 0.0), (-0.25, 0.0), (0.25, 0.0), (0.0, -0.25), (0.0, 0.25))  # share of (W, H)
FALLBACK_DEPTH_M = 0.3  # rays that miss the table plane: a scene point this far along the ray
_QUANTILES = np.array([NormalDist().inv_cdf((u + 0.5) / 256.0) for u in range(256)])
UNIT_NORMAL_256 = _QUANTILES / _QUANTILES.std()  # 256 equiprobable N(0, 1) levels, unit variance
REFERENCE_EXPOSURE = 156.0  # camera.exposure's default: the twin's render is exposed for it
GAIN_DOUBLING = 64.0  # camera.gain units per doubling of the signal (and of the noise)
FOCUS_DIOPTRE_PER_UNIT = 1.0 / 25.0  # the twin lens at focus f is sharp at 25 / f m (250: 10 cm)
DEFOCUS_REFERENCE_WIDTH_PX = 640.0  # defocus_blur_px is per dioptre at this image width
MIN_DEFOCUS_SIGMA_PX = 0.3  # a narrower blur leaves the frame as rendered
AF_TIME_CONSTANT_S = 0.25  # the autofocus settles on a still scene this fast
AF_HUNT_DIOPTRE = 1.5  # its focus swing while the view moves at AF_MOVING_MPS or faster
AF_HUNT_HZ = 3.0  # the swing's rate: a contrast-detection search stepping through focus
AF_MOVING_MPS = 0.02  # camera speed from which the autofocus hunts fully


def focal_px(height_px: int, fovy_deg: float) -> float:
    """Pinhole focal length in pixels for MuJoCo's vertical field of view."""
    return 0.5 * height_px / math.tan(math.radians(fovy_deg) / 2.0)


# --- exposure and white balance --------------------------------------------------------------------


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


# --- focus -----------------------------------------------------------------------------------------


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


# --- motion blur -----------------------------------------------------------------------------------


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


# --- lens distortion -------------------------------------------------------------------------------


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


# --- noise and compression -------------------------------------------------------------------------


def noise_table(read_std: float, shot_gain: float) -> np.ndarray:
    """65,536-entry uint8 table indexed by level * 256 + u: the noisy output of a pixel at ``level``
    for a uniform random byte ``u``, level + sqrt(read^2 + shot_gain * level) * z_u, rounded, clipped.
    z_u are 256 equiprobable standard-normal levels: a Gaussian to within 1/256 in probability (tails
    end at 2.9 sigma), drawn from one random byte per value, far cheaper than a float normal."""
    levels = np.arange(256, dtype=np.float64)[:, None]
    std = np.sqrt(read_std**2 + shot_gain * levels)
    return np.clip(np.rint(levels + std * UNIT_NORMAL_256[None, :]), 0, 255).astype(np.uint8).ravel()


def add_noise(image: np.ndarray, table: np.ndarray, random_bytes: np.ndarray) -> np.ndarray:
    """``image`` through ``noise_table`` with one fresh random byte per value (``image.size`` bytes)."""
    pair = np.empty((*image.shape, 2), dtype=np.uint8)
    pair[..., 0] = random_bytes.reshape(image.shape)
    pair[..., 1] = image
    return np.take(table, pair.view("<u2")[..., 0])


def jpeg_roundtrip(image: np.ndarray, quality: int) -> np.ndarray:
    """Encode as the C920's MJPEG (4:2:2 chroma where OpenCV offers it) and decode again, RGB."""
    params = [cv2.IMWRITE_JPEG_QUALITY, int(quality)]
    if hasattr(cv2, "IMWRITE_JPEG_SAMPLING_FACTOR"):
        params += [cv2.IMWRITE_JPEG_SAMPLING_FACTOR, cv2.IMWRITE_JPEG_SAMPLING_FACTOR_422]
    ok, data = cv2.imencode(".jpg", cv2.cvtColor(image, cv2.COLOR_RGB2BGR), params)
    if not ok:
        raise RuntimeError("OpenCV could not JPEG-encode a twin frame")
    rgb = hasattr(cv2, "IMREAD_COLOR_RGB")
    decoded = cv2.imdecode(data, cv2.IMREAD_COLOR_RGB if rgb else cv2.IMREAD_COLOR)
    if decoded is None:
        raise RuntimeError("OpenCV could not decode the JPEG it had just encoded")
    return np.asarray(decoded) if rgb else np.asarray(cv2.cvtColor(decoded, cv2.COLOR_BGR2RGB))


# --- the pipeline ----------------------------------------------------------------------------------


class CameraEffects:
    """The pipeline of one camera: settings, auto-loop state and the seeded noise generator.

    Thread-safe: the fast clock, the real-time camera thread and previews may all render through it.
    """

    def __init__(self, cfg: CameraConfig, fovy_deg: float, light_k: float, seed: int) -> None:
        self.cfg = cfg
        self.fovy_deg = float(fovy_deg)
        self.latency_s = float(cfg.sim_latency_s)
        self.exposure_time_s = float(cfg.exposure_time_s)
        self._lock = threading.Lock()
        self._rng = np.random.default_rng(seed)
        self._maps: dict[tuple[int, int], tuple[np.ndarray, np.ndarray]] = {}
        self._light_k = float(light_k)
        self._gain = float(cfg.exposure_gain)
        self._manual = manual_brightness(cfg)
        self._autofocus = Autofocus(cfg.focus * FOCUS_DIOPTRE_PER_UNIT) if cfg.autofocus else None
        self._wb_k = float(cfg.white_balance_k)
        self._wb = locked_wb_gains(self._light_k, self._wb_k)
        self._gains: np.ndarray | None = None  # exposure x white balance; None: all exactly 1
        self._noise: np.ndarray | None = None
        self._last_stamp_s: float | None = None
        self._set_noise(cfg.noise_std)
        self._update_gains()

    @classmethod
    def read_noise_only(cls, noise_std: float, fovy_deg: float, seed: int) -> CameraEffects:
        """A camera with read noise and nothing else (the UR emulator's MJPEG camera)."""
        cfg = dataclasses.replace(CameraConfig(), noise_std=float(noise_std))
        return cls(cfg, fovy_deg, REFERENCE_K, seed)

    @property
    def timed(self) -> bool:
        """Whether frames need the state history (latency or an exposure window)."""
        return self.latency_s > 0 or self.exposure_time_s > 0

    @property
    def exposure_gain(self) -> float:
        return self._gain

    @property
    def needs_view(self) -> bool:
        """Whether ``process`` wants the camera's position and scene distance (the lens blur does)."""
        return self.cfg.defocus_blur_px > 0

    @property
    def lens_dioptre(self) -> float:
        """Where the lens focuses now (dioptres): ``focus``, or where the autofocus has it."""
        if self._autofocus is not None:
            return self._autofocus.lens_dioptre
        return float(self.cfg.focus) * FOCUS_DIOPTRE_PER_UNIT

    @property
    def white_balance_gains(self) -> np.ndarray:
        return self._wb.copy()

    def set_sensor(self, *, exposure_gain: float, white_balance_k: float, noise_std: float) -> None:
        """Locked exposure gain, white balance and read noise (with auto loops on: their start)."""
        with self._lock:
            self._gain = float(np.clip(exposure_gain, *GAIN_RANGE))
            self._wb_k = float(white_balance_k)
            self._wb = locked_wb_gains(self._light_k, self._wb_k)
            self._set_noise(noise_std)
            self._update_gains()

    @property
    def light_temperature_k(self) -> float:
        return self._light_k

    def set_light_temperature(self, kelvin: float) -> None:
        """The scene lights' temperature after a re-draw (see ``locked_wb_gains`` for its part)."""
        with self._lock:
            self._light_k = float(kelvin)
            if not self.cfg.auto_white_balance:
                self._wb = locked_wb_gains(self._light_k, self._wb_k)
                self._update_gains()

    def process(
        self,
        image: np.ndarray,
        stamp_s: float | None = None,
        motion_px: np.ndarray | None = None,
        view: tuple[np.ndarray, float] | None = None,
    ) -> np.ndarray:
        """The camera's frame from a render. ``stamp_s`` (cell time) advances the auto loops (None: a
        preview, the loops hold); ``motion_px`` is the scene's image motion during the exposure;
        ``view`` is the camera's position and the scene's distance (m) at the image centre (lens blur)."""
        cfg = self.cfg
        with self._lock:
            gains = self._gains
        if gains is not None:
            image = apply_gains(image, gains)
        if stamp_s is not None and (cfg.auto_exposure or cfg.auto_white_balance):
            self._meter(image, stamp_s)
        if view is not None and cfg.defocus_blur_px > 0:
            sigma = self._defocus(image.shape[1], stamp_s, view)
            if sigma >= MIN_DEFOCUS_SIGMA_PX:
                image = lens_blur(image, sigma)
        if motion_px is not None:
            length = float(np.hypot(*motion_px))
            if length >= MIN_BLUR_PX:
                cap = MAX_BLUR_FRACTION * image.shape[1]
                image = motion_blur(image, np.asarray(motion_px) * min(1.0, cap / length))
        if cfg.distortion_k1 != 0 or cfg.distortion_k2 != 0:
            image = cv2.remap(image, *self._maps_for(image), cv2.INTER_LINEAR, borderMode=cv2.BORDER_CONSTANT)
        with self._lock:
            table = self._noise
            bytes_ = self._rng.bit_generator.random_raw(-(-image.size // 8)) if table is not None else None
        if table is not None and bytes_ is not None:
            image = add_noise(image, table, bytes_.view(np.uint8)[: image.size])
        if cfg.jpeg_quality > 0:
            image = jpeg_roundtrip(image, cfg.jpeg_quality)
        return image

    # --- internals ----------------------------------------------------------------------------------

    def _defocus(self, width_px: int, stamp_s: float | None, view: tuple[np.ndarray, float]) -> float:
        camera_pos, distance_m = view
        scene = 1.0 / max(float(distance_m), 1e-3)
        with self._lock:
            af = self._autofocus
            lens = (
                self.lens_dioptre if af is None or stamp_s is None else af.update(stamp_s, camera_pos, scene)
            )
        return defocus_sigma_px(self.cfg, lens, scene, width_px)

    def _set_noise(self, read_std: float) -> None:
        # the sensor gain amplifies what the sensor adds: read noise std x g, shot noise variance x g
        g = sensor_gain(self.cfg)
        read_std, shot = float(read_std) * g, float(self.cfg.shot_noise) * g
        self._noise = noise_table(read_std, shot) if read_std > 0 or shot > 0 else None

    def _update_gains(self) -> None:
        gains = self._gain * self._manual * self._wb
        auto = self.cfg.auto_exposure or self.cfg.auto_white_balance
        self._gains = None if not auto and np.all(gains == 1.0) else gains

    def _meter(self, image: np.ndarray, stamp_s: float) -> None:
        means = np.array(cv2.mean(image)[:3])
        with self._lock:
            last = self._last_stamp_s
            if last is not None and stamp_s <= last:
                return  # a frame that lost a race to a newer one: the loops already moved past it
            self._last_stamp_s = stamp_s
            if last is None:
                return
            self._gain, self._wb = adapt(self._gain, self._wb, means, stamp_s - last, self.cfg)
            self._update_gains()

    def _maps_for(self, image: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        size = (image.shape[1], image.shape[0])
        maps = self._maps.get(size)
        if maps is None:
            maps = distortion_maps(size, self.fovy_deg, self.cfg.distortion_k1, self.cfg.distortion_k2)
            self._maps[size] = maps
        return maps


class StateHistory:
    """A ring of (cell time, qpos) pushed every control period: the state a frame shows when the
    camera has latency, and the camera pose at the start of its exposure. Pushing copies one qpos."""

    def __init__(self, nq: int, span_s: float, period_s: float) -> None:
        size = math.ceil(span_s / period_s) + 8
        self._times = np.full(size, -np.inf)
        self._qpos = np.zeros((size, nq))
        self._next = 0
        self._count = 0

    def push(self, time_s: float, qpos: np.ndarray) -> None:
        i = self._next
        self._times[i] = time_s
        self._qpos[i] = qpos
        self._next = (i + 1) % len(self._times)
        self._count = min(self._count + 1, len(self._times))

    def at(self, time_s: float) -> np.ndarray | None:
        """qpos at ``time_s``, linear between the two pushes around it (quaternions are normalised by
        mj_kinematics); clamped to the oldest / newest push; None before the first push."""
        if self._count == 0:
            return None
        n = len(self._times)
        order = (np.arange(self._next - self._count, self._next)) % n  # oldest first
        times = self._times[order]
        k = int(np.searchsorted(times, time_s))
        if k <= 0:
            return self._qpos[order[0]].copy()
        if k >= len(order):
            return self._qpos[order[-1]].copy()
        t0, t1 = times[k - 1], times[k]
        a = 0.0 if t1 <= t0 else (time_s - t0) / (t1 - t0)
        return (1.0 - a) * self._qpos[order[k - 1]] + a * self._qpos[order[k]]
