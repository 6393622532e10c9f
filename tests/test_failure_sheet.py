"""Failure contact sheets: a failed trial's acted-on frames with the predicted and true corrections drawn.

The drawing is tested on synthetic images (an arrow points where its correction points: tool +x right,
+y down), the truth against the labels' convention, the camera convention on the twin itself (moving the
tool shifts the picture the way the arrow says), and the plumbing on the twin with an Oracle predictor
that fails on purpose (no training): a failed trial's sheet lies beside the log and its record names it,
a successful trial gets none.
"""

from __future__ import annotations

import os

os.environ.setdefault("MUJOCO_GL", "egl")

import cv2
import numpy as np
import pytest
from c2f_fixtures import twin_profile, write_profile

from app.cell_factory import guard_cell
from app.config import load_profile
from app.control.collection import correction_matrix
from app.control.collection.labels import correction_to_p0
from app.control.grasping.scene import TwinScene
from app.control.grasping.servo import ActedFrame, ActedFrames, thumbnail
from app.control.p0 import make_p0, pregrasp_pose_above
from app.control.trials import read_trial_records, render_failure_sheet, sheet_file_name, true_correction
from app.control.trials.failure_sheet import (
    GAP_PX,
    PREDICTED_RGB,
    SHEET_FRAMES,
    TILE_WIDTH_PX,
    TRUE_RGB,
    draw_tile,
    image_offset_px,
    sheet_grid,
)
from app.control.trials.log import TrialLog, encode_record
from app.control.trials.runner import TrialOptions, TrialRunner
from app.geometry import apply_relative, matrix_to_pose, pose_to_matrix, relative_pose
from app.sim import build_twin_cell

PROFILE = twin_profile(
    "failure-sheet-test",
    """
[controller]
coarse_speed_mps = 0.1
refine_speed_mps = 0.05
descend_speed_mps = 0.12
lift_m = 0.06
hold_s = 0.3
coarse_timeout_s = 6.0
refine_timeout_s = 4.0
stale_timeout_s = 0.3
[trials]
start_height_m = 0.1
start_offset_m = 0.02
object_offset_m = 0.015
""",
)

HUGE = ([0.0, 0.0, 5.0], [1.0, 0.0, 0.0, 0.0])  # far outside the label range: the stage stops at once


def grey(w: int = 160, h: int = 120) -> np.ndarray:
    return np.full((h, w, 3), 128, dtype=np.uint8)


def colour_pixels(tile: np.ndarray, rgb, image_rows: int) -> tuple[np.ndarray, np.ndarray]:
    """(xs, ys) of the pixels of exactly that colour in the tile's image part."""
    ys, xs = np.nonzero(np.all(tile[:image_rows] == np.array(rgb, dtype=np.uint8), axis=2))
    return xs, ys


# ---- drawing (pure) ---------------------------------------------------------------------------------


def test_image_offset_convention_tool_x_right_tool_y_down():
    assert image_offset_px(np.array([0.002, 0.0, 0.05]), 4.0) == pytest.approx((8.0, 0.0))
    assert image_offset_px(np.array([0.0, -0.003, 0.0]), 2.0) == pytest.approx((0.0, -6.0))


@pytest.mark.parametrize(
    ("t_xy", "direction"),
    [((0.01, 0.0), (1, 0)), ((-0.01, 0.0), (-1, 0)), ((0.0, 0.01), (0, 1)), ((0.0, -0.01), (0, -1))],
    ids=["+x-right", "-x-left", "+y-down", "-y-up"],
)
def test_the_predicted_arrow_points_where_the_correction_points(t_xy, direction):
    t = np.array([*t_xy, 0.03])
    tile = draw_tile(grey(), t, np.array([1.0, 0, 0, 0]), px_per_mm=4.0)
    assert tile.shape[1] == TILE_WIDTH_PX
    cx, cy = TILE_WIDTH_PX // 2, 120  # the 160 x 120 image drawn at twice its size
    xs, ys = colour_pixels(tile, PREDICTED_RGB, 240)
    assert len(xs) > 30
    along = (xs - cx) * direction[0] + (ys - cy) * direction[1]
    across = (xs - cx) * direction[1] - (ys - cy) * direction[0]
    assert along.min() > -3 and along.max() == pytest.approx(40, abs=3)  # 10 mm at 4 px/mm
    assert np.abs(across).max() <= 12  # the shaft and its head, no more
    assert not colour_pixels(tile, TRUE_RGB, 240)[0].size  # no truth given: no true arrow


