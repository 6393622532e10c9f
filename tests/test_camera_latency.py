"""Capture latency (#17): the estimator on synthetic signals, the doctor's sway on the twin with a simulated
latency, the stamps with ``camera.latency_s`` taken off, writing the key into a profile, and the emulated
cell's MJPEG stream."""

from __future__ import annotations

import dataclasses
import json
import os
import time

os.environ.setdefault("MUJOCO_GL", "egl")

import cv2
import numpy as np
import pytest

from app.cell_factory import MonotonicClock, guard_arm, open_cell
from app.cli import main
from app.cli.doctor_cmd import save_latency, with_latency
from app.config import load_profile
from app.config.loader import PROFILES_DIR
from app.doctor import SWAY_PERIOD_S, measure_camera_latency, sway_offset_m
from app.hw.camera_latency import estimate_latency, free_band, image_positions
from app.hw.opencv_camera import OpenCvCamera

SIZE = (320, 240)  # the twin's render: 1 s of sway renders in about 0.5 s at this size
SIM_TOOL_MASK = (0.0, 0.68, 0.24, 1.0, 0.76, 0.68, 1.0, 1.0)


def sway_path(duration_s: float = 3.6, period_s: float = 0.002) -> tuple[np.ndarray, np.ndarray]:
    """The doctor's sway along x sampled every control cycle, still for 0.3 s before and after."""
    t = np.arange(0.0, duration_s, period_s)
    x = np.array([sway_offset_m(v - 0.3) for v in t])
    return t, np.stack([0.4 + x, np.full_like(x, -0.1), np.full_like(x, 0.3)], axis=1)


def frames_seen(state_t, positions, lag_s, px_per_m=(300.0, -1200.0), noise_px=0.0, seed=0):
    """Frame stamps at 30 fps and the image positions a camera running ``lag_s`` late would see."""
    frame_t = np.arange(state_t[0] + 0.01, state_t[-1], 1 / 30)
    x = np.interp(frame_t - lag_s, state_t, positions[:, 0])
    noise = np.random.default_rng(seed).normal(0.0, noise_px, (len(frame_t), 2))
    return frame_t, np.outer(x - x[0], px_per_m) + noise


def twin_profile(sim_profile, **camera):
    """The shipped twin with a textured (laminate) table, whose grain shows sub-pixel motion."""
    scene = dataclasses.replace(sim_profile.scene, table_texture="laminate")
    return dataclasses.replace(
        sim_profile, scene=scene, camera=dataclasses.replace(sim_profile.camera, **camera)
    )


# --- the estimator ----------------------------------------------------------------------------------------


@pytest.mark.parametrize("lag_s", [0.0, 0.0237, 0.061, 0.117, -0.02])
def test_the_estimator_finds_a_lag_between_frames_from_synthetic_signals(lag_s):
    state_t, positions = sway_path()
    frame_t, image = frames_seen(state_t, positions, lag_s, noise_px=0.05)
    est = estimate_latency(frame_t, image, state_t, positions)
    assert est.lag_s == pytest.approx(lag_s, abs=0.001)  # a frame period is 33 ms
    assert est.quality > 0.99 and est.px_per_m == pytest.approx(np.hypot(300.0, 1200.0), rel=0.01)


def test_pixel_steps_and_noise_cost_little_and_pure_noise_has_no_quality():
    state_t, positions = sway_path()
    frame_t, image = frames_seen(state_t, positions, 0.045, noise_px=0.1, seed=1)
    stepped = estimate_latency(frame_t, np.round(image), state_t, positions)  # an aliased render
    assert stepped.lag_s == pytest.approx(0.045, abs=0.004) and stepped.quality > 0.9
    noise = np.random.default_rng(2).normal(0.0, 1.0, image.shape)
    assert estimate_latency(frame_t, noise, state_t, positions).quality < 0.3


def test_the_estimator_refuses_frames_outside_the_arm_states():
    state_t, positions = sway_path()
    frame_t, image = frames_seen(state_t, positions, 0.0)
    with pytest.raises(ValueError, match="inside the arm states' span"):
        estimate_latency(frame_t + 10.0, image, state_t, positions)
    with pytest.raises(ValueError, match="one per frame"):
        estimate_latency(frame_t, image[1:], state_t, positions)


