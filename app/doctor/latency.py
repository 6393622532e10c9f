"""``doctor --camera-latency``: sway the TCP a few mm and match the image motion to the TCP's to
measure the camera's capture latency (the estimator itself is ``app.hw.camera_latency``).

Apart from the camera check because it moves the arm and needs both the arm and camera checks passed.
"""

from __future__ import annotations

import logging
import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from app.config.schema import Profile
from app.control.motion import CartesianMotion, GuardedArm, ServoStream
from app.doctor.arm import MOVE_ATTEMPTS, WATCHDOG_TEXT, _slow
from app.doctor.report import DeviceCheck
from app.errors import AppError, HardwareError
from app.hw.camera_latency import (
    MAX_LAG_S,
    MIN_FRAMES,
    MIN_LAG_S,
    estimate_latency,
    free_band,
    image_positions,
)

log = logging.getLogger(__name__)

SWAY_AMPLITUDE_M = 0.004  # the latency sway: a few mm along base x, well inside any [safety] box
SWAY_PERIOD_S = 1.0  # over twice the lag window, so one lag fits (see app.hw.camera_latency)
SWAY_CYCLES = 3
SWAY_POST_ROLL_S = 0.2  # still frames after the sway, past -MIN_LAG_S of states
MIN_LATENCY_QUALITY = 0.8  # R^2 of image motion explained by the TCP motion below which it is refused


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
