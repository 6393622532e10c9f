"""The C920-like twin camera (#15): each sensor and lens effect measured on rendered twin frames."""

from __future__ import annotations

import dataclasses
import math
import os
from contextlib import contextmanager

os.environ.setdefault("MUJOCO_GL", "egl")

import cv2
import numpy as np
import pytest

from app.config.schema import CameraConfig
from app.sim import build_twin_cell
from app.sim.camera_effects import (
    CameraEffects,
    StateHistory,
    distort_points,
    distortion_maps,
    focal_px,
    locked_wb_gains,
    motion_blur,
    noise_table,
    scene_motion_px,
)

SIZE = (96, 72)
FOVY_DEG = 43.3165  # the twin camera's vertical field of view (C920 at 640x480)
FAR_AWAY_XY = (0.6, 0.6)  # out of the camera's view at home


@contextmanager
def twin(profile, size=SIZE, scene: dict | None = None, clock: str | None = None, **camera):
    """A twin cell whose [camera] (and [scene], [sim] clock) differ from the profile's by the arguments."""
    p = dataclasses.replace(profile, camera=dataclasses.replace(profile.camera, **camera))
    if scene:
        p = dataclasses.replace(p, scene=dataclasses.replace(p.scene, **scene))
    if clock:
        p = dataclasses.replace(p, sim=dataclasses.replace(p.sim, clock=clock))
    cell = build_twin_cell(p, image_size_px=size)
    try:
        yield cell
    finally:
        cell.close()


def drive(cell, speed_mps: float, seconds: float, on_period=None) -> list:
    """Stream the TCP along base x at a constant speed; the frames captured on the way."""
    cell.camera.set_streaming(True)
    start = cell.arm.read_state().tcp_pose_in_base.copy()
    frames, seq = [], cell.camera.latest().seq
    for k in range(1, round(seconds / cell.arm.period_s) + 1):
        target = start.copy()
        target[0] += speed_mps * k * cell.arm.period_s
        cell.arm.servo_tcp(target)
        cell.arm.wait_period()
        if on_period is not None:
            on_period(cell)
        frame = cell.camera.latest()
        if frame.seq != seq:
            frames.append(frame)
            seq = frame.seq
    return frames


def next_frames(cell, n: int) -> list[np.ndarray]:
    frame = cell.camera.latest()
    out = []
    for _ in range(n):
        frame = cell.camera.wait_newer(frame.seq, 1.0)
        out.append(frame.image)
    return out


def gradient_energy(image: np.ndarray) -> float:
    grey = image.astype(float).mean(axis=2)
    return float((np.diff(grey, axis=0) ** 2).mean() + (np.diff(grey, axis=1) ** 2).mean())


def object_centroid(cell, empty: np.ndarray) -> np.ndarray:
    mask = np.abs(cell.camera.render_now().astype(int) - empty).sum(axis=2) > 60
    ys, xs = np.nonzero(mask)
    return np.array([xs.mean(), ys.mean()])


# --- defaults and white balance ---------------------------------------------------------------------


def test_defaults_and_a_balance_at_the_reference_leave_the_render_as_it_is(cell):
    image = cell.camera.render_now()
    effects = CameraEffects(CameraConfig(), FOVY_DEG, 5500.0, seed=0)
    assert effects.process(image, 1.0, np.array([0.2, 0.1])) is image  # every effect off
    for light_k in (3000.0, 8000.0):  # the render carries the light's tint: a 5500 K balance adds none
        effects.set_light_temperature(light_k)
        assert effects.process(image, 2.0) is image
    assert np.all(locked_wb_gains(5500.0, 5500.0) == 1.0)
    assert not cell.camera.effects.timed  # no state history is kept either


def test_a_balance_at_the_lights_temperature_shows_grey_as_grey(sim_profile):
    def chroma(image):
        means = image.reshape(-1, 3).mean(axis=0)
        return means / means.mean()

    with twin(sim_profile) as neutral:
        reference = chroma(neutral.camera.render_now())
    with twin(sim_profile, scene={"light_temperature_k": 3000.0}) as warm:
        cast = chroma(warm.camera.render_now())  # balanced for 5500 K: an orange cast
        warm.camera.apply_sensor(exposure_gain=1.0, white_balance_k=3000.0, noise_std=0.0)
        balanced = chroma(warm.camera.render_now())
    assert cast[0] / cast[2] > 1.3 * reference[0] / reference[2]
    assert balanced == pytest.approx(reference, abs=0.02)


