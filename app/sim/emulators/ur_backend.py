"""Arm backends for the UR emulator: what physically follows the controller's joint targets.

The controller turns every command into one joint target per period; a backend follows it and reports the
actual joints. ``KinematicBackend`` follows exactly (no dynamics, deterministic). ``TwinBackend`` streams
the targets into the MuJoCo twin's arm, so contacts and the twin's servo dynamics show up on the wire.
"""

from __future__ import annotations

import logging
from typing import Protocol

import numpy as np

from app.config.schema import Profile
from app.errors import ConfigError
from app.geometry import matrix_to_pose
from app.kinematics import ur5e

log = logging.getLogger(__name__)


class ArmBackend(Protocol):
    name: str

    def actual(self) -> tuple[np.ndarray, np.ndarray]:
        """(joints_rad, joint_speeds_radps) measured after the last ``follow``."""

    def follow(self, q_target: np.ndarray, dt: float) -> None:
        """Track this joint target over one period of ``dt`` seconds."""

    def set_free_drive(self, enabled: bool) -> None: ...

    def place(self, joints_rad: np.ndarray) -> None:
        """Put the arm at these joints at rest (test set-up, or a hand-guided arm in free drive)."""

    def close(self) -> None: ...


class KinematicBackend:
    """Joint targets are tracked exactly: actual == target every period."""

    name = "kinematic"

    def __init__(self, home_joints_rad: np.ndarray):
        self._q = np.array(home_joints_rad, dtype=float)
        self._qd = np.zeros(6)

    def actual(self) -> tuple[np.ndarray, np.ndarray]:
        return self._q.copy(), self._qd.copy()

    def follow(self, q_target: np.ndarray, dt: float) -> None:
        q_target = np.asarray(q_target, dtype=float)
        self._qd = (q_target - self._q) / dt
        self._q = q_target.copy()

    def set_free_drive(self, enabled: bool) -> None:
        """Nobody pushes a kinematic arm: free drive just holds until ``place`` moves it."""

    def place(self, joints_rad: np.ndarray) -> None:
        self._q = np.array(joints_rad, dtype=float)
        self._qd = np.zeros(6)

    def close(self) -> None:
        pass


class TwinBackend:
    """Follows the targets with the MuJoCo twin's arm (``app.sim.build_twin_cell``), one physics period each.

    The twin runs on its fast clock, stepped by this backend once per controller cycle, so twin time and
    controller time advance together. Its arm takes TCP setpoints with the profile's tool offset, so each
    joint target goes through FK with that offset; the joints it reports are what RTDE publishes.
    """

    name = "twin"

    def __init__(self, profile: Profile, camera_size_px: tuple[int, int] | None = None):
        import dataclasses

        from app.sim import build_twin_cell

        fast = dataclasses.replace(profile, sim=dataclasses.replace(profile.sim, clock="fast"))
        # The twin's own camera is never read here; the offscreen buffer fits the emulator's camera stream.
        self._cell = build_twin_cell(fast, image_size_px=camera_size_px or (64, 48))
        self._arm = self._cell.arm
        self._t_flange_tcp = np.eye(4)
        self._t_flange_tcp[:3, 3] = np.asarray(profile.arm.tcp_offset_m, dtype=float)
        self._free_drive = False
        self._q = np.array(self._arm.read_state().joints_rad, dtype=float)
        self._qd = np.zeros(6)

    @property
    def twin_cell(self):
        """The twin behind this arm (the emulator's wrist camera renders its scene)."""
        return self._cell

    def actual(self) -> tuple[np.ndarray, np.ndarray]:
        return self._q.copy(), self._qd.copy()

    def follow(self, q_target: np.ndarray, dt: float) -> None:
        if not self._free_drive:
            self._arm.servo_tcp(matrix_to_pose(ur5e.forward(q_target) @ self._t_flange_tcp))
        self._arm.wait_period()
        q_new = np.array(self._arm.read_state().joints_rad, dtype=float)
        self._qd = (q_new - self._q) / dt
        self._q = q_new

    def set_free_drive(self, enabled: bool) -> None:
        self._free_drive = enabled
        self._arm.set_free_drive(enabled)

    def place(self, joints_rad: np.ndarray) -> None:
        self._arm.place_joints(np.asarray(joints_rad, dtype=float))
        self._q, self._qd = np.array(joints_rad, dtype=float), np.zeros(6)

    def close(self) -> None:
        self._cell.close()


def build_backend(name: str, profile: Profile, camera_size_px: tuple[int, int] | None = None) -> ArmBackend:
    if name == "kinematic":
        return KinematicBackend(np.asarray(profile.arm.home_joints_rad, dtype=float))
    if name == "twin":
        return TwinBackend(profile, camera_size_px)
    raise ConfigError(f"unknown UR emulator backend {name!r}: choose 'kinematic' or 'twin'")