def test_the_true_arrow_is_drawn_in_its_own_colour():
    q = np.array([1.0, 0, 0, 0])
    tile = draw_tile(grey(), np.array([0.01, 0, 0.03]), q, np.array([0.0, 0.008, 0.03]), q, px_per_mm=4.0)
    xs, ys = colour_pixels(tile, TRUE_RGB, 240)
    assert len(xs) > 30 and ys.mean() > 120 + 10 and np.abs(xs - 160).max() <= 12  # +y: below the centre
    px, _ = colour_pixels(tile, PREDICTED_RGB, 240)
    assert px.mean() > 160 + 10  # the prediction (+x) to the right


def test_an_automatic_scale_keeps_the_arrows_in_the_tile():
    q = np.array([1.0, 0, 0, 0])
    tile = draw_tile(grey(), np.array([0.08, 0.0, 0.0]), q)  # 80 mm
    xs, _ = colour_pixels(tile, PREDICTED_RGB, 240)
    assert xs.max() < TILE_WIDTH_PX - 10 and xs.max() > 160 + 50
    draw_tile(grey(), np.array([np.nan, 0.0, 0.0]), q)  # a refused NaN prediction draws no arrow, no error


def test_true_correction_is_the_label_convention():
    rng = np.random.default_rng(7)
    down = np.array([0.4, 0.1, 0.2, np.pi, 0.0, 0.0])  # the tool pointing down
    tcp = down + np.concatenate([rng.uniform(-0.03, 0.03, 3), rng.uniform(-0.2, 0.2, 3)])
    p0 = down + np.concatenate([rng.uniform(-0.03, 0.03, 3), [0.0, 0.0, 0.3]])
    t, q = true_correction(tcp, p0)
    lt, lq = correction_to_p0(tcp, p0)  # what a dataset label of a frame taken at `tcp` holds
    assert t == pytest.approx(lt) and q == pytest.approx(lq) and q[0] >= 0
    assert correction_matrix(t, q) == pytest.approx(relative_pose(tcp, p0), abs=1e-12)
    reached = pose_to_matrix(apply_relative(tcp, correction_matrix(t, q)))  # the correction lands on P0
    assert reached == pytest.approx(pose_to_matrix(p0), abs=1e-9)


def acted(seq: int, stage: str = "coarse", refused: str = "") -> ActedFrame:
    return ActedFrame(
        stage, seq, seq / 30, grey(), np.array([0.004, -0.002, 0.03]), np.array([1.0, 0, 0, 0]),
        np.array([0.4, 0.1, 0.25, np.pi, 0, 0]), refused,
    )  # fmt: skip


def test_acted_frames_stay_bounded_spread_and_keep_the_last():
    keep = ActedFrames(12)
    for i in range(100):
        keep.add(acted(i))
    seqs = [f.frame_seq for f in keep.frames()]
    assert len(seqs) == 12 and seqs[0] == 0 and seqs[-1] == 99 and seqs == sorted(seqs)
    gaps = np.diff(seqs[:-1])  # the newest one comes at whatever distance
    assert gaps.max() <= 2 * gaps.min()  # spread over the whole attempt, not bunched at its end
    assert len(keep._held) <= 2 * 12 - 1  # what it holds stays bounded too
    few = ActedFrames(12)
    for i in range(5):
        few.add(acted(i))
    assert [f.frame_seq for f in few.frames()] == [0, 1, 2, 3, 4]
    big = np.zeros((480, 640, 3), np.uint8)
    assert thumbnail(big).shape == (120, 160, 3)
    camera = ActedFrames(12)  # a real camera's 640 x 480 frames: kept as storage-sized copies
    for i in range(30):
        frame = acted(i)
        frame.image = big
        camera.add(frame)
    kept = camera.frames()
    assert len(kept) == 12 and all(f.image.shape == (120, 160, 3) and f.image is not big for f in kept)


