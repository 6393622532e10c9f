"""Twin scenes drawn from seeds: ``draw_scene(profile, k)`` is scene k of the profile's [randomize].

Scene k is a pure function of (randomize.seed, k) and the profile, so scene k shows the same images in
every run and held-out sets use unseen k. Each group of values (lights, table, clutter, object, physics,
camera) draws from its own stream of ``SeedSequence([seed, k])``, and every value is drawn even where a
range fixes it: narrowing one range leaves the other draws of scene k as they were.

Nothing here touches MuJoCo: ``TwinPhysics.apply_scene`` writes a draw into the model.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from app.config.schema import Profile
from app.sim.colour import balance_gains
from app.sim.scene_objects import CLUTTER_SHAPES, TABLE_HALF_M, ClutterItem, object_spec

REFERENCE_K = 5500.0  # the render is what a camera balanced for this sees: a 5500 K light is white
FILL_SHARE = 0.5  # a fill light's intensity, as a share of the key light's
FILL_AZIMUTH_DEG = (120.0, -120.0)  # fill lights: the key light turned about the object's vertical
FILL_AZIMUTH_JITTER_DEG = 25.0
MIN_LIGHT_HEIGHT_M = 0.4
CLUTTER_RING_M = 0.2  # clutter lies this wide a ring outside the keep-out disc: mostly in the view
CLUTTER_GAP_M = 0.01  # between two clutter items
BASE_KEEPOUT_M = 0.15  # clutter stays this far from the robot's base axis
STREAMS = ("lights", "table", "clutter", "object", "physics", "camera")
_STATIC_CLUTTER_STREAM = 7919  # the profile's own clutter (scene.clutter_count) draws from (scene.seed, this)

Vec3 = tuple[float, float, float]


@dataclass(frozen=True)
class SceneDraw:
    """Everything one drawn scene changes; ``object_scale`` only takes effect when a model compiles."""

    k: int
    object_xy_m: tuple[float, float]  # where the lights aim and what the clutter keeps clear of
    light_positions_m: tuple[Vec3, ...]  # key light first; the count is the number of lights
    light_intensities: tuple[float, ...]
    light_temperature_k: float
    table_texture: str
    table_rgb: Vec3
    texture_seed: int  # the table's and the object's texture patterns
    clutter: tuple[ClutterItem, ...]
    object_rgb: Vec3
    object_label: bool
    object_scale: float
    object_mass_scale: float
    object_friction: float
    exposure_gain: float
    white_balance_k: float
    noise_std: float
    mount_offset_m: Vec3  # camera bumped, flange frame
    mount_tilt_rad: Vec3  # ... and turned about the flange axes

    @property
    def light_count(self) -> int:
        return len(self.light_positions_m)


def light_rgb(intensity: float, temperature_k: float) -> np.ndarray:
    """A light's diffuse colour: ``intensity`` tinted by its colour temperature as a camera balanced for
    ``REFERENCE_K`` sees it (so a 5500 K light is exactly white). The camera's own white balance
    multiplies the rest (``camera_effects.locked_wb_gains``)."""
    return intensity * balance_gains(temperature_k, REFERENCE_K)


def light_dir(pos_m: np.ndarray, target_xy_m: tuple[float, ...]) -> np.ndarray:
    """Unit direction from ``pos_m`` to the table point ``target_xy_m``."""
    direction = np.array([target_xy_m[0], target_xy_m[1], 0.0]) - np.asarray(pos_m, dtype=float)
    norm = float(np.linalg.norm(direction))
    return direction / norm if norm > 1e-9 else np.array([0.0, 0.0, -1.0])


def fill_positions(key_m: np.ndarray, target_xy_m: tuple[float, ...], azimuths_deg) -> list[np.ndarray]:
    """Fill lights: the key light's position turned by each azimuth about the vertical through the target."""
    key = np.asarray(key_m, dtype=float)
    rel = key[:2] - np.asarray(target_xy_m[:2], dtype=float)
    out = []
    for az in np.radians(np.asarray(azimuths_deg, dtype=float)):
        c, s = np.cos(az), np.sin(az)
        xy = np.asarray(target_xy_m[:2]) + np.array([c * rel[0] - s * rel[1], s * rel[0] + c * rel[1]])
        out.append(np.array([xy[0], xy[1], key[2]]))
    return out


