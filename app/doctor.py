"""The cell doctor: is every device of a profile there, what is it, and does it work?

``run_doctor(profile, move=False)`` connects each device on its own (one that does not answer does not
hide the others), reads what it is and its state, and with ``move`` makes a tiny safe motion: the TCP 5 mm
up and back through the safety gate and the motion core, the gripper open, closed a little and open again.
With ``camera_latency`` it also sways the TCP a few mm (``measure_camera_latency``) and matches the image
motion to the TCP's to measure the camera's capture latency (``app.hw.camera_latency``).
``diagnose_cell(cell, profile)`` runs the same checks on a cell that is already open (the TUI's).
An operator runs this first on a new cell: every failure says what happened and what to do.
"""

from __future__ import annotations

import contextlib
import dataclasses
import logging
import math
import socket
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from app.cell_factory import (
    REAL_DEVICES,
    MonotonicClock,
    connect_device,
    device_address,
    guard_arm,
    open_cell,
)
from app.config.schema import Profile
from app.control.motion import CartesianMotion, GuardedArm, ServoStream
from app.errors import AppError, HardwareError
from app.hw.camera_latency import (
    MAX_LAG_S,
    MIN_FRAMES,
    MIN_LAG_S,
    estimate_latency,
    free_band,
    image_positions,
)
from app.hw.contracts import Cell

log = logging.getLogger(__name__)

MOVE_UP_M = 0.005
MOVE_SPEED_MPS = 0.02  # the doctor's moves are slow whatever [motion] allows
MOVE_TOLERANCE_M = 0.001  # the TCP must reach 5 mm up within this
MOVE_ATTEMPTS = 3  # a move the control-loop watchdog stopped (a loaded PC) is tried again, and reported
WATCHDOG_TEXT = "control loop watchdog"  # app.control.motion.loop's HardwareError for a missed deadline
GRIP_CLOSE_BY_MM = 30.0  # the gripper check closes this far from the open width
GRIP_TOLERANCE_MM = 2.0
CAMERA_WINDOW_S = 1.0
MIN_RATE_FRACTION = 0.5  # a camera below half its camera.fps fails
DARK_LEVEL, BRIGHT_LEVEL = 30.0, 225.0  # a mean grey level outside these is worth a warning
SWAY_AMPLITUDE_M = 0.004  # the latency sway: a few mm along base x, well inside any [safety] box
SWAY_PERIOD_S = 1.0  # over twice the lag window, so one lag fits (see app.hw.camera_latency)
SWAY_CYCLES = 3
SWAY_POST_ROLL_S = 0.2  # still frames after the sway, past -MIN_LAG_S of states
MIN_LATENCY_QUALITY = 0.8  # R^2 of image motion explained by the TCP motion below which it is refused
DASHBOARD_QUERIES = {
    "polyscope": "PolyscopeVersion",
    "serial": "get serial number",
    "model": "get robot model",
}


@dataclass
class DeviceCheck:
    """What the doctor found about one device."""

    device: str  # arm, gripper, camera
    address: str
    reachable: bool = False
    ok: bool = False
    message: str = ""  # the first problem and what to do ("" when ok)
    info: dict[str, Any] = field(default_factory=dict)  # identity and state
    move: dict[str, Any] | None = None  # what --move did
    latency: dict[str, Any] | None = None  # what --camera-latency measured (the camera's check)
    warnings: list[str] = field(default_factory=list)  # worth fixing, but the device works

    def fail(self, message: str) -> None:
        if self.ok or not self.message:
            self.message = message
        self.ok = False

    def to_dict(self) -> dict[str, Any]:
        return dataclasses.asdict(self)


@dataclass
class DoctorReport:
    profile: str
    kind: str
    moved: bool
    devices: list[DeviceCheck]
    source_path: str = ""  # the profile file, where --camera-latency writes camera.latency_s

    @property
    def ok(self) -> bool:
        return all(d.ok for d in self.devices)

    def to_dict(self) -> dict[str, Any]:
        return {"ok": self.ok, "profile": self.profile, "kind": self.kind, "move": self.moved,
                "devices": {d.device: d.to_dict() for d in self.devices}}  # fmt: skip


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


# --- arm -------------------------------------------------------------------------------------------------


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


# --- gripper ---------------------------------------------------------------------------------------------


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


# --- camera ----------------------------------------------------------------------------------------------