def test_a_sheet_has_one_tile_per_frame_and_no_truth_on_the_real_cell():
    frames = [acted(i) for i in range(5)] + [acted(5, "refine", refused="bad_prediction")]
    truth = np.array([0.405, 0.098, 0.2, np.pi, 0, 0])
    sheet = render_failure_sheet(frames, truth, ["trial x: FAILED"], px_per_mm=4.0)
    rows, cols = sheet_grid(len(frames))
    assert (rows, cols) == (2, 4) and sheet.shape[1] == cols * TILE_WIDTH_PX + (cols + 1) * GAP_PX
    real = render_failure_sheet(frames, None, ["trial x: FAILED"], px_per_mm=4.0)
    assert np.any(np.all(real == PREDICTED_RGB, axis=2)) and not np.any(np.all(real == TRUE_RGB, axis=2))
    assert np.any(np.all(sheet == TRUE_RGB, axis=2))


# ---- on the twin ------------------------------------------------------------------------------------


class Oracle:
    """Ground-truth corrections; from call ``fault_at`` (counted from the last reset) a huge one."""

    def __init__(self, twin, scene: TwinScene) -> None:
        self.twin, self.scene = twin, scene
        self.calls, self.fault_at = 0, None

    def arm(self, fault_at: int | None) -> None:
        self.calls, self.fault_at = 0, fault_at

    def __call__(self, image: np.ndarray):
        self.calls += 1
        if self.fault_at is not None and self.calls == self.fault_at:
            return _Correction(*HUGE)
        tcp = np.array(self.twin.arm.read_state().tcp_pose_in_base)
        return _Correction(*correction_to_p0(tcp, self.scene.true_p0(self.twin.object_pose_in_base())))


class _Correction:
    def __init__(self, t, q) -> None:
        self.t_xyz_m, self.q_wxyz, self.latency_s = np.asarray(t, float), np.asarray(q, float), 0.0


def stage_model(family: str, predict):
    from app.control.grasping.checks import LabelRange
    from app.control.grasping.fusion import MeasurementNoise
    from app.control.grasping.models import StageModel

    wide = LabelRange(np.full(3, -0.3), np.full(3, 0.3), np.pi)
    return StageModel(family, predict, wide, MeasurementNoise(0.002, 0.02), "oracle", "")


@pytest.fixture(scope="module")
def profile(tmp_path_factory):
    return load_profile(write_profile(tmp_path_factory.mktemp("failure_sheet"), PROFILE))


@pytest.fixture
def twin(profile):
    cell = build_twin_cell(profile)
    yield cell
    cell.close()


@pytest.fixture
def p0(twin, profile):
    obj = twin.object_pose_in_base()
    pose = pregrasp_pose_above(obj, profile.teach.pregrasp_height_m)
    return make_p0(
        "cube", pose, profile.teach.grasp_depth_m, 100.0, extra={"object_pose_in_base": obj.tolist()}
    )


