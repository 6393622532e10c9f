"""The trial log and the batch summary: one complete line per record, torn lines skipped, Wilson CI;
the record read back checked field by field, and one spelling per failure kind."""

from __future__ import annotations

import csv
import dataclasses
import io
import json
import math

import numpy as np
import pytest
from trial_records import record, record_json, stage_json

from app.control.grasping import FailureKind
from app.control.grasping.scene import stage_errors
from app.control.trials import TrialRecord, TrialStage, read_trial_records
from app.control.trials.log import (
    TrialLog,
    encode_record,
    read_trial_log,
    records_csv,
    summarise,
    summary_markdown,
    wilson_interval,
)
from app.errors import DatasetError, HardwareError, PlanningError, SafetyError
from app.geometry import matrix_to_pose, pose_to_matrix, rot_z
from app.hw.camera_guard import StaleFrameError


@pytest.mark.parametrize(
    ("k", "n", "lo", "hi"),
    [(0, 10, 0.0, 0.27754), (10, 10, 0.72246, 1.0), (5, 10, 0.23659, 0.76341), (18, 20, 0.69897, 0.97211)],
)
def test_wilson_interval_matches_the_closed_form(k, n, lo, hi):
    got = wilson_interval(k, n)
    assert got == pytest.approx((lo, hi), abs=1e-4)


def test_wilson_interval_edge_cases():
    assert wilson_interval(0, 0) == (0.0, 1.0)
    with pytest.raises(ValueError):
        wilson_interval(3, 2)


def test_every_appended_record_is_one_complete_json_line(tmp_path):
    path = tmp_path / "logs" / "trials.jsonl"
    with TrialLog(path) as log:
        log.append(record(0, "success", 4.0, 1.0))
        failed = record(1, "failure", float("nan"), None)
        failed.extra["array_like"] = (1, 2)  # a key this version does not know is kept, after the others
        log.append(failed)
    lines = path.read_bytes().split(b"\n")
    assert lines[-1] == b"" and len(lines) == 3
    parsed = [json.loads(line) for line in lines[:2]]
    assert parsed[0]["outcome"] == "success"
    assert parsed[1]["stages"][0]["planar_error_m"] is None  # NaN is not JSON: it becomes null
    assert "\n" in parsed[1]["failure_reason"]  # a newline inside a string stays escaped in one line
    assert list(parsed[1])[-1] == "array_like" and parsed[1]["array_like"] == [1, 2]
    assert read_trial_records(path)[1].extra == {"array_like": [1, 2]}


def test_a_torn_last_line_is_skipped_and_the_next_run_starts_a_fresh_line(tmp_path):
    path = tmp_path / "trials.jsonl"
    with TrialLog(path) as log:
        log.append(record(0, "success", 4.0, 1.0))
    with open(path, "ab") as fh:
        fh.write(b'{"batch_id": "b1", "trial_id": "b1-0001", "outc')  # a kill mid-write
    assert [r["trial_id"] for r in read_trial_log(path)] == ["b1-0000"]
    with TrialLog(path) as log:
        log.append(record(2, "failure", 9.0, None, batch="b2"))
    assert [r["trial_id"] for r in read_trial_log(path)] == ["b1-0000", "b2-0002"]
    assert [r["trial_id"] for r in read_trial_log(path, batch_id="b2")] == ["b2-0002"]
    assert [r.trial_id for r in read_trial_records(path)] == ["b1-0000", "b2-0002"]
    assert [r.trial_id for r in read_trial_records(path, batch_id="b2")] == ["b2-0002"]


def test_reading_a_missing_log_says_how_to_make_one(tmp_path):
    with pytest.raises(DatasetError, match="python -m app trials"):
        read_trial_log(tmp_path / "none.jsonl")
    with pytest.raises(DatasetError, match="python -m app trials"):
        read_trial_records(tmp_path / "none.jsonl")


def test_summary_rate_interval_and_stage_errors():
    records = [
        record(0, "success", 4.0, 1.0),
        record(1, "success", 6.0, 3.0),
        record(2, "failure", 20.0, None),
        record(3, "success", 8.0, 2.0),
        record(4, "cancelled", 30.0, None, failure_kind="cancelled"),  # no attempt: counted apart
    ]
    s = summarise(records)
    assert s["trials"] == 4 and s["successes"] == 3 and s["success_rate"] == 0.75 and s["cancelled"] == 1
    assert s["ci95"] == pytest.approx(list(wilson_interval(3, 4)))
    assert s["planar_error_after_coarse"] == {
        "n": 4,
        "mean_mm": pytest.approx(9.5),
        "median_mm": pytest.approx(7.0),
    }
    assert s["planar_error_after_refine"] == {
        "n": 3,
        "mean_mm": pytest.approx(2.0),
        "median_mm": pytest.approx(2.0),
    }
    assert s["failures"] == {"timeout": 1}
    empty = summarise([])
    assert empty["success_rate"] is None and empty["ci95"] == [0.0, 1.0]
    assert empty["planar_error_after_coarse"]["mean_mm"] is None


