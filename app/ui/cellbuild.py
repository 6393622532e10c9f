"""Build the session's cell from a profile, one device at a time, so the header can show each link.

Both cells come from :mod:`app.cell_factory`, as for the CLI. The twin runs on the real-time clock (the
arm moves at wall-clock pace in front of the operator) and renders at the size collection stores
(``app.workflows.dataset_runs.render_size_px``); its camera is read through a
:class:`~app.ui.frame_relay.FrameRelay`, so no control loop renders. The real cell connects arm, gripper
and camera separately (``connect_device``): a device that does not answer becomes an ``Offline*``
stand-in whose every use raises HardwareError with the connect error, so the rest of the cell stays
usable and the operator sees which link is down. Every arm is the factory's guarded arm
(:class:`app.control.motion.GuardedArm`) whose stop latch is the session's stop event.
"""

from __future__ import annotations

import logging
import threading
from dataclasses import dataclass, field
from typing import Any, NoReturn

import numpy as np

from app.cell_factory import MonotonicClock, OpenedCell, connect_device, device_address, guard_arm, open_cell
from app.config.schema import Profile
from app.control.motion import GuardedArm
from app.errors import AppError, HardwareError
from app.hw.contracts import ArmState, Frame, GripperState
from app.ui.frame_relay import FrameRelay
from app.workflows.dataset_runs import render_size_px

log = logging.getLogger(__name__)

DEVICES = ("arm", "gripper", "camera")


@dataclass
class DeviceLink:
    state: str = "connecting"  # connecting, connected, offline, closed
    detail: str = ""


@dataclass
class SessionCell:
    cell: OpenedCell  # cell.arm is the guarded arm
    links: dict[str, DeviceLink] = field(default_factory=dict)

    @property
    def gate(self) -> GuardedArm:
        """The cell's guarded arm: every setpoint, the stop latch."""
        return self.cell.guard

    def close(self) -> None:
        """Camera, gripper, then the arm; a failing close does not keep the others open."""
        for name in ("camera", "gripper", "arm"):
            device = getattr(self.cell, name)
            try:
                device.close()
            except Exception:  # closing is best effort: log and go on to the next device
                log.exception("closing the %s failed", name)
            self.links[name] = DeviceLink("closed", "")


def realtime_profile(profile: Profile) -> Any:
    """The twin profile on the wall-clock pace (the UI never runs the fast clock)."""
    return profile.with_overrides(
        {"sim": {"clock": "realtime"}}, reason="the UI runs the twin on the wall clock"
    )


def build_session_cell(profile: Profile, stop_event: threading.Event) -> SessionCell:
    if profile.kind == "sim":
        return _build_twin(profile, stop_event)
    return _connect_real(profile, stop_event)


def _build_twin(profile: Profile, stop_event: threading.Event) -> SessionCell:
    opened = open_cell(
        realtime_profile(profile), image_size_px=render_size_px(profile), stop_event=stop_event
    )
    opened.camera = FrameRelay(opened.camera)  # no control loop renders a twin frame in its own thread
    links = {name: DeviceLink("connected", "twin") for name in DEVICES}
    return SessionCell(opened, links)


def _connect_real(profile: Profile, stop_event: threading.Event) -> SessionCell:
    """Each device on its own (``app.cell_factory.connect_device``), in the factory's order."""
    links: dict[str, DeviceLink] = {}
    devices = {}
    for name in DEVICES:
        try:
            devices[name] = connect_device(profile, name)
        except AppError as exc:
            log.error("%s not connected: %s", name, exc)
            links[name] = DeviceLink("offline", str(exc))
            devices[name] = OFFLINE[name](str(exc), profile)
        else:
            links[name] = DeviceLink("connected", device_address(profile, name))
    cell = OpenedCell(
        arm=guard_arm(devices["arm"], profile, stop_event), gripper=devices["gripper"],
        camera=devices["camera"], clock=MonotonicClock(), kind="real",
    )  # fmt: skip
    return SessionCell(cell, links)


class _Offline:
    """A device that did not connect: every use says why and what to do."""

    what = "device"

    def __init__(self, reason: str, profile: Profile) -> None:
        self.reason = reason
        self.profile = profile

    def _raise(self) -> NoReturn:
        raise HardwareError(
            f"the {self.what} is not connected ({self.reason}); fix the link and restart the UI"
        )

    def stop(self) -> None:
        pass  # nothing moves

    def close(self) -> None:
        pass


class OfflineArm(_Offline):
    what = "arm"

    def __init__(self, reason: str, profile: Profile) -> None:
        super().__init__(reason, profile)
        self.period_s = float(profile.motion.period_s)

    def read_state(self) -> ArmState:
        self._raise()

    def servo_tcp(self, tcp_pose_in_base: np.ndarray) -> None:
        self._raise()

    def wait_period(self) -> None:
        self._raise()

    def set_free_drive(self, enabled: bool) -> None:
        self._raise()


class OfflineGripper(_Offline):
    what = "gripper"

    def __init__(self, reason: str, profile: Profile) -> None:
        super().__init__(reason, profile)
        self.max_width_mm = float(profile.gripper.max_width_mm)
        self.max_force_n = float(profile.gripper.max_force_n)

    def read_state(self) -> GripperState:
        self._raise()

    def move(self, width_mm: float, force_n: float, wait: bool = True) -> GripperState:
        self._raise()


class OfflineCamera(_Offline):
    what = "camera"

    def __init__(self, reason: str, profile: Profile) -> None:
        super().__init__(reason, profile)
        self.width_px = int(profile.camera.width_px)
        self.height_px = int(profile.camera.height_px)

    def latest(self) -> Frame | None:
        self._raise()

    def wait_newer(self, seq: int, timeout_s: float) -> Frame:
        self._raise()


OFFLINE = {"arm": OfflineArm, "gripper": OfflineGripper, "camera": OfflineCamera}
