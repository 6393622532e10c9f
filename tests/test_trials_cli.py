"""``python -m app trials``: the log survives SIGKILL mid-batch, and --json agrees with the log.

The models here are untrained networks saved through the real model store (what matters is the log,
not the grasp): their predictions are near the recorded label mean, so trials run every stage quickly.
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

os.environ.setdefault("MUJOCO_GL", "egl")

import numpy as np
import pytest
import torch
from c2f_fixtures import cli, teach_cube, twin_profile, write_profile

from app.control.trials.log import read_trial_log, read_trial_records, summarise, wilson_interval
from app.learn.model import build_model, parse_arch
from app.learn.preprocess import Normalisation
from app.learn.store import save_model

REPO = Path(__file__).resolve().parents[1]

PROFILE = twin_profile(
    "trials-cli-test",
    """
[controller]
coarse_speed_mps = 0.12
refine_speed_mps = 0.05
descend_speed_mps = 0.15
coarse_timeout_s = 3.0
refine_timeout_s = 1.5
refine_tolerance_m = 0.003
refine_on_limit = "grasp"
lift_m = 0.06
hold_s = 0.2
[trials]
start_height_m = 0.08
start_offset_m = 0.01
object_offset_m = 0.005
""",
)

WIDE_RANGES = {
    "t_x_m": [-0.04, 0.04],
    "t_y_m": [-0.04, 0.04],
    "t_z_m": [-0.01, 0.1],
    "angle_deg": [0.0, 180.0],
}


def save_untrained(models_root: Path, family: str, t_mean_m: tuple[float, float, float]) -> None:
    torch.manual_seed(0)
    net = build_model(parse_arch("paper", 32))
    norm = Normalisation(32, (160, 120), (0.1, 0.2, 0.6), (0.1, 0.1, 0.2), t_mean_m, 1e-4)
    meta = {"object": "cube", "family": family, "label_ranges": WIDE_RANGES}
    save_model(models_root / "cube" / family, net, norm, meta)


@pytest.fixture(scope="module")
def setup(tmp_path_factory):
    root = tmp_path_factory.mktemp("trials_cli")
    profile = write_profile(root, PROFILE)
    teach_cube(profile, root / "data", "--json")
    save_untrained(root / "models", "cone", (0.0, 0.0, 0.03))
    save_untrained(root / "models", "planar", (0.0, 0.0, 0.0))
    return root, profile


def trials_argv(root: Path, profile: Path, n: int, log: Path, *extra: str) -> list[str]:
    roots = ["--data-root", str(root / "data"), "--models-root", str(root / "models")]
    return ["trials", "--profile", str(profile), "--object", "cube", "--n", str(n), "--log", str(log),
            *roots, "--json", *extra]  # fmt: skip


def complete_lines(path: Path) -> int:
    return path.read_bytes().count(b"\n") if path.exists() else 0


def test_sigkill_mid_batch_leaves_every_finished_trial_complete(setup):
    root, profile = setup
    log = root / "killed.jsonl"
    env = dict(os.environ, PYTHONUNBUFFERED="1")
    proc = subprocess.Popen(
        [sys.executable, "-m", "app", *trials_argv(root, profile, 50, log, "--seed", "5")],
        cwd=REPO, env=env, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True,
    )  # fmt: skip
    try:
        deadline = time.monotonic() + 120
        while complete_lines(log) < 2 and proc.poll() is None and time.monotonic() < deadline:
            time.sleep(0.02)
        assert proc.poll() is None, proc.stderr.read()[-2000:]
        assert complete_lines(log) >= 2, "no two trials finished within 120 s"
        time.sleep(0.3)  # land the kill somewhere inside the next trial
        os.kill(proc.pid, signal.SIGKILL)
        proc.wait(timeout=10)
    finally:
        if proc.poll() is None:
            proc.kill()
        proc.stderr.close()
    assert proc.returncode == -signal.SIGKILL
    raw = log.read_bytes()
    lines = raw.split(b"\n")
    finished = lines[:-1]  # everything up to the last newline was a finished trial
    assert len(finished) >= 2
    records = [json.loads(line) for line in finished]  # every one parses
    assert [r["index"] for r in records] == list(range(len(records)))
    for r in records:
        assert r["outcome"] in ("success", "failure") and r["stages"] and r["stages"][0]["name"] == "coarse"
        assert r["seed"] == 5 and r["models"]["coarse"]["weights_sha256"]
    assert read_trial_log(log) == records
    assert [
        r.to_json() for r in read_trial_records(log)
    ] == records  # each line reads back checked, as written


def test_json_summary_agrees_with_the_log(setup):
    root, profile = setup
    log = root / "consistent.jsonl"
    log.write_bytes(b'{"batch_id": "older", "outcome": "success"}\n{"batch_id": "torn", "outc')
    code, out = cli(trials_argv(root, profile, 3, log, "--seed", "2", "--no-fusion"))
    assert code == 0, out
    summary = json.loads(out.strip().splitlines()[-1])
    records = read_trial_log(log, batch_id=summary["batch_id"])
    assert len(records) == summary["trials"] == 3
    successes = sum(r["outcome"] == "success" for r in records)
    assert summary["successes"] == successes and summary["success_rate"] == pytest.approx(successes / 3)
    assert summary["ci95"] == pytest.approx(list(wilson_interval(successes, 3)))
    for stage in ("coarse", "refine"):
        errors = [s["planar_error_m"] * 1e3 for r in records for s in r["stages"] if s["name"] == stage]
        reported = summary[f"planar_error_after_{stage}"]
        assert reported["n"] == len(errors)
        if errors:
            assert reported["mean_mm"] == pytest.approx(np.mean(errors))
            assert reported["median_mm"] == pytest.approx(np.median(errors))
    assert summary["fusion"] is False and summary["refine"] is True
    assert [r["index"] for r in records] == [0, 1, 2]
    assert len(read_trial_log(log)) == 4  # the older batch's line is kept, the torn line skipped
    typed = read_trial_records(log, batch_id=summary["batch_id"])  # the older (partial) line: not this batch
    assert [r.to_json() for r in typed] == records and summarise(typed)["failures"] == summary["failures"]
    md, csv_text = Path(summary["summary_md"]).read_text(), Path(summary["summary_csv"]).read_text()
    assert "| trials | 3 |" in md and csv_text.count("\n") == 4


def test_a_command_for_another_twin_object_shows_that_object():
    """``trials --object prism`` on a profile whose twin shows the cube must run the prism (not the
    prism's models against the cube); the real cell's scene is left as it is."""
    from app.cell_factory import profile_for_object
    from app.config import load_profile
    from app.errors import ConfigError

    profile = profile_for_object(load_profile("sim"), "prism")  # what every workflow applies first
    assert profile.scene.object == "prism"
    real = load_profile("real")
    assert profile_for_object(real, "prism") is real
    with pytest.raises(ConfigError, match="the twin has no object 'mug': it can show cube, cylinder"):
        profile_for_object(load_profile("sim"), "mug")
