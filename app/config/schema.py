"""The profile schema: one frozen dataclass per section, units in the field names.

A field's metadata carries its allowed range or choices (see ``fields.py``); the loader enforces them.
Later capabilities add their own sections here (collection, training, controller, trials).
"""

from __future__ import annotations

import dataclasses
import typing
from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any

from app.config.fields import choice, flag, num, rects, section, span, text, vec


@dataclass(frozen=True)
class ArmConfig:
    host: str = text("127.0.0.2", "robot IP (real cell only)")
    connect_timeout_s: float = num(3.0, 0.1, 60.0)
    home_joints_rad: tuple[float, ...] = vec(
        (-0.0747, -1.6899, 1.7151, -1.596, -1.5708, -0.0747), -6.3, 6.3, "TCP 25 cm above the object"
    )
    tcp_offset_m: tuple[float, ...] = vec(
        (0.0, 0.0, 0.2), -0.5, 0.5, "flange -> fingertip centre, flange frame"
    )
    servo_lookahead_s: float = num(0.1, 0.03, 0.2, "servoL lookahead_time (real cell)")
    servo_gain: float = num(300.0, 100.0, 2000.0, "servoL gain (real cell)")
    joint_speed_limit_radps: float = num(3.14, 0.01, 3.14)
    servo_process: bool = flag(
        False, "real cell: run the 500 Hz servo loop in its own process (app/control/rt), apart from vision"
    )
    servo_heartbeat_timeout_s: float = num(
        0.5, 0.01, 5.0, "servo process: no setpoint for this long while the arm moves -> brake to rest"
    )


@dataclass(frozen=True)
class GripperConfig:
    host: str = text("127.0.0.1", "Compute Box IP (real cell only)")
    port: int = num(502, 1, 65535)
    unit_id: int = num(65, 0, 247)
    timeout_s: float = num(3.0, 0.1, 30.0, "longest a grip may take before it is an error")
    max_width_mm: float = num(160.0, 1.0, 160.0)
    max_force_n: float = num(120.0, 1.0, 120.0)
    grip_force_n: float = num(40.0, 1.0, 120.0)
    open_width_mm: float = num(100.0, 0.0, 160.0, "opening before a grasp (when open_margin_mm is 0)")
    open_margin_mm: float = num(
        0.0,
        0.0,
        100.0,
        "> 0: open to the object's width + this instead (trials.object_width_mm, or the twin's)",
    )
    stroke_time_s: float = num(1.4, 0.1, 10.0, "full 160 mm stroke time (twin)")