def test_auto_white_balance_converges_to_grey_world_and_a_locked_one_keeps_its_cast(sim_profile):
    kw = {"white_balance_k": 9000.0, "auto_time_constant_s": 0.1}
    with twin(sim_profile, auto_white_balance=True, **kw) as auto, twin(sim_profile, **kw) as locked:
        auto_means = next_frames(auto, 20)[-1].reshape(-1, 3).mean(axis=0)
        locked_means = next_frames(locked, 20)[-1].reshape(-1, 3).mean(axis=0)
    assert auto_means.max() / auto_means.min() < 1.1
    assert locked_means.max() / locked_means.min() > 3  # the blue table, made bluer by the 9000 K balance


# --- exposure ---------------------------------------------------------------------------------------


def test_auto_exposure_brings_a_darkened_scene_back_and_locked_exposure_does_not(sim_profile):
    kw = {"ae_target": 100.0, "auto_time_constant_s": 0.1}
    with twin(sim_profile, auto_exposure=True, **kw) as auto, twin(sim_profile, **kw) as locked:
        assert next_frames(auto, 20)[-1].mean() == pytest.approx(100.0, abs=4.0)
        bright = next_frames(locked, 2)[-1].mean()
        for cell in (auto, locked):
            cell.physics.model.light_diffuse[:] *= 0.35
            cell.physics.model.light_ambient[:] *= 0.35
        auto_frames = [f.mean() for f in next_frames(auto, 15)]
        locked_dark = next_frames(locked, 15)[-1].mean()
        gain = auto.camera.effects.exposure_gain
    assert auto_frames[0] < 60  # the first frames show the darker scene ...
    assert auto_frames[-1] == pytest.approx(100.0, rel=0.05)  # ... 0.5 s (5 time constants) later it is back
    assert gain > 2.0
    assert locked_dark < 0.5 * bright


def test_apply_sensor_sets_the_locked_gain_and_the_read_noise(cell):
    cell.reset()
    plain = cell.camera.render_now()
    try:
        cell.camera.apply_sensor(exposure_gain=1.5, white_balance_k=5500.0, noise_std=0.0)
        brighter = cell.camera.render_now()
        assert np.array_equal(brighter, np.clip(np.rint(plain * 1.5), 0, 255).astype(np.uint8))
        cell.camera.apply_sensor(exposure_gain=1.0, white_balance_k=5500.0, noise_std=4.0)
        noisy = cell.camera.render_now().astype(int)
        assert (noisy - plain).std() == pytest.approx(4.0, rel=0.15)
    finally:
        cell.camera.apply_sensor(exposure_gain=1.0, white_balance_k=5500.0, noise_std=0.0)
    assert np.array_equal(cell.camera.render_now(), plain)


# --- noise ------------------------------------------------------------------------------------------


def test_noise_table_has_the_read_and_shot_noise_std_per_level():
    table = noise_table(read_std=2.0, shot_gain=0.5).reshape(256, 256).astype(float)
    for level in (30, 100, 180):
        assert table[level].mean() == pytest.approx(level, abs=0.1)
        assert table[level].std() == pytest.approx(math.sqrt(4.0 + 0.5 * level), rel=0.03)


def test_noise_is_fresh_every_frame_and_repeats_under_the_same_seed(sim_profile):
    kw = {"noise_std": 3.0, "shot_noise": 1.0}
    with twin(sim_profile, **kw) as a, twin(sim_profile, **kw) as b:
        frames_a, frames_b = next_frames(a, 3), next_frames(b, 3)
        render = a.camera.render_now()
    assert all(np.array_equal(x, y) for x, y in zip(frames_a, frames_b, strict=True))
    diff = frames_a[0].astype(int) - frames_a[1]  # a still scene: the difference is the noise alone
    assert np.count_nonzero(diff) > 0.8 * diff.size
    level = frames_a[0].reshape(-1, 3).mean(axis=0)  # red is dark, blue bright on the blue table
    assert diff.reshape(-1, 3).std(axis=0) == pytest.approx(np.sqrt(2 * (9.0 + level)), rel=0.2)
    cfg = dataclasses.replace(CameraConfig(), **kw)
    same = [CameraEffects(cfg, FOVY_DEG, 5500.0, seed=7).process(render) for _ in range(2)]
    other = CameraEffects(cfg, FOVY_DEG, 5500.0, seed=8).process(render)
    assert np.array_equal(same[0], same[1]) and not np.array_equal(same[0], other)


