"""Camera controls (#17): the [camera] focus, exposure, white balance and gain keys reach an OpenCV capture
backend and are read back, the doctor shows both and warns on autofocus, and the twin honours the same
keys (measured on rendered frames)."""

from __future__ import annotations

import dataclasses
import logging
import os
import time

os.environ.setdefault("MUJOCO_GL", "egl")

import cv2
import numpy as np
import pytest

from app.cell_factory import MonotonicClock
from app.cli.doctor_cmd import human_report
from app.doctor import DeviceCheck, DoctorReport, check_camera
from app.hw.camera_sources import V4L2_AUTO_EXPOSURE
from app.hw.opencv_camera import OpenCvCamera
from app.sim import build_twin_cell

SIZE = (160, 120)
CONTROL_PROPS = {
    cv2.CAP_PROP_AUTOFOCUS: "autofocus", cv2.CAP_PROP_FOCUS: "focus",
    cv2.CAP_PROP_AUTO_EXPOSURE: "auto_exposure", cv2.CAP_PROP_EXPOSURE: "exposure", cv2.CAP_PROP_GAIN: "gain",
    cv2.CAP_PROP_AUTO_WB: "auto_white_balance", cv2.CAP_PROP_WB_TEMPERATURE: "white_balance_k",
}  # fmt: skip


class FakeCapture:
    """A V4L2 device behind cv2.VideoCapture's interface: records every ``set``, keeps what it accepts
    (clamped to its ranges), refuses the properties in ``refuse`` and delivers grey frames at 100 fps."""

    def __init__(self, *args, refuse=(), ranges=None, start=None) -> None:
        self.args = args
        self.refuse = set(refuse)
        self.ranges = ranges or {}
        self.sets: list[tuple[str, float]] = []
        self.values = {cv2.CAP_PROP_FRAME_WIDTH: 64.0, cv2.CAP_PROP_FRAME_HEIGHT: 48.0, **(start or {})}

    def isOpened(self) -> bool:
        return True

    def set(self, prop: int, value: float) -> bool:
        self.sets.append((CONTROL_PROPS.get(prop, str(prop)), float(value)))
        if prop in self.refuse:
            return False
        lo, hi = self.ranges.get(prop, (-np.inf, np.inf))
        self.values[prop] = float(np.clip(value, lo, hi))
        return True

    def get(self, prop: int) -> float:
        return self.values.get(prop, -1.0)  # OpenCV's answer for a property the device lacks

    def grab(self) -> bool:
        time.sleep(0.01)
        return True

    def retrieve(self):
        return True, np.full((48, 64, 3), 100, np.uint8)

    def read(self):
        return self.grab(), self.retrieve()[1]

    def release(self) -> None:
        pass


def usb_camera(sim_profile, fake: FakeCapture, **camera) -> OpenCvCamera:
    cfg = dataclasses.replace(sim_profile.camera, source="usb", width_px=64, height_px=48, **camera)
    return OpenCvCamera(cfg, capture=lambda *args: setattr(fake, "args", args) or fake)


def stubborn_c920() -> FakeCapture:
    """A camera whose autofocus cannot be switched off and whose white balance stops at 6500 K."""
    return FakeCapture(
        refuse={cv2.CAP_PROP_AUTOFOCUS},
        ranges={cv2.CAP_PROP_WB_TEMPERATURE: (2000.0, 6500.0)},
        start={cv2.CAP_PROP_AUTOFOCUS: 1.0},
    )


def twin_camera_profile(profile, **camera):
    return dataclasses.replace(profile, camera=dataclasses.replace(profile.camera, **camera))


def sharpness(image: np.ndarray) -> float:
    grey = image.astype(float).mean(axis=2)
    return float((np.diff(grey, axis=0) ** 2).mean() + (np.diff(grey, axis=1) ** 2).mean())


# --- the real camera's driver -------------------------------------------------------------------------------


def test_the_controls_reach_the_capture_auto_switches_first_and_are_read_back(sim_profile):
    fake = FakeCapture()
    with usb_camera(sim_profile, fake) as camera:
        controls = camera.health().controls
    assert fake.args[1] == cv2.CAP_V4L2
    assert fake.sets == [
        ("autofocus", 0.0), ("focus", 75.0), ("auto_exposure", V4L2_AUTO_EXPOSURE[False]),
        ("exposure", 156.0), ("gain", 0.0), ("auto_white_balance", 0.0), ("white_balance_k", 5500.0),
    ]  # fmt: skip
    assert [(c.key, c.requested, c.read_back) for c in controls] == [(k, v, v) for k, v in fake.sets]
    assert all(c.took for c in controls)


