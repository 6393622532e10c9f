"""The twin scene: the profile's object where the profile puts it, resets, and object helpers."""

from __future__ import annotations

import dataclasses
import os

os.environ.setdefault("MUJOCO_GL", "egl")

import numpy as np
import pytest

from app.config.schema import SceneConfig
from app.errors import ConfigError
from app.geometry import rotvec_to_matrix, yaw_of
from app.sim import OBJECT_NAMES, build_twin_cell
from app.sim.scene_objects import OBJECTS, object_spec


def test_profile_object_choices_are_the_twin_objects():
    choices = dataclasses.fields(SceneConfig)[0].metadata["choices"]
    assert tuple(choices) == OBJECT_NAMES == ("cube", "cylinder", "prism", "bottle")


def test_objects_are_graspable_sizes_and_distinct_shapes():
    for spec in OBJECTS.values():
        grasp_width = min(spec.size_m[:2])
        assert 0.04 <= grasp_width <= 0.06, spec.name
    assert OBJECTS["cube"].size_m == (0.05, 0.05, 0.05)
    assert len({spec.size_m for spec in OBJECTS.values()}) == len(OBJECTS)


def test_unknown_object_name_is_a_config_error_listing_the_choices():
    with pytest.raises(ConfigError, match="choose one of cube, cylinder, prism, bottle"):
        object_spec("sphere")


def test_the_object_rests_on_the_table_at_the_profile_place(sim_profile, cell):
    cell.reset()
    cell.clock.sleep(0.2)
    pose = cell.object_pose_in_base()
    assert np.allclose(pose[:2], sim_profile.scene.object_xy_m, atol=1e-3)
    assert pose[2] == pytest.approx(cell.object_size_m[2] / 2, abs=5e-4)  # table top at base z = 0
    assert cell.object_name == "cube"


@pytest.mark.parametrize("name", OBJECT_NAMES)
def test_each_object_stands_still_where_the_profile_puts_it(sim_profile, name):
    scene = dataclasses.replace(
        sim_profile.scene, object=name, object_xy_m=(-0.4, -0.15), object_yaw_deg=30.0
    )
    twin = build_twin_cell(dataclasses.replace(sim_profile, scene=scene), image_size_px=(64, 48))
    try:
        twin.clock.sleep(0.5)
        pose = twin.object_pose_in_base()
        assert np.allclose(pose[:2], (-0.4, -0.15), atol=1e-3)
        assert np.degrees(yaw_of(rotvec_to_matrix(pose[3:]))) == pytest.approx(30.0, abs=0.5)
        assert pose[2] == pytest.approx(twin.object_size_m[2] / 2, abs=1e-3)
    finally:
        twin.close()


def test_place_object_moves_and_turns_it_and_reset_puts_it_back(sim_profile, cell):
    cell.place_object((-0.5, -0.05), np.radians(-40.0))
    cell.clock.sleep(0.1)
    pose = cell.object_pose_in_base()
    assert np.allclose(pose[:2], (-0.5, -0.05), atol=1e-3)
    assert np.degrees(yaw_of(rotvec_to_matrix(pose[3:]))) == pytest.approx(-40.0, abs=0.5)
    t_before = cell.clock.now()
    cell.reset()
    assert cell.clock.now() >= t_before  # the cell clock never goes back
    assert np.allclose(cell.object_pose_in_base()[:2], sim_profile.scene.object_xy_m, atol=1e-3)
    assert np.allclose(cell.arm.read_state().joints_rad, sim_profile.arm.home_joints_rad, atol=1e-3)
    assert cell.gripper.read_state().width_mm == pytest.approx(sim_profile.gripper.open_width_mm, abs=0.5)
