"""The trial log and the batch summary: one complete line per record, torn lines skipped, Wilson CI."""

from __future__ import annotations

import csv
import io
import json
import math

import numpy as np
import pytest

from app.control.grasping.scene import stage_errors
from app.control.trials.log import (
    TrialLog,
    read_trial_log,
    records_csv,
    summarise,
    summary_markdown,
    wilson_interval,
)
from app.errors import DatasetError
from app.geometry import matrix_to_pose, pose_to_matrix, rot_z


def record(i: int, outcome: str, coarse_mm: float | None, refine_mm: float | None, batch: str = "b1") -> dict:
    stages = []
    if coarse_mm is not None:
        stages.append({"name": "coarse", "planar_error_m": coarse_mm / 1e3, "predictions": 10})
    if refine_mm is not None:
        stages.append({"name": "refine", "planar_error_m": refine_mm / 1e3, "predictions": 5})
    return {
        "batch_id": batch,
        "trial_id": f"{batch}-{i:04d}",
        "outcome": outcome,
        "failure_kind": None if outcome == "success" else "timeout",
        "failure_reason": None if outcome == "success" else "coarse did not finish, see\nthe log",
        "stages": stages,
        "duration_s": 12.5,
    }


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
        log.append({**record(1, "failure", float("nan"), None), "array_like": (1, 2)})
    lines = path.read_bytes().split(b"\n")
    assert lines[-1] == b"" and len(lines) == 3
    parsed = [json.loads(line) for line in lines[:2]]
    assert parsed[0]["outcome"] == "success"
    assert parsed[1]["stages"][0]["planar_error_m"] is None  # NaN is not JSON: it becomes null
    assert "\n" in parsed[1]["failure_reason"]  # a newline inside a string stays escaped in one line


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


def test_reading_a_missing_log_says_how_to_make_one(tmp_path):
    with pytest.raises(DatasetError, match="python -m app trials"):
        read_trial_log(tmp_path / "none.jsonl")


def test_summary_rate_interval_and_stage_errors():
    records = [
        record(0, "success", 4.0, 1.0),
        record(1, "success", 6.0, 3.0),
        record(2, "failure", 20.0, None),
        record(3, "success", 8.0, 2.0),
        {**record(4, "cancelled", 30.0, None), "failure_kind": "cancelled"},  # no attempt: counted apart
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
    records[0]["stages"][1]["yaw_error_rad"] = np.radians(-2.0)  # the size counts, not the sign
    records[1]["stages"][1]["yaw_error_rad"] = np.radians(4.0)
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