@dataclass(frozen=True)
class CameraConfig:
    source: str = choice("twin", ("twin", "usb", "file", "url"))
    device: str = text(
        "0", "usb: index or /dev/v4l/by-id path; file: a video file or image folder; url: an MJPEG http URL"
    )
    width_px: int = num(640, 16, 4096)
    height_px: int = num(480, 16, 4096)
    fps: float = num(30.0, 1.0, 240.0)
    hfov_deg: float = num(55.8, 10.0, 150.0, "horizontal field of view (twin; C920 at 640x480)")
    mount_offset_m: tuple[float, ...] = vec((0.0, -0.08, 0.06), -0.5, 0.5, "camera in the flange frame")
    mount_tilt_deg: float = num(15.0, -90.0, 90.0, "tilt of the optical axis toward the tool axis")
    max_frame_age_s: float = num(0.2, 0.005, 5.0, "older frames are stale and pause visual control")
    noise_std: float = num(0.0, 0.0, 50.0, "twin: read noise, std on the 0-255 scale, fresh every frame")
    # The camera's controls: the real camera gets them through OpenCV when it opens (V4L2 units, read
    # back and logged when one does not take; `doctor` shows both) and the twin honours them. The
    # defaults lock everything, so images keep one look between collection and trials: a wrist camera's
    # working distance hardly changes, and autofocus and auto exposure would hunt as the arm moves.
    autofocus: bool = flag(False, "autofocus; off holds the lens at focus (twin: hunts while moving)")
    focus: float = num(75.0, 0.0, 255.0, "manual focus, V4L2 focus_absolute (C920: 0 far .. 250 near)")
    auto_exposure: bool = flag(
        False,
        "auto exposure (V4L2 aperture priority); off locks it at exposure; twin: drives the image mean to "
        "ae_target",
    )
    exposure: float = num(
        156.0,
        1.0,
        10000.0,
        "manual exposure, V4L2 exposure_absolute in 100 us (C920: 3-2047; 156 = 15.6 ms, short enough for "
        "little motion blur); twin: brightness x exposure / 156",
    )
    gain: float = num(0.0, 0.0, 255.0, "sensor gain, V4L2 units (C920: 0-255); twin: x 2^(gain/64)")
    auto_white_balance: bool = flag(False, "auto white balance (twin: grey world); off locks white_balance_k")
    white_balance_k: float = num(5500.0, 2000.0, 12000.0, "locked white balance (K; C920: 2000-6500)")
    latency_s: float = num(
        0.0,
        0.0,
        0.5,
        "the delay from exposure to a frame's timestamp, subtracted from every frame's timestamp (`doctor "
        "--camera-latency` measures it)",
    )
    # The twin's C920-like sensor and lens (twin only). 0 / off leaves each effect out.
    shot_noise: float = num(0.0, 0.0, 4.0, "twin: shot noise gain: std = sqrt(gain * level), 0-255 scale")
    exposure_gain: float = num(1.0, 0.05, 20.0, "twin: locked exposure as an image gain; auto: its start")
    ae_target: float = num(110.0, 10.0, 245.0, "twin: the mean grey level auto exposure aims at")
    auto_time_constant_s: float = num(0.5, 0.01, 10.0, "twin: how fast auto exposure / white balance adapt")
    defocus_blur_px: float = num(
        0.0,
        0.0,
        20.0,
        "twin: lens blur sigma (px at 640 px wide) per dioptre of focus error (focus f is sharp at 25/f m); "
        "0 = a pinhole, sharp at any focus",
    )
    distortion_k1: float = num(0.0, -0.5, 0.5, "twin: radial lens distortion r' = r (1 + k1 r^2 + k2 r^4)")
    distortion_k2: float = num(0.0, -0.5, 0.5, "twin: radial distortion, 4th order")
    exposure_time_s: float = num(0.0, 0.0, 0.1, "twin: motion blur window (not exposure's)")
    jpeg_quality: int = num(0, 0, 100, "twin: MJPEG compression quality (0 = uncompressed)")
    sim_latency_s: float = num(
        0.0, 0.0, 0.5, "twin: a frame shows the world this long before its capture (latency_s takes it off)"
    )


@dataclass(frozen=True)
class MotionConfig:
    period_s: float = num(0.002, 0.001, 0.02, "controller cycle (500 Hz on UR e-Series)")
    max_speed_mps: float = num(0.25, 0.001, 1.0)
    max_accel_mps2: float = num(1.2, 0.01, 10.0)
    max_jerk_mps3: float = num(10.0, 0.1, 1000.0)
    max_rot_speed_radps: float = num(0.8, 0.01, 3.14)
    max_rot_accel_radps2: float = num(4.0, 0.01, 40.0)
    max_rot_jerk_radps3: float = num(40.0, 0.1, 4000.0)
    arrive_tolerance_m: float = num(1e-4, 1e-6, 0.01)


@dataclass(frozen=True)
class SafetyConfig:
    workspace_min_m: tuple[float, ...] = vec((-0.8, -0.8, 0.0), -2.0, 2.0, "TCP box in the base frame")
    workspace_max_m: tuple[float, ...] = vec((0.8, 0.8, 0.9), -2.0, 2.0)
    min_tcp_height_m: float = num(0.01, -1.0, 2.0, "height floor for the TCP, base frame")
    max_step_m: float = num(0.003, 1e-5, 0.05, "largest TCP translation per cycle")
    max_step_rad: float = num(0.01, 1e-5, 0.5, "largest TCP rotation per cycle")
    on_violation: str = choice("refuse", ("refuse", "clamp"), "what to do with a command outside")


