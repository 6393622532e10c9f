"""The narrow device contract shared by the MuJoCo twin and the real cell.

Poses cross it in the UR controller's own convention (base frame, metres, rotation vector), exactly
what RTDE's ``actual_TCP_pose`` reports, so a P0 saved on the twin or the real robot means the same.
Every state read is an immutable snapshot carrying a timestamp on the *cell clock*: ``time.monotonic()``
on the real cell, simulated time on the twin's fast clock. Frames carry their capture time on that
same clock, so a frame can be matched to the robot state at its instant.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, Protocol, runtime_checkable

import numpy as np


def _frozen_array(values) -> np.ndarray:
    arr = np.array(values, dtype=float)
    arr.setflags(write=False)
    return arr


@dataclass(frozen=True)
class ArmState:
    timestamp_s: float
    tcp_pose_in_base: np.ndarray  # (6,) [x, y, z, rx, ry, rz], m and rad (rotation vector)
    joints_rad: np.ndarray  # (6,)
    tcp_speed_in_base: np.ndarray = field(default_factory=lambda: _frozen_array(np.zeros(6)))
    robot_mode: str = "RUNNING"  # UR names: POWER_OFF, IDLE, RUNNING, ...
    safety_status: str = "NORMAL"  # NORMAL, PROTECTIVE_STOP, EMERGENCY_STOP, ...
    program_running: bool = True
    connected: bool = True

    def __post_init__(self) -> None:
        object.__setattr__(self, "tcp_pose_in_base", _frozen_array(self.tcp_pose_in_base))
        object.__setattr__(self, "joints_rad", _frozen_array(self.joints_rad))
        object.__setattr__(self, "tcp_speed_in_base", _frozen_array(self.tcp_speed_in_base))

    @property
    def motion_allowed(self) -> bool:
        return (
            self.connected
            and self.program_running
            and self.safety_status == "NORMAL"
            and self.robot_mode == "RUNNING"
        )


@dataclass(frozen=True)
class GripperState:
    timestamp_s: float
    width_mm: float  # between the fingertips (TCP offset already applied)
    busy: bool
    grip_detected: bool
    safety_error: bool = False
    target_force_n: float = 0.0  # the RG6 measures no force: this is the commanded value


@dataclass(frozen=True)
class Frame:
    image: np.ndarray  # (H, W, 3) uint8, RGB
    timestamp_s: float  # capture instant on the cell clock
    seq: int  # increases by one per captured frame

    def age_s(self, now_s: float) -> float:
        return now_s - self.timestamp_s


@runtime_checkable
class Clock(Protocol):
    """The cell's clock. On the twin's fast clock, sleeping advances the simulation."""

    def now(self) -> float: ...

    def sleep(self, duration_s: float) -> None: ...


@runtime_checkable
class Arm(Protocol):
    """A 6-axis arm commanded by streaming TCP setpoints at the controller period."""

    @property
    def period_s(self) -> float:
        """The controller cycle (0.002 s on a UR e-Series)."""
        ...

    def read_state(self) -> ArmState: ...

    def servo_tcp(self, tcp_pose_in_base: np.ndarray) -> None:
        """Send one TCP setpoint; it takes effect over the next period. Only the safety filter calls it."""

    def wait_period(self) -> None:
        """Block until the next control cycle (on the twin's fast clock this advances physics)."""

    def stop(self) -> None:
        """Stop streaming, decelerate and hold the current pose (servoStop on the UR)."""

    def set_free_drive(self, enabled: bool) -> None: ...

    def close(self) -> None: ...


@runtime_checkable
class Gripper(Protocol):
    max_width_mm: float
    max_force_n: float

    def read_state(self) -> GripperState: ...

    def move(self, width_mm: float, force_n: float, wait: bool = True) -> GripperState:
        """Move the fingers to ``width_mm`` with at most ``force_n``; with ``wait`` block until not busy
        (raises HardwareError on timeout) and return the final state."""

    def stop(self) -> None: ...

    def close(self) -> None: ...


@runtime_checkable
class Camera(Protocol):
    width_px: int
    height_px: int

    def latest(self) -> Frame | None:
        """The newest frame, or None before the first one."""

    def wait_newer(self, seq: int, timeout_s: float) -> Frame:
        """Block until a frame with ``frame.seq > seq`` exists; HardwareError on timeout."""

    def close(self) -> None: ...


@runtime_checkable
class GroundTruth(Protocol):
    """The twin's ground truth: which object it shows, where it really is, and placing it (trials)."""

    @property
    def object_name(self) -> str: ...

    def object_pose_in_base(self) -> np.ndarray:
        """UR pose [x, y, z, rx, ry, rz] of the object centre in the base frame."""
        ...

    @property
    def object_size_m(self) -> np.ndarray:
        """Full extents (x, y, z) of the object in its own frame, metres."""
        ...

    def place_object(self, xy_m: np.ndarray, yaw_rad: float) -> None:
        """Stand the object upright on the table at ``xy_m`` (base frame), turned by ``yaw_rad``."""
        ...

    def camera_pose_in_base(self) -> np.ndarray:
        """4x4 pose of the wrist camera now: it looks along its -z axis, image x right, image y up."""
        ...

    def reset_arm(self) -> None:
        """Put the arm back at its home joints (the twin's stand-in for an operator recovering it)."""
        ...

    def set_joints(self, joints_rad: Any, settle_s: float = ...) -> None:
        """Teleport the arm to ``joints_rad`` at rest, then let the scene settle ``settle_s``."""
        ...

    def show_scene(self, k: int) -> Any:
        """Draw scene ``k`` of the profile's ``[randomize]`` ranges and show it (lights, table, clutter,
        object look, camera mount and sensor); the same ``k`` gives the same images."""
        ...

    @property
    def grasp_yaw_symmetry_deg(self) -> float:
        """The smallest turn of the object about the vertical that the gripper cannot tell from none
        (the cube 90, round objects 0 = any): the paper's yaw accuracy is measured modulo it."""
        ...

    def clutter_footprints(self) -> list[tuple[float, float, float]]:
        """(x, y, radius) in the base frame of each other thing on the table now: the discs that hold
        them (a trial placement keeps the open fingers clear of them)."""
        ...


@dataclass
class Cell:
    """The devices of one cell, built from a profile. Close in a fixed order: camera, gripper, arm.

    ``truth`` is what only a simulation knows (the twin); None on the real cell, where the operator
    places the object and nobody knows its exact pose.
    """

    arm: Arm
    gripper: Gripper
    camera: Camera
    clock: Clock
    kind: str  # "sim" or "real"
    truth: GroundTruth | None = None

    def close(self) -> None:
        for device in (self.camera, self.gripper, self.arm):
            device.close()
