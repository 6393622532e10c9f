"""The one place that builds a cell from a profile: ``open_cell(profile) -> OpenedCell``.

Every cell's arm is the one guarded arm (``app.control.motion.GuardedArm``: the stop latch and the safety
filter in front of the driver), built here once from the profile; every front end moves through it.

- ``kind = "sim"``: the MuJoCo twin (``build_twin``) behind the contracts; the ``TwinCell`` (object pose,
  teleports, scene) stays reachable as ``cell.twin``.
- ``kind = "real"``: the UR5e over RTDE, the RG6 over Modbus TCP and the camera, connected in that order
  with the cell's ``MonotonicClock`` (the clock the drivers stamp states and frames with). A device that
  does not connect raises an error naming the device and its address, after closing what was opened.

``profile_for_object(profile, name)`` makes the twin show the object a command names.
Front ends that want each link separately (the TUI, the doctor) call ``connect_device(profile, name)``.
Drivers are imported on use, so building the twin never loads ur_rtde or pymodbus.
"""

from __future__ import annotations

import contextlib
import dataclasses
import logging
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

from app.config.schema import Profile
from app.control.motion import GuardedArm
from app.errors import ConfigError, HardwareError
from app.hw.contracts import Arm, Cell

if TYPE_CHECKING:
    from app.sim import TwinCell

log = logging.getLogger(__name__)

REAL_DEVICES = ("arm", "gripper", "camera")  # connect order; Cell.close() goes the other way


class MonotonicClock:
    """The real cell's clock (``app.hw.contracts.Clock``): ``time.monotonic()``."""

    realtime = True

    def now(self) -> float:
        return time.monotonic()

    def sleep(self, duration_s: float) -> None:
        time.sleep(max(0.0, duration_s))


def profile_for_object(profile: Profile, object_name: str | None) -> Any:
    """The profile whose twin shows ``object_name`` (one of the twin's objects); as it is on the real cell,
    whose scene is whatever stands on the table. A command naming another object than the profile's
    ``scene.object`` must not run the twin's cube against a prism's P0 and models."""
    if profile.kind != "sim" or not object_name or object_name == profile.scene.object:
        return profile
    from app.config.schema import SceneConfig

    choices = next(f for f in dataclasses.fields(SceneConfig) if f.name == "object").metadata["choices"]
    if object_name not in choices:
        raise ConfigError(
            f"the twin has no object {object_name!r}: it can show {', '.join(choices)}; name one of them, "
            "or use a real-cell profile for other objects"
        )
    return profile.with_overrides(
        {"scene": {"object": object_name}}, reason=f"the command's object {object_name!r}"
    )


@dataclass
class OpenedCell(Cell):
    """A ``Cell`` whose arm is the guarded arm, plus, on the twin, the ``TwinCell`` it came from (None on
    the real cell)."""

    twin: Any = None

    @property
    def guard(self) -> GuardedArm:
        assert isinstance(self.arm, GuardedArm)  # open_cell and guard_cell build it so
        return self.arm


GuardType = Callable[..., GuardedArm]  # (arm, safety, stop_event) -> the guard: GuardedArm or a subclass


def guard_arm(
    arm: Arm, profile: Profile, stop_event: threading.Event | None = None, guard_type: GuardType | None = None
) -> GuardedArm:
    """The one guarded arm of a cell: ``arm`` behind the stop latch (``stop_event``, a new one if None)
    and the profile's safety filter. ``guard_type``: a subclass that also records (the dry runs')."""
    if isinstance(arm, GuardedArm):
        raise ConfigError("this arm is guarded already: pass the driver, not the guard")
    if guard_type is not None:
        return guard_type(arm, profile.safety, stop_event)
    return GuardedArm(arm, profile.safety, stop_event)


def guard_cell(
    cell: Cell | TwinCell, profile: Profile, stop_event: threading.Event | None = None,
    guard_type: GuardType | None = None,
) -> OpenedCell:  # fmt: skip
    """``cell``'s devices with its arm guarded (a cell built by hand: the twin of a test, the TUI's)."""
    twin = cell.truth if cell.kind == "sim" else None
    return OpenedCell(
        arm=guard_arm(cell.arm, profile, stop_event, guard_type), gripper=cell.gripper, camera=cell.camera,
        clock=cell.clock, kind=cell.kind, truth=cell.truth, twin=twin,
    )  # fmt: skip