@dataclass(frozen=True)
class SceneConfig:
    """The twin's scene; the same twin can run randomised scenes from these."""

    object: str = choice("cube", ("cube", "cylinder", "prism", "bottle"))
    object_xy_m: tuple[float, ...] = vec((-0.45, -0.1), -1.0, 1.0, "object centre on the table, base frame")
    object_yaw_deg: float = num(0.0, -180.0, 180.0)
    light_pos_m: tuple[float, ...] = vec((0.3, -0.4, 1.5), -5.0, 5.0)
    light_intensity: float = num(0.8, 0.0, 2.0)
    table_rgb: tuple[float, ...] = vec((0.1, 0.25, 0.75), 0.0, 1.0, "blue background, as in the paper")
    seed: int = num(0, 0, 2**31 - 1, "texture speckle, table grain and clutter placement")
    # The look of a real cell (twin): shadows, a textured table, clutter, materials, more lights.
    shadows: bool = flag(False, "lights cast shadows (arm and fingers shade the table and the object)")
    shadow_size_px: int = num(512, 64, 4096, "shadow map side: 512 = 1.6 mm texels, 2 ms at 64 px (RESULTS)")
    table_texture: str = choice(
        "plain", ("plain", "wood", "fabric", "laminate"), "the table's surface (procedural, seeded)"
    )
    clutter_count: int = num(0, 0, 8, "other objects on the table, outside the grasp zone")
    clutter_clearance_m: float = num(0.12, 0.04, 0.6, "clutter stays this far from the object's place")
    object_rgb: tuple[float, ...] = vec(
        (-1.0, -1.0, -1.0), -1.0, 1.0, "the object's body colour; -1 keeps the object's own"
    )
    object_label: bool = flag(False, "a printed label on the object's side")
    specular: float = num(0.1, 0.0, 1.0, "specular reflection of the table and objects")
    light_count: int = num(1, 1, 3, "lights: the key light plus fill lights around it")
    light_temperature_k: float = num(5500.0, 2000.0, 12000.0, "the lights' colour temperature")


@dataclass(frozen=True)
class SimConfig:
    clock: str = choice("fast", ("fast", "realtime"), "fast: as fast as the CPU; realtime: wall clock")
    physics_timestep_s: float = num(0.002, 0.0002, 0.01)


