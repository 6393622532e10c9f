"""[collect] and its trajectory families [collect.planar], [.planar_rot], [.cone], [.cone_rot]: the
self-supervised data collection (app/control/collection).
"""

from __future__ import annotations

from dataclasses import dataclass

from app.config.fields import choice, flag, num, section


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
