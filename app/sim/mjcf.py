"""The twin's MJCF, generated from the profile: table, lights, UR5e + gripper + camera, one object.

Rendering is set up for CPU speed: no multisampling, an offscreen buffer exactly as large as the largest
image the camera renders, shadows only when ``scene.shadows`` asks (one map, sized for a CPU), and by
default a plain (untextured) blue table as in the paper.

Every model also carries the rig of a realistic scene, idle unless the profile or a drawn scene
(app/sim/randomize.py) uses it: three lights (the fills inactive), a table texture and material (unused
by a plain table) and eight clutter slots (parked under the table, transparent, without contacts). Idle,
none of it changes an image or a contact, so the default profile renders as before, byte for byte;
``TwinPhysics.apply_scene`` switches parts on without recompiling.
"""

from __future__ import annotations

import logging

import numpy as np

from app.config.schema import Profile
from app.geometry import rot_z
from app.sim import mjcf_arm as arm
from app.sim import scene_objects as so
from app.sim import textures as tx
from app.sim.randomize import (
    FILL_AZIMUTH_DEG,
    FILL_SHARE,
    fill_positions,
    light_dir,
    light_rgb,
    static_clutter,
)
from app.sim.scene_objects import ObjectSpec, object_spec

log = logging.getLogger(__name__)

TABLE_HALF_M = so.TABLE_HALF_M
TABLE_THICKNESS_M = 0.04
TABLE_GEOM = "table"
TABLE_TEXTURE = "table_tex"  # also the table material's name
TABLE_TEX_PX = 512
TABLE_TILE_M = 0.5  # one texture tile spans this on the table: 1 mm per texel
_TABLE_STREAM = 104729  # table pixels draw from (seed, this): the object's texture stream stays as it was
LIGHT_NAMES = ("key", "fill1", "fill2")
KEY_AMBIENT = 0.35  # the key light's ambient share (the fills add none)
# The key light's shadow map covers +- this about the light's axis (which meets the object's place): the
# wrist camera's view of the table from 40 cm above the object (+- 0.22 m) with room for the dotted line
# MuJoCo leaves along the map's edge; a 512 px map has 1.6 mm texels. Beyond it the table is lit.
SHADOW_HALF_M = 0.4
# (specular, shininess) of the table per surface; a plain table has no material: MuJoCo's default
SURFACES: dict[str, tuple[float, float]] = {
    "plain": (0.5, 0.5),
    "wood": (0.35, 0.3),
    "fabric": (0.08, 0.05),
    "laminate": (0.6, 0.7),
}


def _num(v: float) -> str:
    return repr(float(v))


def _nums(values) -> str:
    return " ".join(_num(v) for v in values)


def object_body_name(spec: ObjectSpec) -> str:
    return spec.name


def object_joint_name(spec: ObjectSpec) -> str:
    return f"{spec.name}_free"


def _lights_xml(profile: Profile) -> str:
    """Directional lights toward the object's place: the key light at ``light_pos_m`` and two fill
    lights around the object at half its intensity, active up to ``light_count``, tinted by
    ``light_temperature_k`` (``randomize.light_rgb``); the scene's specular strength is the lights'.
    With ``scene.shadows`` the key light casts them; the fills stay soft (each shadow-casting light
    costs a pass over its shadow map and one more lit pass: the fills would double the cost).

    Directional, because MuJoCo lights per vertex: a spot on the big table box would need many quads
    per face (slow to render) to look right, while a directional light shades a flat face evenly and
    its shadow map is looked up per pixel.
    """
    scene = profile.scene
    key = np.asarray(scene.light_pos_m, dtype=float)
    positions = [key, *fill_positions(key, scene.object_xy_m, FILL_AZIMUTH_DEG)]
    lines = []
    for n, (name, pos) in enumerate(zip(LIGHT_NAMES, positions, strict=True)):
        intensity = scene.light_intensity * (1.0 if n == 0 else FILL_SHARE)
        diffuse = light_rgb(intensity, scene.light_temperature_k)
        ambient = KEY_AMBIENT * diffuse if n == 0 and not scene.shadows else np.zeros(3)
        active = "true" if n < scene.light_count else "false"
        shadow = "true" if scene.shadows and n == 0 else "false"  # soft fills: no hard shadows
        lines.append(
            f'<light name="{name}" type="directional" pos="{arm.vec_str(pos)}" '
            f'dir="{arm.vec_str(light_dir(pos, scene.object_xy_m))}" castshadow="{shadow}" active="{active}" '
            f'diffuse="{_nums(diffuse)}" ambient="{_nums(ambient)}" '
            f'specular="{_nums([scene.specular] * 3)}"/>'
        )
    return "\n".join(lines)


