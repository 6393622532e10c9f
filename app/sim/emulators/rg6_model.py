"""The RG6 finger model behind the Modbus emulator: pure state and time, no sockets.

Widths are in mm, times in emulator seconds (wall seconds times ``time_scale``). The linkage is a one-link
arc: each finger swings about a pivot, half the aluminium width is ``L sin(phi)`` and the finger turns at a
constant angular speed, so the aperture moves fastest near closed and slowest near open, like the real
linkage. ``L`` and the angular speed come from OnRobot's finger-joint range (1.1928 rad) and the
~1.4 s full stroke (see docs: rg6_modbus.md section 9).

Behaviour reproduced from the connectivity guide: grip is ignored while busy, stop is always accepted,
busy rises a little after the command (the race every driver must handle), closing on an object stops at
the object with grip detected, and a safety error refuses motion until a power cycle.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from dataclasses import dataclass

RG6_MAX_WIDTH_MM = 160.0
RG6_MAX_FORCE_N = 120.0
FINGER_JOINT_RANGE_RAD = 1.1928
# Pivot-to-fingertip length that makes 2 L sin(range) equal the 160 mm stroke.
FINGER_LENGTH_MM = RG6_MAX_WIDTH_MM / 2.0 / math.sin(FINGER_JOINT_RANGE_RAD)
FAULTS = ("none", "silent", "safety")  # the emulator's fault switches (see rg6_server)


@dataclass(frozen=True)
class FingerTiming:
    stroke_time_s: float = 1.4  # full 160 -> 0 mm at the mechanism's top angular speed
    busy_delay_s: float = 0.020  # busy rises this long after a grip command (assumption, see the notes)
    contact_settle_s: float = 0.10  # force build-up after contact, still busy
    end_settle_s: float = 0.03  # busy stays up this long after reaching the target


@dataclass(frozen=True)
class FingerReadout:
    """One instant of the gripper, in mm, as the registers report it."""

    width_mm: float  # between the aluminium fingers (register 267)
    width_with_offset_mm: float  # between the fingertips (register 275)
    fingertip_offset_mm: float  # register 258
    depth_mm: float  # register 263, relative to fully closed
    relative_depth_mm: float  # register 264, relative to where the latest motion started
    busy: bool
    grip_detected: bool
    safety_error: bool


@dataclass
class _Motion:
    command_t: float
    start_phi: float
    end_phi: float  # where the fingers stop: the target, or the object
    contact: bool


def phi_of_width(width_mm: float) -> float:
    half = min(max(width_mm, 0.0), RG6_MAX_WIDTH_MM) / 2.0
    return math.asin(min(half / FINGER_LENGTH_MM, 1.0))


def width_of_phi(phi: float) -> float:
    return 2.0 * FINGER_LENGTH_MM * math.sin(phi)


def depth_of_phi(phi: float) -> float:
    # The fingertip retreats toward the body as the finger swings open (sign: assumption, no source).
    return -FINGER_LENGTH_MM * (1.0 - math.cos(phi))


class RG6FingerModel:
    """Finger state of one RG6, evaluated lazily at the emulator clock's current time."""

    def __init__(
        self,
        timing: FingerTiming | None = None,
        *,
        start_width_mm: float = RG6_MAX_WIDTH_MM,
        object_width_mm: float | None = None,
        time_scale: float = 1.0,
        wall_clock: Callable[[], float] = time.monotonic,
    ) -> None:
        if time_scale <= 0:
            raise ValueError(f"time_scale must be > 0, got {time_scale}")
        self.timing = timing or FingerTiming()
        self.time_scale = float(time_scale)
        self._wall_clock = wall_clock
        self._wall_origin = wall_clock()
        self.object_width_mm = object_width_mm
        self.safety_error = False
        self.fingertip_offset_mm = 0.0
        self._omega_radps = FINGER_JOINT_RANGE_RAD / self.timing.stroke_time_s
        phi = phi_of_width(start_width_mm)
        self._motion = _Motion(command_t=-1e9, start_phi=phi, end_phi=phi, contact=False)

    def now(self) -> float:
        return (self._wall_clock() - self._wall_origin) * self.time_scale

    # --- commands ---------------------------------------------------------------------------------------

    def grip(self, target_width_mm: float, with_offset: bool) -> bool:
        """Start a motion to ``target_width_mm``; False when ignored (busy or safety error)."""
        t = self.now()
        if self.safety_error or self._busy_at(t):
            return False
        phi_now = self._phi_at(t)
        aluminium_target = target_width_mm + (2.0 * self.fingertip_offset_mm if with_offset else 0.0)
        end_phi = phi_of_width(aluminium_target)
        contact = False
        contact_phi = self._object_contact_phi(phi_now)
        if contact_phi is not None and end_phi < contact_phi:
            end_phi, contact = contact_phi, True
        self._motion = _Motion(command_t=t, start_phi=phi_now, end_phi=end_phi, contact=contact)
        return True

    def stop(self) -> None:
        t = self.now()
        phi = self._phi_at(t)
        reached = self._reach_time() <= t
        self._motion = _Motion(
            command_t=-1e9, start_phi=phi, end_phi=phi, contact=self._motion.contact and reached
        )

    def set_fingertip_offset(self, offset_mm: float) -> None:
        self.fingertip_offset_mm = float(offset_mm)

    # --- readout ----------------------------------------------------------------------------------------

    def readout(self) -> FingerReadout:
        t = self.now()
        phi = self._phi_at(t)
        width = width_of_phi(phi)
        return FingerReadout(
            width_mm=width,
            width_with_offset_mm=width - 2.0 * self.fingertip_offset_mm,
            fingertip_offset_mm=self.fingertip_offset_mm,
            depth_mm=depth_of_phi(phi),
            relative_depth_mm=depth_of_phi(phi) - depth_of_phi(self._motion.start_phi),
            busy=self._busy_at(t),
            grip_detected=self._motion.contact and t >= self._reach_time(),
            safety_error=self.safety_error,
        )

    # --- internals --------------------------------------------------------------------------------------

    def _object_contact_phi(self, phi_now: float) -> float | None:
        """Finger angle at which closing meets the object, if one sits between the fingers."""
        if self.object_width_mm is None:
            return None
        contact_width = self.object_width_mm + 2.0 * self.fingertip_offset_mm
        if width_of_phi(phi_now) < contact_width - 0.05:
            return None  # fingers already narrower than the object: it cannot be between them
        return phi_of_width(contact_width)

    def _start_time(self) -> float:
        return self._motion.command_t + self.timing.busy_delay_s

    def _reach_time(self) -> float:
        travel = abs(self._motion.end_phi - self._motion.start_phi) / self._omega_radps
        return self._start_time() + travel

    def _busy_at(self, t: float) -> bool:
        settle = self.timing.contact_settle_s if self._motion.contact else self.timing.end_settle_s
        return self._start_time() <= t < self._reach_time() + settle

    def _phi_at(self, t: float) -> float:
        m = self._motion
        if t <= self._start_time():
            return m.start_phi
        if t >= self._reach_time():
            return m.end_phi
        step = self._omega_radps * (t - self._start_time())
        return m.start_phi + math.copysign(step, m.end_phi - m.start_phi)