@dataclass(frozen=True)
class TrainConfig:
    """[train]: the pose-correction network's training run (app/learn)."""

    epochs: int = num(200, 1, 100000, "upper bound; early stopping usually ends the run first")
    batch_size: int = num(64, 1, 4096)
    lr: float = num(1e-4, 1e-7, 1.0, "Adam learning rate")
    lr_decay_factor: float = num(0.5, 0.01, 1.0, "lr multiplier on a validation plateau")
    lr_patience_epochs: int = num(5, 1, 10000, "epochs without improvement before the lr is cut")
    early_stop_patience_epochs: int = num(15, 1, 100000, "epochs without improvement before stopping")
    min_delta: float = num(0.001, 0.0, 0.5, "relative val-loss improvement that counts (0.001 = 0.1 %)")
    input_size_px: int = num(64, 16, 512, "network input side, a multiple of 16 (64 or 128)")
    arch: str = text("paper+rot6d", "'paper' (the baseline) or 'paper+opt+...': coordconv, bn, rot6d, yaw")
    dropout: float = num(0.1, 0.0, 0.9, "dropout after each hidden fully connected layer")
    fc_widths: tuple[int, ...] = vec(
        (512, 256, 128), 8, 4096, "the three hidden fully connected layers' widths (the paper's 4 FC layers)"
    )
    rotation_loss_weight: float = num(0.01, 0.0, 100.0, "loss = MSE(t, m) + weight * MSE(rotation)")
    ema_decay: float = num(
        0.0,
        0.0,
        0.9999,
        "score and save a moving average of the weights with this decay per step (0.999 = about the"
        " last 1,000 steps); 0 = off, the paper's recipe",
    )
    calibrate_outputs: bool = field(
        default=True,
        metadata={
            "doc": "after training, fit a gain per translation axis (with an offset on the height) and on "
            "the yaw on the validation split, applied on output (app/learn/calibration.py); false = the "
            "paper's raw outputs"
        },
    )
    augment_colour: float = num(0.0, 0.0, 0.5, "colour jitter strength (brightness/contrast/gain), 0 = off")
    augment_noise_std: float = num(0.0, 0.0, 0.2, "Gaussian pixel noise, 0-1 scale, 0 = off")
    augment_shift_px: int = num(0, 0, 16, "random image shift up to this many input pixels, 0 = off")
    # more augmentations (app/learn/augment.py), each drawn per image and off at 0
    augment_brightness: float = num(0.0, 0.0, 0.9, "exposure-like gain in [1 - this, 1 + this], 0 = off")
    augment_contrast: float = num(0.0, 0.0, 0.9, "contrast about the mean, x [1 - this, 1 + this], 0 = off")
    augment_gamma: float = num(0.0, 0.0, 1.0, "gamma x^g, g log-uniform in [1/(1 + this), 1 + this], 0 = off")
    augment_hue_deg: float = num(0.0, 0.0, 180.0, "hue: chroma rotation (YIQ) by up to +- this, 0 = off")
    augment_blur_sigma_px: float = num(0.0, 0.0, 3.0, "Gaussian blur, sigma in [0, this] input px, 0 = off")
    augment_jpeg_quality: int = num(
        0,
        0,
        100,
        "JPEG-like compression (8x8 block DCT quantisation of the input) at a quality drawn in "
        "[this, 100]: lower is stronger, 0 = off",
    )
    augment_erase_p: float = num(
        0.0, 0.0, 1.0, "random erasing: chance per image of a rectangle (2-20 % of it) of noise, 0 = off"
    )
    input_norm: str = choice(
        "dataset",
        ("dataset", "per_image"),
        "network input: 'dataset' = (x - mean) / std per channel with the training set's statistics; "
        "'per_image' = each image first standardised by its own mean and std (all channels, outside "
        "tool_mask), so the exposure drops out; saved with the model",
    )
    tool_mask: tuple[float, ...] = rects(
        "image parts that move with the camera (the gripper fingers), blanked before the network: their"
        " shading follows the tool's turn, not the object's; x0, y0, x1, y1 fractions per rectangle"
    )
    weights_dtype: str = choice(
        "float16",
        ("float16", "float32"),
        "how model.safetensors stores the weights: float16 halves the file, changing predictions by "
        "< 0.01 mm (bench/RESULTS.md); the metrics recorded are the stored model's",
    )
    seed: int = num(0, 0, 2**31 - 1)
    val_fraction: float = num(0.2, 0.05, 0.5, "share of trajectory segments held out for validation")
    device: str = choice("auto", ("auto", "cpu", "cuda"), "auto: CUDA when available")
    cpu_threads: int = num(0, 0, 256, "torch CPU threads; 0 = all cores up to 8 (fix it to reproduce)")


def _overrides_of(cls: type, name: str, doc: str) -> type:
    """A dataclass with ``cls``'s fields, each optional (None = keep the base section's value), with the
    same allowed ranges: one table may change any key of another without repeating its schema."""
    hints = typing.get_type_hints(cls)
    fields = [
        (f.name, hints[f.name] | None, field(default=None, metadata=f.metadata))
        for f in dataclasses.fields(cls)
    ]
    made = dataclasses.make_dataclass(name, fields, frozen=True, namespace={"__doc__": doc})
    made.__module__ = __name__  # found by name here, so a profile pickles (the twin's servo process)
    return made


TrainOverrides = _overrides_of(
    TrainConfig, "TrainOverrides", "[family_train.<family>]: [train] keys that differ for one family's models"
)


