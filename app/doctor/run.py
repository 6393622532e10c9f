"""Running the doctor: each device of a profile opened on its own (one that does not answer does not
hide the others), or an open cell's devices, through the arm, gripper and camera checks in turn.
"""

from __future__ import annotations

import contextlib
from typing import Any

from app.cell_factory import (
    REAL_DEVICES,
    MonotonicClock,
    connect_device,
    device_address,
    guard_arm,
    open_cell,
)
from app.config.schema import Profile
from app.doctor.arm import check_arm
from app.doctor.camera import CAMERA_WINDOW_S, check_camera
from app.doctor.gripper import check_gripper
from app.doctor.latency import check_camera_latency
from app.doctor.report import DeviceCheck, DoctorReport
from app.errors import AppError
from app.hw.contracts import Cell


def run_doctor(
    profile: Profile,
    move: bool = False,
    camera_window_s: float = CAMERA_WINDOW_S,
    camera_latency: bool = False,
    image_size_px: tuple[int, int] | None = None,
) -> DoctorReport:
    """Open every device of ``profile`` separately, check it (and move it with ``move``; sway it and
    measure the camera's latency with ``camera_latency``), close it. ``image_size_px``: the twin's
    render size (default the camera's)."""
    if profile.kind == "sim":
        cell = open_cell(profile, image_size_px)
        try:
            twin_checks = [DeviceCheck(name, f"twin {name}", reachable=True) for name in REAL_DEVICES]
            return diagnose_cell(cell, profile, move, twin_checks, camera_window_s, camera_latency)
        finally:
            cell.close()
    checks = []
    devices: dict[str, Any] = {"clock": MonotonicClock()}
    for name in REAL_DEVICES:
        check = DeviceCheck(name, device_address(profile, name))
        checks.append(check)
        try:
            device = connect_device(profile, name)
            devices[name] = guard_arm(device, profile) if name == "arm" else device
            check.reachable = True
        except AppError as exc:
            check.fail(str(exc))
    try:
        _check_devices(devices, profile, move, checks, camera_window_s)
        if camera_latency:
            check_camera_latency(devices, profile, checks)
    finally:
        for name in reversed(REAL_DEVICES):  # camera, gripper, arm: the order Cell.close() uses
            if name in devices:
                with contextlib.suppress(Exception):
                    devices[name].close()
    return DoctorReport(profile.name, profile.kind, move, checks, profile.source_path)


def diagnose_cell(
    cell: Cell, profile: Profile, move: bool = False, checks: list[DeviceCheck] | None = None,
    camera_window_s: float = CAMERA_WINDOW_S, camera_latency: bool = False,
) -> DoctorReport:  # fmt: skip
    """The doctor's checks on an open cell (nothing is closed here)."""
    if checks is None:
        checks = [DeviceCheck(n, device_address(profile, n), reachable=True) for n in REAL_DEVICES]
    devices = {"arm": cell.arm, "gripper": cell.gripper, "camera": cell.camera, "clock": cell.clock}
    _check_devices(devices, profile, move, checks, camera_window_s)
    if camera_latency:
        check_camera_latency(devices, profile, checks)
    return DoctorReport(profile.name, cell.kind, move, checks, profile.source_path)


def _check_devices(
    devices: dict[str, Any], profile: Profile, move: bool, checks: list[DeviceCheck], window_s: float
) -> None:
    by_name = {c.device: c for c in checks}
    steps = (
        ("arm", lambda d, c: check_arm(d, profile, c, move)),
        ("gripper", lambda d, c: check_gripper(d, profile, c, move)),
        ("camera", lambda d, c: check_camera(d, devices["clock"], profile, c, window_s)),
    )
    for name, step in steps:
        check = by_name[name]
        if name not in devices:
            continue
        check.ok = True
        try:
            step(devices[name], check)
        except AppError as exc:  # a device that fails mid-check: say so, go on with the next one
            check.fail(str(exc))
        except (OSError, RuntimeError) as exc:
            check.fail(f"{check.address}: {type(exc).__name__}: {exc}")