def _headlight_ambient(profile: Profile) -> np.ndarray:
    """The key light's ambient share where it casts shadows: a shadow-casting light lights nothing in
    its shadow, not even ambiently, so its ambient moves to the (otherwise dark) headlight."""
    scene = profile.scene
    if not scene.shadows:
        return np.zeros(3)
    return KEY_AMBIENT * light_rgb(scene.light_intensity, scene.light_temperature_k)


def table_texture_pixels(name: str, rgb: tuple[float, ...], seed: int) -> np.ndarray:
    """The table tile of surface ``name`` ("plain" too: flat) in colour ``rgb``, pattern from ``seed``."""
    rng = np.random.default_rng(np.random.SeedSequence([int(seed), _TABLE_STREAM]))
    make = tx.TABLE_TEXTURES[name](rgb) if name != "plain" else tx.noisy_flat(rgb, 0.0)
    return make(TABLE_TEX_PX, rng)


def _table_xml(profile: Profile) -> str:
    """The table box: its colour as a plain rgba (no material), or white under the textured material."""
    scene = profile.scene
    if scene.table_texture == "plain":
        look = f'rgba="{" ".join(f"{c:.4g}" for c in (*scene.table_rgb, 1.0))}"'
    else:
        look = f'material="{TABLE_TEXTURE}" rgba="1 1 1 1"'
    return (
        f'<geom name="{TABLE_GEOM}" type="box" size="{TABLE_HALF_M} {TABLE_HALF_M} {TABLE_THICKNESS_M / 2}"\n'
        f'      pos="0 0 {-TABLE_THICKNESS_M / 2}" {look} contype="1" conaffinity="1"\n'
        '      friction="0.6 0.005 0.0001"/>'
    )


def _table_assets(profile: Profile) -> str:
    specular, shininess = SURFACES[profile.scene.table_texture]
    repeat = 1.0 / TABLE_TILE_M
    return (
        f'<texture name="{TABLE_TEXTURE}" type="2d" builtin="flat" width="{TABLE_TEX_PX}" '
        f'height="{TABLE_TEX_PX}" rgb1="1 1 1"/>\n'
        f'<material name="{TABLE_TEXTURE}" texture="{TABLE_TEXTURE}" texuniform="true" '
        f'texrepeat="{repeat:g} {repeat:g}" specular="{specular}" shininess="{shininess}"/>'
    )


def object_texture(profile: Profile, spec: ObjectSpec) -> tx.TextureSpec:
    """The object's texture as [scene] asks: its own colour or ``object_rgb``, with a label or not."""
    rgb = profile.scene.object_rgb
    return spec.texture(None if min(rgb) < 0 else tuple(rgb), profile.scene.object_label)


def _object_xml(profile: Profile, spec: ObjectSpec) -> str:
    x, y = profile.scene.object_xy_m
    yaw = np.radians(profile.scene.object_yaw_deg)
    quat = (np.cos(yaw / 2), 0.0, 0.0, np.sin(yaw / 2))
    pos = (x, y, spec.rest_height_m + 1e-4)
    return (
        f'<body name="{object_body_name(spec)}" pos="{arm.vec_str(pos)}" quat="{arm.vec_str(quat)}">\n'
        f'<freejoint name="{object_joint_name(spec)}"/>\n{spec.geoms_mjcf()}\n</body>'
    )


