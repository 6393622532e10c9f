"""The twin's realistic scene: shadows, textured tables, clutter, object looks, more lights; the default
profile renders exactly as a model without any of it."""

from __future__ import annotations

import os
import xml.etree.ElementTree as ET

os.environ.setdefault("MUJOCO_GL", "egl")

import mujoco
import numpy as np
import pytest

from app.geometry import pose_to_matrix
from app.kinematics import inverse
from app.sim import build_twin_cell
from app.sim import scene_objects as so
from app.sim import textures as tx
from app.sim.mjcf import LIGHT_NAMES, TABLE_TEXTURE, build_mjcf, compile_model, table_texture_pixels
from app.sim.randomize import draw_clutter
from app.sim.twin_camera import _Offscreen

SIZE = (96, 72)
TEXTURES = ("wood", "fabric", "laminate")


def scene_profile(sim_profile, **scene):
    return sim_profile.with_overrides({"scene": scene}, "test_twin_realism")


def render_home(profile, size=SIZE) -> np.ndarray:
    cell = build_twin_cell(profile, image_size_px=size)
    try:
        return cell.camera.render_now().astype(int)
    finally:
        cell.close()


def render_model(model, qpos) -> np.ndarray:
    """A frame of the wrist camera straight from ``model`` (no camera pipeline)."""
    data = mujoco.MjData(model)
    data.qpos[:] = qpos
    mujoco.mj_forward(model, data)
    renderer = _Offscreen(model, *SIZE)
    camera = mujoco.MjvCamera()
    camera.type = mujoco.mjtCamera.mjCAMERA_FIXED
    camera.fixedcamid = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_CAMERA, "wrist_cam")
    try:
        return renderer.render(model, data, camera)
    finally:
        renderer.close()


def without_rig(xml: str) -> str:
    """The generated MJCF with the idle rig cut out: the fill lights, the clutter slots, the table's
    texture and material (what the model had before the realistic scene)."""
    root = ET.fromstring(xml)
    world, asset = root.find("worldbody"), root.find("asset")
    for el in list(world):
        if (el.tag == "light" and el.get("name") != "key") or (el.get("name") or "").startswith("clutter"):
            world.remove(el)
    for el in list(asset):
        if el.get("name") == TABLE_TEXTURE:
            asset.remove(el)
    return ET.tostring(root, encoding="unicode")


def test_default_mjcf_has_no_shadows_one_light_a_plain_table_and_no_visible_clutter(sim_profile):
    root = ET.fromstring(build_mjcf(sim_profile, SIZE)[0])
    assert root.find("visual/quality").get("shadowsize") == "0"
    assert root.find("visual/quality").get("offsamples") == "0"
    lights = {el.get("name"): el for el in root.iter("light")}
    assert set(lights) == set(LIGHT_NAMES)
    assert [lights[n].get("active") for n in LIGHT_NAMES] == ["true", "false", "false"]
    assert all(el.get("castshadow") == "false" for el in lights.values())
    assert root.find("visual/headlight").get("ambient") == "0.0 0.0 0.0"
    table = root.find("worldbody/geom[@name='table']")
    assert table.get("material") is None and table.get("rgba") == "0.1 0.25 0.75 1"
    clutter = [g for g in root.iter("geom") if (g.get("name") or "").startswith("clutter")]
    assert len(clutter) == so.CLUTTER_SLOTS
    for geom in clutter:
        assert geom.get("rgba").split()[3] == "0" and geom.get("contype") == "0" == geom.get("conaffinity")


def test_the_idle_rig_changes_no_pixel_of_the_default_render(sim_profile):
    """The shipped models were trained on the images of a model without the rig: same bytes."""
    model = compile_model(sim_profile, SIZE, seed=0)
    xml, textures = build_mjcf(sim_profile, SIZE, seed=0)
    bare = mujoco.MjModel.from_xml_string(without_rig(xml))
    tx.apply_textures(bare, textures, 0)
    assert bare.nlight == 1 and bare.ngeom == model.ngeom - so.CLUTTER_SLOTS
    qpos = model.qpos0.copy()
    qpos[:6] = sim_profile.arm.home_joints_rad
    assert np.array_equal(render_model(model, qpos), render_model(bare, qpos))


def tcp_above_table_joints(cell, height_m: float) -> np.ndarray:
    home = cell.arm.read_state()
    tcp = pose_to_matrix(home.tcp_pose_in_base)
    tcp[2, 3] = height_m
    flange = tcp @ np.linalg.inv(pose_to_matrix(np.r_[cell.profile.arm.tcp_offset_m, 0.0, 0.0, 0.0]))
    return inverse(flange, home.joints_rad)


def test_shadows_darken_the_table_under_the_gripper_and_leave_lit_parts_alone(sim_profile):
    images = []
    for profile in (sim_profile, scene_profile(sim_profile, shadows=True, shadow_size_px=512)):
        cell = build_twin_cell(profile, image_size_px=SIZE)
        try:
            cell.set_joints(tcp_above_table_joints(cell, 0.10))  # gripper 10 cm above the table
            images.append(cell.camera.render_now().astype(int).sum(axis=2))
        finally:
            cell.close()
    off, on = images
    shaded = (slice(0, 18), slice(50, 90))  # the table beyond the cube, under the gripper body
    assert on[shaded].mean() < 0.6 * off[shaded].mean()
    lit = (slice(62, 72), slice(34, 62))  # the table between the fingers, toward the camera
    assert np.abs(on[lit] - off[lit]).max() <= 3  # the key light's ambient moved to the headlight
    assert np.all(on <= off + 3)  # shadows only darken


