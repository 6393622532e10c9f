"""The doctor's gripper check: identity, state and fault bits, and with ``--move`` open, close a
little and open again, each width checked against its target.
"""

from __future__ import annotations

from typing import Any

from app.config.schema import Profile
from app.doctor.report import DeviceCheck

GRIP_CLOSE_BY_MM = 30.0  # the gripper check closes this far from the open width
GRIP_TOLERANCE_MM = 2.0


def check_gripper(gripper: Any, profile: Profile, check: DeviceCheck, move: bool) -> None:
    info = getattr(gripper, "info", None)
    if info is not None:
        check.info.update(product=info.product, firmware=info.firmware, serial=info.serial)
    state = gripper.read_state()
    check.info.update(width_mm=round(state.width_mm, 2), busy=state.busy, grip_detected=state.grip_detected,
                      safety_error=state.safety_error)  # fmt: skip
    read_status = getattr(gripper, "read_status", None)
    if callable(read_status):
        status = read_status()
        check.info.update(status_bits=f"0x{status.status_bits:02X}", faults=status.describe_fault())
    if state.safety_error:
        check.fail(f"{check.address} reports a safety error: release the switches and power-cycle the tool")
        return
    if move:
        check.move = open_close(gripper, profile)
        if not check.move["ok"]:
            check.fail(f"{check.address}: {check.move['message']}")


def open_close(gripper: Any, profile: Profile) -> dict[str, Any]:
    """Open, close by ``GRIP_CLOSE_BY_MM`` and open again; every width is checked against its target."""
    force = min(profile.gripper.grip_force_n, gripper.max_force_n)
    open_mm = min(profile.gripper.open_width_mm, gripper.max_width_mm)
    targets = (open_mm, max(0.0, open_mm - GRIP_CLOSE_BY_MM), open_mm)
    widths, problems = [], []
    for target in targets:
        state = gripper.move(target, force, wait=True)
        widths.append(round(state.width_mm, 2))
        if state.grip_detected:
            problems.append(f"something stopped the fingers at {state.width_mm:.1f} mm (target {target:.0f})")
        elif abs(state.width_mm - target) > GRIP_TOLERANCE_MM:
            problems.append(f"the fingers stopped at {state.width_mm:.1f} mm for a {target:.0f} mm command")
    message = "; ".join(problems) + ("; clear the fingers and run the doctor again" if problems else "")
    return {"ok": not problems, "message": message, "targets_mm": list(targets), "widths_mm": widths}