def test_the_twin_camera_sees_a_correction_the_way_the_arrow_draws_it(twin, profile, p0):
    """Stand the tool 10 mm off P0 along its own x (then y) axis: the true correction is +x (+y), and the
    picture's content (the cube on the table) shifts right (down) against the one seen at P0."""
    runner = TrialRunner(guard_cell(twin, profile), profile, p0, None, None, trial_log=None)

    def frame_at(tool_offset: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        pose = pose_to_matrix(p0.pose)
        pose[:3, 3] += pose[:3, :3] @ tool_offset
        runner.move_to(matrix_to_pose(pose))
        twin.clock.sleep(0.2)
        runner.history.refresh()
        grey_top = cv2.cvtColor(twin.camera.latest().image, cv2.COLOR_RGB2GRAY).astype(np.float64)
        return grey_top[: int(0.6 * grey_top.shape[0])], runner.history.tcp_pose()  # above the fingers

    at_p0, _ = frame_at(np.zeros(3))
    window = cv2.createHanningWindow(at_p0.shape[::-1], cv2.CV_64F)
    for axis in (0, 1):
        offset = np.zeros(3)
        offset[axis] = -0.01  # the tool 10 mm back along its axis: P0 lies 10 mm ahead along it
        image, tcp = frame_at(offset)
        t, _ = true_correction(tcp, p0.pose)
        assert t[axis] == pytest.approx(0.01, abs=1e-3)
        (du, dv), _ = cv2.phaseCorrelate(at_p0, image, window)
        arrow = np.array(image_offset_px(t, 1.0))
        shift = np.array([du, dv])
        assert shift[axis] > 2.0 and abs(shift[1 - axis]) < 0.5 * shift[axis]  # moved along the axis
        assert np.sign(shift[axis]) == np.sign(arrow[axis])


def test_a_failed_trial_writes_its_sheet_beside_the_log_and_a_success_none(twin, profile, p0, tmp_path):
    scene = TwinScene.of(twin, p0, profile)
    oracle = Oracle(twin, scene)
    log_path = tmp_path / "trials.jsonl"
    options = TrialOptions(n=3, seed=3, batch_id="fs")
    with TrialLog(log_path) as log:
        models = stage_model("cone", oracle), stage_model("planar", oracle)
        runner = TrialRunner(guard_cell(twin, profile), profile, p0, *models, log)
        oracle.arm(30)  # many frames, then a refused prediction in the coarse approach
        many = runner.run_one(0, options)
        oracle.arm(None)
        ok = runner.run_one(1, options)
        oracle.arm(5)
        few = runner.run_one(2, options)
    assert many.outcome == few.outcome == "failure" and many.failure_kind == "bad_prediction"
    assert ok.outcome == "success", ok.failure_reason
    assert "failure_sheet" not in ok.extra
    pngs = sorted(p.name for p in tmp_path.glob("*.png"))
    assert pngs == sorted(sheet_file_name(log_path, r.trial_id) for r in (many, few))
    assert not list(tmp_path.glob("*.tmp"))  # written atomically: no temporary file left
    typed = read_trial_records(log_path)  # the log reads back checked, the sheets named in the records
    assert [r.trial_id for r in typed] == ["fs-0000", "fs-0001", "fs-0002"]
    assert encode_record(typed[0].to_json()) + encode_record(typed[1].to_json()) + encode_record(
        typed[2].to_json()
    ) == log_path.read_bytes()  # fmt: skip
    for record, expected in ((typed[0], SHEET_FRAMES), (typed[2], 5)):
        sheet = record.extra["failure_sheet"]
        assert sheet["file"] == f"trials-{record.trial_id}.failure.png"
        assert len(sheet["frames"]) == expected  # bounded: 30 acted-on frames give 12 tiles
        assert sheet["frames"][0] == ["coarse", sheet["frames"][0][1]]
        seqs = [seq for _, seq in sheet["frames"]]
        assert seqs == sorted(seqs) and len(set(seqs)) == len(seqs)
        image = cv2.imread(str(log_path.with_name(sheet["file"])))
        assert image is not None
        _, cols = sheet_grid(expected)
        assert image.shape[1] == cols * TILE_WIDTH_PX + (cols + 1) * GAP_PX
        rgb = cv2.cvtColor(image, cv2.COLOR_BGR2RGB)
        assert np.any(np.all(rgb == PREDICTED_RGB, axis=2)) and np.any(np.all(rgb == TRUE_RGB, axis=2))
    assert typed[2].stages[0].predictions == 5


def test_no_sheets_when_switched_off(twin, profile, p0, tmp_path):
    oracle = Oracle(twin, TwinScene.of(twin, p0, profile))
    oracle.arm(4)
    with TrialLog(tmp_path / "t.jsonl") as log:
        runner = TrialRunner(guard_cell(twin, profile), profile, p0, stage_model("cone", oracle), None, log)
        record = runner.run_one(0, TrialOptions(n=1, batch_id="off", failure_sheets=False))
    assert record.outcome == "failure" and "failure_sheet" not in record.extra
    assert not list(tmp_path.glob("*.png"))


def test_the_cli_flag_switches_the_sheets_off():
    from app.cli import build_parser
    from app.cli.trials_cmd import _options

    args = build_parser().parse_args(["trials", "--object", "cube", "--no-failure-sheets"])
    assert _options(args, load_profile("sim")).failure_sheets is False
    args = build_parser().parse_args(["trials", "--object", "cube"])
    assert _options(args, load_profile("sim")).failure_sheets is True
