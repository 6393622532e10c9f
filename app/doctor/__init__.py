"""The cell doctor: is every device of a profile there, what is it, and does it work?

``run_doctor(profile, move=False)`` connects each device on its own (one that does not answer does not
hide the others), reads what it is and its state, and with ``move`` makes a tiny safe motion: the TCP 5 mm
up and back through the safety gate and the motion core, the gripper open, closed a little and open again.
With ``camera_latency`` it also sways the TCP a few mm (``measure_camera_latency``) and matches the image
motion to the TCP's to measure the camera's capture latency (``app.hw.camera_latency``).
``diagnose_cell(cell, profile)`` runs the same checks on a cell that is already open (the TUI's).
An operator runs this first on a new cell: every failure says what happened and what to do.

The checks, one module each: ``arm.py``, ``gripper.py``, ``camera.py`` and ``latency.py`` (the sway);
``run.py`` runs them, ``report.py`` holds what they found. Everything is re-exported here.
"""

from app.doctor.arm import (
    DASHBOARD_QUERIES,
    MOVE_ATTEMPTS,
    MOVE_SPEED_MPS,
    MOVE_TOLERANCE_M,
    MOVE_UP_M,
    WATCHDOG_TEXT,
    check_arm,
    dashboard_info,
    move_arm_up_and_back,
)
from app.doctor.camera import (
    BRIGHT_LEVEL,
    CAMERA_WINDOW_S,
    DARK_LEVEL,
    MIN_RATE_FRACTION,
    camera_controls,
    camera_warnings,
    check_camera,
)
from app.doctor.gripper import GRIP_CLOSE_BY_MM, GRIP_TOLERANCE_MM, check_gripper, open_close
from app.doctor.latency import (
    MIN_LATENCY_QUALITY,
    SWAY_AMPLITUDE_M,
    SWAY_CYCLES,
    SWAY_PERIOD_S,
    SWAY_POST_ROLL_S,
    SwayRecord,
    check_camera_latency,
    measure_camera_latency,
    record_sway,
    sway_offset_m,
)
from app.doctor.report import DeviceCheck, DoctorReport
from app.doctor.run import diagnose_cell, run_doctor

__all__ = [
    "BRIGHT_LEVEL",
    "CAMERA_WINDOW_S",
    "DARK_LEVEL",
    "DASHBOARD_QUERIES",
    "GRIP_CLOSE_BY_MM",
    "GRIP_TOLERANCE_MM",
    "MIN_LATENCY_QUALITY",
    "MIN_RATE_FRACTION",
    "MOVE_ATTEMPTS",
    "MOVE_SPEED_MPS",
    "MOVE_TOLERANCE_M",
    "MOVE_UP_M",
    "SWAY_AMPLITUDE_M",
    "SWAY_CYCLES",
    "SWAY_PERIOD_S",
    "SWAY_POST_ROLL_S",
    "WATCHDOG_TEXT",
    "DeviceCheck",
    "DoctorReport",
    "SwayRecord",
    "camera_controls",
    "camera_warnings",
    "check_arm",
    "check_camera",
    "check_camera_latency",
    "check_gripper",
    "dashboard_info",
    "diagnose_cell",
    "measure_camera_latency",
    "move_arm_up_and_back",
    "open_close",
    "record_sway",
    "run_doctor",
    "sway_offset_m",
]