def test_image_positions_measure_sub_pixel_shifts_of_a_texture_and_the_band_avoids_the_fingers():
    """Phase correlation's sub-pixel peak is biased by up to about 0.3 px (it is a centroid); the lag fit
    only needs positions that grow with the shift."""
    rng = np.random.default_rng(3)
    texture = cv2.GaussianBlur(rng.uniform(0, 255, (140, 180)).astype(np.float32), (0, 0), 1.5)
    texture = (texture - texture.min()) / np.ptp(texture) * 255
    shifts = [(0.0, 0.0), (0.3, -0.7), (-1.25, 2.5), (2.0, 0.4)]
    images = []
    for dx, dy in shifts:
        moved = cv2.warpAffine(
            texture, np.float32([[1, 0, dx], [0, 1, dy]]), (180, 140), flags=cv2.INTER_CUBIC
        )
        images.append(np.repeat(moved[20:120, 20:160, None], 3, axis=2).astype(np.uint8))
    assert image_positions(images) == pytest.approx(np.array(shifts), abs=0.35)
    assert free_band(SIM_TOOL_MASK, 240) == (0, 163)  # above the twin's fingers
    assert free_band((), 240) == (0, 240)
    with pytest.raises(ValueError, match="tool_mask"):
        free_band((0.0, 0.1, 1.0, 0.9), 240)


# --- the twin -----------------------------------------------------------------------------------------------


@pytest.mark.parametrize("sim_latency_s", [0.0, 0.04, 0.08])
def test_the_doctor_sway_measures_the_twins_simulated_latency(sim_profile, sim_latency_s):
    profile = twin_profile(sim_profile, sim_latency_s=sim_latency_s)
    cell = open_cell(profile, SIZE)
    try:
        start = cell.arm.read_state().tcp_pose_in_base.copy()
        result = measure_camera_latency(cell.guard, cell.camera, profile)
        back = cell.arm.read_state().tcp_pose_in_base
    finally:
        cell.close()
    assert result["ok"], result
    assert result["latency_s"] == pytest.approx(sim_latency_s, abs=0.005)
    assert result["quality"] > 0.9 and result["frames"] > 80
    assert np.linalg.norm(back[:3] - start[:3]) < 0.001  # the doctor puts the TCP back


def test_latency_s_comes_off_the_twins_stamps_so_the_doctor_measures_what_is_left(sim_profile):
    profile = twin_profile(sim_profile, sim_latency_s=0.08, latency_s=0.05)
    cell = open_cell(profile, SIZE)
    try:
        cell.camera.set_streaming(True)
        frame = cell.camera.latest()
        cell.clock.sleep(0.2)
        newer = cell.camera.wait_newer(frame.seq, 1.0)
        # captured at a physics step, stamped latency_s before it
        assert (newer.timestamp_s + 0.05) / cell.arm.period_s == pytest.approx(
            round((newer.timestamp_s + 0.05) / cell.arm.period_s), abs=1e-6
        )
        assert cell.clock.now() - newer.timestamp_s >= 0.05
        result = measure_camera_latency(cell.guard, cell.camera, profile)
    finally:
        cell.close()
    assert result["residual_s"] == pytest.approx(0.03, abs=0.005)
    assert result["latency_s"] == pytest.approx(0.08, abs=0.005)


def test_doctor_camera_latency_writes_the_key_into_the_profile_keeping_its_comments(tmp_path, capsys):
    profile = tmp_path / "my_twin.toml"
    profile.write_text(
        f'extends = "{PROFILES_DIR / "sim.toml"}"\nname = "my_twin"\n\n'
        '[scene]\ntable_texture = "laminate"\n\n[camera]\n# the wrist camera\n'
        "width_px = 320   # small: fast\nheight_px = 240\nsim_latency_s = 0.04\n"
    )
    code = main(["doctor", "--profile", str(profile), "--camera-latency", "--json"])
    report = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert code == 0 and report["ok"] and report["latency_saved"] is True, report
    latency = report["devices"]["camera"]["latency"]
    assert latency["latency_s"] == pytest.approx(0.04, abs=0.005)
    text = profile.read_text()
    assert "# the wrist camera\nwidth_px = 320   # small: fast\n" in text
    assert load_profile(profile).camera.latency_s == pytest.approx(latency["latency_s"], abs=1e-4)