@dataclass(frozen=True)
class FamilyTrainConfig:
    """[family_train.planar], [.planar_rot], [.cone], [.cone_rot]: per-family changes to [train]."""

    planar: TrainOverrides = section(TrainOverrides)  # type: ignore[valid-type]
    planar_rot: TrainOverrides = section(TrainOverrides)  # type: ignore[valid-type]
    cone: TrainOverrides = section(TrainOverrides)  # type: ignore[valid-type]
    cone_rot: TrainOverrides = section(TrainOverrides)  # type: ignore[valid-type]


@dataclass(frozen=True)
class TeachConfig:
    """[teach]: P0, the pre-grasp pose (app/workflows/p0_store.py)."""

    pregrasp_height_m: float = num(0.12, 0.01, 0.5, "--from-object: TCP this far above the object origin")
    grasp_depth_m: float = num(0.12, 0.0, 0.5, "descend this far below P0 before closing")
    yaw_offset_deg: float = num(0.0, -180.0, 180.0, "--from-object: tool yaw relative to the object's")


@dataclass(frozen=True)
class PlanarFamilyConfig:
    """[collect.planar]: zig-zag over a square centred on P0, height and orientation fixed."""

    side_m: float = num(0.10, 0.002, 0.5, "side of the square centred on P0")
    rows: int = num(6, 2, 200, "zig-zag rows across the square")
    speed_mps: float = num(0.0165, 0.001, 0.25, "TCP speed while capturing")
    samples: int = num(1300, 1, 10_000_000, "default dataset size (--samples overrides)")


@dataclass(frozen=True)
class PlanarRotFamilyConfig:
    """[collect.planar_rot]: the zig-zag plus a yaw wave about the tool z axis."""

    side_m: float = num(0.10, 0.002, 0.5)
    rows: int = num(6, 2, 200)
    speed_mps: float = num(0.0105, 0.001, 0.25)
    rot_speed_radps: float = num(0.2, 0.01, 3.0, "rotation speed cap while capturing")
    yaw_range_deg: float = num(30.0, 0.0, 90.0, "yaw spans +- this about P0's")
    yaw_sweep_m: float = num(0.07, 0.001, 10.0, "path length of one -range -> +range sweep")
    samples: int = num(2000, 1, 10_000_000)


@dataclass(frozen=True)
class ConeFamilyConfig:
    """[collect.cone]: straight approaches to P0 from a grid of start poses at several heights."""

    side_m: float = num(0.10, 0.002, 1.0, "side of the start-pose grid, centred above P0")
    grid: int = num(4, 1, 50, "start poses per side of the grid")
    height_min_m: float = num(0.03, 0.0, 0.5, "lowest start height above P0")
    height_max_m: float = num(0.09, 0.0, 0.5, "highest start height above P0")
    heights: int = num(3, 1, 50, "start heights, evenly spaced from min to max")
    speed_mps: float = num(0.045, 0.001, 0.25)
    samples: int = num(2750, 1, 10_000_000)


@dataclass(frozen=True)
class ConeRotFamilyConfig:
    """[collect.cone_rot]: the cone with a yaw at each start pose."""

    side_m: float = num(0.10, 0.002, 1.0)
    grid: int = num(4, 1, 50)
    height_min_m: float = num(0.03, 0.0, 0.5)
    height_max_m: float = num(0.09, 0.0, 0.5)
    heights: int = num(3, 1, 50)
    speed_mps: float = num(0.046, 0.001, 0.25)
    rot_speed_radps: float = num(0.3, 0.01, 3.0)
    yaw_range_deg: float = num(30.0, 0.0, 90.0)
    yaw_steps: int = num(5, 1, 100, "start yaws: one uniform draw per equal share of the +- range, in turn")
    samples: int = num(2850, 1, 10_000_000)