def check_camera(camera: Any, clock: Any, profile: Profile, check: DeviceCheck, window_s: float) -> None:
    health = getattr(camera, "health", None)
    if callable(health):
        h = health()
        check.info.update(mode=h.mode, source=h.source, healthy=h.healthy)
    else:
        check.info["mode"] = f"{camera.width_px}x{camera.height_px} twin render at {profile.camera.fps:g} fps"
    timeout_s = max(1.0, 5.0 / profile.camera.fps)
    latest = camera.latest()
    first = camera.wait_newer(0 if latest is None else latest.seq, timeout_s)  # seq counts from 1
    frames, start_s = [first], first.timestamp_s
    while frames[-1].timestamp_s - start_s < window_s:
        frames.append(camera.wait_newer(frames[-1].seq, timeout_s))
    age_s = clock.now() - frames[-1].timestamp_s
    span_s = frames[-1].timestamp_s - start_s
    rate = (frames[-1].seq - first.seq) / span_s if span_s > 0 else 0.0
    check.info.update(frame_size_px=[int(first.image.shape[1]), int(first.image.shape[0])],
                      frame_age_ms=round(age_s * 1e3, 1), rate_fps=round(rate, 2),
                      frames_in_window=len(frames))  # fmt: skip
    check.info["controls"] = camera_controls(camera)
    check.info["mean_level"] = round(float(frames[-1].image.mean()), 1)
    check.warnings += camera_warnings(check.info["controls"], check.info["mean_level"])
    if rate < MIN_RATE_FRACTION * profile.camera.fps:
        check.fail(
            f"{check.address} delivers {rate:.1f} fps, under half of camera.fps = {profile.camera.fps:g}: "
            f"check the cable/USB bus and the CPU load, or lower camera.fps"
        )
    elif age_s > profile.camera.max_frame_age_s:
        check.fail(
            f"{check.address}: the newest frame is {age_s * 1e3:.0f} ms old (limit "
            f"{profile.camera.max_frame_age_s * 1e3:.0f} ms): visual control would pause; check the link"
        )


def camera_controls(camera: Any) -> dict[str, dict[str, Any]]:
    """Each camera control as asked for and as the camera reads it back: a V4L2 camera's from its open,
    the twin's (which honours them all); empty for a stream or a file, whose images are what they are."""
    health = getattr(camera, "health", None)
    if callable(health):
        return {r.key: r.as_dict() for r in getattr(health(), "controls", ())}
    return dict(getattr(camera, "controls", {}))


def camera_warnings(controls: dict[str, dict[str, Any]], mean_level: float) -> list[str]:
    """What an operator should fix about the camera's settings, though it delivers frames."""
    warnings = []
    autofocus = controls.get("autofocus", {}).get("read_back")
    if autofocus is not None and float(autofocus) >= 0.5:
        warnings.append(
            "autofocus is on: a wrist camera's autofocus hunts while the arm moves and blurs the frames; set "
            "camera.autofocus = false and camera.focus for the working distance"
        )
    for key, c in controls.items():
        if not c["took"]:
            shown = "nothing" if c["read_back"] is None else f"{c['read_back']:g}"
            warnings.append(
                f"camera.{key} = {c['requested']:g} did not take (the camera reports {shown}): check the "
                f"camera's range with `v4l2-ctl --list-ctrls`, or leave the key at its default"
            )
    if mean_level < DARK_LEVEL or mean_level > BRIGHT_LEVEL:
        how = "raise camera.exposure or camera.gain" if mean_level < DARK_LEVEL else "lower camera.exposure"
        warnings.append(f"the image's mean grey level is {mean_level:.0f} of 255: {how}, or change the light")
    return warnings


# --- camera latency --------------------------------------------------------------------------------------


@dataclass
class SwayRecord:
    """What the latency sway recorded: the frames and every arm state, on the cell clock."""

    frame_times_s: np.ndarray
    images: list[np.ndarray]
    state_times_s: np.ndarray
    tcp_positions_m: np.ndarray


def sway_offset_m(t_s: float) -> float:
    """The sway's TCP offset along base x at ``t_s`` into it: a sine under a raised-cosine envelope, so
    it starts and ends at rest, and its growing swings are not periodic (one lag fits best)."""
    duration_s = SWAY_PERIOD_S * SWAY_CYCLES
    if not 0.0 <= t_s <= duration_s:
        return 0.0
    envelope = 0.5 * (1.0 - math.cos(2.0 * math.pi * t_s / duration_s))
    return SWAY_AMPLITUDE_M * envelope * math.sin(2.0 * math.pi * t_s / SWAY_PERIOD_S)


def record_sway(safe: GuardedArm, camera: Any, profile: Profile) -> SwayRecord:
    """Stream the sway through the guarded arm, keeping every arm state and every new frame; the arm is
    still for ``MAX_LAG_S`` before (frames late by up to that still have states) and after it."""
    stream = ServoStream(safe, profile.motion)
    start = np.array(safe.read_state().tcp_pose_in_base, dtype=float)
    states: list[Any] = []
    times, images, seq = [], [], -1
    cycles = round((MAX_LAG_S + SWAY_PERIOD_S * SWAY_CYCLES + SWAY_POST_ROLL_S) / safe.period_s)
    with safe.listening(states.append):
        try:
            for k in range(cycles):
                target = start.copy()
                target[0] += sway_offset_m(k * safe.period_s - MAX_LAG_S)
                stream.set_target(target)
                stream.step()
                frame = camera.latest()
                if frame is not None and frame.seq != seq:
                    times.append(frame.timestamp_s)
                    images.append(frame.image)
                    seq = frame.seq
        finally:
            stream.stop()
    return SwayRecord(
        np.array(times), images, np.array([s.timestamp_s for s in states]),
        np.array([s.tcp_pose_in_base[:3] for s in states]),
    )  # fmt: skip