def test_with_an_auto_switch_on_its_manual_value_is_left_to_the_camera(sim_profile):
    fake = FakeCapture()
    on = {"autofocus": True, "auto_exposure": True, "auto_white_balance": True, "gain": 40.0}
    with usb_camera(sim_profile, fake, **on):
        pass
    assert fake.sets == [
        ("autofocus", 1.0),
        ("auto_exposure", 3.0),
        ("gain", 40.0),
        ("auto_white_balance", 1.0),
    ]  # V4L2: 3 = aperture priority (auto)


def test_a_refused_or_clamped_control_is_kept_as_read_back_and_logged(sim_profile, caplog):
    fake = stubborn_c920()
    camera = usb_camera(sim_profile, fake, white_balance_k=8000.0)
    with caplog.at_level(logging.WARNING, "app.hw.camera_sources"), camera:
        controls = {c.key: c for c in camera.health().controls}
    autofocus, balance = controls["autofocus"], controls["white_balance_k"]
    assert (autofocus.accepted, autofocus.read_back, autofocus.took) == (False, 1.0, False)
    assert (balance.requested, balance.read_back, balance.took) == (8000.0, 6500.0, False)
    assert controls["focus"].took and controls["exposure"].took
    messages = [r.getMessage() for r in caplog.records]
    assert any("camera.autofocus = 0 was refused" in m for m in messages), messages
    assert any("camera.white_balance_k = 8000 did not take: the camera reports 6500" in m for m in messages)


def test_a_control_the_device_lacks_reads_back_as_nothing(sim_profile):
    fake = FakeCapture()
    fake.get = lambda prop: -1.0 if prop == cv2.CAP_PROP_GAIN else FakeCapture.get(fake, prop)
    with usb_camera(sim_profile, fake) as camera:
        gain = next(c for c in camera.health().controls if c.key == "gain")
    assert gain.read_back is None and not gain.took


# --- the doctor ---------------------------------------------------------------------------------------------


def test_the_doctor_shows_requested_and_read_back_controls_and_warns_on_autofocus(sim_profile):
    check = DeviceCheck("camera", "usb camera 0", reachable=True, ok=True)
    with usb_camera(sim_profile, stubborn_c920(), white_balance_k=8000.0) as camera:
        check_camera(camera, MonotonicClock(), sim_profile, check, 0.3)
    assert check.ok, check.message  # warnings do not fail the camera: it delivers frames
    controls = check.info["controls"]
    assert controls["autofocus"] == {"requested": 0.0, "read_back": 1.0, "took": False}
    assert controls["focus"] == {"requested": 75.0, "read_back": 75.0, "took": True}
    assert any(w.startswith("autofocus is on") for w in check.warnings), check.warnings
    assert any(
        "camera.white_balance_k = 8000 did not take (the camera reports 6500)" in w for w in check.warnings
    )
    text = human_report(DoctorReport("p", "real", False, [check]))
    assert "controls: autofocus off (reads on), focus 75, auto_exposure off," in text
    assert "warning: autofocus is on" in text


def test_the_doctor_warns_on_the_twins_autofocus_and_reports_its_controls(sim_profile):
    for autofocus in (False, True):
        twin = build_twin_cell(twin_camera_profile(sim_profile, autofocus=autofocus), image_size_px=(64, 48))
        check = DeviceCheck("camera", "twin camera", reachable=True, ok=True)
        try:
            check_camera(twin.camera, twin.clock, sim_profile, check, 0.2)
        finally:
            twin.close()
        assert check.info["controls"]["autofocus"] == {
            "requested": autofocus,
            "read_back": autofocus,
            "took": True,
        }
        assert check.info["controls"]["exposure"]["read_back"] == 156.0
        assert any("autofocus is on" in w for w in check.warnings) == autofocus, check.warnings


