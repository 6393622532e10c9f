"""Stopping and resuming a collection; refusals with clear messages (different profile, P0, no P0)."""

import contextlib
import io
import json
import os
import threading

os.environ.setdefault("MUJOCO_GL", "egl")

import numpy as np
from helpers_collect_kill import teach, write_profile

from app.cell_factory import guard_cell
from app.cli import main
from app.config import load_profile
from app.control.collection import trajectories as tr
from app.control.collection.collect import RESUME_MIN_REMAINING_M, collect
from app.control.p0 import make_p0
from app.dataset import check_dataset, open_dataset
from app.sim import build_twin_cell
from app.workflows.dataset_runs import collection_profile, open_writer, render_size_px, resume_writer
from app.workflows.p0_store import load_p0, save_p0

FAMILY = "planar"
SAMPLES = 150


def run_cli(argv):
    out, err = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        code = main(argv)
    lines = out.getvalue().strip().splitlines()
    return code, (json.loads(lines[-1]) if lines else {}), err.getvalue()


def test_stop_then_resume_continues_the_interrupted_segment(tmp_path):
    path = write_profile(tmp_path)
    teach(path, tmp_path)
    profile = collection_profile(load_profile(path))
    p0 = load_p0(tmp_path, "cube")
    out = tmp_path / "run"
    stop = threading.Event()

    def progress(p):
        if p.samples >= 47:
            stop.set()

    cell = build_twin_cell(profile, image_size_px=render_size_px(profile))
    writer = open_writer(profile, p0, FAMILY, SAMPLES, 0, out, tmp_path, "sim")
    result = collect(guard_cell(cell, profile), profile, p0, FAMILY, SAMPLES, writer, progress, stop)
    writer.close(end=False)
    cell.close()
    assert result.stopped and not result.complete and 47 <= result.samples < SAMPLES
    assert check_dataset(out).ok and open_dataset(out).meta["end_time"] is None
    before = open_dataset(out).rows[-1]

    cell = build_twin_cell(profile, image_size_px=render_size_px(profile))  # a fresh twin, as after a restart
    writer = resume_writer(profile, p0, out, FAMILY, SAMPLES)
    again = collect(guard_cell(cell, profile), profile, p0, FAMILY, SAMPLES, writer)
    writer.close(end=True)
    cell.close()
    assert again.complete and again.samples == SAMPLES and again.added == SAMPLES - result.samples
    ds = open_dataset(out)
    assert ds.labels["index"].tolist() == list(range(SAMPLES)) and check_dataset(out).ok
    after = ds.rows[result.samples]
    # back on the trajectory where the last sample was: the same segment, continuing toward its end
    # (unless the stop came within RESUME_MIN_REMAINING_M of its end: then the next segment starts)
    seg = next(tr.iter_segments(FAMILY, profile.collect.planar, 0, from_id=before["segment"]))
    a, b = (tr.pose_to_offset(p0.pose, np.array(r["tcp_pose_in_base"]))[:2] for r in (before, after))
    if np.linalg.norm(seg.end[:2] - a) < RESUME_MIN_REMAINING_M:
        assert after["segment"] == before["segment"] + 1
        return
    assert after["segment"] == before["segment"]
    direction = (seg.end - seg.start)[:2] / np.linalg.norm((seg.end - seg.start)[:2])
    assert np.linalg.norm(b - a) < 2e-3 and float(np.dot(b - a, direction)) >= -1e-4
    across = (b - seg.start[:2]) - np.dot(b - seg.start[:2], direction) * direction
    assert np.linalg.norm(across) < 5e-4  # on the segment's line


def _stopped_run(tmp_path, path):
    argv = ["collect", "--profile", str(path), "--object", "cube", "--family", FAMILY, "--samples", "20",
            "--out", str(tmp_path / "run"), "--data-root", str(tmp_path), "--json"]  # fmt: skip
    code, summary, _ = run_cli(argv)
    assert code == 0 and summary["samples"] == 20
    return tmp_path / "run"


def test_resume_with_another_profile_or_p0_is_refused(tmp_path):
    path = write_profile(tmp_path)
    teach(path, tmp_path)
    run = _stopped_run(tmp_path, path)
    other = write_profile(tmp_path, collect_top="transit_speed_mps = 0.15", name="other")
    code, summary, _ = run_cli(["collect", "--resume", str(run), "--profile", str(other),
                                  "--samples", "40", "--data-root", str(tmp_path), "--json"])  # fmt: skip
    assert code == 2 and summary["ok"] is False
    assert "cannot be resumed" in summary["error"] and "profile_hash" in summary["error"]
    assert "start a new run folder" in summary["error"]
    old = load_p0(tmp_path, "cube")
    save_p0(tmp_path, make_p0("cube", old.pose + np.array([0.003, 0, 0, 0, 0, 0]), 0.12, 90.0))
    code, summary, _ = run_cli(["collect", "--resume", str(run), "--profile", str(path), "--samples", "40",
                                "--data-root", str(tmp_path), "--json"])  # fmt: skip
    assert code == 2 and "p0_pose_in_base" in summary["error"] and "profile_hash" not in summary["error"]
    assert len(open_dataset(run)) == 20 and check_dataset(run).ok  # a refused run is left untouched


def test_collect_without_p0_names_the_teach_command(tmp_path):
    path = write_profile(tmp_path)
    code, summary, _ = run_cli(["collect", "--profile", str(path), "--object", "prism", "--family", "cone",
                                  "--data-root", str(tmp_path), "--json"])  # fmt: skip
    assert code == 2 and summary["error_type"] == "DatasetError"
    assert f"python -m app teach --profile {path} --object prism --data-root {tmp_path}" in summary["error"]
    assert not (tmp_path / "datasets").exists()  # nothing was created
    # the twin can only show its own objects: another name is refused with the list
    code, summary, _ = run_cli(["collect", "--profile", str(path), "--object", "mug", "--family", "cone",
                                  "--data-root", str(tmp_path), "--json"])  # fmt: skip
    assert code == 2 and "the twin has no object 'mug': it can show cube, cylinder, prism" in summary["error"]