def test_markdown_and_csv_summaries_carry_the_numbers():
    records = [record(0, "success", 4.0, 1.0), record(1, "failure", 20.0, None)]
    s = summarise(records)
    md = summary_markdown(s, "batch b1")
    lo, hi = s["ci95"]
    assert "| success rate | 0.500 (95 % CI " + f"{lo:.3f} - {hi:.3f}" in md
    assert "mean 12.00, median 12.00 (n=2)" in md and "| failures: timeout | 1 |" in md
    rows = list(csv.DictReader(io.StringIO(records_csv(records))))
    assert [r["outcome"] for r in rows] == ["success", "failure"]
    assert float(rows[0]["coarse_planar_error_mm"]) == pytest.approx(4.0)
    assert rows[1]["refine_planar_error_mm"] == ""
    assert not math.isnan(float(rows[0]["duration_s"]))


def test_stage_errors_measure_yaw_about_the_tool_axis_and_the_summary_reports_it():
    truth = matrix_to_pose(np.eye(4) @ np.diag([1.0, -1.0, -1.0, 1.0]))  # tool pointing down
    turned = pose_to_matrix(truth)
    turned[:3, :3] = turned[:3, :3] @ rot_z(np.radians(3.0))
    turned[:3, 3] += [0.003, -0.004, 0.001]
    e = stage_errors({"final_tcp_pose_in_base": matrix_to_pose(turned).tolist()}, truth)
    assert e["planar_error_m"] == pytest.approx(0.005) and e["height_error_m"] == pytest.approx(0.001)
    assert e["yaw_error_rad"] == pytest.approx(np.radians(3.0))
    assert stage_errors({}, truth)["yaw_error_rad"] is None
    records = [record(i, "success", 4.0, 1.0) for i in range(2)]
    records[0].stages[1].yaw_error_rad = np.radians(-2.0)  # the size counts, not the sign
    records[1].stages[1].yaw_error_rad = np.radians(4.0)
    s = summarise(records)
    assert s["yaw_error_after_refine"] == {
        "n": 2,
        "mean_deg": pytest.approx(3.0),
        "median_deg": pytest.approx(3.0),
    }
    assert "|yaw error| after refine (deg) | mean 3.00" in summary_markdown(s)
    assert float(
        next(csv.DictReader(io.StringIO(records_csv(records))))["refine_yaw_error_deg"]
    ) == pytest.approx(-2.0)


def test_a_record_reads_back_equal_and_writes_back_the_same_bytes(tmp_path):
    line = record_json(3, "failure", 9.0, 2.5, failure_kind="not_held")
    line["stages"].append(stage_json("grasp", None, verdict={"verifier": "twin", "object_lift_m": 0.0}))
    rec = TrialRecord.from_json(line, "test")
    assert rec.to_json() == line and list(rec.to_json()) == list(line)  # the same keys, in the same order
    assert [list(s.to_json()) for s in rec.stages] == [list(s) for s in line["stages"]]
    assert rec.failure_kind is FailureKind.NOT_HELD and rec.object_name == "cube"
    assert rec.stage("grasp").extra == {"verdict": {"verifier": "twin", "object_lift_m": 0.0}}
    assert rec.stage("refine").planar_error_m == pytest.approx(0.0025) and rec.stage("release") is None
    assert rec.true_p0_pose_in_base == line["placement"]["true_p0_pose_in_base"]
    with TrialLog(tmp_path / "t.jsonl") as log:
        log.append(rec)
    raw = (tmp_path / "t.jsonl").read_bytes()
    assert raw == encode_record(line)
    [back] = read_trial_records(tmp_path / "t.jsonl")
    assert back == rec and encode_record(back.to_json()) == raw


