"""The doctor's camera check: frames, rate and age over a window, and the camera's controls as asked
for and as read back, with warnings on what an operator should fix (autofocus, a dark image).
"""

from __future__ import annotations

from typing import Any

from app.config.schema import Profile
from app.doctor.report import DeviceCheck

CAMERA_WINDOW_S = 1.0
MIN_RATE_FRACTION = 0.5  # a camera below half its camera.fps fails
DARK_LEVEL, BRIGHT_LEVEL = 30.0, 225.0  # a mean grey level outside these is worth a warning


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
