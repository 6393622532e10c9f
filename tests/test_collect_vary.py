"""Pauses between passes to vary the scene (``collect.vary_every_segments``, ``collect --vary-every``):
the arm at rest and nothing streamed while the operator answers, the samples so far on disk, a clean
dataset after going on, a resumable one after stopping; the CLI flag's checks and its terminal prompt."""

import contextlib
import io
import json
import os
import threading
import time

os.environ.setdefault("MUJOCO_GL", "egl")

import numpy as np
import pytest
from helpers_collect_kill import label_lines, teach, write_profile

from app.cell_factory import guard_cell
from app.cli import main
from app.config import load_profile
from app.control.collection import trajectories as tr
from app.control.collection.collect import collect
from app.control.motion import guarded_arm
from app.control.p0 import make_p0, pregrasp_pose_above
from app.dataset import check_dataset, open_dataset
from app.errors import ConfigError
from app.sim import build_twin_cell
from app.workflows.collect import resume_settings
from app.workflows.dataset_runs import collection_profile, open_writer, render_size_px, resume_writer

FAMILY = "planar"  # 5 segments a pass on the small profile, ~18 samples a segment
SAMPLES = 150  # segments 0..7: pauses before segments 2, 4 and 6
EVERY = 2
AT_REST_MPS = 1e-3
HOLD_S = 0.2  # each answer waits this long: nothing may be streamed meanwhile
ON_LINE_M = 5e-4  # a stored pose lies on its segment's line within this


@pytest.fixture(scope="module")
def profile(tmp_path_factory):
    path = write_profile(tmp_path_factory.mktemp("profile"), collect_top=f"vary_every_segments = {EVERY}")
    return collection_profile(load_profile(path))


def _twin(profile):
    cell = build_twin_cell(profile, image_size_px=render_size_px(profile))
    pose = pregrasp_pose_above(cell.object_pose_in_base(), profile.teach.pregrasp_height_m)
    return cell, make_p0("cube", pose, 0.12, 90.0)


class Operator:
    """An ``on_vary`` that records what it sees while it "varies the scene", then answers."""

    def __init__(self, cell, folder, answers=(), hold_s=HOLD_S):
        self.gate = guarded_arm(cell)
        self.folder, self.answers, self.hold_s = folder, list(answers), hold_s
        self.prompts, self.seen = [], []

    def __call__(self, prompt):
        sent, dropped = self.gate.commands_sent, self.gate.commands_dropped
        speed = np.asarray(self.gate.peek_state().tcp_speed_in_base, dtype=float)
        on_disk = label_lines(self.folder)
        report = check_dataset(self.folder)
        time.sleep(self.hold_s)  # the operator at work: the arm must stay put
        self.seen.append({
            "speed_mps": float(np.linalg.norm(speed[:3])), "speed_radps": float(np.linalg.norm(speed[3:])),
            "streaming": self.gate.streaming, "sent_while_paused": self.gate.commands_sent - sent,
            "dropped_while_paused": self.gate.commands_dropped - dropped, "on_disk": on_disk,
            "check_ok": report.ok and report.samples == on_disk,
        })  # fmt: skip
        self.prompts.append(prompt)
        return self.answers.pop(0) if self.answers else True


def _assert_paused_at_rest(operator):
    assert operator.seen
    for seen, prompt in zip(operator.seen, operator.prompts, strict=True):
        assert seen["speed_mps"] < AT_REST_MPS and seen["speed_radps"] < 0.01, seen
        assert not seen["streaming"] and seen["sent_while_paused"] == 0 and seen["dropped_while_paused"] == 0
        assert seen["on_disk"] == prompt.samples and seen["check_ok"], seen  # every sample so far written


def _assert_on_the_planned_path(folder, profile, p0):
    """Every stored pose on its segment's line (the pauses moved nothing off the path), indices dense."""
    ds = open_dataset(folder)
    assert ds.labels["index"].tolist() == list(range(len(ds))) and check_dataset(folder).ok
    cfg = tr.family_config(profile.collect, FAMILY)
    segments = {}
    for seg in tr.iter_segments(FAMILY, cfg, 0):
        if seg.segment_id > int(ds.labels["segment"].max()):
            break
        segments[seg.segment_id] = seg
    for row in ds.rows:
        seg = segments[row["segment"]]
        xy = tr.pose_to_offset(p0.pose, np.array(row["tcp_pose_in_base"]))[:2]
        a, b = seg.start[:2], seg.end[:2]
        d = (b - a) / np.linalg.norm(b - a)
        across = (xy - a) - np.dot(xy - a, d) * d
        assert np.linalg.norm(across) < ON_LINE_M, (row["index"], row["segment"], across)


