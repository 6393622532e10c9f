"""``CameraEffects``: one camera's pipeline, its settings, the auto-loop state and the seeded noise
generator, applying the steps of the sibling modules to each rendered frame in order.
"""

from __future__ import annotations

import dataclasses
import threading

import cv2
import numpy as np

from app.config.schema import CameraConfig
from app.sim.camera_effects.focus import (
    FOCUS_DIOPTRE_PER_UNIT,
    MIN_DEFOCUS_SIGMA_PX,
    Autofocus,
    defocus_sigma_px,
    lens_blur,
)
from app.sim.camera_effects.gains import (
    GAIN_RANGE,
    adapt,
    apply_gains,
    locked_wb_gains,
    manual_brightness,
    sensor_gain,
)
from app.sim.camera_effects.jpeg import jpeg_roundtrip
from app.sim.camera_effects.lens import distortion_maps
from app.sim.camera_effects.motion_blur import MAX_BLUR_FRACTION, MIN_BLUR_PX, motion_blur
from app.sim.camera_effects.noise import add_noise, noise_table
from app.sim.randomize import REFERENCE_K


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
