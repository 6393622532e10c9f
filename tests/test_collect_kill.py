"""Crash safety of `python -m app collect`: SIGKILL at random points, resume, end complete; SIGINT."""

import os
import random
import signal
import time

import numpy as np
import pytest
from helpers_collect_kill import (
    collect_argv,
    last_json,
    start_cli,
    teach,
    wait_for_lines,
    write_profile,
)

from app.dataset import check_dataset, open_dataset

os.environ.setdefault("MUJOCO_GL", "egl")

SAMPLES = 240


@pytest.fixture
def taught(tmp_path):
    profile = write_profile(tmp_path)
    teach(profile, tmp_path / "data")
    return profile, tmp_path / "data"


def test_sigkill_at_random_points_then_resume_ends_complete(taught, tmp_path):
    profile, data_root = taught
    out = tmp_path / "run"
    rng = random.Random(1234)
    argv = collect_argv(profile, data_root, "planar-rot", SAMPLES, out)
    resume = ["collect", "--resume", str(out), "--data-root", str(data_root), "--json"]
    counts = []
    # kill after a random number of new samples, and once at a random instant of a resume's start-up
    # (importing, building the twin, moving back onto the trajectory)
    for attempt, when in enumerate(["samples", "startup", "samples", "samples"]):
        proc = start_cli(argv if attempt == 0 else resume)
        before = counts[-1] if counts else 0
        if when == "samples":
            target = before + rng.randint(5, 50)
            wait_for_lines(proc, out, target)
        else:
            target = before
            time.sleep(rng.uniform(0.2, 1.2))
        assert proc.poll() is None, proc.communicate()[1]  # killed while running, not after an error
        proc.send_signal(signal.SIGKILL)
        proc.communicate(timeout=30)
        report = check_dataset(out)
        assert report.ok, report.problems  # a torn line or orphan image is only a note
        counts.append(report.samples)
        assert report.samples >= target  # nothing listed before the kill is lost
    proc = start_cli(["collect", "--resume", str(out), "--data-root", str(data_root), "--json"])
    stdout, stderr = proc.communicate(timeout=120)
    assert proc.returncode == 0, stderr
    summary = last_json(stdout)
    assert summary["ok"] and summary["samples"] == SAMPLES and summary["dir"] == str(out)
    report = check_dataset(out)
    assert report.ok and report.samples == SAMPLES and not report.notes
    ds = open_dataset(out)
    assert sorted(ds.labels["index"].tolist()) == list(range(SAMPLES))  # unique, contiguous indices
    assert ds.meta["end_time"] is not None and len(ds.meta["resumed_at"]) in (
        3,
        4,
    )  # 4 if the start-up kill came late
    # each resume moved back onto the trajectory: the resumed sample continues the last segment
    seg = ds.labels["segment"]
    assert np.all(np.diff(seg) >= 0)
    assert counts == sorted(counts)


def test_sigint_stops_cleanly_and_leaves_a_resumable_dataset(taught, tmp_path):
    profile, data_root = taught
    out = tmp_path / "run"
    proc = start_cli(collect_argv(profile, data_root, "cone", SAMPLES, out))
    wait_for_lines(proc, out, 40)
    proc.send_signal(signal.SIGINT)
    stdout, stderr = proc.communicate(timeout=60)
    assert proc.returncode == 130, stderr
    summary = last_json(stdout)
    assert summary["ok"] is False and summary["stopped"] is True
    assert summary["resume"] == f"python -m app collect --resume {out}"
    report = check_dataset(out)
    assert report.ok and report.samples == summary["samples"] and not report.notes  # closed cleanly
    assert 40 <= report.samples < SAMPLES
    proc = start_cli(["collect", "--resume", str(out), "--data-root", str(data_root), "--json"])
    stdout, stderr = proc.communicate(timeout=120)
    assert proc.returncode == 0, stderr
    assert last_json(stdout)["samples"] == SAMPLES and check_dataset(out).ok