def measure_camera_latency(
    safe: GuardedArm, camera: Any, profile: Profile, attempts: int = MOVE_ATTEMPTS
) -> dict[str, Any]:
    """Sway, then estimate the frames' delay behind the arm; ``latency_s`` is the total (the profile's
    ``camera.latency_s``, already off the stamps, plus what is still left), ready for the profile. A sway
    the control-loop watchdog stopped (a loaded PC) is tried again, as the test motion is."""
    record = _sway_and_return(safe, camera, profile, attempts)
    if len(record.images) < MIN_FRAMES:
        raise HardwareError(
            f"the camera delivered {len(record.images)} frames during the {SWAY_PERIOD_S * SWAY_CYCLES:g} s "
            f"sway (need {MIN_FRAMES}): check its rate with a plain `doctor` first"
        )
    rows = free_band(profile.train.tool_mask, record.images[0].shape[0])
    image = image_positions(record.images, rows)
    est = estimate_latency(record.frame_times_s, image, record.state_times_s, record.tcp_positions_m)
    total = float(profile.camera.latency_s + est.lag_s)
    result = {
        "latency_s": round(max(0.0, total), 4), "residual_s": round(est.lag_s, 4),
        "quality": round(est.quality, 3), "frames": est.frames,
        "px_per_mm": round(est.px_per_m / 1e3, 3), "sway_mm": round(SWAY_AMPLITUDE_M * 1e3, 2),
    }  # fmt: skip
    message = _latency_problem(est.lag_s, est.quality, total)
    return {"ok": not message, "message": message} | result


def _sway_and_return(safe: GuardedArm, camera: Any, profile: Profile, attempts: int) -> SwayRecord:
    """``record_sway``, then the TCP exactly back at its start (after any other error it stays stopped
    where it is, at most the sway's amplitude away)."""
    start = np.array(safe.read_state().tcp_pose_in_base, dtype=float)
    back = CartesianMotion(safe, _slow(profile))
    for attempt in range(1, attempts):
        try:
            record = record_sway(safe, camera, profile)
        except HardwareError as exc:
            if WATCHDOG_TEXT not in str(exc):
                raise
            log.warning("doctor: latency sway attempt %d stopped (%s); trying again", attempt, exc)
            back.move_to(start)
            continue
        back.move_to(start)
        return record
    record = record_sway(safe, camera, profile)  # the last attempt: its error is the doctor's answer
    back.move_to(start)
    return record


def _latency_problem(lag_s: float, quality: float, total_s: float) -> str:
    if quality < MIN_LATENCY_QUALITY:
        return (
            f"the image motion does not follow the sway (fit R^2 {quality:.2f}, need "
            f"{MIN_LATENCY_QUALITY}): give the camera a lit, textured view (not a plain table), keep the "
            f"fingers inside [train] tool_mask, and run it again"
        )
    if not MIN_LAG_S + 0.002 < lag_s < MAX_LAG_S - 0.002:
        return (
            f"the best lag {lag_s * 1e3:.0f} ms is at the edge of the window tried "
            f"[{MIN_LAG_S * 1e3:.0f}, {MAX_LAG_S * 1e3:.0f}] ms: check camera.latency_s and the camera's rate"
        )
    if total_s < -0.005:
        return (
            f"the frames lead the arm by {-total_s * 1e3:.0f} ms: check that the camera and arm share a clock"
        )
    return ""


def check_camera_latency(devices: dict[str, Any], profile: Profile, checks: list[DeviceCheck]) -> None:
    """``measure_camera_latency`` on the camera's check, when the arm and camera checks passed."""
    by_name = {c.device: c for c in checks}
    camera = by_name["camera"]
    if not (by_name["arm"].ok and camera.ok):
        camera.fail("the camera latency needs a working arm and camera: fix the failures above first")
        return
    try:
        camera.latency = measure_camera_latency(devices["arm"], devices["camera"], profile)
    except (AppError, ValueError) as exc:
        camera.fail(f"camera latency: {exc}")
        return
    if not camera.latency["ok"]:
        camera.fail(f"camera latency: {camera.latency['message']}")


def _slow(profile: Profile) -> Any:
    return dataclasses.replace(
        profile.motion, max_speed_mps=min(profile.motion.max_speed_mps, MOVE_SPEED_MPS)
    )
