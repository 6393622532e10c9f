"""The twin wrist camera: the object shows dark on blue, frames follow the cell clock at camera.fps."""

from __future__ import annotations

import dataclasses
import os

os.environ.setdefault("MUJOCO_GL", "egl")

import numpy as np
import pytest

from app.hw.contracts import Camera
from app.sim import build_twin_cell

SIZE = (160, 120)
FAR_AWAY_XY = (0.6, 0.6)  # out of the camera's view at home


@pytest.fixture(scope="module")
def cell(sim_profile):
    twin = build_twin_cell(sim_profile, image_size_px=SIZE)
    yield twin
    twin.close()


@pytest.fixture()
def fresh(cell):
    cell.reset()
    return cell


def object_mask(cell) -> tuple[np.ndarray, np.ndarray]:
    """Pixels that change when the object is taken out of view, and the image with the object."""
    with_object = cell.camera.render_now().astype(int)
    pose = cell.object_pose_in_base()
    cell.place_object(FAR_AWAY_XY, 0.0)
    without = cell.camera.render_now().astype(int)
    cell.place_object(pose[:2], float(pose[5]))
    return np.abs(with_object - without).sum(axis=2) > 60, with_object


def test_twin_camera_implements_the_camera_contract(cell):
    assert isinstance(cell.camera, Camera)
    assert (cell.camera.width_px, cell.camera.height_px) == SIZE
    assert cell.camera.latest().image.shape == (SIZE[1], SIZE[0], 3)


def test_the_cube_is_dark_on_the_blue_table(fresh):
    frame = fresh.camera.latest()
    image = frame.image.astype(int)
    assert image.std() > 10  # not a constant image
    mask, _ = object_mask(fresh)
    assert mask.sum() > 100  # the cube covers a visible patch at 25 cm
    cube = image[mask]
    assert cube.mean() < 60  # dark
    background = image[~mask]
    top_half = image[: SIZE[1] // 2][~mask[: SIZE[1] // 2]]
    assert np.median(top_half[:, 2]) > 1.5 * np.median(top_half[:, 0])  # blue table around it
    assert background.mean() > cube.mean() + 40


def test_the_frame_changes_when_the_object_moves(fresh):
    before = fresh.camera.render_now().astype(int)
    ys, xs = np.nonzero(object_mask(fresh)[0])
    pose = fresh.object_pose_in_base()
    fresh.place_object(pose[:2] + np.array([0.03, 0.0]), 0.0)
    after = fresh.camera.render_now().astype(int)
    assert np.abs(after - before).sum(axis=2).astype(bool).sum() > 100
    ys2, xs2 = np.nonzero(object_mask(fresh)[0])
    shift_px = np.hypot(xs2.mean() - xs.mean(), ys2.mean() - ys.mean())
    assert shift_px > 5  # 3 cm at 25 cm is ~15 px at this size


def test_frames_come_at_camera_fps_on_the_cell_clock(fresh):
    first = fresh.camera.latest()
    frames = [fresh.camera.wait_newer(first.seq, 1.0)]
    for _ in range(5):
        frames.append(fresh.camera.wait_newer(frames[-1].seq, 1.0))
    assert [f.seq for f in frames] == list(range(first.seq + 1, first.seq + 7))
    gaps = np.diff([f.timestamp_s for f in frames])
    interval = 1.0 / fresh.profile.camera.fps
    assert np.all(np.abs(gaps - interval) <= fresh.arm.period_s + 1e-9)
    # fast clock: wait_newer returns at the step that captured the frame
    assert frames[-1].timestamp_s == pytest.approx(fresh.clock.now())


def test_an_idle_camera_renders_nothing_and_then_serves_a_fresh_frame(fresh):
    seq = fresh.camera.latest().seq
    fresh.clock.sleep(3.0)  # nobody reads: streaming stops after camera.IDLE_AFTER_S
    assert not fresh.camera.streaming
    fresh.clock.sleep(1.0)
    frame = fresh.camera.latest()
    assert frame.seq <= seq + 35  # frames only in the first idle second (30 fps)
    assert frame.timestamp_s == pytest.approx(fresh.clock.now())


def first_frame(profile, seed: int, noise_std: float) -> np.ndarray:
    camera = dataclasses.replace(profile.camera, noise_std=noise_std)
    twin = build_twin_cell(dataclasses.replace(profile, camera=camera), seed=seed, image_size_px=(64, 48))
    try:
        return twin.camera.latest().image.astype(int)
    finally:
        twin.close()


def test_noise_is_added_and_repeats_under_the_same_seed(sim_profile):
    noisy_a, noisy_b = first_frame(sim_profile, 3, 6.0), first_frame(sim_profile, 3, 6.0)
    clean = first_frame(sim_profile, 3, 0.0)
    assert np.array_equal(noisy_a, noisy_b)
    assert (noisy_a - clean).std() == pytest.approx(6.0, rel=0.2)
    assert not np.array_equal(first_frame(sim_profile, 4, 6.0), noisy_a)


def test_full_size_frame_has_c920_intrinsics_and_looks_along_the_tool(sim_profile):
    twin = build_twin_cell(sim_profile)
    try:
        assert twin.camera.latest().image.shape == (480, 640, 3)
        p = twin.physics
        assert p.model.cam_fovy[p.idx.camera] == pytest.approx(43.3, abs=0.1)
        twin.clock.sleep(0.01)
        import mujoco

        mujoco.mj_forward(p.model, p.data)
        optical_axis = -p.data.cam_xmat[p.idx.camera].reshape(3, 3)[:, 2]
        tool_z = p.data.site_xmat[p.idx.tcp_site].reshape(3, 3)[:, 2]
        tilt = np.degrees(np.arccos(optical_axis @ tool_z))
        assert tilt == pytest.approx(sim_profile.camera.mount_tilt_deg, abs=0.01)
        assert optical_axis[2] < -0.9  # tool down: the camera looks down
    finally:
        twin.close()
