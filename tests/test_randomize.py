"""Scenes drawn from seeds: scene k is the same for the same (seed, k), stays inside the [randomize]
ranges, and ``TwinCell.show_scene`` shows it without recompiling (textures re-uploaded)."""

from __future__ import annotations

import dataclasses
import os

os.environ.setdefault("MUJOCO_GL", "egl")

import cv2
import numpy as np
import pytest

from app.cli import main as cli_main
from app.errors import ConfigError
from app.sim import build_twin_cell
from app.sim.randomize import FILL_SHARE, MIN_LIGHT_HEIGHT_M, draw_scene, own_object_rgb

SIZE = (64, 48)
QUIET = {"noise_std": [0.0, 0.0]}  # no read noise: frames compare byte for byte


def randomized(profile, **changes):
    return profile.with_overrides({"randomize": changes}, "test_randomize")


@pytest.fixture(scope="module")
def quiet(sim_profile):
    return randomized(sim_profile, **QUIET)


def test_scene_k_is_a_pure_function_of_the_seed_and_k(sim_profile):
    assert draw_scene(sim_profile, 3) == draw_scene(sim_profile, 3)
    assert draw_scene(sim_profile, 3) != draw_scene(sim_profile, 4)
    assert draw_scene(randomized(sim_profile, seed=1), 3) != draw_scene(sim_profile, 3)


def test_draws_stay_inside_the_randomize_ranges(sim_profile):
    r, scene = sim_profile.randomize, sim_profile.scene
    textures, counts = set(), set()
    for k in range(60):
        d = draw_scene(sim_profile, k)
        assert r.light_count[0] <= d.light_count <= r.light_count[1]
        key = np.asarray(d.light_positions_m[0])
        offset = key - np.asarray(scene.light_pos_m)
        assert np.all(np.abs(offset[:2]) <= r.light_offset_m + 1e-12)
        assert key[2] >= MIN_LIGHT_HEIGHT_M
        assert r.light_intensity[0] <= d.light_intensities[0] <= r.light_intensity[1]
        for fill in d.light_intensities[1:]:
            assert FILL_SHARE * r.light_intensity[0] <= fill <= FILL_SHARE * r.light_intensity[1]
        assert r.light_temperature_k[0] <= d.light_temperature_k <= r.light_temperature_k[1]
        assert d.table_texture in r.table_textures
        assert np.all(np.abs(np.subtract(d.table_rgb, scene.table_rgb)) <= r.table_rgb_jitter + 1e-12)
        assert r.clutter_count[0] <= len(d.clutter) <= r.clutter_count[1]
        own = np.asarray(own_object_rgb(sim_profile))
        assert np.all(np.abs(np.subtract(d.object_rgb, own)) <= r.object_rgb_jitter + 1e-12)
        assert not d.object_label  # probability 0 by default
        assert d.object_scale == 1.0
        assert r.object_mass_scale[0] <= d.object_mass_scale <= r.object_mass_scale[1]
        assert r.object_friction[0] <= d.object_friction <= r.object_friction[1]
        assert r.exposure_gain[0] <= d.exposure_gain <= r.exposure_gain[1]
        assert r.white_balance_k[0] <= d.white_balance_k <= r.white_balance_k[1]
        assert r.noise_std[0] <= d.noise_std <= r.noise_std[1]
        assert d.mount_offset_m == (0.0, 0.0, 0.0) and d.mount_tilt_rad == (0.0, 0.0, 0.0)
        textures.add(d.table_texture)
        counts.add(len(d.clutter))
    assert textures == set(r.table_textures) and len(counts) > 2  # the draws do vary


def test_a_fixed_range_fixes_a_value_and_leaves_the_other_draws_as_they_were(sim_profile):
    base = draw_scene(sim_profile, 7)
    fixed = draw_scene(randomized(sim_profile, light_intensity=[0.9, 0.9], mount_offset_mm=5.0), 7)
    assert fixed.light_intensities[0] == 0.9
    assert all(v == pytest.approx(FILL_SHARE * 0.9) for v in fixed.light_intensities[1:])
    assert max(abs(v) for v in fixed.mount_offset_m) <= 0.005 and fixed.mount_offset_m != (0.0, 0.0, 0.0)
    changed = {"light_intensities", "mount_offset_m"}
    for f in dataclasses.fields(base):
        if f.name not in changed:
            assert getattr(fixed, f.name) == getattr(base, f.name), f.name


def test_the_label_probability_decides_the_label(sim_profile):
    always = randomized(sim_profile, object_label_probability=1.0)
    assert all(draw_scene(always, k).object_label for k in range(10))


def test_a_randomize_range_is_validated_with_a_clear_error(sim_profile):
    with pytest.raises(ConfigError, match=r"randomize\.light_count = \[3, 1\] is an empty range"):
        sim_profile.with_overrides({"randomize": {"light_count": [3, 1]}}, "test")
    with pytest.raises(ConfigError, match=r"randomize\.table_textures"):
        sim_profile.with_overrides({"randomize": {"table_textures": ["marble"]}}, "test")


