"""The profile schema: one frozen dataclass per section, units in the field names.

A field's metadata carries its allowed range or choices (see ``fields.py``); the loader enforces them.
Later capabilities add their own sections here (collection, training, controller, trials).
"""

from __future__ import annotations

from dataclasses import dataclass

from app.config.fields import choice, num, section, text, vec


@dataclass(frozen=True)
class ArmConfig:
    host: str = text("127.0.0.2", "robot IP (real cell only)")
    connect_timeout_s: float = num(3.0, 0.1, 60.0)
    home_joints_rad: tuple[float, ...] = vec((0.0, -1.5708, 1.5708, -1.5708, -1.5708, 0.0), -6.3, 6.3)
    tcp_offset_m: tuple[float, ...] = vec(
        (0.0, 0.0, 0.2), -0.5, 0.5, "flange -> fingertip centre, flange frame"
    )
    servo_lookahead_s: float = num(0.1, 0.03, 0.2, "servoL lookahead_time (real cell)")
    servo_gain: float = num(300.0, 100.0, 2000.0, "servoL gain (real cell)")
    joint_speed_limit_radps: float = num(3.14, 0.01, 3.14)


@dataclass(frozen=True)
class GripperConfig:
    host: str = text("127.0.0.1", "Compute Box IP (real cell only)")
    port: int = num(502, 1, 65535)
    unit_id: int = num(65, 0, 247)
    timeout_s: float = num(3.0, 0.1, 30.0, "longest a grip may take before it is an error")
    max_width_mm: float = num(160.0, 1.0, 160.0)
    max_force_n: float = num(120.0, 1.0, 120.0)
    grip_force_n: float = num(40.0, 1.0, 120.0)
    open_width_mm: float = num(100.0, 0.0, 160.0)
    stroke_time_s: float = num(1.4, 0.1, 10.0, "full 160 mm stroke time (twin)")


@dataclass(frozen=True)
class CameraConfig:
    source: str = choice("twin", ("twin", "usb", "file"))
    device: str = text("0", "usb: index or /dev/v4l/by-id path; file: a video file or image folder")
    width_px: int = num(640, 16, 4096)
    height_px: int = num(480, 16, 4096)
    fps: float = num(30.0, 1.0, 240.0)
    hfov_deg: float = num(55.8, 10.0, 150.0, "horizontal field of view (twin; C920 at 640x480)")
    mount_offset_m: tuple[float, ...] = vec((0.0, -0.08, 0.06), -0.5, 0.5, "camera in the flange frame")
    mount_tilt_deg: float = num(15.0, -90.0, 90.0, "tilt of the optical axis toward the tool axis")
    max_frame_age_s: float = num(0.2, 0.005, 5.0, "older frames are stale and pause visual control")
    noise_std: float = num(0.0, 0.0, 50.0, "additive pixel noise, 0-255 scale (twin)")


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
    object_xy_m: tuple[float, ...] = vec((0.0, -0.45), -1.0, 1.0, "object centre on the table, base frame")
    object_yaw_deg: float = num(0.0, -180.0, 180.0)
    light_pos_m: tuple[float, ...] = vec((0.3, -0.4, 1.5), -5.0, 5.0)
    light_intensity: float = num(0.8, 0.0, 2.0)
    table_rgb: tuple[float, ...] = vec((0.1, 0.25, 0.75), 0.0, 1.0, "blue background, as in the paper")
    seed: int = num(0, 0, 2**31 - 1)


@dataclass(frozen=True)
class SimConfig:
    clock: str = choice("fast", ("fast", "realtime"), "fast: as fast as the CPU; realtime: wall clock")
    physics_timestep_s: float = num(0.002, 0.0002, 0.01)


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
    source_path: str = ""
    source_hash: str = ""