def _uniform(rng: np.random.Generator, span: tuple[float, ...]) -> float:
    return float(rng.uniform(span[0], span[1]))  # uniform(a, a) is a: a fixed range still draws


def _integer(rng: np.random.Generator, span: tuple[int, ...]) -> int:
    return int(rng.integers(int(span[0]), int(span[1]) + 1))


def _clip_rgb(rgb: np.ndarray) -> Vec3:
    r, g, b = (float(v) for v in np.clip(rgb, 0.0, 1.0))
    return (r, g, b)


def _vec3(v: np.ndarray) -> Vec3:
    return (float(v[0]), float(v[1]), float(v[2]))


def _clutter_shape(rng: np.random.Generator) -> tuple[str, Vec3]:
    shape = CLUTTER_SHAPES[int(rng.integers(len(CLUTTER_SHAPES)))]
    dims = rng.uniform(0.0, 1.0, 3)  # always three: the stream does not depend on the shape
    if shape == "box":
        return shape, _vec3(np.array([0.03, 0.03, 0.02]) + dims * np.array([0.05, 0.05, 0.05]))
    if shape == "cylinder":
        d = 0.03 + 0.04 * dims[0]
        return shape, (d, d, 0.03 + 0.07 * dims[2])
    d = 0.03 + 0.03 * dims[0]
    return shape, (d, d, d)


def draw_clutter(
    rng: np.random.Generator, count: int, object_xy_m: tuple[float, ...], clearance_m: float
) -> tuple[ClutterItem, ...]:
    """``count`` items in a ring around the object: each wholly outside the disc of ``clearance_m``
    around it, clear of the others and of the robot's base, on the table."""
    centre = np.asarray(object_xy_m[:2], dtype=float)
    items: list[ClutterItem] = []
    for _ in range(count):
        shape, size = _clutter_shape(rng)
        rgb = _clip_rgb(rng.uniform(0.05, 0.95, 3))
        yaw = float(rng.uniform(-np.pi, np.pi))
        probe = ClutterItem(shape, size, rgb, (0.0, 0.0), yaw)
        reach = probe.footprint_radius_m
        best, best_bad = None, None
        for _attempt in range(200):
            r = rng.uniform(clearance_m + reach, clearance_m + reach + CLUTTER_RING_M)
            a = rng.uniform(-np.pi, np.pi)
            xy = centre + r * np.array([np.cos(a), np.sin(a)])
            on_table = bool(np.all(np.abs(xy) + reach < TABLE_HALF_M))
            off_base = float(np.linalg.norm(xy)) >= BASE_KEEPOUT_M + reach
            overlaps = sum(
                float(np.linalg.norm(xy - np.asarray(o.xy_m))) < reach + o.footprint_radius_m + CLUTTER_GAP_M
                for o in items
            )
            bad = overlaps + 10 * (not on_table) + 10 * (not off_base)
            if best_bad is None or bad < best_bad:
                best, best_bad = xy, bad
            if bad == 0:
                break
        assert best is not None
        items.append(ClutterItem(shape, size, rgb, (float(best[0]), float(best[1])), yaw))
    return tuple(items)


def static_clutter(profile: Profile, seed: int | None = None) -> tuple[ClutterItem, ...]:
    """The profile's own clutter (``scene.clutter_count`` items), placed from ``seed`` (default
    ``scene.seed``)."""
    scene = profile.scene
    if scene.clutter_count == 0:
        return ()
    seed = int(scene.seed if seed is None else seed)
    rng = np.random.default_rng(np.random.SeedSequence([seed, _STATIC_CLUTTER_STREAM]))
    return draw_clutter(rng, scene.clutter_count, scene.object_xy_m, scene.clutter_clearance_m)