@dataclass(frozen=True)
class CollectConfig:
    """[collect]: self-supervised data collection around P0 (app/control/collection/collect.py)."""

    transit_speed_mps: float = num(0.2, 0.001, 0.5, "moves between capture segments (no frames)")
    transit_rot_speed_radps: float = num(0.8, 0.01, 3.0)
    state_buffer_cycles: int = num(200, 8, 100_000, "ring buffer of arm states for frame interpolation")
    frame_timeout_s: float = num(1.0, 0.05, 30.0, "longest wait for a camera frame while moving")
    max_state_gap_s: float = num(
        0.01, 0.001, 0.1, "arm states further apart around a frame: the frame is skipped, not guessed"
    )
    twin_render: str = choice(
        "storage", ("storage", "camera"), "twin: render at the dataset's storage size (fast) or the camera's"
    )
    twin_control_period_s: float = num(
        0.02, 0.0, 0.02, "twin fast clock: control period while collecting (0 = motion.period_s, 500 Hz)"
    )
    twin_transit: str = choice(
        "move", ("move", "teleport"), "twin fast clock: reach each segment's start by a move, or by a "
        "teleport of the arm (no frame is kept between segments either way; the real cell always moves)",
    )  # fmt: skip
    camera_fps: float = num(
        0.0, 0.0, 120.0, "frames kept per second while collecting (0 = camera.fps): fewer per segment, "
        "so more segments (scenes, start poses) for the same samples; the twin renders at this rate, a "
        "real camera keeps its own and its frames are thinned to it",
    )  # fmt: skip
    derive_region: bool = flag(
        False, "size the family's region from the trial condition (app/workflows/regions.py), not [collect.*]"
    )
    vary_every_segments: int = num(
        0, 0, 100_000, "real cell: pause every N segments (arm at rest) for the operator to vary the "
        "scene (lighting, clutter), then go on; 0 = never (the CLI's --vary-every overrides it)",
    )  # fmt: skip
    planar: PlanarFamilyConfig = section(PlanarFamilyConfig)
    planar_rot: PlanarRotFamilyConfig = section(PlanarRotFamilyConfig)
    cone: ConeFamilyConfig = section(ConeFamilyConfig)
    cone_rot: ConeRotFamilyConfig = section(ConeRotFamilyConfig)


@dataclass(frozen=True)
class ControllerConfig:
    """[controller]: coarse-to-fine grasping (app/control/grasping/controller.py)."""

    coarse_family: str = choice("cone", ("cone", "cone-rot"), "model family of the coarse approach")
    refine_family: str = choice("planar", ("planar", "planar-rot"), "model family of the refinement")
    safety_height_m: float = num(
        0.12, 0.0, 2.0, "visual servoing keeps the TCP above this base height (paper: 0.16 m); below P0"
    )
    coarse_dz_tolerance_m: float = num(0.008, 0.0005, 0.1, "coarse ends when the predicted |dz| is below")
    coarse_timeout_s: float = num(15.0, 0.1, 600.0, "coarse approach time limit (cell clock)")
    coarse_speed_mps: float = num(0.06, 0.001, 1.0, "TCP speed cap of the coarse servo")
    refine_tolerance_m: float = num(0.002, 1e-4, 0.05, "refinement ends when |dx, dy| stays below")
    refine_tolerance_deg: float = num(2.0, 0.01, 45.0, "... and |dyaw| (planar-rot) stays below")
    refine_consecutive: int = num(3, 1, 1000, "for this many consecutive frames")
    refine_timeout_s: float = num(8.0, 0.1, 600.0, "refinement time limit (cell clock)")
    refine_speed_mps: float = num(0.03, 0.001, 1.0, "TCP speed cap of the refinement servo")
    refine_on_limit: str = choice("fail", ("fail", "grasp"), "at the refinement limit: fail or grasp")
    rot_speed_radps: float = num(0.5, 0.01, 3.14, "tool rotation speed cap while servoing")
    fusion: bool = field(default=False, metadata={"doc": "Kalman-fuse predictions (constant target)"})
    stale_timeout_s: float = num(1.0, 0.01, 60.0, "stale camera frames pause the servo this long, then stop")
    label_margin_fraction: float = num(0.25, 0.0, 10.0, "sanity check: label range widened by this share")
    label_margin_m: float = num(0.005, 0.0, 1.0, "... and by at least this per axis")
    label_margin_deg: float = num(15.0, 0.0, 180.0, "... and the rotation range by this")
    box_half_side_m: float = num(0.08, 0.005, 1.0, "servo targets stay within this of P0 in x and y")
    box_above_p0_m: float = num(0.2, 0.01, 2.0, "... and at most this far above P0")
    descend_speed_mps: float = num(0.05, 0.001, 0.5, "grasp descent, lift and release speed cap")
    lift_m: float = num(0.08, 0.0, 0.5, "lift after closing, before verifying")
    close_width_mm: float = num(0.0, 0.0, 160.0, "close toward this width; the grip stops on the object")
    hold_s: float = num(0.5, 0.0, 30.0, "success: the object stays held this long after the lift")
    success_lift_m: float = num(0.05, 0.0, 0.5, "twin success: object raised at least this")
    finger_tolerance_m: float = num(0.02, 0.001, 0.2, "twin success: object centre near the TCP axis")
    grip_width_tolerance_mm: float = num(10.0, 0.1, 160.0, "gripper success: width near the object's")
    verifier: str = choice("auto", ("auto", "twin", "gripper"), "auto: twin ground truth on the twin")
    inference_threads: int = num(1, 0, 64, "torch threads while servoing (batch of one); 0 = leave as is")