# --- motion blur ------------------------------------------------------------------------------------


def test_motion_blur_is_a_line_from_each_point_back_to_where_it_was():
    image = np.zeros((40, 60, 3), dtype=np.uint8)
    image[20, 30] = 240
    for motion in ((8.0, 3.0), (-2.0, 9.0)):
        out = motion_blur(image, np.array(motion)).astype(float)[..., 0]
        assert out.sum() == pytest.approx(240.0, rel=0.1)
        ys, xs = np.nonzero(out)
        offsets = np.stack([xs - 30, ys - 20], axis=1)
        along = offsets @ np.array(motion) / np.hypot(*motion)
        assert along.min() == pytest.approx(-np.hypot(*motion), abs=1.0) and along.max() == 0
        across = np.abs(offsets @ np.array([-motion[1], motion[0]]) / np.hypot(*motion))
        assert across.max() <= 1.0  # whole-pixel shear: a rasterised line


def test_scene_motion_of_a_camera_sliding_over_the_table():
    down = np.eye(3)  # the camera's x right, y up in the image, looking along its -z: down
    start, end = (np.array([0.0, 0.0, 0.4]), down), (np.array([0.01, 0.0, 0.4]), down)
    motion = scene_motion_px(start, end, (96, 72), FOVY_DEG, plane_z_m=0.0)
    f = focal_px(72, FOVY_DEG)
    assert motion == pytest.approx([-f * 0.01 / 0.4, 0.0], abs=1e-6)  # the table slides left


def test_motion_blur_grows_with_the_camera_speed(sim_profile):
    def blurred_over_sharp(cell, speed_mps: float) -> float:
        """Gradient energy of the last frame over that of the same state rendered without blur."""
        cell.reset()
        pairs = []

        def keep(c) -> None:  # a frame captured in this period shows the state now
            frame = c.camera.latest()
            if frame.timestamp_s == c.clock.now():
                pairs.append((frame.image, c.camera.render_now()))

        drive(cell, speed_mps, 0.25, on_period=keep)
        blurred, sharp = pairs[-1]
        return gradient_energy(blurred) / gradient_energy(sharp)

    with twin(sim_profile, exposure_time_s=0.1) as cell:
        still = drive(cell, 0.0, 0.2)[-1].image
        assert np.array_equal(still, cell.camera.render_now())  # a still camera: as rendered
        slow, fast = blurred_over_sharp(cell, 0.08), blurred_over_sharp(cell, 0.2)
    assert 0.9 > slow > 1.1 * fast
    assert fast < 0.8


# --- latency ----------------------------------------------------------------------------------------


def test_latency_shows_the_world_as_it_was_the_set_time_before_the_stamp(sim_profile):
    latency = 0.1
    with twin(sim_profile, sim_latency_s=latency) as cell:
        period = cell.arm.period_s
        views: dict[int, np.ndarray] = {}
        record = lambda c: views.__setitem__(round(c.clock.now() / period), c.camera.render_now())  # noqa: E731
        frames = drive(cell, 0.2, 0.4, on_period=record)
    late = [f for f in frames if f.timestamp_s > 0.25]
    assert len(late) >= 3
    for frame in late:
        tick = round(frame.timestamp_s / period)
        then = np.abs(frame.image.astype(int) - views[tick - round(latency / period)]).mean()
        now = np.abs(frame.image.astype(int) - views[tick]).mean()
        frame_earlier = np.abs(frame.image.astype(int) - views[tick - round(1.5 * latency / period)]).mean()
        assert then < 0.3 and now > 1.0 and frame_earlier > 0.4


