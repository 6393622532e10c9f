"""The twin's MJCF, generated from the profile: table, light, UR5e + gripper + camera, one object.

Rendering is set up for CPU speed: no shadows, no multisampling, an offscreen buffer exactly as
large as the largest image the camera renders, and a plain (untextured) blue table as in the paper:
a textured table doubles the cost of a 640x480 frame on a software renderer.
"""

from __future__ import annotations

import logging

import numpy as np

from app.config.schema import Profile
from app.geometry import rot_z
from app.sim import mjcf_arm as arm
from app.sim import textures as tx
from app.sim.scene_objects import ObjectSpec, object_spec

log = logging.getLogger(__name__)

TABLE_HALF_M = 1.2
TABLE_THICKNESS_M = 0.04


def object_body_name(spec: ObjectSpec) -> str:
    return spec.name


def object_joint_name(spec: ObjectSpec) -> str:
    return f"{spec.name}_free"


def _light_xml(profile: Profile) -> str:
    """A directional key light from ``light_pos_m`` toward the object's place, no shadows.

    Directional, because MuJoCo lights per vertex: a spot on the big table box would need many quads
    per face (slow to render) to look right.
    """
    scene = profile.scene
    pos = np.asarray(scene.light_pos_m, dtype=float)
    target = np.array([scene.object_xy_m[0], scene.object_xy_m[1], 0.0])
    direction = target - pos
    norm = float(np.linalg.norm(direction))
    direction = direction / norm if norm > 1e-9 else np.array([0.0, 0.0, -1.0])
    i = scene.light_intensity
    return (
        f'<light name="key" type="directional" pos="{arm.vec_str(pos)}" dir="{arm.vec_str(direction)}" '
        f'castshadow="false" diffuse="{i} {i} {i}" ambient="{0.35 * i} {0.35 * i} {0.35 * i}" '
        'specular="0.1 0.1 0.1"/>'
    )


def _object_xml(profile: Profile, spec: ObjectSpec) -> str:
    x, y = profile.scene.object_xy_m
    yaw = np.radians(profile.scene.object_yaw_deg)
    quat = (np.cos(yaw / 2), 0.0, 0.0, np.sin(yaw / 2))
    pos = (x, y, spec.rest_height_m + 1e-4)
    return (
        f'<body name="{object_body_name(spec)}" pos="{arm.vec_str(pos)}" quat="{arm.vec_str(quat)}">\n'
        f'<freejoint name="{object_joint_name(spec)}"/>\n{spec.geoms_mjcf()}\n</body>'
    )


def build_mjcf(profile: Profile, render_size_px: tuple[int, int]) -> tuple[str, list[tx.TextureSpec]]:
    """The MJCF text and the textures to write into the compiled model.

    ``render_size_px`` is the largest (width, height) the camera will render: the offscreen buffer.
    """
    spec = object_spec(profile.scene.object)
    cam = profile.camera
    width, height = render_size_px
    fovy = arm.fovy_deg(cam.hfov_deg, cam.width_px, cam.height_px)
    table_rgba = " ".join(f"{c:.4g}" for c in (*profile.scene.table_rgb, 1.0))
    flange_children = arm.gripper_body(profile.arm.tcp_offset_m) + arm.camera_body(
        cam.mount_offset_m, cam.mount_tilt_deg, fovy
    )
    xml = f"""<mujoco model="c2f_twin">
<compiler angle="radian" autolimits="true"/>
<option timestep="{profile.sim.physics_timestep_s}" integrator="implicitfast" cone="pyramidal"
        impratio="10">
  <flag multiccd="enable"/>
</option>
<visual>
  <quality shadowsize="0" offsamples="0" numslices="16" numstacks="4" numquads="1"/>
  <global offwidth="{width}" offheight="{height}"/>
  <headlight ambient="0 0 0" diffuse="0 0 0" specular="0 0 0"/>
  <map znear="0.005" zfar="20"/>
</visual>
<asset>
{spec.assets_mjcf()}
</asset>
<worldbody>
{_light_xml(profile)}
<geom name="table" type="box" size="{TABLE_HALF_M} {TABLE_HALF_M} {TABLE_THICKNESS_M / 2}"
      pos="0 0 {-TABLE_THICKNESS_M / 2}" rgba="{table_rgba}" contype="1" conaffinity="1"
      friction="0.6 0.005 0.0001"/>
{arm.arm_bodies(flange_children)}
{_object_xml(profile, spec)}
</worldbody>
<actuator>
{arm.arm_actuators()}
</actuator>
{arm.gripper_extras(profile.gripper.max_force_n)}
</mujoco>
"""
    return xml, list(spec.textures)


def compile_model(profile: Profile, render_size_px: tuple[int, int], seed: int):
    """Compile the generated MJCF into an ``mujoco.MjModel`` with the code-generated textures."""
    import mujoco

    from app.errors import ConfigError

    xml, texture_specs = build_mjcf(profile, render_size_px)
    try:
        model = mujoco.MjModel.from_xml_string(xml)
    except ValueError as exc:
        raise ConfigError(
            f"the twin model generated from profile {profile.source_path or profile.name!r} does not "
            f"compile ({exc}); check the [scene], [camera] and [arm] values"
        ) from exc
    tx.apply_textures(model, texture_specs, seed)
    log.debug(
        "twin model: %d bodies, %d geoms, timestep %.4f s", model.nbody, model.ngeom, model.opt.timestep
    )
    return model


def object_quat_wxyz(yaw_rad: float) -> np.ndarray:
    """Upright orientation with yaw about the table normal, w-first."""
    from app.geometry import matrix_to_quat

    return matrix_to_quat(rot_z(yaw_rad))