def test_pauses_between_passes_at_rest_with_the_samples_on_disk(profile, tmp_path):
    cell, p0 = _twin(profile)
    folder = tmp_path / "run"
    writer = open_writer(profile, p0, FAMILY, SAMPLES, 0, folder, tmp_path, "sim")
    guarded = guard_cell(cell, profile)
    operator = Operator(guarded, folder)
    progress = []
    try:
        result = collect(guarded, profile, p0, FAMILY, SAMPLES, writer, progress.append, None, operator)
    finally:
        writer.close(end=True)
        cell.close()
    assert result.complete and not result.stopped and result.samples == SAMPLES and result.clamps == 0
    # a pause before every pass but the first: segment ids 2, 4, ... up to the last segment run
    expected = list(range(EVERY, result.last_segment + 1, EVERY))
    assert len(expected) >= 2 and [p.segment_id for p in operator.prompts] == expected
    assert [p.next_pass for p in operator.prompts] == [s // EVERY + 1 for s in expected]
    assert result.pauses == len(expected) and result.paused_s >= HOLD_S * len(expected)
    assert result.seconds < result.paused_s + 60 and result.rate_sps > 0
    _assert_paused_at_rest(operator)
    first = operator.prompts[0]
    assert first.passes is not None and first.passes >= first.next_pass and first.target == SAMPLES
    assert "change the lighting or move the clutter" in first.text and "keep the object and the camera" in (
        first.text
    )
    assert f"pass {first.next_pass} of about {first.passes}" in first.text
    assert any(p.paused for p in progress) and not progress[-1].paused
    ds = open_dataset(folder)
    for prompt in operator.prompts:  # the samples on disk at a pause are exactly the passes before it
        assert int(np.sum(ds.labels["segment"] < prompt.segment_id)) == prompt.samples
    _assert_on_the_planned_path(folder, profile, p0)


def test_stopping_at_a_pause_leaves_a_resumable_dataset(profile, tmp_path):
    cell, p0 = _twin(profile)
    folder = tmp_path / "run"
    writer = open_writer(profile, p0, FAMILY, SAMPLES, 0, folder, tmp_path, "sim")
    guarded = guard_cell(cell, profile)
    operator = Operator(guarded, folder, answers=[True, False], hold_s=0.0)
    stop = threading.Event()
    try:
        result = collect(guarded, profile, p0, FAMILY, SAMPLES, writer, None, stop, operator)
    finally:
        writer.close(end=False)
        cell.close()
    stopped_at = operator.prompts[-1]
    assert len(operator.prompts) == 2 and stopped_at.segment_id == 2 * EVERY
    assert result.stopped and stop.is_set() and not result.complete and result.pauses == 2
    assert result.samples == stopped_at.samples and result.last_segment == stopped_at.segment_id - 1
    assert open_dataset(folder).meta["end_time"] is None and check_dataset(folder).ok
    _assert_paused_at_rest(operator)

    cell, _ = _twin(profile)  # a fresh twin, as after a restart
    writer = resume_writer(profile, p0, folder, FAMILY, SAMPLES)
    guarded = guard_cell(cell, profile)
    again = Operator(guarded, folder, hold_s=0.0)
    try:
        more = collect(guarded, profile, p0, FAMILY, SAMPLES, writer, None, None, again)
    finally:
        writer.close(end=True)
        cell.close()
    assert more.complete and more.samples == SAMPLES and more.added == SAMPLES - result.samples
    # the resumed run starts with the pass it stopped before (no pause first), then pauses as before
    assert again.prompts and all(p.segment_id > stopped_at.segment_id for p in again.prompts)
    assert all(p.segment_id % EVERY == 0 for p in again.prompts)
    _assert_paused_at_rest(again)
    _assert_on_the_planned_path(folder, profile, p0)


def test_a_stop_during_the_pause_ends_the_run(profile, tmp_path):
    cell, p0 = _twin(profile)
    folder = tmp_path / "run"
    writer = open_writer(profile, p0, FAMILY, SAMPLES, 0, folder, tmp_path, "sim")
    guarded = guard_cell(cell, profile)
    stop = threading.Event()

    def stop_key(prompt):  # the operator presses STOP while the prompt is open; the wait returns
        stop.set()
        return True

    try:
        result = collect(guarded, profile, p0, FAMILY, SAMPLES, writer, None, stop, stop_key)
    finally:
        writer.close(end=False)
        cell.close()
    assert result.stopped and not result.complete and result.pauses == 1 and result.last_segment == EVERY - 1
    assert check_dataset(folder).ok and len(open_dataset(folder)) == result.samples


def test_pauses_without_anyone_to_ask_are_refused_before_anything_moves(profile, tmp_path):
    cell, p0 = _twin(profile)
    writer = open_writer(profile, p0, FAMILY, SAMPLES, 0, tmp_path / "run", tmp_path, "sim")
    guarded = guard_cell(cell, profile)
    try:
        with pytest.raises(ConfigError, match=r"vary_every_segments = 2 .* set it to 0"):
            collect(guarded, profile, p0, FAMILY, SAMPLES, writer)
        assert guarded_arm(guarded).commands_sent == 0 and writer.count == 0
    finally:
        writer.close(end=False)
        cell.close()


# --- the CLI ------------------------------------------------------------------------------------


def run_cli(argv):
    out, err = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        code = main(argv)
    lines = out.getvalue().strip().splitlines()
    return code, (json.loads(lines[-1]) if lines else {}), err.getvalue()


class Terminal(io.StringIO):
    """stdin at a terminal: each line is typed once the next question shows on stderr (then end of input)."""

    def __init__(self, stderr, answers):
        super().__init__()
        self.stderr, self.answers, self.typed = stderr, list(answers), 0

    def isatty(self):
        return True

    def readline(self, *args):
        deadline = time.monotonic() + 60
        while self.stderr.getvalue().count("press Enter to go on") <= self.typed:
            if time.monotonic() > deadline:
                return ""
            time.sleep(0.01)
        self.typed += 1
        return self.answers.pop(0) if self.answers else ""


def run_cli_at_terminal(monkeypatch, argv, answers):
    out, err = io.StringIO(), io.StringIO()
    with monkeypatch.context() as patch, contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        patch.setattr("sys.stdin", Terminal(err, answers))
        code = main(argv)
    return code, json.loads(out.getvalue().strip().splitlines()[-1]), err.getvalue()


def _argv(path, tmp_path, *extra, samples=SAMPLES):
    return ["collect", "--profile", str(path), "--object", "cube", "--family", FAMILY, "--samples",
            str(samples), "--out", str(tmp_path / "run"), "--data-root", str(tmp_path), "--json",
            *extra]  # fmt: skip


def test_the_flag_is_checked_and_a_pause_needs_a_terminal(tmp_path):
    plain = write_profile(tmp_path)
    code, summary, _ = run_cli(_argv(plain, tmp_path, "--vary-every", "-1"))
    assert code == 2 and "--vary-every -1 must be 0 (never pause)" in summary["error"]
    code, summary, _ = run_cli(_argv(plain, tmp_path, "--vary-every", "2"))  # pytest's stdin: no terminal
    assert code == 2 and summary["error_type"] == "ConfigError"
    assert (
        "--vary-every 2 pauses the collection" in summary["error"]
        and "stdin is not a terminal" in summary["error"]
    )
    assert "run it from a terminal, or pass --vary-every 0" in summary["error"]
    pausing = write_profile(tmp_path, collect_top="vary_every_segments = 3", name="pausing")
    code, summary, _ = run_cli(_argv(pausing, tmp_path))  # the profile's own key needs a terminal too
    assert code == 2 and "collect.vary_every_segments = 3" in summary["error"]
    assert not (tmp_path / "run").exists()  # refused before anything was created
    # --vary-every 0 overrides the profile (recorded in the run's provenance): no pause, no terminal
    teach(pausing, tmp_path)
    code, summary, _ = run_cli(_argv(pausing, tmp_path, "--vary-every", "0", samples=30))
    assert code == 0 and summary["ok"] and summary["pauses"] == 0
    overrides = open_dataset(tmp_path / "run").meta["profile_overrides"]
    assert {"key": "collect.vary_every_segments", "value": 0, "reason": "collect --vary-every"} in overrides
    assert resume_settings(tmp_path / "run").vary_every == 0


def test_the_terminal_prompt_goes_on_stops_and_resumes(tmp_path, monkeypatch):
    path = write_profile(tmp_path)  # the profile never pauses: --vary-every does
    teach(path, tmp_path)
    code, summary, err = run_cli_at_terminal(
        monkeypatch, _argv(path, tmp_path, "--vary-every", str(EVERY)), ["\n", "what\n", "q\n"]
    )
    run = tmp_path / "run"
    assert code == 130 and summary["ok"] is False and summary["stopped"] and summary["pauses"] == 2
    assert err.count("Vary the scene before pass") == 2 and "before pass 2 of about" in err
    assert "press Enter to go on, or type q and Enter to stop" in err and "'what': press Enter" in err
    assert summary["resume"] == f"python -m app collect --resume {run}"
    assert summary["last_segment"] == 2 * EVERY - 1 and check_dataset(run).ok
    assert resume_settings(run).vary_every == EVERY

    # a resume keeps the run's pauses (its profile): another --vary-every is refused, naming the fix
    code, refused, _ = run_cli(["collect", "--resume", str(run), "--vary-every", "3", "--data-root",
                                str(tmp_path), "--json"])  # fmt: skip
    assert code == 2 and "--vary-every 3 differs from the run's 2" in refused["error"]
    code, refused, _ = run_cli(["collect", "--resume", str(run), "--data-root", str(tmp_path), "--json"])
    assert code == 2 and "stdin is not a terminal: resume it from a terminal" in refused["error"]
    code, done, err = run_cli_at_terminal(
        monkeypatch, ["collect", "--resume", str(run), "--data-root", str(tmp_path), "--json"], []
    )  # every pause answered by the end of input: stops again, resumable
    assert code == 130 and done["pauses"] == 1 and done["samples"] > summary["samples"]
    code, done, err = run_cli_at_terminal(
        monkeypatch, ["collect", "--resume", str(run), "--data-root", str(tmp_path), "--json"], ["\n"] * 20
    )
    assert code == 0 and done["ok"] and done["samples"] == SAMPLES
    ds = open_dataset(run)
    assert ds.labels["index"].tolist() == list(range(SAMPLES)) and check_dataset(run).ok
