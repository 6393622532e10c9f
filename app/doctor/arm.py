"""The doctor's arm check: the robot's mode and state, the dashboard's identity, and with ``--move``
the TCP 5 mm up and back through the guarded arm and the motion core, slowly.
"""

from __future__ import annotations

import dataclasses
import logging
import socket
from typing import Any

import numpy as np

from app.config.schema import Profile
from app.control.motion import CartesianMotion, GuardedArm
from app.doctor.report import DeviceCheck
from app.errors import HardwareError

log = logging.getLogger(__name__)

MOVE_UP_M = 0.005
MOVE_SPEED_MPS = 0.02  # the doctor's moves are slow whatever [motion] allows
MOVE_TOLERANCE_M = 0.001  # the TCP must reach 5 mm up within this
MOVE_ATTEMPTS = 3  # a move the control-loop watchdog stopped (a loaded PC) is tried again, and reported
WATCHDOG_TEXT = "control loop watchdog"  # app.control.motion.loop's HardwareError for a missed deadline
DASHBOARD_QUERIES = {
    "polyscope": "PolyscopeVersion",
    "serial": "get serial number",
    "model": "get robot model",
}


def check_arm(arm: Any, profile: Profile, check: DeviceCheck, move: bool) -> None:
    state = arm.read_state()
    check.info.update(
        robot_mode=state.robot_mode, safety_status=state.safety_status,
        program_running=state.program_running, connected=state.connected,
        tcp_pose_in_base=[round(float(v), 5) for v in state.tcp_pose_in_base],
        joints_rad=[round(float(v), 5) for v in state.joints_rad],
    )  # fmt: skip
    host = getattr(arm.raw if isinstance(arm, GuardedArm) else arm, "host", None)  # the UR driver's
    if host:
        check.info.update(dashboard_info(host, profile.arm.connect_timeout_s))
    if not state.motion_allowed:
        check.fail(
            f"{check.address} does not allow motion (robot mode {state.robot_mode}, safety "
            f"{state.safety_status}, program {'running' if state.program_running else 'stopped'}): "
            f"clear it on the teach pendant"
        )
        return
    if move:
        assert isinstance(arm, GuardedArm)  # the factory's (open_cell, guard_arm above)
        check.move = move_arm_up_and_back(arm, profile)
        if not check.move["ok"]:
            check.fail(f"{check.address}: {check.move['message']}")


def dashboard_info(host: str, timeout_s: float) -> dict[str, str]:
    """PolyScope version, serial number and model from the UR dashboard server (port 29999)."""
    try:
        with socket.create_connection((host, 29999), timeout=timeout_s) as sock:
            reader = sock.makefile("r", encoding="utf-8", errors="replace")
            reader.readline()  # welcome
            answers = {}
            for key, command in DASHBOARD_QUERIES.items():
                sock.sendall((command + "\n").encode())
                answers[key] = reader.readline().strip()
            return answers
    except OSError as exc:
        return {"dashboard_error": f"the dashboard of {host} did not answer ({exc})"}


def move_arm_up_and_back(safe: GuardedArm, profile: Profile, attempts: int = MOVE_ATTEMPTS) -> dict[str, Any]:
    """5 mm straight up and back through the cell's guarded arm + CartesianMotion, slowly.

    A move stopped by the control-loop watchdog (this PC missed the 500 Hz deadline) is tried again from
    where it stopped, always returning to the same start; the stops are counted in the result.
    """
    motion = CartesianMotion(safe, _slow(profile))
    start = np.array(safe.read_state().tcp_pose_in_base, dtype=float)
    up = start.copy()
    up[2] += MOVE_UP_M
    stops: list[str] = []
    for attempt in range(1, attempts + 1):
        try:
            there = motion.move_to(up)
            back = motion.move_to(start)
            break
        except HardwareError as exc:
            if WATCHDOG_TEXT not in str(exc) or attempt == attempts:
                raise
            stops.append(str(exc))
            log.warning("doctor: test motion attempt %d stopped (%s); trying again", attempt, exc)
        finally:
            safe.stop()
    return _move_result(start, there, back, stops)


def _move_result(start: np.ndarray, there: Any, back: Any, stops: list[str]) -> dict[str, Any]:
    rise_m = float(there.actual_pose[2] - start[2])
    ok = abs(rise_m - MOVE_UP_M) <= MOVE_TOLERANCE_M and back.position_error_m <= MOVE_TOLERANCE_M
    message = "" if ok else (
        f"the TCP rose {rise_m * 1e3:.2f} mm for a {MOVE_UP_M * 1e3:.0f} mm command and came back within "
        f"{back.position_error_m * 1e3:.2f} mm (tolerance {MOVE_TOLERANCE_M * 1e3:.0f} mm): check the servo "
        f"gain, the payload and the speed slider"
    )  # fmt: skip
    return {"ok": ok, "message": message, "rise_mm": round(rise_m * 1e3, 3),
            "return_error_mm": round(back.position_error_m * 1e3, 3),
            "duration_s": round(there.trajectory_duration_s + back.trajectory_duration_s, 3),
            "watchdog_stops": len(stops), "first_stop": stops[0] if stops else ""}  # fmt: skip


def _slow(profile: Profile) -> Any:
    return dataclasses.replace(
        profile.motion, max_speed_mps=min(profile.motion.max_speed_mps, MOVE_SPEED_MPS)
    )