def test_the_same_scene_gives_the_same_image_and_another_scene_another(quiet):
    cells = [build_twin_cell(quiet, image_size_px=SIZE) for _ in range(2)]
    try:
        draws = [cell.show_scene(5) for cell in cells]
        assert draws[0] == draws[1] == cells[0].scene_draw
        a, b = (cell.camera.render_now() for cell in cells)
        assert np.array_equal(a, b)
        cells[1].show_scene(6)
        assert not np.array_equal(a, cells[1].camera.render_now())
    finally:
        for cell in cells:
            cell.close()


def test_show_scene_uploads_the_new_table_texture_to_a_running_renderer(quiet):
    wood = randomized(quiet, table_textures=["wood"], light_count=[1, 1], clutter_count=[0, 0])
    running = build_twin_cell(wood, image_size_px=SIZE)
    fresh = build_twin_cell(wood, image_size_px=SIZE)
    try:
        before = running.camera.render_now()  # this renderer uploaded the plain table's textures
        running.show_scene(2)
        fresh.show_scene(2)  # its renderer is made after the change
        after, reference = running.camera.render_now(), fresh.camera.render_now()
        assert np.array_equal(after, reference)
        table = (slice(0, 16), slice(0, 64))
        assert after[table].astype(float).std(axis=(0, 1)).max() > 2.0  # the grain shows
        assert before[table].astype(float).std(axis=(0, 1)).max() == 0.0
        running.show_scene(3)  # another wood: another pattern and colour
        assert not np.array_equal(running.camera.render_now(), after)
    finally:
        running.close()
        fresh.close()


def test_show_scene_writes_physics_camera_mount_and_sensor(sim_profile):
    profile = randomized(sim_profile, mount_offset_mm=10.0, mount_tilt_deg=3.0, clutter_count=[6, 6])
    cell = build_twin_cell(profile, image_size_px=SIZE)
    try:
        model, idx, rig = cell.physics.model, cell.physics.idx, cell.physics.rig
        draw = cell.show_scene(11)
        assert model.body_mass[idx.object_body] == pytest.approx(rig.mass0 * draw.object_mass_scale)
        assert np.allclose(model.geom_friction[rig.object_geoms, 0], draw.object_friction)
        assert np.allclose(model.cam_pos[idx.camera], rig.cam_pos0 + draw.mount_offset_m)
        assert not np.allclose(model.cam_quat[idx.camera], rig.cam_quat0)
        assert list(model.light_active) == [n < draw.light_count for n in range(3)]
        assert sum(model.geom_rgba[g, 3] > 0 for g in rig.clutter_geoms) == 6
        assert cell.camera.effects.exposure_gain == pytest.approx(draw.exposure_gain)
        cell.clock.sleep(0.3)  # the object and the clutter stay put
        assert cell.object_pose_in_base()[2] == pytest.approx(cell.object_size_m[2] / 2, abs=1e-3)
    finally:
        cell.close()


def test_a_session_draw_shows_scene_0_at_build_with_its_object_scale(sim_profile):
    profile = randomized(sim_profile, per="session", object_scale=[1.2, 1.2])
    cell = build_twin_cell(profile, image_size_px=SIZE)
    try:
        assert cell.scene_draw == draw_scene(profile, 0)
        assert np.allclose(cell.object_size_m, 1.2 * 0.05)
        cell.clock.sleep(0.2)
        assert cell.object_pose_in_base()[2] == pytest.approx(0.03, abs=1e-3)
    finally:
        cell.close()
    plain = build_twin_cell(sim_profile, image_size_px=SIZE)
    assert plain.scene_draw is None  # randomize.per = "off": the profile's own scene
    plain.close()


def test_the_scenes_command_writes_a_labelled_contact_sheet(tmp_path, capsys):
    out = tmp_path / "sheet.png"
    args = ["sim", "scenes", "--n", "3", "--seed-base", "4", "--tile", "64x48", "--out", str(out)]
    assert cli_main(args) == 0
    assert "scenes 4..6" in capsys.readouterr().out
    sheet = cv2.imread(str(out))
    assert sheet.shape == (2 * (48 + 4) + 4, 2 * (64 + 4) + 4, 3)  # 2 x 2 grid, one tile blank
    assert sheet[4:52, 72:136].std() > 5.0


def test_snapshot_with_a_seed_shows_that_scene(tmp_path):
    paths = [tmp_path / name for name in ("own.png", "seed2.png", "seed2_again.png")]
    assert cli_main(["sim", "snapshot", "--out", str(paths[0])]) == 0
    for path in paths[1:]:
        assert cli_main(["sim", "snapshot", "--seed", "2", "--out", str(path)]) == 0
    own, seed2, again = (cv2.imread(str(p)) for p in paths)
    assert own.shape == seed2.shape == (480, 640, 3)
    assert not np.array_equal(own, seed2) and np.array_equal(seed2, again)