def build_mjcf(
    profile: Profile, render_size_px: tuple[int, int], seed: int | None = None, spec: ObjectSpec | None = None
) -> tuple[str, list[tx.TextureSpec]]:
    """The MJCF text and the object textures to write into the compiled model.

    ``render_size_px`` is the largest (width, height) the camera will render: the offscreen buffer.
    ``seed`` (default ``scene.seed``) places the profile's own clutter; ``spec`` is the object (default
    ``scene.object`` at its own size).
    """
    spec = spec or object_spec(profile.scene.object)
    scene, cam = profile.scene, profile.camera
    width, height = render_size_px
    fovy = arm.fovy_deg(cam.hfov_deg, cam.width_px, cam.height_px)
    flange_children = arm.gripper_body(profile.arm.tcp_offset_m) + arm.camera_body(
        cam.mount_offset_m, cam.mount_tilt_deg, fovy
    )
    texture = object_texture(profile, spec)
    object_assets = spec.assets_mjcf()
    shadow_px = scene.shadow_size_px if scene.shadows else 0
    xml = f"""<mujoco model="c2f_twin">
<compiler angle="radian" autolimits="true"/>
<option timestep="{profile.sim.physics_timestep_s}" integrator="implicitfast" cone="pyramidal"
        impratio="10">
  <flag multiccd="enable"/>
</option>
<visual>
  <quality shadowsize="{shadow_px}" offsamples="0" numslices="16" numstacks="4" numquads="1"/>
  <global offwidth="{width}" offheight="{height}"/>
  <headlight ambient="{_nums(_headlight_ambient(profile))}" diffuse="0 0 0" specular="0 0 0"/>
  <map znear="0.005" zfar="20"/>
</visual>
<asset>
{object_assets}
{_table_assets(profile)}
</asset>
<worldbody>
{_lights_xml(profile)}
{_table_xml(profile)}
{so.clutter_mjcf(static_clutter(profile, seed))}
{arm.arm_bodies(flange_children)}
{_object_xml(profile, spec)}
</worldbody>
<actuator>
{arm.arm_actuators()}
</actuator>
{arm.gripper_extras(profile.gripper.max_force_n)}
</mujoco>
"""
    return xml, [texture]


def compile_model(
    profile: Profile, render_size_px: tuple[int, int], seed: int, spec: ObjectSpec | None = None
):
    """Compile the generated MJCF into an ``mujoco.MjModel`` with the code-generated textures."""
    import mujoco

    from app.errors import ConfigError

    xml, texture_specs = build_mjcf(profile, render_size_px, seed, spec)
    try:
        model = mujoco.MjModel.from_xml_string(xml)
    except ValueError as exc:
        raise ConfigError(
            f"the twin model generated from profile {profile.source_path or profile.name!r} does not "
            f"compile ({exc}); check the [scene], [camera] and [arm] values"
        ) from exc
    tx.apply_textures(model, texture_specs, seed)
    scene = profile.scene
    if scene.table_texture != "plain":
        tx.write_texture(
            model, TABLE_TEXTURE, table_texture_pixels(scene.table_texture, scene.table_rgb, seed)
        )
    if scene.shadows:  # concentrate the map's texels on the cell (MuJoCo sizes it by the model's extent)
        model.vis.map.shadowclip = SHADOW_HALF_M / float(model.stat.extent)
    log.debug(
        "twin model: %d bodies, %d geoms, timestep %.4f s", model.nbody, model.ngeom, model.opt.timestep
    )
    return model


def object_quat_wxyz(yaw_rad: float) -> np.ndarray:
    """Upright orientation with yaw about the table normal, w-first."""
    from app.geometry import matrix_to_quat

    return matrix_to_quat(rot_z(yaw_rad))
