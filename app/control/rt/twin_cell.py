"""The twin with its physics in the servo process: ``build_servo_twin_cell(profile)`` (issue #17).

Built by ``app.cell_factory.build_twin`` when the profile asks for it.

With ``[arm] servo_process = true`` and the real-time clock, the twin runs as the real cell does: the
500 Hz loop (Ruckig follower -> the safety filter -> servo) in its own process, which here also owns
the physics it drives (``app/control/rt/twin_driver.py``), so rendering, inference and the UI in this
interpreter cannot stall a period. This side keeps a copy of the model that mirrors every tick
(``MirrorClock``) for the camera and the ground truth, and edits the world by requests:

- ``TwinServoLink``: the arm (the servo link) plus the world edits that concern it (teleports);
- ``GripperLink``: the gripper's commands by request, its state from the mirrored tick;
- ``ServoTwinCell``: ``TwinCell`` whose edits (place the object, reset, draw a scene) go to the child.
"""

from __future__ import annotations

import logging
import multiprocessing
from typing import Any

import numpy as np

from app.config.schema import Profile
from app.control.rt.link import ServoLink, std_streams_with_fds
from app.control.rt.twin_driver import TwinServoSpec
from app.errors import HardwareError
from app.hw.contracts import GripperState
from app.sim.cell import SETTLE_S, TwinCell
from app.sim.mirror import MirrorClock
from app.sim.randomize import SceneDraw, draw_scene
from app.sim.twin import TwinPhysics
from app.sim.twin_camera import TwinCamera
from app.sim.twin_gripper import check_command
from app.sim.world_ring import WorldRing

log = logging.getLogger(__name__)


class TwinServoLink(ServoLink):
    """The servo link of the twin: the ``Arm`` contract, teleports, and closing the mirror with it."""

    def __init__(self, profile: Profile, spec: TwinServoSpec, ring: WorldRing) -> None:
        super().__init__(profile, "twin", spec)
        self._ring = ring
        self.mirror: MirrorClock | None = None

    def edit(self, name: str, *args: Any) -> None:
        """One world edit in the child; returns once this side's mirror shows it."""
        tick = int(self.request(f"twin.{name}", *args))
        if self.mirror is not None:
            self.mirror.wait_tick(tick)

    def place_joints(self, joints_rad: np.ndarray) -> None:
        """Teleport the arm at rest (the child stops the follower first)."""
        self.edit("place_joints", np.asarray(joints_rad, dtype=float))

    def close(self) -> None:
        try:
            super().close()
        finally:
            if self.mirror is not None:
                self.mirror.close()
                self.mirror = None
            if self._ring is not None:
                self._ring.close()
                self._ring = None  # type: ignore[assignment]


class GripperLink:
    """Implements ``app.hw.contracts.Gripper`` on the twin's gripper in the servo process."""

    def __init__(self, link: TwinServoLink, clock: MirrorClock, profile: Profile) -> None:
        g = profile.gripper
        self._link, self._clock = link, clock
        self.max_width_mm, self.max_force_n = float(g.max_width_mm), float(g.max_force_n)
        self._timeout_s = float(g.timeout_s)
        self._closed = False

    def read_state(self) -> GripperState:
        width, busy, grip, force = self._clock.gripper
        return GripperState(
            timestamp_s=self._clock.gripper_time_s, width_mm=width, busy=bool(busy),
            grip_detected=bool(grip), target_force_n=force,
        )  # fmt: skip

    def move(self, width_mm: float, force_n: float, wait: bool = True) -> GripperState:
        check_command(width_mm, force_n, self.max_width_mm, self.max_force_n, self._closed)
        self._link.edit("grip_move", float(width_mm), float(force_n))
        if wait and not self._clock.wait_until(lambda: not self._clock.gripper[1], self._timeout_s):
            raise HardwareError(
                f"gripper still moving {self._timeout_s:.1f} s after a move to {width_mm:.1f} mm "
                f"(now at {self.read_state().width_mm:.1f} mm): check for an obstruction or raise "
                "gripper.timeout_s"
            )
        return self.read_state()

    def stop(self) -> None:
        self._link.edit("grip_stop")

    def close(self) -> None:
        self._closed = True

    def teleport(self, width_mm: float) -> None:
        self._link.edit("grip_teleport", float(width_mm))


class ServoTwinCell(TwinCell):
    """``TwinCell`` whose world edits are made in the servo process and then shown here."""

    @property
    def link(self) -> TwinServoLink:
        assert isinstance(self.arm, TwinServoLink)  # build_servo_twin_cell builds it so
        return self.arm

    def _place_object_at(self, pos_m: np.ndarray, quat_wxyz: np.ndarray) -> None:
        self.link.edit("place_object", np.asarray(pos_m, float), np.asarray(quat_wxyz, float))

    def reset(self) -> None:
        self.link.edit("reset", float(self.profile.gripper.open_width_mm))
        self.clock.sleep(SETTLE_S)

    def _apply(self, draw: SceneDraw) -> None:
        self.link.edit("apply_scene", draw)  # physics (clutter, mass, friction) in the child ...
        super()._apply(draw)  # ... and the look (lights, textures, mount) here, where it is rendered


def build_servo_twin_cell(profile: Profile, seed: int, size: tuple[int, int]) -> ServoTwinCell:
    """The twin cell of ``profile`` with its physics in the servo process (see the module docstring)."""
    session = draw_scene(profile, 0) if profile.randomize.per != "off" else None
    scale = session.object_scale if session else 1.0
    physics = TwinPhysics(profile, size, seed, scale)
    with std_streams_with_fds():  # the ring's resource tracker is spawned with our stderr (the TUI's)
        ring = WorldRing.create(physics.model.nq)
    reader, writer = multiprocessing.Pipe(duplex=False)
    spec = TwinServoSpec(profile, seed, scale, ring.name, writer, session)
    link = TwinServoLink(profile, spec, ring)
    try:
        link.start()
    except BaseException:
        ring.close()
        reader.close()
        raise
    finally:
        writer.close()  # the child holds its own end: its exit closes the pipe
    clock = MirrorClock(physics, ring, reader, physics.period_s)
    link.mirror = clock
    try:
        clock.start()
        gripper = GripperLink(link, clock, profile)
        camera = TwinCamera(physics, clock, profile, size, seed)
        cell = ServoTwinCell(physics, link, gripper, camera, clock, profile, seed)
        if session is not None:
            TwinCell._apply(cell, session)  # the child built its copy with the session's scene
    except BaseException:
        link.close()
        raise
    log.info(
        "twin cell: physics and the 500 Hz servo loop in the servo process (pid %s), object %s, "
        "camera %dx%d at %.0f fps", link.pid, physics.object.name, size[0], size[1], profile.camera.fps,
    )  # fmt: skip
    return cell
