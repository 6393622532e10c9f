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
from app.sim import mjcf_arm as arm
from app.sim.mjcf import compile_model, object_body_name, object_joint_name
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


class TwinPhysics:
    """Model, data, lock and the per-period step. Not a device itself: the devices share it."""

    def __init__(self, profile: Profile, render_size_px: tuple[int, int], seed: int) -> None:
        self.profile = profile
        self.object = object_spec(profile.scene.object)
        self.model = compile_model(profile, render_size_px, seed)
        self.data = mujoco.MjData(self.model)
        self._scratch = mujoco.MjData(self.model)
        self.idx = _index(self.model, self.object)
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