def test_a_shipped_profile_is_left_as_it_is_and_the_line_to_add_is_printed(tmp_path):
    shipped = PROFILES_DIR / "sim.toml"
    before = shipped.read_text()
    saved, note = save_latency(shipped, 0.0312)
    assert not saved and "latency_s = 0.0312" in note and "[camera]" in note
    assert shipped.read_text() == before
    broken = tmp_path / "read_only" / "p.toml"  # a file that cannot be written: said so, nothing raised
    saved, note = save_latency(broken, 0.02)
    assert not saved and "could not write" in note and "latency_s = 0.0200" in note


def test_the_latency_key_is_edited_in_place_added_to_camera_or_appended():
    kept = "[camera]\nfps = 30.0\nlatency_s = 0.0   # measured\n\n[motion]\nlatency_s = 1\n"
    assert (
        with_latency(kept, 0.0423)
        == "[camera]\nfps = 30.0\nlatency_s = 0.0423   # measured\n\n[motion]\nlatency_s = 1\n"
    )
    added = with_latency('name = "x"\n[camera]\nfps = 30.0  # c\n\n[motion]\nmax_speed_mps = 0.1\n', 0.03)
    assert (
        added
        == 'name = "x"\n[camera]\nfps = 30.0  # c\nlatency_s = 0.0300\n\n[motion]\nmax_speed_mps = 0.1\n'
    )
    assert with_latency("[camera]\n", 0.01) == "[camera]\nlatency_s = 0.0100\n"
    assert with_latency('name = "x"', 0.01) == 'name = "x"\n\n[camera]\nlatency_s = 0.0100\n'


# --- the real camera driver ---------------------------------------------------------------------------------


class StillCapture:
    """A stand-in for cv2.VideoCapture: an open device delivering grey frames at 100 fps."""

    def __init__(self, *args) -> None:
        self.grabs: list[float] = []

    def isOpened(self) -> bool:
        return True

    def get(self, prop: int) -> float:
        return {cv2.CAP_PROP_FRAME_WIDTH: 64.0, cv2.CAP_PROP_FRAME_HEIGHT: 48.0}.get(prop, 0.0)

    def set(self, prop: int, value: float) -> bool:
        return True

    def grab(self) -> bool:
        time.sleep(0.01)
        self.grabs.append(time.monotonic())
        return True

    def retrieve(self):
        return True, np.full((48, 64, 3), 90, np.uint8)

    def release(self) -> None:
        pass


def test_the_opencv_camera_stamps_a_frame_latency_s_before_its_grab(sim_profile):
    cfg = dataclasses.replace(sim_profile.camera, source="usb", width_px=64, height_px=48, latency_s=0.07)
    captures: list[StillCapture] = []
    camera = OpenCvCamera(cfg, capture=lambda *a: captures.append(StillCapture(*a)) or captures[-1]).open()
    try:
        frame = camera.wait_newer(3, 2.0)
    finally:
        camera.close()
    grabbed = captures[0].grabs[frame.seq - 1]
    assert frame.timestamp_s == pytest.approx(grabbed - 0.07, abs=0.002)


# --- the emulated cell: the real drivers, the twin's camera over MJPEG --------------------------------------


@pytest.mark.slow
@pytest.mark.timeout(180)
def test_the_emulated_cells_mjpeg_stream_latency_is_measured(tmp_path):
    from helpers_contract import LOAD_STOPS, emulated_profile_path, ur_emulator_lifetime

    from app.cell_factory import connect_device

    emulators = ur_emulator_lifetime(camera=True)
    ur = next(emulators)
    try:
        profile = load_profile(emulated_profile_path(tmp_path, ur.host, 5020))
        arm = guard_arm(connect_device(profile, "arm"), profile)
        camera = connect_device(profile, "camera")
        try:
            camera.wait_newer(0, 5.0)
            assert MonotonicClock().now() - camera.latest().timestamp_s < 0.5
            try:
                result = measure_camera_latency(arm, camera, profile)
            except Exception as exc:  # a loaded 2-core machine may miss the 500 Hz stream
                if any(stop in str(exc) for stop in LOAD_STOPS):
                    pytest.skip(f"machine too loaded for 500 Hz streaming: {exc}")
                raise
        finally:
            camera.close()
            arm.close()
    finally:
        emulators.close()
    # The truth is unknown: the emulator renders at the joints of the moment and JPEG, HTTP and decoding
    # follow, against the RTDE state's own delay; we measured 4-8 ms. Under a few frames, not negative.
    assert result["ok"], result
    assert -0.005 < result["residual_s"] < 0.1 and result["quality"] > 0.8, result
    assert SWAY_PERIOD_S > 2 * 0.3  # the lag window stays under half the sway's period
