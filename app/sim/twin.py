"""The twin's physics: one MjModel/MjData, stepped one control period at a time under one lock.

Devices hook into the period: ``before_period`` hooks write actuator targets (arm servo, gripper
ramp), ``after_period`` hooks read the result (gripper status, camera ticks). Whoever steps (the
fast clock in the caller's thread, or the real-time clock's stepping thread) holds ``lock``.
"""

from __future__ import annotations

import logging
import threading
from collections.abc import Callable
from dataclasses import dataclass

import mujoco
import numpy as np

from app.config.schema import Profile
from app.errors import ConfigError
from app.sim import mjcf
from app.sim import mjcf_arm as arm
from app.sim import scene_objects as so
from app.sim import textures as tx
from app.sim.mjcf import compile_model, object_body_name, object_joint_name
from app.sim.randomize import SceneDraw, light_dir, light_rgb
from app.sim.scene_objects import ObjectSpec, object_spec

log = logging.getLogger(__name__)

Hook = Callable[[], None]


@dataclass(frozen=True)
class TwinIndex:
    """Addresses into the model, resolved once by name."""

    arm_qpos: np.ndarray  # (6,) qpos addresses of the arm joints
    arm_dof: np.ndarray  # (6,) dof addresses
    arm_actuators: np.ndarray  # (6,)
    finger_qpos: np.ndarray  # (2,)
    finger_dof: np.ndarray  # (2,)
    grip_actuator: int
    grip_tendon: int
    tcp_site: int
    flange_site: int
    camera: int
    object_body: int
    object_qpos: int  # first of 7 (x y z qw qx qy qz)
    object_dof: int  # first of 6


def _index(model: mujoco.MjModel, spec: ObjectSpec) -> TwinIndex:
    def oid(kind: mujoco.mjtObj, name: str) -> int:
        i = mujoco.mj_name2id(model, kind, name)
        if i < 0:
            raise KeyError(f"{name!r} is missing from the twin model")
        return i

    joints = [oid(mujoco.mjtObj.mjOBJ_JOINT, n) for n in arm.JOINT_NAMES]
    fingers = [oid(mujoco.mjtObj.mjOBJ_JOINT, n) for n in arm.FINGER_JOINTS]
    obj_joint = oid(mujoco.mjtObj.mjOBJ_JOINT, object_joint_name(spec))
    return TwinIndex(
        arm_qpos=np.array([model.jnt_qposadr[j] for j in joints]),
        arm_dof=np.array([model.jnt_dofadr[j] for j in joints]),
        arm_actuators=np.array([oid(mujoco.mjtObj.mjOBJ_ACTUATOR, n) for n in arm.JOINT_NAMES]),
        finger_qpos=np.array([model.jnt_qposadr[j] for j in fingers]),
        finger_dof=np.array([model.jnt_dofadr[j] for j in fingers]),
        grip_actuator=oid(mujoco.mjtObj.mjOBJ_ACTUATOR, arm.GRIP_ACTUATOR),
        grip_tendon=oid(mujoco.mjtObj.mjOBJ_TENDON, arm.GRIP_TENDON),
        tcp_site=oid(mujoco.mjtObj.mjOBJ_SITE, "tcp"),
        flange_site=oid(mujoco.mjtObj.mjOBJ_SITE, "flange"),
        camera=oid(mujoco.mjtObj.mjOBJ_CAMERA, arm.CAMERA_NAME),
        object_body=oid(mujoco.mjtObj.mjOBJ_BODY, object_body_name(spec)),
        object_qpos=int(model.jnt_qposadr[obj_joint]),
        object_dof=int(model.jnt_dofadr[obj_joint]),
    )


