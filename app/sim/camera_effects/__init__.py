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

One module per step (``gains``, ``focus``, ``motion_blur``, ``lens``, ``noise``, ``jpeg``) and the
pipeline over them (``pipeline``); the state history the caller keeps is ``app.sim.state_history``.
Every name is re-exported here.
"""

from app.sim.camera_effects.focus import (
    AF_HUNT_DIOPTRE,
    AF_HUNT_HZ,
    AF_MOVING_MPS,
    AF_TIME_CONSTANT_S,
    DEFOCUS_REFERENCE_WIDTH_PX,
    FOCUS_DIOPTRE_PER_UNIT,
    MIN_DEFOCUS_SIGMA_PX,
    Autofocus,
    defocus_sigma_px,
    lens_blur,
)
from app.sim.camera_effects.gains import (
    GAIN_DOUBLING,
    GAIN_RANGE,
    REFERENCE_EXPOSURE,
    adapt,
    apply_gains,
    locked_wb_gains,
    manual_brightness,
    sensor_gain,
)
from app.sim.camera_effects.jpeg import jpeg_roundtrip
from app.sim.camera_effects.lens import distort_points, distortion_maps, focal_px
from app.sim.camera_effects.motion_blur import (
    BLUR_POINTS,
    FALLBACK_DEPTH_M,
    MAX_BLUR_FRACTION,
    MIN_BLUR_PX,
    motion_blur,
    scene_motion_px,
)
from app.sim.camera_effects.noise import UNIT_NORMAL_256, add_noise, noise_table
from app.sim.camera_effects.pipeline import CameraEffects
from app.sim.state_history import StateHistory

__all__ = [
    "AF_HUNT_DIOPTRE",
    "AF_HUNT_HZ",
    "AF_MOVING_MPS",
    "AF_TIME_CONSTANT_S",
    "BLUR_POINTS",
    "DEFOCUS_REFERENCE_WIDTH_PX",
    "FALLBACK_DEPTH_M",
    "FOCUS_DIOPTRE_PER_UNIT",
    "GAIN_DOUBLING",
    "GAIN_RANGE",
    "MAX_BLUR_FRACTION",
    "MIN_BLUR_PX",
    "MIN_DEFOCUS_SIGMA_PX",
    "REFERENCE_EXPOSURE",
    "UNIT_NORMAL_256",
    "Autofocus",
    "CameraEffects",
    "StateHistory",
    "adapt",
    "add_noise",
    "apply_gains",
    "defocus_sigma_px",
    "distort_points",
    "distortion_maps",
    "focal_px",
    "jpeg_roundtrip",
    "lens_blur",
    "locked_wb_gains",
    "manual_brightness",
    "motion_blur",
    "noise_table",
    "scene_motion_px",
    "sensor_gain",
]