@dataclass(frozen=True)
class TrialsConfig:
    """[trials]: grasp trials (app/control/trials/runner.py); the paper's protocol."""

    start_height_m: float = num(0.12, 0.0, 0.5, "each trial starts this far above P0")
    start_offset_m: float = num(0.02, 0.0, 0.3, "random start offset up to +- this in x and y")
    object_offset_m: float = num(0.02, 0.0, 0.3, "twin: random object offset from its taught place, +- x, y")
    yaw_range_deg: float = num(0.0, 0.0, 180.0, "twin: random object yaw within +- this (--yaw-range)")
    placement: str = choice(
        "near",
        ("near", "view"),
        "twin: near: object within +- object_offset_m of its taught place; view: uniform over where it "
        "lies fully inside the camera's view from the start pose (the paper's protocol)",
    )
    view_margin_m: float = num(0.005, 0.0, 0.1, "view placement: the object keeps this far inside the view")
    accuracy_mm: float = num(5.0, 0.1, 100.0, "accurate: TCP within this of the true pre-grasp pose at close")
    accuracy_deg: float = num(5.0, 0.1, 180.0, "... and within this of its yaw")
    object_width_mm: float = num(0.0, 0.0, 160.0, "gripper verifier: expected grip width (0 = any grip)")
    transit_speed_mps: float = num(0.15, 0.001, 1.0, "moves between trials (start, return)")
    seed: int = num(0, 0, 2**31 - 1)
    log_dir: str = text("trials", "default folder of trial logs and batch summaries")


@dataclass(frozen=True)
class RandomizeConfig:
    """[randomize]: twin scenes drawn from seeds (app/sim/randomize.py): scene K is the same images for
    the same K. Each range is (low, high); a range with low == high fixes the value."""

    per: str = choice(
        "off",
        ("off", "session", "segment", "trial"),
        "draw a scene once per session, per collection segment, per trial, or never",
    )
    seed: int = num(0, 0, 2**31 - 1, "scene K is drawn from (seed, K): held-out sets use unseen seeds")
    light_count: tuple[int, ...] = span((1, 3), 1, 3, "number of lights")
    light_offset_m: float = num(0.4, 0.0, 2.0, "key light position: +- this in x, y, z")
    light_intensity: tuple[float, ...] = span((0.5, 1.1), 0.0, 2.0)
    light_temperature_k: tuple[float, ...] = span((3000.0, 7500.0), 2000.0, 12000.0)
    table_textures: tuple[str, ...] = field(
        default=("plain", "wood", "fabric", "laminate"),
        metadata={"choices": ("plain", "wood", "fabric", "laminate"), "doc": "the tables drawn among"},
    )
    table_rgb_jitter: float = num(0.15, 0.0, 1.0, "table colour: +- this per channel")
    clutter_count: tuple[int, ...] = span((0, 4), 0, 8)
    object_rgb_jitter: float = num(0.1, 0.0, 1.0, "object colour: +- this per channel")
    object_label_probability: float = num(0.0, 0.0, 1.0, "share of scenes with a label on the object")
    object_scale: tuple[float, ...] = span((1.0, 1.0), 0.5, 1.5, "object size factor (drawn per session)")
    object_mass_scale: tuple[float, ...] = span((0.7, 1.3), 0.1, 10.0)
    object_friction: tuple[float, ...] = span((0.6, 1.2), 0.05, 3.0, "sliding friction")
    exposure_gain: tuple[float, ...] = span((0.8, 1.25), 0.05, 20.0, "locked exposure drawn from this")
    white_balance_k: tuple[float, ...] = span((4500.0, 6500.0), 2000.0, 12000.0)
    noise_std: tuple[float, ...] = span((0.0, 3.0), 0.0, 50.0, "read noise")
    mount_offset_mm: float = num(0.0, 0.0, 20.0, "camera bumped: +- this in each axis of the flange frame")
    mount_tilt_deg: float = num(0.0, 0.0, 10.0, "... and tilted by up to this about each axis")


