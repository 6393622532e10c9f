"""Labels on the twin: the correction closes on P0, and it is the pose *at the frame's instant*.

Ground truth: a physics hook records the twin's true TCP (forward kinematics of the simulated joints)
after every control period, the same instants the camera renders at. A label built from a state read a
few cycles after the frame fails the same comparison, so the check does see a late pose read.
"""

import os

os.environ.setdefault("MUJOCO_GL", "egl")

import dataclasses

import numpy as np
import pytest
from helpers_collect_kill import write_profile

from app.cell_factory import guard_cell
from app.config import load_profile
from app.control.collection.collect import collect
from app.control.collection.labels import PoseAtTime, frame_label, label_closure_error, label_error_against
from app.control.p0 import make_p0, pregrasp_pose_above
from app.dataset import check_dataset, open_dataset
from app.errors import HardwareError
from app.sim import build_twin_cell
from app.workflows.dataset_runs import collection_profile, open_writer, render_size_px

TRUTH_TOL_M = 2e-6  # a label must match the true TCP at its frame instant this closely
TRUTH_TOL_RAD = 2e-5


class TruthRecorder:
    """The twin's true TCP pose after every physics period, keyed by simulated time."""

    def __init__(self, cell):
        self.cell = cell
        self.times: list[float] = []
        self.poses: list[np.ndarray] = []
        cell.physics.add_hooks(after=self._record)

    def _record(self):
        self.times.append(self.cell.physics.time_s)
        self.poses.append(self.cell.arm.tcp_pose_from_joints(self.cell.physics.arm_joints()))

    def index_at(self, t):
        i = int(np.searchsorted(self.times, t - 1e-9))
        assert abs(self.times[i] - t) < 1e-9, f"no physics step at the frame instant {t}"
        return i


def run_collection(tmp_path, clock, family, samples, collect_extra=""):
    # the UR's own 500 Hz cycle (not the collection's faster 50 Hz twin default): one cycle late = 2 ms
    path = write_profile(tmp_path, clock, collect_top="twin_control_period_s = 0.0\n" + collect_extra)
    profile = collection_profile(load_profile(path))
    assert profile.motion.period_s == 0.002
    cell = build_twin_cell(profile, image_size_px=render_size_px(profile))
    truth = TruthRecorder(cell)
    state = cell.arm.read_state()
    pose = pregrasp_pose_above(cell.object_pose_in_base(), profile.teach.pregrasp_height_m)
    p0 = make_p0("cube", pose, 0.12, 90.0, joints_rad=state.joints_rad)
    writer = open_writer(profile, p0, family, samples, 0, tmp_path / "run", tmp_path, "sim")
    try:
        result = collect(guard_cell(cell, profile), profile, p0, family, samples, writer)
    finally:
        writer.close(end=True)
        cell.close()
    run_s = cell.clock.now()
    return result, open_dataset(tmp_path / "run"), truth, p0, run_s


