"""The twin's physics inside the servo process (``arm_kind = "twin"``): the same loop as for the UR5e.

The child builds the twin's physics from the whole profile (same model, seed and drawn session scene as
the parent's copy), with the twin's arm and gripper on it. Its ``wait_period`` sleeps until the next
period boundary of the wall clock, steps physics one period and publishes the tick to the world ring
(``app/sim/world_ring.py``); so the 500 Hz servo loop and the physics it drives share nothing with the
parent's interpreter, where the camera renders and the network infers. The parent edits the world
(places the object, teleports the arm, draws a scene, moves the gripper) by requests between cycles.
"""

from __future__ import annotations

import logging
import os
import time
from dataclasses import dataclass
from typing import Any

import numpy as np

from app.config.schema import Profile
from app.errors import AppError, HardwareError
from app.hw.contracts import ArmState
from app.sim.world_ring import WorldRing, notify

log = logging.getLogger(__name__)

SPIN_S = 0.0003  # sleep until this close to the period boundary, then spin
MAX_LAG_S = 0.02  # further behind than this (a stalled machine): start the period grid again from now


@dataclass(frozen=True)
class TwinServoSpec:
    """What the child needs to build the same twin as the parent's copy."""

    profile: Profile
    seed: int
    object_scale: float
    world_name: str  # the world ring's shared memory
    tick_fd_conn: Any  # a Connection: its file descriptor carries one byte per tick
    session_draw: Any = None  # the session's drawn scene (randomize.per != "off"), applied at build


class TwinServoDriver:
    """The ``Arm`` the servo loop drives, on the twin's physics in this process."""

    def __init__(self, spec: TwinServoSpec) -> None:
        from app.sim.clock import FastClock
        from app.sim.twin import TwinPhysics
        from app.sim.twin_arm import TwinArm
        from app.sim.twin_gripper import TwinGripper

        profile = spec.profile
        # the parent renders; this copy only steps (the render size does not change the bodies)
        self.physics = physics = TwinPhysics(profile, (64, 48), spec.seed, spec.object_scale)
        self._clock = FastClock(physics)  # the gripper's own waits; nothing here waits on it
        self.arm = TwinArm(physics, self._clock, profile)
        self.gripper = TwinGripper(physics, self._clock, profile)
        self.period_s = physics.period_s
        with physics.lock:
            self.gripper.teleport(profile.gripper.open_width_mm)
        if spec.session_draw is not None:
            physics.apply_scene(spec.session_draw)
        self.world = WorldRing(spec.world_name)
        self._tick_conn = spec.tick_fd_conn
        self._tick_fd = spec.tick_fd_conn.fileno()
        os.set_blocking(self._tick_fd, False)
        self.tick = 0
        self.resyncs = 0
        self._anchor = time.perf_counter()
        self._k = 0
        self._publish()

    # --- the Arm contract (the servo loop's driver) --------------------------------------------------

    def read_state(self) -> ArmState:
        return self.arm.read_state()

    def servo_tcp(self, pose: np.ndarray) -> None:
        try:
            self.arm.servo_tcp(pose)
        except AppError as exc:  # a refused setpoint (IK branch jump): the loop latches it and stops
            raise HardwareError(str(exc)) from exc

    def wait_period(self) -> None:
        """Until the next period boundary, then one physics period, published."""
        self._k += 1
        deadline = self._anchor + self._k * self.period_s
        remaining = deadline - time.perf_counter()
        if remaining > SPIN_S:
            time.sleep(remaining - SPIN_S)
        while time.perf_counter() < deadline:
            pass
        if time.perf_counter() - deadline > MAX_LAG_S:
            self.resyncs += 1
            self._anchor, self._k = time.perf_counter(), 0
        self.physics.step_period()
        self.tick += 1
        self._publish()

    def stop(self) -> None:
        self.arm.stop()

    def set_free_drive(self, enabled: bool) -> None:
        self.arm.set_free_drive(enabled)

    def reconnect(self) -> None:
        """Nothing to reconnect: the twin's link cannot drop."""

    def close(self) -> None:
        self.arm.close()
        self.world.close()
        self._tick_conn.close()

    # --- the parent's edits --------------------------------------------------------------------------

    def handle(self, name: str, args: tuple) -> Any:
        """One edit of the world; returns the tick after which the parent's mirror shows it."""
        p = self.physics
        if name == "place_object":
            p.set_object_pose(np.asarray(args[0], float), np.asarray(args[1], float))
        elif name == "place_joints":
            self.arm.place_joints(np.asarray(args[0], float))
        elif name == "reset":
            with p.lock:
                p.reset_keep_time()
                self.arm.hold_joints(p.arm_joints())
                self.gripper.teleport(float(args[0]))
        elif name == "apply_scene":
            p.apply_scene(args[0])
        elif name == "grip_move":
            self.gripper.move(float(args[0]), float(args[1]), wait=False)
        elif name == "grip_stop":
            self.gripper.stop()
        elif name == "grip_teleport":
            with p.lock:
                self.gripper.teleport(float(args[0]))
        else:
            raise ValueError(f"unknown twin edit {name!r}")
        self.tick += 1  # a tick of its own (same time): the mirror shows the edit before the next step
        self._publish()
        return self.tick

    def _publish(self) -> None:
        g = self.gripper.read_state()
        grip = (g.width_mm, float(g.busy), float(g.grip_detected), g.target_force_n)
        with self.physics.lock:
            qpos = self.physics.data.qpos.copy()
            t = self.physics.time_s
        self.world.publish(self.tick, t, qpos, grip)
        notify(self._tick_fd)
