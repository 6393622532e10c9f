"""P0: small timestamped JSON per object, earlier versions kept, clear errors, pre-grasp geometry."""

import json

import numpy as np
import pytest

from app.control import p0 as p0_values
from app.errors import ConfigError, DatasetError
from app.geometry import matrix_to_pose, pose_to_matrix, rot_z, yaw_of
from app.workflows import p0_store

POSE = np.array([0.05, -0.45, 0.15, np.pi, 0.0, 0.0])


def test_save_and_load_round_trip(tmp_path):
    p0 = p0_values.make_p0("cube", POSE, 0.12, 90.0, method="from-object", profile_name="sim")
    path = p0_store.save_p0(tmp_path, p0)
    assert path == tmp_path / "objects" / "cube" / "p0.json"
    raw = json.loads(path.read_text())  # human-readable JSON with the conventions spelled out
    assert (
        raw["object"] == "cube" and raw["grasp_depth_m"] == 0.12 and "rotation vector" in raw["conventions"]
    )
    assert raw["taught_at"].endswith("Z")
    loaded = p0_store.load_p0(tmp_path, "cube")
    assert loaded == p0 and np.array_equal(loaded.pose, POSE)


def test_teaching_again_keeps_the_previous_version(tmp_path):
    first = p0_values.make_p0("cube", POSE, 0.12, 90.0)
    p0_store.save_p0(tmp_path, first)
    second = p0_values.make_p0("cube", POSE + np.array([0.01, 0, 0, 0, 0, 0]), 0.10, 80.0)
    p0_store.save_p0(tmp_path, second)
    third = p0_values.make_p0("cube", POSE + np.array([0.02, 0, 0, 0, 0, 0]), 0.10, 80.0)
    p0_store.save_p0(tmp_path, third)
    assert p0_store.load_p0(tmp_path, "cube") == third
    versions = p0_store.list_p0_versions(tmp_path, "cube")
    assert [p0_store.read_p0_file(v) for v in versions] == [first, second]
    assert all(v.name.startswith("p0-") and v.suffix == ".json" for v in versions)


def test_missing_p0_names_the_teach_command(tmp_path):
    with pytest.raises(DatasetError) as err:
        p0_store.load_p0(tmp_path, "mug", profile_arg="sim")
    msg = str(err.value)
    assert "python -m app teach --profile sim --object mug" in msg and f"--data-root {tmp_path}" in msg


def test_bad_names_and_values_are_refused(tmp_path):
    with pytest.raises(ConfigError, match="folder name"):
        p0_values.make_p0("../etc", POSE, 0.1, 50.0)
    with pytest.raises(ConfigError, match="grasp depth"):
        p0_values.make_p0("cube", POSE, -0.1, 50.0)
    with pytest.raises(ConfigError, match="6 finite"):
        p0_values.make_p0("cube", [0, 0, np.nan, 0, 0, 0], 0.1, 50.0)
    path = p0_store.p0_path(tmp_path, "cube")
    path.parent.mkdir(parents=True)
    path.write_text('{"format": "p0/1", "object": "cube"}')
    with pytest.raises(DatasetError, match="teach P0 again"):
        p0_store.load_p0(tmp_path, "cube")


def test_pregrasp_pose_points_the_tool_down_above_the_object_with_its_yaw():
    obj = np.eye(4)
    obj[:3, :3] = rot_z(0.3)
    obj[:3, 3] = [0.02, -0.5, 0.025]
    pose = p0_values.pregrasp_pose_above(matrix_to_pose(obj), 0.12)
    t = pose_to_matrix(pose)
    assert np.allclose(t[:3, 3], [0.02, -0.5, 0.145])
    assert np.allclose(t[:3, 2], [0, 0, -1])  # tool z axis down
    assert yaw_of(t[:3, :3]) == pytest.approx(0.3)  # tool x along the object's x
    # from a tool yawed near 0.3 + pi the half-turn-symmetric grasp is chosen instead of spinning
    near = rot_z(0.3 + np.pi - 0.1) @ np.diag([1.0, -1.0, -1.0])
    flipped = pose_to_matrix(p0_values.pregrasp_pose_above(matrix_to_pose(obj), 0.12, near_tool_rot=near))
    assert np.allclose(flipped[:3, 0], -t[:3, 0]) and np.allclose(flipped[:3, 2], [0, 0, -1])


def _teach_cli(argv):
    import contextlib
    import io

    from app.cli import main

    out, err = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        code = main(["teach", *argv, "--json"])
    return code, json.loads(out.getvalue().strip().splitlines()[-1])


def test_teach_cli_on_the_twin_from_the_object_and_from_the_arm(tmp_path, monkeypatch):
    monkeypatch.setenv("MUJOCO_GL", "egl")
    from app.config import load_profile
    from app.sim import build_twin_cell

    profile = load_profile("sim")
    twin = build_twin_cell(profile)
    object_pose, home_tcp = twin.object_pose_in_base(), twin.arm.read_state().tcp_pose_in_base
    twin.close()
    code, out = _teach_cli(
        ["--profile", "sim", "--object", "cube", "--from-object", "--data-root", str(tmp_path)]
    )
    assert code == 0 and out["method"] == "from-object" and out["previous_p0_file"] is None
    t = pose_to_matrix(np.array(out["pose_in_base"]))
    above = np.array([0, 0, profile.teach.pregrasp_height_m])
    assert np.allclose(t[:3, 3], object_pose[:3] + above, atol=1e-9)
    assert np.allclose(t[:3, 2], [0, 0, -1], atol=1e-9)  # tool pointing down
    assert out["grasp_depth_m"] == profile.teach.grasp_depth_m
    assert out["gripper_open_mm"] == profile.gripper.open_width_mm
    # taught again from the arm's current pose (the twin starts at home): the first version is kept
    code, again = _teach_cli(["--profile", "sim", "--object", "cube", "--grasp-depth-m", "0.08",
                              "--data-root", str(tmp_path)])  # fmt: skip
    assert code == 0 and again["method"] == "current-pose" and again["grasp_depth_m"] == 0.08
    assert np.allclose(again["pose_in_base"], home_tcp, atol=1e-6)
    assert p0_store.read_p0_file(again["previous_p0_file"]).pose_in_base == tuple(out["pose_in_base"])


def test_teach_from_object_on_the_real_cell_is_refused_with_the_way_to_do_it(tmp_path):
    code, out = _teach_cli(
        ["--profile", "real", "--object", "cube", "--from-object", "--data-root", str(tmp_path)]
    )
    assert code == 2 and out["error_type"] == "ConfigError" and "free-drive" in out["error"]
    assert not (tmp_path / "objects").exists()