@dataclass(frozen=True)
class Override:
    """One value a profile has from code, not from its files: ``key`` as the TOML names it
    ("collect.planar.samples"), the validated value, and why (recorded in the profile's provenance; like
    the hash, equality leaves the reason out)."""

    key: str
    value: Any
    reason: str = field(compare=False)

    def to_json(self) -> dict[str, Any]:
        value = list(self.value) if isinstance(self.value, tuple) else self.value
        return {"key": self.key, "value": value, "reason": self.reason}


@dataclass(frozen=True)
class Profile:
    name: str = text("sim")
    kind: str = choice("sim", ("sim", "real"))
    description: str = text("")
    arm: ArmConfig = section(ArmConfig)
    gripper: GripperConfig = section(GripperConfig)
    camera: CameraConfig = section(CameraConfig)
    motion: MotionConfig = section(MotionConfig)
    safety: SafetyConfig = section(SafetyConfig)
    scene: SceneConfig = section(SceneConfig)
    sim: SimConfig = section(SimConfig)
    train: TrainConfig = section(TrainConfig)
    family_train: FamilyTrainConfig = section(FamilyTrainConfig)
    teach: TeachConfig = section(TeachConfig)
    collect: CollectConfig = section(CollectConfig)
    controller: ControllerConfig = section(ControllerConfig)
    trials: TrialsConfig = section(TrialsConfig)
    randomize: RandomizeConfig = section(RandomizeConfig)
    # provenance (set by the loader and by with_overrides, never by a TOML file): the file loaded, the
    # hash of its files (and of the overrides on top, in turn), and those overrides
    source_path: str = ""
    source_hash: str = ""
    source_overrides: tuple[Override, ...] = ()

    def with_overrides(self, changes: Mapping[str, Mapping[str, Any]], reason: str) -> Profile:
        """This profile with ``changes`` on top: TOML table name -> key -> value, e.g.
        ``{"scene": {"object": "prism"}, "collect.planar": {"samples": 300}}``. The values pass the
        loader's checks (an unknown section or key, a wrong type, a value out of range or not among the
        choices: ConfigError naming ``section.key``, the value and what is allowed, and ``reason``). Each
        value that differs from this profile's is recorded in ``source_overrides`` with ``reason``, and
        ``source_hash`` then covers the files and those values; a change to nothing returns ``self``."""
        from app.config.loader import apply_overrides

        return apply_overrides(self, changes, reason)


def train_config_for(profile: Profile, family: str | None) -> TrainConfig:
    """[train] with the family's [family_train.<family>] keys on top (``family`` as datasets name it:
    "cone-rot"; None or an unknown family: [train] as it is)."""
    overrides = getattr(profile.family_train, (family or "").replace("-", "_"), None)
    if overrides is None:
        return profile.train
    changed = {k: v for k, v in dataclasses.asdict(overrides).items() if v is not None}
    return dataclasses.replace(profile.train, **changed)
