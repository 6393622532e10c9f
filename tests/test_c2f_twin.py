"""Coarse-to-fine on the twin with models trained here: data collected with ``collect``, a few epochs.

One module fixture teaches P0, collects a small cone and a small planar dataset and trains both models
(32 px, a few hundred samples each). The coarse stage hands over 2 cm above P0
(``coarse_dz_tolerance_m = 0.02``), before its own x, y have settled, so the refinement has work to do.
"""

from __future__ import annotations

import dataclasses
import json
import os

os.environ.setdefault("MUJOCO_GL", "egl")

import numpy as np
import pytest
from c2f_fixtures import cli, teach_cube, twin_profile, write_profile

from app.cell_factory import guard_cell
from app.config import load_profile
from app.control.grasping.controller import CoarseToFine
from app.control.grasping.models import load_stage_model
from app.control.grasping.scene import TwinScene, stage_errors
from app.control.trials.log import read_trial_log
from app.control.trials.runner import TrialRunner
from app.learn.store import ModelStore
from app.learn.train import train_from_dirs
from app.sim import build_twin_cell
from app.workflows.p0_store import load_p0

PROFILE = twin_profile(
    "c2f-twin-test",
    """
[collect.planar]
side_m = 0.04
rows = 5
speed_mps = 0.04
samples = 300
[collect.cone]
side_m = 0.05
grid = 3
heights = 3
height_min_m = 0.04
height_max_m = 0.11
speed_mps = 0.15
samples = 480
[train]
epochs = 15
batch_size = 16
lr = 0.001
arch = "paper+coordconv+bn"
input_size_px = 32
early_stop_patience_epochs = 100
cpu_threads = 1
[controller]
coarse_speed_mps = 0.1
refine_speed_mps = 0.05
descend_speed_mps = 0.12
coarse_dz_tolerance_m = 0.02
refine_tolerance_m = 0.003
lift_m = 0.06
hold_s = 0.3
[trials]
start_height_m = 0.1
start_offset_m = 0.025
object_offset_m = 0.015
""",
)

CLEAN_FAILURES = {"bad_prediction", "outside_box", "timeout", "not_held", "descent_blocked"}


@pytest.fixture(scope="module")
def trained(tmp_path_factory):
    root = tmp_path_factory.mktemp("c2f_twin")
    path = write_profile(root, PROFILE)
    data = str(root / "data")
    teach_cube(path, data)
    profile = load_profile(path)
    # planar learns faster in smaller batches; the cone keeps the profile's
    settings = {"cone": profile.train, "planar": dataclasses.replace(profile.train, batch_size=8, epochs=12)}
    for family, cfg in settings.items():
        ds = root / "datasets" / family
        code, out = cli(["collect", "--profile", str(path), "--object", "cube", "--family", family,
                         "--out", str(ds), "--data-root", data, "--json"])  # fmt: skip
        assert code == 0, out
        result = train_from_dirs(
            [ds], cfg, root / "models" / "cube" / family, metadata={"object": "cube", "family": family}
        )
        assert result.val_metrics["translation_error_m"]["mean"] < 0.015, result.history
    return root, path, profile


def attempt_from(trained, start_offset_xy, object_offset_xy):
    """One coarse-to-fine attempt on a fresh twin: arm at a start pose above P0, object moved."""
    root, _, profile = trained
    p0 = load_p0(root / "data", "cube")
    store = ModelStore(root / "models")
    coarse = load_stage_model(store, "cube", "cone", profile.controller)
    refine = load_stage_model(store, "cube", "planar", profile.controller)
    twin = build_twin_cell(profile)
    try:
        cell = guard_cell(twin, profile)
        runner = TrialRunner(cell, profile, p0, coarse, refine, trial_log=None)
        start = p0.pose.copy()
        start[:2] += start_offset_xy
        start[2] += profile.trials.start_height_m
        runner.move_to(start)
        taught = np.array(p0.extra["object_pose_in_base"])
        twin.place_object(taught[:2] + np.asarray(object_offset_xy), 0.0)
        twin.clock.sleep(0.1)
        truth = TwinScene.of(twin, p0, profile).true_p0(twin.object_pose_in_base())
        runner.history.reset_excursion()
        controller = CoarseToFine(cell, profile, p0, coarse, refine, history=runner.history)
        result = controller.run()
        speed = float(np.linalg.norm(twin.arm.read_state().tcp_speed_in_base[:3]))
        return result, truth, controller.box, (runner.history.tcp_lo_m, runner.history.tcp_hi_m), speed
    finally:
        twin.close()


def test_a_trial_from_a_start_offset_converges_refines_and_grasps(trained):
    result, truth, _, _, _ = attempt_from(trained, (0.025, -0.02), (0.01, 0.005))
    assert result.outcome == "success", result.failure_reason
    errors = {s.name: stage_errors(s.to_dict(), truth)["planar_error_m"] for s in result.stages}
    assert (
        result.stage("coarse").end_reason == "converged" and result.stage("refine").end_reason == "converged"
    )
    assert errors["refine"] < errors["coarse"], errors
    assert errors["refine"] < 0.004
    assert result.verdict.success and result.verdict.details["object_lift_m"] >= 0.05


def test_an_object_outside_the_trained_region_fails_cleanly_inside_the_box(trained):
    result, _, box, (lo, hi), speed = attempt_from(trained, (0.0, 0.0), (0.09, 0.04))  # trained: +-25 mm
    assert result.outcome == "failure" and result.failure_kind in CLEAN_FAILURES, result.failure_reason
    assert result.failure_reason
    assert np.all(lo[:2] >= box.lo_m[:2] - 1e-3) and np.all(hi <= box.hi_m + 1e-3)
    assert speed < 0.01


def test_a_trials_batch_succeeds_and_logs_models_and_errors(trained):
    root, path, _ = trained
    log = root / "trials.jsonl"
    roots = ["--data-root", str(root / "data"), "--models-root", str(root / "models")]
    for extra in (["--n", "2", "--seed", "11"], ["--n", "1", "--seed", "12", "--fusion"]):
        code, out = cli(
            [
                "trials",
                "--profile",
                str(path),
                "--object",
                "cube",
                "--log",
                str(log),
                *roots,
                "--json",
                *extra,
            ]
        )
        assert code == 0, out
    records = read_trial_log(log)
    assert [r["fusion"] for r in records] == [False, False, True]
    for r in records:
        stages = {s["name"]: s for s in r["stages"]}
        assert r["outcome"] == "success", (r["failure_kind"], r["failure_reason"])
        assert list(stages) == ["coarse", "refine", "grasp", "release"] and r["return_ok"]
        assert stages["refine"]["planar_error_m"] < 0.005
        assert stages["coarse"]["predictions"] > 5 and stages["refine"]["predictions"] >= 3
        assert (
            r["models"]["refine"]["path"].endswith("cube/planar")
            and len(r["models"]["refine"]["weights_sha256"]) == 64
        )
    assert json.loads(out.strip().splitlines()[-1])["successes"] == 1
