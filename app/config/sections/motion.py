"""[motion], [safety]: the motion core's limits and the safety filter's box (app/control/motion)."""

from __future__ import annotations

from dataclasses import dataclass

from app.config.fields import choice, num, vec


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