class SceneRig:
    """The model parts a drawn scene writes, resolved once, with the compiled values it scales from."""

    def __init__(self, model: mujoco.MjModel, spec: ObjectSpec, idx: TwinIndex) -> None:
        def oid(kind: mujoco.mjtObj, name: str) -> int:
            i = mujoco.mj_name2id(model, kind, name)
            if i < 0:
                raise KeyError(f"{name!r} is missing from the twin model")
            return i

        self.lights = [oid(mujoco.mjtObj.mjOBJ_LIGHT, n) for n in mjcf.LIGHT_NAMES]
        self.table_geom = oid(mujoco.mjtObj.mjOBJ_GEOM, mjcf.TABLE_GEOM)
        self.table_material = oid(mujoco.mjtObj.mjOBJ_MATERIAL, mjcf.TABLE_TEXTURE)
        names = [so.clutter_slot_name(i) for i in range(so.CLUTTER_SLOTS)]
        self.clutter_bodies = [oid(mujoco.mjtObj.mjOBJ_BODY, n) for n in names]
        self.clutter_geoms = [oid(mujoco.mjtObj.mjOBJ_GEOM, n) for n in names]
        body = idx.object_body
        self.object_geoms = [g for g in range(model.ngeom) if model.geom_bodyid[g] == body]
        self.mass0 = float(model.body_mass[body])
        self.inertia0 = model.body_inertia[body].copy()
        self.cam_pos0 = model.cam_pos[idx.camera].copy()
        self.cam_quat0 = model.cam_quat[idx.camera].copy()
        self.spec = spec


