"""Build the twin cell from a profile: ``build_twin_cell(profile) -> TwinCell``.

A ``TwinCell`` holds the devices of the contract (``.arm .gripper .camera .clock``; ``.as_cell()``
gives the plain ``Cell``, with the twin as its ``GroundTruth``) and the twin-only helpers that resets
and scene randomisation need: ``show_scene(k)`` shows drawn scene k (app/sim/randomize.py) without
recompiling the model.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any

import numpy as np

from app.config.schema import Profile
from app.errors import SafetyError
from app.geometry import matrix_to_pose, quat_to_matrix
from app.hw.contracts import Cell
from app.kinematics import JOINT_LIMITS_RAD
from app.sim.clock import FastClock, RealtimeClock
from app.sim.mjcf import object_quat_wxyz
from app.sim.randomize import SceneDraw, draw_scene, static_clutter
from app.sim.twin import TwinPhysics
from app.sim.twin_arm import TwinArm
from app.sim.twin_camera import TwinCamera
from app.sim.twin_gripper import TwinGripper

if TYPE_CHECKING:
    from app.sim.mirror import MirrorClock

log = logging.getLogger(__name__)

SETTLE_S = 0.05  # after a teleport, let contacts and servos settle this long


@dataclass
class TwinCell:
    physics: TwinPhysics
    # or, with the physics in the servo process, its link and gripper link (app/control/rt/twin_cell.py)
    arm: TwinArm | Any
    gripper: TwinGripper | Any
    camera: TwinCamera
    clock: FastClock | RealtimeClock | MirrorClock
    profile: Profile
    seed: int
    scene_draw: SceneDraw | None = field(default=None)  # the scene shown now; None: the profile's own

    kind = "sim"

    @property
    def truth(self) -> TwinCell:
        """The twin is its own ground truth (``app.hw.contracts.GroundTruth``), as in ``as_cell()``."""
        return self

    def as_cell(self) -> Cell:
        """The contract view; its ``close()`` closes camera, gripper, then the arm (and the clock)."""
        return Cell(
            arm=self.arm, gripper=self.gripper, camera=self.camera, clock=self.clock, kind="sim", truth=self
        )

    @property
    def object_name(self) -> str:
        return self.physics.object.name

    @property
    def grasp_yaw_symmetry_deg(self) -> float:
        return float(self.physics.object.grasp_yaw_symmetry_deg)

    @property
    def object_size_m(self) -> np.ndarray:
        """Full extents (x, y, z) of the object in its own frame, metres."""
        return np.array(self.physics.object.size_m)

    def object_pose_in_base(self) -> np.ndarray:
        """UR-convention pose [x, y, z, rx, ry, rz] of the object centre in the base frame."""
        with self.physics.lock:
            pos, quat = self.physics.object_pos_quat()
        t = np.eye(4)
        t[:3, :3] = quat_to_matrix(quat)
        t[:3, 3] = pos
        return matrix_to_pose(t)

    def camera_pose_in_base(self) -> np.ndarray:
        """4x4 pose of the wrist camera (MuJoCo's convention: it looks along -z, image y up)."""
        with self.physics.lock:
            cam = self.physics.idx.camera
            t = np.eye(4)
            t[:3, :3] = np.array(self.physics.data.cam_xmat[cam]).reshape(3, 3)
            t[:3, 3] = self.physics.data.cam_xpos[cam]
        return t

    def place_object(self, xy_m, yaw_rad: float) -> None:
        """Stand the object upright on the table at ``xy_m`` (base frame) turned by ``yaw_rad``."""
        x, y = (float(v) for v in xy_m)
        pos = np.array([x, y, self.physics.object.rest_height_m + 1e-4])
        self._place_object_at(pos, object_quat_wxyz(float(yaw_rad)))

    def _place_object_at(self, pos_m: np.ndarray, quat_wxyz: np.ndarray) -> None:
        self.physics.set_object_pose(pos_m, quat_wxyz)

    def set_joints(self, joints_rad, settle_s: float = SETTLE_S) -> None:
        """Teleport the arm to ``joints_rad`` and hold it there, then let the scene settle."""
        q = np.asarray(joints_rad, dtype=float)
        if q.shape != (6,) or not np.all(np.isfinite(q)):
            raise SafetyError(f"set_joints got {q.tolist()}: give 6 finite joint angles in rad")
        outside = (q < JOINT_LIMITS_RAD[:, 0]) | (q > JOINT_LIMITS_RAD[:, 1])
        if np.any(outside):
            raise SafetyError(
                f"set_joints {np.round(q, 4).tolist()} rad is outside the UR5e joint limits at joint(s) "
                f"{(np.flatnonzero(outside) + 1).tolist()}: wrap the angles into the limits"
            )
        self.arm.place_joints(q)
        self.clock.sleep(settle_s)

    def reset_arm(self) -> None:
        """The arm back at the profile's home joints (``GroundTruth.reset_arm``)."""
        self.set_joints(self.profile.arm.home_joints_rad)

    def reset(self) -> None:
        """Arm at home, gripper open, object at the profile's place; the cell clock keeps running."""
        assert isinstance(self.arm, TwinArm) and isinstance(self.gripper, TwinGripper)  # ServoTwinCell's own
        with self.physics.lock:
            self.physics.reset_keep_time()
            self.arm.hold_joints(self.physics.arm_joints())
            self.gripper.teleport(self.profile.gripper.open_width_mm)
        self.clock.sleep(SETTLE_S)

    def clutter_footprints(self) -> list[tuple[float, float, float]]:
        """(x, y, radius) of each clutter item shown now: the drawn scene's, else the profile's own."""
        items = (
            self.scene_draw.clutter
            if self.scene_draw is not None
            else static_clutter(self.profile, self.seed)
        )
        return [(float(i.xy_m[0]), float(i.xy_m[1]), float(i.footprint_radius_m)) for i in items]

    def show_scene(self, k: int) -> SceneDraw:
        """Draw scene ``k`` of the profile's [randomize] ranges around the object where it stands and show
        it: lights, table, clutter, object colour, label, mass and friction, camera mount and sensor.

        Drawn even with ``randomize.per = "off"``. The object's size stays the compiled one (it is drawn
        per session, see ``build_twin_cell``).
        """
        with self.physics.lock:
            xy = self.physics.object_pos_quat()[0][:2]
        draw = draw_scene(self.profile, k, object_xy_m=tuple(xy))
        self._apply(draw)
        return draw

    def _apply(self, draw: SceneDraw) -> None:
        self.physics.apply_scene(draw)
        self.camera._renderer.scene_version += 1  # every renderer uploads the rewritten textures
        self.camera.apply_sensor(
            exposure_gain=draw.exposure_gain, white_balance_k=draw.white_balance_k, noise_std=draw.noise_std
        )
        self.camera.set_light_temperature(draw.light_temperature_k)
        self.scene_draw = draw

    def close(self) -> None:
        self.as_cell().close()


def build_twin_cell(
    profile: Profile, seed: int | None = None, image_size_px: tuple[int, int] | None = None
) -> TwinCell:
    """The twin cell of ``profile`` (its [sim] clock decides fast or real-time), all in this process;
    ``app.cell_factory.build_twin`` puts the physics in the servo process when the profile asks.

    ``seed`` (default ``scene.seed``) fixes textures and camera noise; with the fast clock a run
    repeats exactly. ``image_size_px`` (width, height) renders smaller images than the profile's
    camera for fast collection: the vertical field of view stays the profile's. With ``randomize.per``
    other than "off" the cell shows drawn scene 0 (the session's), its object scale compiled in.
    """
    seed = int(profile.scene.seed if seed is None else seed)
    size = image_size_px or (profile.camera.width_px, profile.camera.height_px)
    size = (int(size[0]), int(size[1]))
    session = draw_scene(profile, 0) if profile.randomize.per != "off" else None
    physics = TwinPhysics(profile, size, seed, session.object_scale if session else 1.0)
    clock = RealtimeClock(physics) if profile.sim.clock == "realtime" else FastClock(physics)
    arm = TwinArm(physics, clock, profile, on_close=clock.close)
    gripper = TwinGripper(physics, clock, profile)
    camera = TwinCamera(physics, clock, profile, size, seed)
    cell = TwinCell(physics, arm, gripper, camera, clock, profile, seed)
    with physics.lock:
        gripper.teleport(profile.gripper.open_width_mm)
    if session is not None:
        cell._apply(session)
    clock.start()
    log.info(
        "twin cell: %s clock, object %s, camera %dx%d at %.0f fps",
        profile.sim.clock,
        physics.object.name,
        size[0],
        size[1],
        profile.camera.fps,
    )
    return cell
