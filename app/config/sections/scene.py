"""[scene], [sim], [randomize]: the twin's scene, its clock and physics, and the seeded scene draws.

Apart because only the twin (app/sim) reads them; the real cell ignores these sections.
"""

from __future__ import annotations

from dataclasses import dataclass, field

from app.config.fields import choice, flag, num, span, vec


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
