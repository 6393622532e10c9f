"""The honest bench's trial protocol on the twin: the paper's placement anywhere in the start view, the
blind baseline, and the accuracy measure.

The blind baseline needs no model: it grasps at the taught P0 with the camera unused. Where the object
stands at its taught place it must succeed and be accurate; where the object stands well away it must
fail. A condition the blind grasp passes measures the gripper, not vision.
"""

from __future__ import annotations

from contextlib import contextmanager

import numpy as np
import pytest
from c2f_fixtures import twin_profile, write_profile

from app.cell_factory import open_cell
from app.config import load_profile
from app.control.collection import offset_to_pose
from app.control.grasping import TwinScene
from app.control.grasping.view import draw_in_view, object_corners
from app.control.scenes import scene_index
from app.control.trials.runner import TrialOptions, TrialRunner
from app.errors import ConfigError
from app.workflows.paths import Paths
from app.workflows.teach import ensure_p0
from app.workflows.trials import run_trials

PROFILE = twin_profile(
    "bench-protocol-test",
    """
[controller]
descend_speed_mps = 0.15
lift_m = 0.06
hold_s = 0.2
box_half_side_m = 0.2
[trials]
start_height_m = 0.12
start_offset_m = 0.0
object_offset_m = 0.0
""",
)


@pytest.fixture(scope="module")
def profile(tmp_path_factory):
    return load_profile(write_profile(tmp_path_factory.mktemp("bench_protocol"), PROFILE))


@pytest.fixture(scope="module")
def paths(tmp_path_factory, profile):
    root = tmp_path_factory.mktemp("bench_protocol_data")
    p = Paths(root / "data", root / "models", root / "trials")
    ensure_p0(profile, p, "cube")
    return p


@contextmanager
def scene_at_the_start_pose(profile, paths, image_size_px):
    """(cell, trial scene) with the arm at the paper's start pose, 12 cm above the cube's P0."""
    p0 = ensure_p0(profile, paths, "cube")
    cell = open_cell(profile, image_size_px)
    try:
        runner = TrialRunner(cell, profile, p0, None, None, None)
        runner.move_to(offset_to_pose(p0.pose, np.array([0.0, 0.0, 0.12, 0.0])))
        yield cell, TwinScene.of(cell.truth, p0, profile)
    finally:
        cell.close()


def test_a_paper_placement_never_puts_the_object_outside_the_start_view(profile, paths):
    view_profile = profile.with_overrides({"trials": {"placement": "view"}}, "test")
    with scene_at_the_start_pose(view_profile, paths, (160, 120)) as (cell, scene):
        view = scene.start_view()
        rng = np.random.default_rng(7)
        offsets = []
        for _ in range(150):
            rec = scene.place(rng, 0.0, 45.0)
            obj = np.asarray(rec["object_pose_in_base"])
            yaw = np.arctan2(*_yaw_sin_cos(obj))
            assert view.sees_all(object_corners(obj[:2], yaw, cell.truth.object_size_m, 0.0)), rec
            offsets.append(rec["offset_xy_m"])
        spread = np.ptp(np.array(offsets), axis=0)
        assert np.all(spread > 0.15), spread  # the region is the view's, not a hand-set +-15 mm
        # the projection is the camera's own: the dark cube, placed where the view model says the image
        # centre lies, shows up at the image centre of the rendered frame
        cam = view.camera_in_base
        ray = cam[:3, :3] @ np.array([0.0, 0.0, -1.0])
        centre_z = cell.truth.object_size_m[2] / 2
        hit = cam[:3, 3] + ray * (centre_z - cam[2, 3]) / ray[2]
        cell.truth.place_object(hit[:2], 0.0)
        cell.clock.sleep(0.05)
        image = cell.camera.latest().image.astype(float)
        dark = image.sum(axis=2) < 60
        rows, cols = np.nonzero(dark[: int(0.66 * image.shape[0])])  # above the fingers
        assert len(rows) > 50
        assert abs(cols.mean() - image.shape[1] / 2) < 6 and abs(rows.mean() - image.shape[0] / 2) < 6


def _yaw_sin_cos(pose: np.ndarray) -> tuple[float, float]:
    from app.geometry import pose_to_matrix

    r = pose_to_matrix(pose)[:3, :3]
    return float(r[1, 0]), float(r[0, 0])


def test_the_blind_baseline_grasps_at_p0_and_fails_where_the_object_moved(profile, paths, tmp_path):
    at_p0 = run_trials(profile, paths, "cube", TrialOptions(n=1, seed=1, mode="blind", batch_id="b0"))
    [rec] = at_p0.records
    assert rec.mode == "blind" and rec.models == {"coarse": None, "refine": None}
    assert [s.name for s in rec.stages][:2] == ["blind", "grasp"]
    assert rec.grasped and rec.accurate and rec.accuracy["position_error_mm"] < 2.0
    moved = profile.with_overrides({"trials": {"placement": "view"}}, "test")
    far = run_trials(moved, paths, "cube", TrialOptions(n=2, seed=5, mode="blind", batch_id="b1"))
    offsets = [np.hypot(*r.placement["offset_xy_m"]) for r in far.records]
    assert max(offsets) > 0.04, offsets  # the view region reaches well beyond the fingers
    for r, off in zip(far.records, offsets, strict=True):
        if off > 0.04:  # well beyond the open fingers' reach around the object
            assert not r.grasped and not r.accurate, (off, r.failure_reason)
    assert far.summary["accurate_rate"] is not None and far.summary["modes"] == ["blind"]