def test_fast_clock_labels_close_on_p0_and_match_the_truth_at_the_frame_instant(tmp_path):
    result, ds, truth, p0, _ = run_collection(tmp_path, "fast", "planar-rot", 150)
    assert result.complete and len(ds) == 150 and check_dataset(ds.dir).ok
    late = {1: 0, 3: 0}
    moving = 0
    for row in ds.rows:
        assert row["frame_timestamp_s"] >= row["state_timestamps_s"][0] - 1e-12
        assert row["frame_timestamp_s"] <= row["state_timestamps_s"][1] + 1e-12
        err_m, err_rad = label_closure_error(row, p0.pose)
        assert err_m <= 1e-4 and err_rad <= 1e-3  # the stored correction takes the stored pose to P0
        i = truth.index_at(row["frame_timestamp_s"])
        err_m, err_rad = label_error_against(row, truth.poses[i], p0.pose)
        assert err_m <= TRUTH_TOL_M and err_rad <= TRUTH_TOL_RAD, (row["index"], err_m, err_rad)
        # a label from the state read k cycles after the frame: the same check must reject it
        step_m = np.linalg.norm(truth.poses[i + 1][:3] - truth.poses[i][:3])
        if step_m < 10 * TRUTH_TOL_M:
            continue  # the arm is (nearly) at rest: a late read cannot be told apart, nor does it matter
        moving += 1
        for k in late:
            t = row["frame_timestamp_s"]
            delayed = frame_label(PoseAtTime(t, truth.poses[i + k], t, t), p0.pose, row["segment"])
            err_m, err_rad = label_error_against(delayed, truth.poses[i], p0.pose)
            late[k] += err_m > TRUTH_TOL_M or err_rad > TRUTH_TOL_RAD
    assert moving >= 100  # the check ran on frames taken while moving, not at stops
    seq, seg = np.array([r["frame_seq"] for r in ds.rows]), ds.labels["segment"]
    assert np.all(np.diff(seq)[np.diff(seg) == 0] == 1)  # every frame of a segment is stored, none twice
    assert late[1] == moving and late[3] == moving


def test_teleport_transits_keep_every_label_true_and_take_less_cell_time(tmp_path):
    (tmp_path / "move").mkdir()
    (tmp_path / "teleport").mkdir()
    moved, moved_ds, _, _, moved_s = run_collection(tmp_path / "move", "fast", "cone", 120)
    result, ds, truth, p0, teleport_s = run_collection(
        tmp_path / "teleport", "fast", "cone", 120, 'twin_transit = "teleport"'
    )
    assert result.complete and len(ds) == 120 and check_dataset(ds.dir).ok
    assert len(set(ds.labels["segment"])) == len(set(moved_ds.labels["segment"]))  # the same segments
    for row in ds.rows:
        i = truth.index_at(row["frame_timestamp_s"])
        err_m, err_rad = label_error_against(row, truth.poses[i], p0.pose)
        assert err_m <= TRUTH_TOL_M and err_rad <= TRUTH_TOL_RAD, (row["index"], err_m, err_rad)
    assert teleport_s < 0.8 * moved_s, (teleport_s, moved_s)  # the transits' cell time is gone
    # the settle reads states as a move does: no segment's first frames fall into a gap of the ring
    assert result.skipped_frames <= moved.skipped_frames, (result.skipped_frames, moved.skipped_frames)


def test_realtime_clock_labels_interpolate_between_state_reads(tmp_path):
    """Paced like the real cell: states and frames come from two threads; labels still match."""
    try:
        result, ds, truth, p0, _ = run_collection(tmp_path, "realtime", "cone", 30)
    except HardwareError as exc:  # the real-time twin needs the CPU it paces: a loaded machine stalls it
        if "watchdog" not in str(exc):
            raise
        pytest.skip(f"machine too loaded for the real-time twin: {exc}")
    assert result.complete and len(ds) == 30
    for row in ds.rows:
        i = truth.index_at(row["frame_timestamp_s"])
        err_m, err_rad = label_error_against(row, truth.poses[i], p0.pose)
        t0, t1 = row["state_timestamps_s"]
        if t1 == t0:  # a state read at the frame's own instant: exact
            assert err_m <= TRUTH_TOL_M and err_rad <= TRUTH_TOL_RAD, (row["index"], err_m, err_rad)
        else:  # interpolated over <= collect.max_state_gap_s (10 ms): well inside the 0.1 mm budget
            assert err_m <= 5e-5 and err_rad <= 5e-4, (row["index"], t1 - t0, err_m, err_rad)


def test_segment_ids_are_stored_and_increase_along_the_path(tmp_path):
    result, ds, _, _, _ = run_collection(tmp_path, "fast", "planar", 90)
    segments = ds.labels["segment"]
    assert segments[0] == 0 and np.all(np.diff(segments) >= 0) and len(set(segments.tolist())) >= 3
    assert dataclasses.asdict(result)["skipped_frames"] == 0