def test_the_realtime_camera_thread_honours_latency(sim_profile):
    latency = 0.15
    with twin(sim_profile, size=(64, 48), clock="realtime", sim_latency_s=latency) as cell:
        cell.camera.set_streaming(True)
        before = cell.camera.render_now()
        q = cell.physics.arm_joints()
        q[0] += 0.3
        cell.arm.place_joints(q)
        moved_at = cell.clock.now()
        after = cell.camera.render_now()
        frame, frames = cell.camera.latest(), []
        while frame.timestamp_s < moved_at + latency + 0.15:
            frame = cell.camera.wait_newer(frame.seq, 2.0)
            frames.append(frame)

    def differs(image, reference) -> float:
        return float(np.abs(image.astype(int) - reference).mean())

    assert differs(after, before) > 3.0
    shown_old = [f for f in frames if moved_at + 0.01 < f.timestamp_s < moved_at + latency - 0.01]
    shown_new = [f for f in frames if f.timestamp_s > moved_at + latency + 0.01]
    assert shown_old and shown_new
    assert all(differs(f.image, before) < 1.0 for f in shown_old)
    assert all(differs(f.image, after) < 1.0 for f in shown_new)


def test_state_history_interpolates_and_clamps():
    history = StateHistory(nq=2, span_s=0.01, period_s=0.002)
    assert history.at(0.0) is None
    for k in range(30):  # wraps the ring (13 entries) twice
        history.push(0.002 * k, np.array([k, -k], dtype=float))
    assert history.at(0.002 * 25 + 0.001) == pytest.approx([25.5, -25.5])
    assert history.at(10.0) == pytest.approx([29.0, -29.0])
    assert history.at(0.0) == pytest.approx([17.0, -17.0])  # the oldest kept


# --- lens distortion --------------------------------------------------------------------------------


def test_distortion_moves_a_known_point_as_the_model_says():
    size, k1, k2 = (96, 72), 0.3, -0.2
    f, centre = focal_px(72, FOVY_DEG), np.array([47.5, 35.5])
    point = centre + f * np.array([0.3, -0.2])  # r^2 = 0.13
    r2 = 0.13
    expected = centre + f * np.array([0.3, -0.2]) * (1 + k1 * r2 + k2 * r2 * r2)
    assert distort_points(point, size, FOVY_DEG, k1, k2) == pytest.approx(expected)
    image = np.zeros((72, 96, 3), dtype=np.uint8)
    x, y = np.rint(point).astype(int)
    image[y - 1 : y + 2, x - 1 : x + 2] = 200
    warped = cv2.remap(image, *distortion_maps(size, FOVY_DEG, k1, k2), cv2.INTER_LINEAR).astype(float)
    ys, xs = np.nonzero(warped[..., 0])
    weights = warped[ys, xs, 0]
    seen = np.array([(xs * weights).sum(), (ys * weights).sum()]) / weights.sum()
    assert seen == pytest.approx(distort_points(np.array([x, y]), size, FOVY_DEG, k1, k2), abs=0.3)


def test_a_rendered_object_off_centre_moves_as_the_distortion_model_says(sim_profile):
    k1, k2 = 0.5, 0.5
    with twin(sim_profile) as plain, twin(sim_profile, distortion_k1=k1, distortion_k2=k2) as lens:
        home = plain.object_pose_in_base()[:2]
        seen = {}
        for name, cell in (("plain", plain), ("lens", lens)):
            cell.place_object(FAR_AWAY_XY, 0.0)
            empty = cell.camera.render_now().astype(int)
            cell.place_object(home + np.array([0.09, 0.12]), 0.0)
            seen[name] = object_centroid(cell, empty)
    predicted = distort_points(seen["plain"], SIZE, FOVY_DEG, k1, k2)
    assert np.linalg.norm(predicted - seen["plain"]) > 1.5
    assert np.linalg.norm(seen["lens"] - predicted) < 0.3 * np.linalg.norm(predicted - seen["plain"])


# --- compression ------------------------------------------------------------------------------------


def test_low_quality_mjpeg_differs_from_the_render_but_stays_close(sim_profile):
    with twin(sim_profile) as plain, twin(sim_profile, jpeg_quality=15) as mjpeg:
        raw, jpeg = plain.camera.latest().image, mjpeg.camera.latest().image
    assert jpeg.shape == raw.shape and jpeg.dtype == np.uint8 and not jpeg.flags.writeable
    diff = np.abs(jpeg.astype(int) - raw)
    assert diff.max() > 10  # blocks and ringing
    assert diff.mean() < 7.0  # ... on a close image: at quality 15 the colour means move a few levels
    assert jpeg.reshape(-1, 3).mean(axis=0) == pytest.approx(raw.reshape(-1, 3).mean(axis=0), abs=6.0)