def test_per_trial_scenes_follow_the_batch_seed_and_the_index(profile, paths):
    shifted = profile.with_overrides({"randomize": {"per": "trial", "seed": 99}}, "test")
    run = run_trials(shifted, paths, "cube", TrialOptions(n=2, seed=4, mode="blind", batch_id="s"))
    assert [r.placement["scene"] for r in run.records] == [scene_index(4, 0), scene_index(4, 1)]
    plain = run_trials(profile, paths, "cube", TrialOptions(n=1, seed=4, mode="blind", batch_id="p"))
    assert plain.records[0].placement["scene"] is None


def test_the_gripper_opens_to_the_object_width_plus_the_margin(profile, tmp_path):
    from app.workflows.teach import gripper_opening_mm, teach

    wide = profile.with_overrides({"gripper": {"open_margin_mm": 30.0}}, "test")
    p0 = teach(wide, Paths(tmp_path / "data"), "cube", from_object=True).p0
    assert p0.gripper_open_mm == pytest.approx(80.0)  # the 50 mm cube + 30 mm
    set_by_hand = wide.with_overrides({"trials": {"object_width_mm": 60.0}}, "test")
    assert gripper_opening_mm(set_by_hand, None) == pytest.approx(90.0)
    assert gripper_opening_mm(profile, None) == profile.gripper.open_width_mm  # margin 0: as set
    with pytest.raises(ConfigError, match="object_width_mm"):
        gripper_opening_mm(wide, None)  # the real cell: nobody knows the width


def test_an_arm_that_cannot_move_back_to_the_start_is_put_home_on_the_twin(profile, paths, monkeypatch):
    """A failed grasp can leave the wrist where no Cartesian path leads back; the next trial must still
    run (the twin recovers the arm as an operator would) instead of ending the batch with an error."""
    from app.errors import PlanningError

    p0 = ensure_p0(profile, paths, "cube")
    cell = open_cell(profile, (160, 120))
    try:
        runner = TrialRunner(cell, profile, p0, None, None, None)
        real_move, calls, homes = runner.move_to, [], []
        monkeypatch.setattr(cell.truth, "reset_arm", lambda: homes.append(cell.truth.set_joints(
            profile.arm.home_joints_rad)))  # fmt: skip

        def stuck_once(pose):
            calls.append(pose)
            if len(calls) == 1:
                raise PlanningError("the nearest inverse kinematics solution needs a 17.7 deg joint jump")
            real_move(pose)

        monkeypatch.setattr(runner, "move_to", stuck_once)
        record = runner.run_one(0, TrialOptions(n=1, mode="blind", batch_id="stuck"))
        assert len(homes) == 1 and record.grasped
    finally:
        cell.close()


def test_a_paper_placement_keeps_the_open_fingers_clear_of_the_clutter(profile, paths):
    cluttered = profile.with_overrides(
        {"trials": {"placement": "view"}, "scene": {"clutter_count": 3, "clutter_clearance_m": 0.04}}, "test"
    )
    with scene_at_the_start_pose(cluttered, paths, (96, 72)) as (cell, scene):
        keep = scene.keep_clear()
        assert keep is not None and len(keep.footprints) == 3
        assert keep.radius_m >= cluttered.gripper.open_width_mm / 2e3  # the open fingers, not just the cube
        view = scene.start_view()
        size = cell.truth.object_size_m
        # the clutter stands inside the view: a draw blind to it would land the fingers on it
        blind = [draw_in_view(np.random.default_rng(k), view, size, 0.0, 0.005) for k in range(200)]
        assert sum(not keep.clear_at(xy) for xy in blind) > 10
        rng = np.random.default_rng(11)
        for _ in range(100):
            xy = np.asarray(scene.place(rng, 0.0, 0.0)["object_pose_in_base"])[:2]
            for x, y, r in keep.footprints:
                assert np.hypot(xy[0] - x, xy[1] - y) >= keep.radius_m + r, (xy, (x, y, r))


def test_the_yaw_accuracy_is_taken_modulo_the_grasp_symmetry_of_the_object():
    from app.control.grasping.scene import close_accuracy, symmetric_yaw_error_deg
    from app.geometry import matrix_to_pose, pose_to_matrix, rot_z
    from app.sim.scene_objects import object_spec

    assert symmetric_yaw_error_deg(88.0, 90.0) == pytest.approx(2.0)
    assert symmetric_yaw_error_deg(-46.0, 90.0) == pytest.approx(44.0)
    assert symmetric_yaw_error_deg(57.0, 60.0) == pytest.approx(3.0)
    assert symmetric_yaw_error_deg(33.0, 0.0) == 0.0 and symmetric_yaw_error_deg(12.0, 360.0) == 12.0
    # the cube is held the same way a quarter turn off; the prism a sixth (its third and the gripper's
    # half turn); round objects at any turn
    assert [object_spec(n).grasp_yaw_symmetry_deg for n in ("cube", "prism", "cylinder", "bottle")] == [
        90.0, 60.0, 0.0, 0.0,
    ]  # fmt: skip
    truth = np.array([0.4, 0.1, 0.2, np.pi, 0.0, 0.0])
    closed = pose_to_matrix(truth)
    closed[:3, :3] = closed[:3, :3] @ rot_z(np.radians(88.0))  # 88 deg about the tool axis
    grasp = {"close_tcp_pose_in_base": matrix_to_pose(closed).tolist()}
    cube = close_accuracy(grasp, truth, 5.0, 5.0, 90.0)
    plain = close_accuracy(grasp, truth, 5.0, 5.0)
    assert cube["accurate"] and cube["yaw_error_deg"] == pytest.approx(2.0, abs=1e-6)
    assert cube["yaw_error_raw_deg"] == pytest.approx(88.0, abs=1e-6)
    assert not plain["accurate"] and plain["yaw_error_deg"] == pytest.approx(88.0, abs=1e-6)