def test_the_doctor_warns_on_a_dark_image(sim_profile):
    twin = build_twin_cell(twin_camera_profile(sim_profile, exposure=20.0), image_size_px=(64, 48))
    check = DeviceCheck("camera", "twin camera", reachable=True, ok=True)
    try:
        check_camera(twin.camera, twin.clock, sim_profile, check, 0.2)
    finally:
        twin.close()
    assert check.info["mean_level"] < 30 and any("raise camera.exposure" in w for w in check.warnings)


# --- the twin honours the same keys -------------------------------------------------------------------------


def render(profile, **camera) -> np.ndarray:
    twin = build_twin_cell(twin_camera_profile(profile, **camera), image_size_px=SIZE)
    try:
        return twin.camera.render_now().astype(float)
    finally:
        twin.close()


def test_the_twins_exposure_and_gain_scale_the_image_and_gain_the_noise_too(sim_profile):
    base = render(sim_profile)
    unclipped = base * 2 < 250
    for camera, factor in (({"gain": 32.0}, 2**0.5), ({"exposure": 78.0}, 0.5), ({"exposure": 312.0}, 2.0)):
        image = render(sim_profile, **camera)
        assert np.abs(image[unclipped] - base[unclipped] * factor).max() <= 1.0, camera

    def noise(**camera) -> float:  # fresh noise every frame: the std of a difference is sqrt(2) std
        twin = build_twin_cell(twin_camera_profile(sim_profile, noise_std=2.0, **camera), image_size_px=SIZE)
        try:
            a, b = (twin.camera.render_now().astype(float) for _ in range(2))
        finally:
            twin.close()
        return float((a - b)[unclipped].std() / np.sqrt(2))

    same_light = render(sim_profile, exposure=78.0, gain=64.0)  # half the exposure, twice the gain
    assert np.abs(same_light - base).max() <= 1.0
    assert noise(exposure=78.0, gain=64.0) == pytest.approx(2 * noise(), rel=0.1)


def test_the_twins_focus_is_sharp_at_the_scene_distance_only(sim_profile):
    twin = build_twin_cell(sim_profile, image_size_px=SIZE)
    try:  # where the table is along the optical axis (the cube stands on it)
        camera = twin.camera_pose_in_base()
        table_z = twin.object_pose_in_base()[2] - twin.object_size_m[2] / 2
    finally:
        twin.close()
    axis = -camera[:3, 2]
    distance_m = (table_z - camera[2, 3]) / axis[2]
    sharp_focus = 25.0 / distance_m  # the twin lens at focus f is sharp at 25 / f m
    pinhole = render(sim_profile)
    assert np.array_equal(render(sim_profile, defocus_blur_px=6.0, focus=sharp_focus), pinhole)
    for focus in (0.0, sharp_focus + 25.0, 250.0):  # infinity, one dioptre too near, the nearest
        blurred = render(sim_profile, defocus_blur_px=6.0, focus=focus)
        assert sharpness(blurred) < 0.5 * sharpness(pinhole), focus
    assert np.array_equal(render(sim_profile, focus=0.0), pinhole)  # no defocus_blur_px: a pinhole


def test_the_twins_autofocus_hunts_while_the_camera_moves_and_settles_when_it_stops(sim_profile):
    twin = build_twin_cell(
        twin_camera_profile(sim_profile, defocus_blur_px=6.0, autofocus=True), image_size_px=SIZE
    )
    try:
        twin.camera.set_streaming(True)
        start = twin.arm.read_state().tcp_pose_in_base.copy()
        seq, moving, still = twin.camera.latest().seq, [], []
        for k in range(1, 1500):  # 0.8 s at 50 mm/s along base x, then 2.2 s still
            target = start.copy()
            target[0] += 0.05 * min(k, 400) * twin.arm.period_s
            twin.arm.servo_tcp(target)
            twin.arm.wait_period()
            frame = twin.camera.latest()
            if frame.seq != seq:
                (moving if k <= 400 else still).append(sharpness(frame.image))
                seq = frame.seq
        settled = twin.camera.render_now()
    finally:
        twin.close()
    in_focus = sharpness(settled)
    assert min(moving[3:]) < 0.5 * in_focus and max(moving[3:]) > 0.8 * in_focus  # hunting: it swings
    assert still[-10:] == pytest.approx([in_focus] * 10, rel=0.02)  # settled on the scene