def open_cell(
    profile: Profile, image_size_px: tuple[int, int] | None = None, stop_event: threading.Event | None = None
) -> OpenedCell:
    """The twin (rendering at ``image_size_px``, default the camera's) or the connected real cell, its
    arm guarded; ``stop_event`` is the stop latch's (a set event stops the arm and drops setpoints)."""
    if profile.kind == "sim":
        twin = build_twin(profile, profile.scene.seed, image_size_px=image_size_px)
        return OpenedCell(
            arm=guard_arm(twin.arm, profile, stop_event),
            gripper=twin.gripper,
            camera=twin.camera,
            clock=twin.clock,
            kind="sim",
            truth=twin,
            twin=twin,
        )
    opened: dict[str, Any] = {}
    try:
        for name in REAL_DEVICES:
            opened[name] = connect_device(profile, name)
    except BaseException:
        for device in reversed(list(opened.values())):  # a half-built cell must not keep the arm connected
            with contextlib.suppress(Exception):
                device.close()
        raise
    log.info("real cell open: %s", ", ".join(f"{n} {device_address(profile, n)}" for n in REAL_DEVICES))
    opened["arm"] = guard_arm(opened["arm"], profile, stop_event)
    return OpenedCell(clock=MonotonicClock(), kind="real", **opened)


def build_twin(
    profile: Profile, seed: int | None = None, image_size_px: tuple[int, int] | None = None
) -> TwinCell:
    """The twin cell of ``profile`` (``app.sim.build_twin_cell``); with ``arm.servo_process`` on the
    real-time clock, its physics and the 500 Hz servo loop in the servo process, as the real cell's loop
    (``app.control.rt.twin_cell``)."""
    if profile.arm.servo_process and profile.sim.clock == "realtime":
        from app.control.rt.twin_cell import build_servo_twin_cell

        seed = int(profile.scene.seed if seed is None else seed)
        size = image_size_px or (profile.camera.width_px, profile.camera.height_px)
        return build_servo_twin_cell(profile, seed, (int(size[0]), int(size[1])))
    from app.sim import build_twin_cell

    return build_twin_cell(profile, seed, image_size_px=image_size_px)


def device_address(profile: Profile, name: str) -> str:
    """Where a real device of ``profile`` is expected, as an operator would look for it."""
    if name == "arm":
        return f"UR5e at {profile.arm.host}"
    if name == "gripper":
        g = profile.gripper
        return f"RG6 at {g.host}:{g.port} unit {g.unit_id}"
    if name == "camera":
        c = profile.camera
        return f"{c.source} camera {c.device}"
    raise ConfigError(f"unknown cell device {name!r}: choose one of {', '.join(REAL_DEVICES)}")


def connect_device(profile: Profile, name: str) -> Any:
    """Connect one real device (``arm``, ``gripper`` or ``camera``) of ``profile``.

    Errors name the device and its address and keep the driver's reason: HardwareError when it does not
    answer, ConfigError when the profile cannot describe it.
    """
    what = f"the {name} ({device_address(profile, name)})"
    try:
        return _CONNECT[name](profile)
    except ConfigError as exc:
        raise ConfigError(f"{what} cannot be set up: {exc}") from exc
    except (HardwareError, OSError, RuntimeError) as exc:
        raise HardwareError(f"{what} did not connect: {exc}") from exc


def _connect_arm(profile: Profile) -> Any:
    if profile.arm.servo_process:  # the 500 Hz loop in its own process, the driver inside it
        from app.control.rt import ServoLink

        return ServoLink(profile).start()
    from app.hw.ur5e import UR5eArm

    arm = UR5eArm(profile.arm, profile.motion)
    arm.connect()
    return arm


def _connect_gripper(profile: Profile) -> Any:
    from app.hw.rg6 import RG6Gripper

    gripper = RG6Gripper(profile.gripper)
    gripper.connect()
    return gripper


def _open_camera(profile: Profile) -> Any:
    from app.hw.opencv_camera import OpenCvCamera

    return OpenCvCamera(profile.camera).open()


_CONNECT: dict[str, Callable[[Any], Any]] = {
    "arm": _connect_arm,
    "gripper": _connect_gripper,
    "camera": _open_camera,
}