def own_object_rgb(profile: Profile) -> Vec3:
    """``scene.object_rgb``, or the object's own colour where it has a negative channel (-1 -1 -1)."""
    rgb = profile.scene.object_rgb
    if min(rgb) < 0:
        return object_spec(profile.scene.object).body_rgb
    return _clip_rgb(np.asarray(rgb))


def draw_scene(profile: Profile, k: int, object_xy_m: tuple[float, ...] | None = None) -> SceneDraw:
    """Scene ``k`` of ``profile.randomize`` around the object at ``object_xy_m`` (default: its place).

    Ranges are the [randomize] spans around the [scene] values: the key light at ``scene.light_pos_m``
    +- ``light_offset_m``, the table colour at ``scene.table_rgb`` +- its jitter, and so on.
    """
    r, scene = profile.randomize, profile.scene
    xy = tuple(float(v) for v in (scene.object_xy_m if object_xy_m is None else object_xy_m)[:2])
    target = (xy[0], xy[1])
    seq = np.random.SeedSequence([int(r.seed), int(k)])
    rng = dict(zip(STREAMS, (np.random.default_rng(s) for s in seq.spawn(len(STREAMS))), strict=True))

    g = rng["lights"]
    count = _integer(g, r.light_count)
    key = np.asarray(scene.light_pos_m, dtype=float) + g.uniform(-r.light_offset_m, r.light_offset_m, 3)
    key[2] = max(key[2], MIN_LIGHT_HEIGHT_M)
    azimuths = np.asarray(FILL_AZIMUTH_DEG) + g.uniform(-FILL_AZIMUTH_JITTER_DEG, FILL_AZIMUTH_JITTER_DEG, 2)
    positions = [key, *fill_positions(key, target, azimuths)][:count]
    intensities = [
        _uniform(g, r.light_intensity),
        *(FILL_SHARE * _uniform(g, r.light_intensity) for _ in (1, 2)),
    ]
    temperature = _uniform(g, r.light_temperature_k)

    g = rng["table"]
    textures = r.table_textures or ("plain",)
    texture = textures[int(g.integers(len(textures)))]
    jitter = r.table_rgb_jitter
    table_rgb = _clip_rgb(np.asarray(scene.table_rgb) + g.uniform(-jitter, jitter, 3))
    texture_seed = int(g.integers(0, 2**31 - 1))

    g = rng["clutter"]
    clutter = draw_clutter(g, _integer(g, r.clutter_count), target, scene.clutter_clearance_m)

    g = rng["object"]
    jitter = r.object_rgb_jitter
    object_rgb = _clip_rgb(np.asarray(own_object_rgb(profile)) + g.uniform(-jitter, jitter, 3))
    label = bool(g.random() < r.object_label_probability)
    scale = _uniform(g, r.object_scale)

    g = rng["physics"]
    mass_scale, friction = _uniform(g, r.object_mass_scale), _uniform(g, r.object_friction)

    g = rng["camera"]
    exposure, balance, noise = (_uniform(g, s) for s in (r.exposure_gain, r.white_balance_k, r.noise_std))
    offset = g.uniform(-1.0, 1.0, 3) * r.mount_offset_mm / 1000.0
    tilt = g.uniform(-1.0, 1.0, 3) * np.radians(r.mount_tilt_deg)
    return SceneDraw(
        k=int(k),
        object_xy_m=target,
        light_positions_m=tuple(_vec3(p) for p in positions),
        light_intensities=tuple(intensities[:count]),
        light_temperature_k=temperature,
        table_texture=texture,
        table_rgb=table_rgb,
        texture_seed=texture_seed,
        clutter=clutter,
        object_rgb=object_rgb,
        object_label=label,
        object_scale=scale,
        object_mass_scale=mass_scale,
        object_friction=friction,
        exposure_gain=exposure,
        white_balance_k=balance,
        noise_std=noise,
        mount_offset_m=_vec3(offset),
        mount_tilt_rad=_vec3(tilt),
    )
