"""The coarse-to-fine controller on the twin with injected predictors (no training needed).

An *oracle* predictor reads the twin's ground truth: the correction from the current TCP pose to the
true P0 of the placed object. It drives a whole trial to a verified grasp; wrapped so that it returns a
NaN, a huge value, or a target far away at one call, it shows the checks stop the arm where it is.
"""

from __future__ import annotations

import os
import threading

os.environ.setdefault("MUJOCO_GL", "egl")

import numpy as np
import pytest
from c2f_fixtures import twin_profile, write_profile

from app.cell_factory import guard_cell
from app.config import load_profile
from app.control.collection.labels import correction_to_p0
from app.control.grasping import FailureKind
from app.control.grasping.checks import LabelRange
from app.control.grasping.controller import CoarseToFine
from app.control.grasping.fusion import MeasurementNoise
from app.control.grasping.models import StageModel
from app.control.grasping.scene import TwinScene
from app.control.p0 import make_p0, pregrasp_pose_above
from app.control.trials import read_trial_records
from app.control.trials.log import TrialLog, encode_record, read_trial_log
from app.control.trials.runner import TrialOptions, TrialRunner
from app.errors import HardwareError
from app.hw.contracts import Cell, Frame
from app.sim import build_twin_cell

PROFILE = twin_profile(
    "c2f-controller-test",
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

WIDE = LabelRange(np.full(3, -0.3), np.full(3, 0.3), np.pi)
RECORD_KEYS = [  # format c2f-trial/2: the keys of a trial log line, in their order
    "format", "batch_id", "trial_id", "index", "n", "time_utc", "cell_kind", "profile", "object", "p0",
    "models", "fusion", "refine_enabled", "seed", "trial_seed", "yaw_range_deg", "start_pose_in_base",
    "start_offset_m", "placement", "outcome", "failure_kind", "failure_reason", "stages", "verdict",
    "pregrasp_pose_in_base", "tcp_range_m", "servo_box_m", "abort_batch", "started_utc", "return_ok",
    "duration_s", "wall_s", "mode", "accuracy",
]  # fmt: skip
STAGE_KEYS = [
    "name", "ok", "end_reason", "message", "predictions", "cycles", "duration_s", "final_tcp_pose_in_base",
    "final_target_in_base", "last_t_xyz_m", "last_q_wxyz",
]  # fmt: skip


class Oracle:
    """Ground-truth corrections; ``fault(call_index) -> (t, q) | None`` injects a bad one."""

    def __init__(self, twin, scene: TwinScene, fault=None) -> None:
        self.twin, self.scene, self.fault = twin, scene, fault
        self.calls = 0
        self.tcp_at_fault: np.ndarray | None = None

    def __call__(self, image: np.ndarray):
        self.calls += 1
        tcp = np.array(self.twin.arm.read_state().tcp_pose_in_base)
        bad = self.fault(self.calls) if self.fault else None
        if bad is not None:
            self.tcp_at_fault = tcp
            return _Correction(*bad)
        truth = self.scene.true_p0(self.twin.object_pose_in_base())
        return _Correction(*correction_to_p0(tcp, truth))


class _Correction:
    def __init__(self, t, q) -> None:
        self.t_xyz_m, self.q_wxyz, self.latency_s = np.asarray(t, float), np.asarray(q, float), 0.0


def stage_model(family: str, predict) -> StageModel:
    return StageModel(family, predict, WIDE, MeasurementNoise(0.002, 0.02), "oracle", "")


@pytest.fixture(scope="module")
def profile(tmp_path_factory):
    return load_profile(write_profile(tmp_path_factory.mktemp("c2f_controller"), PROFILE))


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


def start_above(twin, profile, p0, offset_xy=(0.015, -0.01)) -> TrialRunner:
    """A runner (for its transit and log-free placement) with the arm at a start pose above P0."""
    runner = TrialRunner(
        guard_cell(twin, profile), profile, p0, stage_model("cone", None), None, trial_log=None
    )
    start = p0.pose.copy()
    start[:2] += offset_xy
    start[2] += profile.trials.start_height_m
    runner.move_to(start)
    return runner


def test_an_oracle_trial_converges_grasps_and_is_logged(twin, profile, p0, tmp_path):
    scene = TwinScene.of(twin, p0, profile)
    oracle = Oracle(twin, scene)
    with TrialLog(tmp_path / "t.jsonl") as log:
        runner = TrialRunner(
            guard_cell(twin, profile),
            profile,
            p0,
            stage_model("cone", oracle),
            stage_model("planar", oracle),
            log,
        )
        batch = runner.run(TrialOptions(n=1, seed=3, batch_id="oracle"))
    [rec] = read_trial_log(tmp_path / "t.jsonl")
    assert rec == batch.records[0].to_json()  # the log holds what the runner made
    assert list(rec) == RECORD_KEYS
    for s in rec["stages"]:  # the stage record, what its stage adds, then the errors against the truth
        assert list(s)[: len(STAGE_KEYS)] == STAGE_KEYS
        assert list(s)[-3:] == ["planar_error_m", "height_error_m", "yaw_error_rad"]
    [typed] = read_trial_records(tmp_path / "t.jsonl")
    assert typed == batch.records[0]
    assert encode_record(typed.to_json()) == (tmp_path / "t.jsonl").read_bytes()  # byte for byte
    assert rec["outcome"] == "success", rec["failure_reason"]
    stages = {s["name"]: s for s in rec["stages"]}
    assert list(stages) == ["coarse", "refine", "grasp", "release"]
    assert stages["coarse"]["end_reason"] == "converged" and stages["coarse"]["predictions"] > 3
    assert stages["refine"]["planar_error_m"] < 0.001
    assert stages["grasp"]["verdict"]["object_lift_m"] >= profile.controller.success_lift_m
    assert np.linalg.norm(rec["placement"]["offset_xy_m"]) > 0  # the object was placed anew
    lo, hi = np.array(rec["tcp_range_m"]["lo"]), np.array(rec["tcp_range_m"]["hi"])
    assert np.all(lo[:2] >= np.array(rec["servo_box_m"]["lo_m"])[:2] - 1e-3)
    assert np.all(hi <= np.array(rec["servo_box_m"]["hi_m"]) + 1e-3)
    assert rec["return_ok"] and rec["models"]["coarse"]["family"] == "cone"


def test_an_error_outside_the_stages_is_logged_as_the_stages_spell_it(twin, profile, p0, monkeypatch):
    """The runner's own catch (an AppError the controller did not turn into a stage failure) used to log
    the class name ("HardwareError") where the stages wrote "hardware_error": now one spelling."""

    def lost_connection(self):
        raise HardwareError("the arm went away")

    monkeypatch.setattr(CoarseToFine, "run", lost_connection)
    runner = TrialRunner(
        guard_cell(twin, profile), profile, p0, stage_model("cone", None), None, trial_log=None
    )
    record = runner.run_one(0, TrialOptions(n=1, batch_id="err"))
    assert record.outcome == "failure" and record.failure_kind is FailureKind.HARDWARE_ERROR
    assert (
        record.to_json()["failure_kind"] == "hardware_error" and record.failure_reason == "the arm went away"
    )


@pytest.mark.parametrize(
    ("fault", "kind", "words"),
    [
        (lambda n: ([np.nan, 0.0, 0.05], [1.0, 0, 0, 0]) if n == 6 else None, "bad_prediction", "non-finite"),
        (lambda n: ([0.0, 0.0, 5.0], [1.0, 0, 0, 0]) if n == 6 else None, "bad_prediction", "label range"),
        (lambda n: ([0.25, 0.0, 0.05], [1.0, 0, 0, 0]) if n == 6 else None, "outside_box", "safety box"),
    ],
    ids=["nan", "huge", "outside-box"],
)
def test_a_bad_prediction_stops_the_arm_where_it_is(twin, profile, p0, fault, kind, words):
    scene = TwinScene.of(twin, p0, profile)
    start_above(twin, profile, p0)
    oracle = Oracle(twin, scene, fault)
    if kind == "bad_prediction" and words == "label range":
        limits = LabelRange(np.full(3, -0.1), np.full(3, 0.2), np.pi)  # what a real model's range looks like
        model = StageModel("cone", oracle, limits, MeasurementNoise(0.002, 0.02))
    else:
        model = stage_model("cone", oracle)
    result = CoarseToFine(guard_cell(twin, profile), profile, p0, model, None).run()
    assert result.outcome == "failure" and result.failure_kind == kind
    assert words in result.failure_reason
    assert oracle.tcp_at_fault is not None and oracle.calls == 6  # no prediction after the bad one
    twin.clock.sleep(0.2)  # let anything still moving show itself
    moved = np.linalg.norm(np.array(twin.arm.read_state().tcp_pose_in_base)[:3] - oracle.tcp_at_fault[:3])
    assert moved < profile.safety.max_step_m
    speed = np.linalg.norm(twin.arm.read_state().tcp_speed_in_base[:3])
    assert speed < 1e-3


class StaleCamera:
    """The twin camera, but after ``good`` frames it keeps returning the last one: it ages."""

    def __init__(self, camera, good: int) -> None:
        self.camera, self.good = camera, good
        self.frozen: Frame | None = None
        self.width_px, self.height_px = camera.width_px, camera.height_px

    def latest(self) -> Frame | None:
        if self.frozen is not None:
            return self.frozen
        frame = self.camera.latest()
        if frame is not None and frame.seq >= self.good:
            self.frozen = frame
        return frame

    def wait_newer(self, seq: int, timeout_s: float) -> Frame:
        return self.camera.wait_newer(seq, timeout_s)

    def close(self) -> None:
        self.camera.close()


def test_stale_frames_pause_the_servo_then_stop_the_trial(twin, profile, p0):
    start_above(twin, profile, p0)
    camera = StaleCamera(twin.camera, good=twin.camera.latest().seq + 5)
    cell = Cell(arm=twin.arm, gripper=twin.gripper, camera=camera, clock=twin.clock, kind="sim", truth=twin)
    oracle = Oracle(twin, TwinScene.of(twin, p0, profile))
    result = CoarseToFine(guard_cell(cell, profile), profile, p0, stage_model("cone", oracle), None).run()
    assert result.failure_kind == "stale_frames"
    assert "camera frame is" in result.failure_reason and "stale_timeout_s" in result.failure_reason
    assert np.linalg.norm(twin.arm.read_state().tcp_speed_in_base[:3]) < 1e-3


def test_cancel_brakes_and_reports_cancelled(twin, profile, p0):
    start_above(twin, profile, p0)
    cancel = threading.Event()
    oracle = Oracle(twin, TwinScene.of(twin, p0, profile))
    seen = []

    def on_prediction(event) -> None:
        seen.append(event)
        if len(seen) == 4:
            cancel.set()

    stages = []
    controller = CoarseToFine(
        guard_cell(twin, profile), profile, p0, stage_model("cone", oracle), stage_model("planar", oracle),
        cancel_event=cancel,
        on_prediction=on_prediction, on_stage=lambda name, rec: stages.append((name, rec)),
    )  # fmt: skip
    result = controller.run()
    assert result.outcome == "cancelled" and result.failure_kind == "cancelled"
    assert len(seen) == 4 and seen[0].stage == "coarse" and np.all(np.isfinite(seen[0].target_in_base))
    assert stages[0] == ("coarse", None) and stages[-1][1].end_reason == "cancelled"
    twin.clock.sleep(0.1)  # the servo settles on the braked setpoint
    assert np.linalg.norm(twin.arm.read_state().tcp_speed_in_base[:3]) < 1e-3


def test_gripper_verifier_and_operator_confirm(twin, profile, p0):
    from app.control.grasping.verify import GripperVerifier

    start_above(twin, profile, p0, offset_xy=(0.0, 0.0))
    oracle = Oracle(twin, TwinScene.of(twin, p0, profile))
    asked = []

    def operator_rejects(verdict) -> bool:
        asked.append(verdict)
        return False

    verifier = GripperVerifier(twin.gripper, expected_width_mm=50.0, tolerance_mm=5.0)  # the cube is 50 mm
    result = CoarseToFine(
        guard_cell(twin, profile), profile, p0, stage_model("cone", oracle), stage_model("planar", oracle),
        verifier=verifier, confirm=operator_rejects,
    ).run()  # fmt: skip
    assert len(asked) == 1 and asked[0].success and asked[0].verifier == "gripper"
    assert abs(asked[0].details["width_mm"] - 50.0) < 5.0 and asked[0].details["grip_detected"]
    assert result.outcome == "failure" and result.failure_kind == "not_held"
    assert "operator" in result.failure_reason
    assert result.verdict.details["automatic_success"] and not result.verdict.details["operator_confirmed"]
    assert result.stage("release").ok  # the object was put back down and the gripper opened
    assert twin.gripper.read_state().width_mm > 90.0


def test_gripper_verifier_reports_an_empty_grip(twin, profile):
    from app.control.grasping.verify import GripperVerifier

    twin.gripper.move(0.0, 40.0, wait=True)  # close on nothing
    reason = GripperVerifier(twin.gripper, 50.0, 5.0).check_now()
    assert "no grip" in reason