@pytest.mark.parametrize("name", TEXTURES)
def test_each_table_texture_is_seeded_tileable_and_unlike_plain(name):
    rgb = (0.1, 0.25, 0.75)
    a, b, other = (table_texture_pixels(name, rgb, s) for s in (3, 3, 4))
    assert a.shape == (512, 512, 3) and a.dtype == np.uint8
    assert np.array_equal(a, b) and not np.array_equal(a, other)
    assert a.astype(float).std(axis=(0, 1)).max() > 4.0  # a pattern, not a flat colour
    plain = table_texture_pixels("plain", rgb, 3)
    assert plain.std(axis=(0, 1)).max() == 0.0
    # tiles seamlessly: across the wrap, neighbouring rows and columns differ as inside the tile (wood
    # rows: the wrap is a plank joint, like the one between its first two planks)
    f = a.astype(float)
    for axis in (0, 1):
        wrap = np.abs(np.take(f, 0, axis=axis) - np.take(f, -1, axis=axis)).mean()
        if name == "wood" and axis == 0:
            inside = np.abs(f[128] - f[127]).mean()
        else:
            inside = np.abs(np.diff(f, axis=axis)).mean()
        assert wrap < 2.0 * inside + 1.0


def test_a_textured_table_renders_unlike_the_plain_one_and_repeats_for_a_seed(sim_profile):
    plain = render_home(sim_profile)
    table = (slice(0, 20), slice(0, 96))  # the table beyond the cube
    for name in TEXTURES:
        profile = scene_profile(sim_profile, table_texture=name)
        image = render_home(profile)
        assert np.abs(image[table] - plain[table]).mean() > 2.0, name
        assert image[table].std(axis=(0, 1)).max() > plain[table].std(axis=(0, 1)).max() + 1.0, name
    again = render_home(scene_profile(sim_profile, table_texture="wood"))
    assert np.array_equal(again, render_home(scene_profile(sim_profile, table_texture="wood")))


def test_clutter_keeps_clear_of_the_object_and_the_count_matches():
    for seed in range(40):
        rng = np.random.default_rng(seed)
        count = seed % (so.CLUTTER_SLOTS + 1)
        clearance = 0.04 + 0.02 * (seed % 5)
        items = draw_clutter(rng, count, (-0.45, -0.1), clearance)
        assert len(items) == count
        for it in items:
            gap = np.hypot(it.xy_m[0] + 0.45, it.xy_m[1] + 0.1) - it.footprint_radius_m
            assert gap >= clearance - 1e-9
            assert gap <= clearance + 0.2 + 1e-9  # in the ring the camera mostly sees
            assert it.shape in so.CLUTTER_SHAPES


def test_profile_clutter_is_in_the_model_visible_with_contacts_and_clear_of_the_object(sim_profile):
    profile = scene_profile(sim_profile, clutter_count=5, clutter_clearance_m=0.1)
    model = compile_model(profile, SIZE, seed=0)
    geoms = [mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_GEOM, so.clutter_slot_name(i)) for i in range(8)]
    visible = [g for g in geoms if model.geom_rgba[g, 3] > 0]
    assert len(visible) == 5
    assert all(model.geom_contype[g] == 1 for g in visible)
    data = mujoco.MjData(model)
    mujoco.mj_forward(model, data)
    for g in visible:
        xy, half = data.geom_xpos[g][:2], model.geom_aabb[g][3:5]  # footprint radius: half the diagonal
        assert np.hypot(xy[0] + 0.45, xy[1] + 0.1) - np.hypot(*half) >= 0.1 - 1e-6
    assert render_home(profile).std() > 0  # it compiles and renders


def test_object_colour_and_label_change_the_object_only(sim_profile):
    base = render_home(sim_profile)
    coloured = render_home(scene_profile(sim_profile, object_rgb=[0.9, 0.4, 0.1]))
    changed = np.abs(coloured - base).sum(axis=2) > 30
    assert 50 < changed.sum() < 0.3 * changed.size  # the cube's pixels, not the table's
    assert coloured[changed][:, 0].mean() > 120  # now orange-red
    labelled = render_home(scene_profile(sim_profile, object_rgb=[0.9, 0.4, 0.1], object_label=True))
    assert not np.array_equal(labelled, coloured)


def test_fill_lights_brighten_the_scene_and_a_warm_light_tints_it(sim_profile):
    one = render_home(sim_profile)
    three = render_home(scene_profile(sim_profile, light_count=3))
    assert three.mean() > one.mean() + 5
    warm = render_home(scene_profile(sim_profile, light_temperature_k=3000.0))
    # the render is balanced for 5500 K and the camera's white balance stays there: red over blue
    assert warm[..., 0].mean() / warm[..., 2].mean() > 1.2 * one[..., 0].mean() / one[..., 2].mean()