class TwinPhysics:
    """Model, data, lock and the per-period step. Not a device itself: the devices share it."""

    def __init__(
        self, profile: Profile, render_size_px: tuple[int, int], seed: int, object_scale: float = 1.0
    ) -> None:
        self.profile = profile
        self.object = object_spec(profile.scene.object).scaled(object_scale)
        self.model = compile_model(profile, render_size_px, seed, self.object)
        self.data = mujoco.MjData(self.model)
        self._scratch = mujoco.MjData(self.model)
        self.idx = _index(self.model, self.object)
        self.rig = SceneRig(self.model, self.object, self.idx)
        self.lock = threading.RLock()
        self.period_s = float(profile.motion.period_s)
        self.substeps = max(1, round(self.period_s / self.model.opt.timestep))
        if abs(self.substeps * self.model.opt.timestep - self.period_s) > 1e-9:
            raise ConfigError(
                f"sim.physics_timestep_s = {self.model.opt.timestep} does not divide motion.period_s = "
                f"{self.period_s}: choose a physics step of the period divided by a whole number"
            )
        self.ticks = 0
        self._before: list[Hook] = []
        self._after: list[Hook] = []
        self.set_arm_joints(np.asarray(profile.arm.home_joints_rad, dtype=float))

    def add_hooks(self, before: Hook | None = None, after: Hook | None = None) -> None:
        with self.lock:
            if before is not None:
                self._before.append(before)
            if after is not None:
                self._after.append(after)

    def step_period(self) -> None:
        """Advance physics by one control period (hooks included)."""
        with self.lock:
            for hook in self._before:
                hook()
            mujoco.mj_step(self.model, self.data, nstep=self.substeps)
            self.ticks += 1
            for hook in self._after:
                hook()

    def mirror_period(self, time_s: float, qpos: np.ndarray) -> None:
        """Show a period stepped elsewhere (the twin's servo process): its joints and time, the frames
        the camera needs, and the after-period hooks (the camera's ticks). Nothing is stepped here."""
        with self.lock:
            period = time_s > self.data.time
            self.data.qpos[:] = qpos
            self.data.time = time_s
            mujoco.mj_kinematics(self.model, self.data)
            mujoco.mj_comPos(self.model, self.data)
            mujoco.mj_camlight(self.model, self.data)
            if period:  # an edit between periods (a teleport) is shown but is no period of its own
                self.ticks += 1
                for hook in self._after:
                    hook()

    @property
    def time_s(self) -> float:
        return float(self.data.time)

    # --- state access (callers hold the lock for consistent multi-field reads) -------------------

    def arm_joints(self) -> np.ndarray:
        return self.data.qpos[self.idx.arm_qpos].copy()

    def arm_joint_speeds(self) -> np.ndarray:
        return self.data.qvel[self.idx.arm_dof].copy()

    def set_arm_joints(self, q: np.ndarray) -> None:
        """Teleport the arm (zero speed) and point its servos at the same joints."""
        with self.lock:
            self.data.qpos[self.idx.arm_qpos] = q
            self.data.qvel[self.idx.arm_dof] = 0.0
            self.data.ctrl[self.idx.arm_actuators] = q
            mujoco.mj_forward(self.model, self.data)

    def tcp_speed_in_base(self) -> np.ndarray:
        """[vx, vy, vz, wx, wy, wz] of the TCP in the base (= world) frame, UR's TCP speed order.

        Computed on a scratch copy of the joints: after mj_step the data's derived quantities
        (site frames, body velocities) still describe the start of that step.
        """
        s, i = self._scratch, self.idx
        s.qpos[:] = self.data.qpos
        mujoco.mj_kinematics(self.model, s)
        mujoco.mj_comPos(self.model, s)
        jacp, jacr = np.zeros((3, self.model.nv)), np.zeros((3, self.model.nv))
        mujoco.mj_jacSite(self.model, s, jacp, jacr, i.tcp_site)
        qd = self.data.qvel[i.arm_dof]
        return np.concatenate([jacp[:, i.arm_dof] @ qd, jacr[:, i.arm_dof] @ qd])

    def object_pos_quat(self) -> tuple[np.ndarray, np.ndarray]:
        a = self.idx.object_qpos
        return self.data.qpos[a : a + 3].copy(), self.data.qpos[a + 3 : a + 7].copy()

    def set_object_pose(self, pos_m: np.ndarray, quat_wxyz: np.ndarray) -> None:
        with self.lock:
            a, v = self.idx.object_qpos, self.idx.object_dof
            self.data.qpos[a : a + 3] = pos_m
            self.data.qpos[a + 3 : a + 7] = quat_wxyz
            self.data.qvel[v : v + 6] = 0.0
            mujoco.mj_forward(self.model, self.data)

    def reset_keep_time(self) -> None:
        """Reset every state to the model's defaults; the clock keeps running (it never goes back)."""
        with self.lock:
            t = self.data.time
            mujoco.mj_resetData(self.model, self.data)
            self.data.time = t
            self.set_arm_joints(np.asarray(self.profile.arm.home_joints_rad, dtype=float))

    # --- drawn scenes -----------------------------------------------------------------------------

    def apply_scene(self, draw: SceneDraw) -> None:
        """Write ``draw`` into the model (lights, table, clutter, object, camera mount), under the lock.

        Textures change in ``model.tex_data`` only: renderers must upload them again (the camera's
        ``scene_version``). The object's size is the compiled one: ``draw.object_scale`` is not applied.
        The texture pixels are made before the lock is taken: the real-time clock steps meanwhile.
        """
        table_px = None
        if draw.table_texture != "plain":
            table_px = mjcf.table_texture_pixels(draw.table_texture, draw.table_rgb, draw.texture_seed)
        texture = self.rig.spec.texture(draw.object_rgb, draw.object_label)
        object_px = tx.texture_pixels(texture, np.random.default_rng(draw.texture_seed))
        with self.lock:
            self._apply_lights(draw)
            self._apply_table(draw, table_px)
            self._apply_clutter(draw)
            tx.write_texture(self.model, texture.name, object_px)
            self._apply_object(draw)
            self._apply_camera(draw)
            # the solver's constants follow the mass; the render's (model extent, centre) stay as compiled
            m = self.model
            extent, center, meansize = m.stat.extent, m.stat.center.copy(), m.stat.meansize
            mujoco.mj_setConst(m, self._scratch)
            m.stat.extent, m.stat.center, m.stat.meansize = extent, center, meansize
            mujoco.mj_forward(m, self.data)

    def _apply_lights(self, draw: SceneDraw) -> None:
        m = self.model
        for n, light in enumerate(self.rig.lights):
            on = n < draw.light_count
            m.light_active[light] = on
            if not on:
                continue
            pos = np.asarray(draw.light_positions_m[n])
            diffuse = light_rgb(draw.light_intensities[n], draw.light_temperature_k)
            m.light_pos[light] = pos
            m.light_dir[light] = light_dir(pos, draw.object_xy_m)
            m.light_diffuse[light] = diffuse
            if n == 0 and self.profile.scene.shadows:  # see mjcf._headlight_ambient
                m.vis.headlight.ambient = mjcf.KEY_AMBIENT * diffuse
            else:
                m.light_ambient[light] = mjcf.KEY_AMBIENT * diffuse if n == 0 else 0.0

    def _apply_table(self, draw: SceneDraw, pixels: np.ndarray | None) -> None:
        m, rig = self.model, self.rig
        if pixels is None:  # plain: the table's colour, no material (as a plain profile compiles it)
            m.geom_matid[rig.table_geom] = -1
            m.geom_rgba[rig.table_geom] = (*draw.table_rgb, 1.0)
            return
        tx.write_texture(m, mjcf.TABLE_TEXTURE, pixels)
        m.geom_matid[rig.table_geom] = rig.table_material
        m.geom_rgba[rig.table_geom] = (1.0, 1.0, 1.0, 1.0)
        specular, shininess = mjcf.SURFACES[draw.table_texture]
        m.mat_specular[rig.table_material] = specular
        m.mat_shininess[rig.table_material] = shininess

    def _apply_clutter(self, draw: SceneDraw) -> None:
        m = self.model
        for i, (body, geom) in enumerate(zip(self.rig.clutter_bodies, self.rig.clutter_geoms, strict=True)):
            if i >= len(draw.clutter):
                m.body_pos[body] = so.CLUTTER_PARK_M
                m.body_quat[body] = (1.0, 0.0, 0.0, 0.0)
                m.geom_rgba[geom, 3] = 0.0
                m.geom_contype[geom] = m.geom_conaffinity[geom] = 0
                m.body_contype[body] = m.body_conaffinity[body] = 0
                continue
            item = draw.clutter[i]
            m.body_pos[body] = item.rest_pos_m
            m.body_quat[body] = (np.cos(item.yaw_rad / 2), 0.0, 0.0, np.sin(item.yaw_rad / 2))
            m.geom_type[geom] = int(getattr(mujoco.mjtGeom, f"mjGEOM_{item.shape.upper()}"))
            m.geom_size[geom] = item.mj_size
            m.geom_aabb[geom] = (0.0, 0.0, 0.0, *item.half_extents_m)
            m.geom_rbound[geom] = item.bound_radius_m
            m.geom_rgba[geom] = (*item.rgb, 1.0)
            m.geom_contype[geom] = m.geom_conaffinity[geom] = 1
            m.body_contype[body] = m.body_conaffinity[body] = 1

    def _apply_object(self, draw: SceneDraw) -> None:
        m, rig, body = self.model, self.rig, self.idx.object_body
        m.body_mass[body] = rig.mass0 * draw.object_mass_scale
        m.body_inertia[body] = rig.inertia0 * draw.object_mass_scale
        m.geom_friction[rig.object_geoms, 0] = draw.object_friction

    def _apply_camera(self, draw: SceneDraw) -> None:
        m, rig, cam = self.model, self.rig, self.idx.camera
        m.cam_pos[cam] = rig.cam_pos0 + np.asarray(draw.mount_offset_m)
        tilt = np.asarray(draw.mount_tilt_rad, dtype=float)
        angle = float(np.linalg.norm(tilt))
        bump = np.array([1.0, 0.0, 0.0, 0.0])
        if angle > 0:
            mujoco.mju_axisAngle2Quat(bump, tilt / angle, angle)
        quat = np.zeros(4)
        mujoco.mju_mulQuat(quat, bump, rig.cam_quat0)
        m.cam_quat[cam] = quat