@pytest.mark.parametrize(
    ("change", "field", "problem"),
    [
        (lambda r: r.pop("outcome"), "outcome", "is missing"),
        (lambda r: r.update(index="3"), "index", "is the string '3', not an integer"),
        (lambda r: r.update(outcome="won"), "outcome", "is 'won', not one of success, failure, cancelled"),
        (lambda r: r.update(failure_kind="gremlins"), "failure_kind", "is 'gremlins', not a failure kind"),
        (lambda r: r.update(duration_s=True), "duration_s", "is true or false, not a number or null"),
        (lambda r: r.update(stages={}), "stages", "is a JSON object, not a list"),
        (lambda r: r["stages"][1].pop("name"), "stages[1].name", "is missing"),
        (lambda r: r["stages"][0].update(predictions=2.5), "stages[0].predictions",
         "is the number 2.5, not an integer"),
        (lambda r: r["stages"][0].update(final_tcp_pose_in_base=[0, "x"]), "stages[0].final_tcp_pose_in_base",
         "holds the string 'x' at [1], not a number"),
        (lambda r: r["models"].pop("coarse"), "models.coarse", "is missing"),
        (lambda r: r.update(placement={"offset_xy_m": [0, 0]}), "placement.true_p0_pose_in_base",
         "is missing"),
        (lambda r: r.update(format="c2f-trial/0"), "format", "is 'c2f-trial/0', not one of 'c2f-trial/1'"),
    ],
)  # fmt: skip
def test_a_malformed_record_is_refused_naming_the_file_the_line_and_the_field(
    tmp_path, change, field, problem
):
    bad = record_json(1, "failure", 9.0, 2.0)
    change(bad)
    path = tmp_path / "trials.jsonl"
    path.write_text(json.dumps(record_json(0)) + "\n" + json.dumps(bad) + "\n")
    with pytest.raises(DatasetError) as info:
        read_trial_records(path)
    message = str(info.value)
    assert message.startswith(f"trial log {path} line 2: field {field!r} {problem}"), message
    assert message.endswith("the line is not a trial record this version reads; fix or remove it")
    assert [r.index for r in read_trial_records(path, batch_id="other")] == []  # other batches: unchecked
    assert len(read_trial_log(path)) == 2  # the raw lines are still there
    with pytest.raises(DatasetError, match="line 1: the line is a list, not a JSON object"):
        TrialRecord.from_json([1, 2], "line 1")


def test_each_failure_kind_has_one_spelling_and_an_old_log_reads_as_it(tmp_path):
    assert FailureKind.of_error(HardwareError("x")) is FailureKind.HARDWARE_ERROR
    assert FailureKind.of_error(StaleFrameError("old frame", 0.5)) is FailureKind.HARDWARE_ERROR
    assert FailureKind.of_error(SafetyError("x")) == "safety_error"
    assert FailureKind.of_error(PlanningError("x")) == "planning_error"
    assert all(k.value == k.value.lower() and " " not in k.value for k in FailureKind)
    assert (
        FailureKind.parse("HardwareError")
        is FailureKind.parse("hardware_error")
        is FailureKind.HARDWARE_ERROR
    )
    with pytest.raises(ValueError, match="not a failure kind"):
        FailureKind.parse("Hardware_Error")
    # one trial from a log written before the enum (the runner spelled it by the class name), one after
    old = record_json(0, "failure", 9.0, None, failure_kind="HardwareError")
    new = record_json(1, "failure", 9.0, None, failure_kind="hardware_error")
    path = tmp_path / "trials.jsonl"
    path.write_text(json.dumps(old) + "\n" + json.dumps(new) + "\n")
    records = read_trial_records(path)
    assert [r.failure_kind for r in records] == [FailureKind.HARDWARE_ERROR] * 2
    assert records[0].to_json()["failure_kind"] == "hardware_error"  # written back in the one spelling
    summary = summarise([*records, record(2, "failure", 9.0, None)])
    assert summary["failures"] == {"hardware_error": 2, "timeout": 1}
    assert "| failures: hardware_error | 2 |" in summary_markdown(summary)
    assert "HardwareError" not in records_csv(records)


def test_a_trial_stage_of_a_stage_record_carries_its_errors():
    from app.control.grasping import StageRecord

    s = StageRecord("coarse", ok=False, end_reason=FailureKind.TIMEOUT, predictions=4, extra={"fusion": True})
    stage = TrialStage.of(s, {"planar_error_m": 0.002, "height_error_m": None, "yaw_error_rad": 0.01})
    assert stage.to_json() == {**s.to_dict(), "planar_error_m": 0.002, "height_error_m": None,
                               "yaw_error_rad": 0.01}  # fmt: skip
    assert dataclasses.replace(stage, extra={}).to_json().keys() == {*stage.to_json()} - {"fusion"}


def test_a_line_of_the_first_format_reads_as_vision_with_accuracy_unknown_and_writes_back_as_it_was():
    line = record_json(1, "success", 9.0, 2.5)
    del line["mode"], line["accuracy"]
    line["format"] = "c2f-trial/1"
    rec = TrialRecord.from_json(line, "test")
    assert rec.mode == "vision" and rec.accurate is None and rec.grasped
    assert rec.to_json() == line and list(rec.to_json()) == list(line)


def test_the_summary_counts_grasped_and_accurate_apart():
    records = [
        TrialRecord.from_json(record_json(i, outcome, 9.0, 2.5), "test")
        for i, outcome in enumerate(["success", "success", "failure", "success"])
    ]
    records[1].accuracy = {
        **records[1].accuracy,
        "accurate": False,
        "position_error_mm": 7.0,
    }  # held, but off
    s = summarise(records)
    assert (s["grasped"], s["accurate"], s["grasped_and_accurate"]) == (3, 2, 2)
    assert s["grasped_rate"] == 0.75 and s["accurate_rate"] == 0.5 and s["accurate_ci95"][0] < 0.5
    assert "accurate (TCP at close" in summary_markdown(s)
