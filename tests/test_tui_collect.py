"""TUI collection on the twin: teach P0, start a small collection, watch the progress move, stop it with
the stop key, and find a valid, resumable dataset (checked and resumed through the UI)."""

from __future__ import annotations

import asyncio
import json

import pytest
from helpers_tui import (
    WATCHDOG_ERROR,
    WATCHDOG_RETRIES,
    make_session,
    running_app,
    wait_for,
    wait_job,
    widget_text,
)
from textual.widgets import Input, ProgressBar, Select

from app.dataset import check_dataset

pytestmark = pytest.mark.timeout(300)

SAMPLES = 400
FIRST_STOP = 30  # samples before the first stop
MORE = 15  # samples the resumed run adds before the second stop
# A collection that a loaded machine stops on the control-loop watchdog is resumed, as an operator would
# (see helpers_tui.WATCHDOG_ERROR).
RESUMES_AFTER_WATCHDOG = WATCHDOG_RETRIES


def _samples(session) -> int:
    job = session.jobs.last()
    return 0 if job is None or job.progress is None else job.progress.samples


async def _collect_until(pilot, app, session, key: str, target: int) -> None:
    """Press ``key`` (n start / r resume) and wait for ``target`` samples; a watchdog stop is resumed."""
    await pilot.press(key)
    for _ in range(RESUMES_AFTER_WATCHDOG + 1):
        await wait_for(pilot, lambda: _samples(session) >= target or not session.jobs.last().running,
                       90, f"{target} samples")  # fmt: skip
        job = session.jobs.last()
        if job.running:
            return
        assert job.status == "failed" and WATCHDOG_ERROR in job.error, job.error
        await wait_job(pilot, session, "collect", 30)  # its worker has finished too
        app.query_one("#collect-runs", Select).value = str(job.history[0])
        await pilot.pause(0.2)
        await pilot.press("r")
    raise AssertionError("the collection kept stopping on the control-loop watchdog")


def test_collect_progress_stop_and_resume(sim_profile, tmp_path):
    asyncio.run(_collect_progress_stop_and_resume(sim_profile, tmp_path))


async def _collect_progress_stop_and_resume(sim_profile, tmp_path):
    session = make_session(sim_profile, tmp_path)
    async with running_app(session) as (app, pilot):
        await pilot.press("2", "b")  # Teach: P0 above the twin's object
        job = await wait_job(pilot, session, "teach", 20)
        assert job.status == "done", job.error
        await pilot.press("3")
        app.query_one("#collect-family", Select).value = "planar"
        app.query_one("#collect-samples", Input).value = str(SAMPLES)
        await pilot.pause(0.2)
        await _collect_until(pilot, app, session, "n", FIRST_STOP)
        await pilot.pause(0.3)
        bar = app.query_one("#collect-bar", ProgressBar)
        assert bar.total == SAMPLES and 0 < bar.progress < SAMPLES
        rate = widget_text(app, "#collect-rate")
        assert f"/{SAMPLES} samples" in rate and "/s" in rate and "ETA" in rate
        await pilot.press("space")
        job = await wait_job(pilot, session, "collect", 30)
        assert job.status == "stopped", job.error
        outcome = job.result
        assert outcome.result.stopped and not outcome.result.complete
        folder = outcome.dir
        report = check_dataset(folder)
        assert report.ok, report.problems
        assert FIRST_STOP <= report.samples < SAMPLES
        meta = json.loads((folder / "meta.json").read_text())
        assert meta["end_time"] is None and meta["requested_samples"] == SAMPLES  # not ended: resumable
        assert "resumable" in widget_text(app, "#collect-report")

        # the run is offered for resume and check; the check runs dataset check through the UI
        app.query_one("#collect-runs", Select).value = str(folder)
        await pilot.pause(0.2)
        await pilot.press("k")
        job = await wait_job(pilot, session, "check", 30)
        assert job.status == "done" and job.result.ok
        assert f"OK, {report.samples} samples" in widget_text(app, "#collect-report")

        # resume it for a little more and stop again: still one valid dataset, grown
        first = report.samples
        await _collect_until(pilot, app, session, "r", first + MORE)
        await pilot.press("space")
        job = await wait_job(pilot, session, "collect", 30)
        assert job.status == "stopped", job.error
        assert job.result.dir == folder
        report = check_dataset(folder)
        assert report.ok, report.problems
        assert report.samples >= first + MORE
