"""Trial records for the tests: a complete line of format c2f-trial/2, as the runner writes it."""

from __future__ import annotations

from typing import Any

from app.control.trials import TrialRecord


def stage_json(name: str, planar_error_m: float | None = None, predictions: int = 0, **extra: Any) -> dict:
    """One stage as the log keeps it (the controller's StageRecord, then the errors against the truth)."""
    return {
        "name": name,
        "ok": True,
        "end_reason": "converged",
        "message": "",
        "predictions": predictions,
        "cycles": 3 * predictions,
        "duration_s": 1.25,
        "final_tcp_pose_in_base": [0.0, -0.45, 0.15, 3.14159, 0.0, 0.0],
        "final_target_in_base": [0.0, -0.45, 0.15, 3.14159, 0.0, 0.0],
        "last_t_xyz_m": [0.001, -0.002, 0.0],
        "last_q_wxyz": [1.0, 0.0, 0.0, 0.0],
        **extra,
        "planar_error_m": planar_error_m,
        "height_error_m": None if planar_error_m is None else 0.0005,
        "yaw_error_rad": None,
    }


def record_json(
    i: int = 0, outcome: str = "success", coarse_mm: float | None = 4.0, refine_mm: float | None = 1.0,
    batch: str = "b1", failure_kind: str | None = None,
) -> dict[str, Any]:  # fmt: skip
    """A whole trial line; a failure defaults to the kind "timeout"."""
    stages = []
    if coarse_mm is not None:
        stages.append(stage_json("coarse", coarse_mm / 1e3, 10, fusion=False))
    if refine_mm is not None:
        stages.append(stage_json("refine", refine_mm / 1e3, 5, fusion=False))
    if failure_kind is None and outcome != "success":
        failure_kind = "timeout"
    truth = [0.0, -0.45, 0.145, 3.14159, 0.0, 0.0]
    return {
        "format": "c2f-trial/2",
        "batch_id": batch,
        "trial_id": f"{batch}-{i:04d}",
        "index": i,
        "n": 10,
        "time_utc": "2026-12-13T10:00:00.000+00:00",
        "cell_kind": "sim",
        "profile": {"name": "sim", "hash": "abc", "path": "profiles/sim.toml"},
        "object": "cube",
        "p0": {"pose_in_base": truth, "taught_at": "2026-12-13T09:00:00+00:00", "grasp_depth_m": 0.03},
        "models": {"coarse": {"family": "cone", "path": "models/cube/cone"}, "refine": None},
        "fusion": False,
        "refine_enabled": refine_mm is not None,
        "seed": 0,
        "trial_seed": [0, i],
        "yaw_range_deg": 0.0,
        "start_pose_in_base": [0.01, -0.44, 0.245, 3.14159, 0.0, 0.0],
        "start_offset_m": [0.01, 0.01],
        "placement": {"offset_xy_m": [0.0, 0.0], "true_p0_pose_in_base": truth},
        "outcome": outcome,
        "failure_kind": failure_kind,
        "failure_reason": None if outcome == "success" else "coarse did not finish, see\nthe log",
        "stages": stages,
        "verdict": None,
        "pregrasp_pose_in_base": [],
        "tcp_range_m": {"lo": [0.0, -0.46, 0.1], "hi": [0.01, -0.44, 0.25]},
        "servo_box_m": {"lo": [-0.05, -0.5, 0.1], "hi": [0.05, -0.4, 0.3]},
        "abort_batch": False,
        "started_utc": "2026-12-13T09:59:47.500+00:00",
        "return_ok": True,
        "duration_s": 12.5,
        "wall_s": 3.5,
        "mode": "vision",
        "accuracy": {
            "accurate": outcome == "success",
            "position_error_mm": 1.5 if outcome == "success" else 12.0,
            "yaw_error_deg": 0.5,
            "tolerance_mm": 5.0,
            "tolerance_deg": 5.0,
        },
    }


def record(
    i: int = 0, outcome: str = "success", coarse_mm: float | None = 4.0, refine_mm: float | None = 1.0,
    batch: str = "b1", failure_kind: str | None = None,
) -> TrialRecord:  # fmt: skip
    return TrialRecord.from_json(record_json(i, outcome, coarse_mm, refine_mm, batch, failure_kind), "test")
