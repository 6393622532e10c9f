"""[arm], [gripper], [camera]: the cell's devices (the real cell's addresses and the twin's stand-ins).

Apart from the rest of the schema because each device driver (app/hw, app/sim) reads only its own.
"""

from __future__ import annotations

from dataclasses import dataclass

from app.config.fields import choice, flag, num, text, vec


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
