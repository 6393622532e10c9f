"""TUI trials on the twin: one coarse-to-fine trial with tiny models made here (trained for one epoch on
synthetic data, so the grasp itself is not expected to succeed); the trial shows in the table with its
outcome and failure reason, the success rate with its interval, and the trial log holds the same record.
"""

from __future__ import annotations

import asyncio
import dataclasses

import pytest
from helpers_tui import make_session, motion_job, running_app, wait_job, widget_text
from textual.widgets import DataTable

from app.config import load_profile
from app.control.trials.log import read_trial_log
from app.dataset import load_for_training
from app.learn.synthetic import write_synthetic_dataset
from app.learn.train import train_model

pytestmark = pytest.mark.timeout(300)

# short stage limits so a trial with an untrained model ends in seconds of wall clock (real-time twin)
PROFILE_EXTRA = """
[controller]
coarse_timeout_s = 2.0
refine_timeout_s = 1.0

[trials]
start_height_m = 0.05
"""


def _tiny_models(tmp_path, profile) -> None:
    cfg = dataclasses.replace(profile.train, epochs=1, input_size_px=32, cpu_threads=1)
    for family in (profile.controller.coarse_family, profile.controller.refine_family):
        folder = tmp_path / "synthetic" / family
        write_synthetic_dataset(folder, segments=6, frames_per_segment=8, seed=len(family))
        train_model(load_for_training([folder]), cfg, tmp_path / "models" / "cube" / family,
                    metadata={"object": "cube", "family": family})  # fmt: skip


def test_one_trial_shows_in_the_table(sim_profile, tmp_path):
    path = tmp_path / "sim_short.toml"
    path.write_text(f'extends = "{sim_profile.source_path}"\n' + PROFILE_EXTRA)
    profile = load_profile(path)
    _tiny_models(tmp_path, profile)
    asyncio.run(_one_trial(profile, tmp_path))


async def _one_trial(profile, tmp_path):
    session = make_session(profile, tmp_path)
    async with running_app(session) as (app, pilot):
        await pilot.press("2", "b")  # Teach: P0 above the twin's object
        job = await wait_job(pilot, session, "teach", 20)
        assert job.status == "done", job.error
        await pilot.press("5")
        await pilot.pause(0.3)
        models = widget_text(app, "#trials-models")  # named before the trial starts
        assert f"coarse {profile.controller.coarse_family}: {tmp_path / 'models' / 'cube'}" in models
        assert "trained 20" in models and "val median" in models
        job, _ = await motion_job(pilot, session, ("n",), "trials", 120)
        assert job.status in ("done", "stopped"), job.error
        log_path = tmp_path / "trials" / "cube" / "trials.jsonl"
        records = read_trial_log(log_path, batch_id=job.result.batch_id)
        assert len(records) == 1
        record = records[0]
        assert record["outcome"] in ("success", "failure")
        await pilot.pause(0.3)
        table = app.query_one("#trials-table", DataTable)
        assert table.row_count == 1
        row = [str(c) for c in table.get_row_at(0)]
        assert row[0] == "1" and row[1] == record["outcome"]
        assert row[2] == (record["failure_kind"] or "")
        rate = widget_text(app, "#trials-rate")
        wins = 1 if record["outcome"] == "success" else 0
        assert f"{wins}/1 succeeded" in rate and "95 % CI" in rate
        assert " done; log " in widget_text(app, "#trials-live")
        await pilot.press("l")  # the trial log as a table, one row per record
        await pilot.pause(0.3)
        viewer = app.screen.query_one("#log-table", DataTable)
        assert viewer.row_count == 1
        assert [str(c) for c in viewer.get_row_at(0)][:3] == [record["batch_id"], "1", record["outcome"]]
        await pilot.press("escape")
