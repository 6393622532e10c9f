"""TUI collection with pauses to vary the scene (``collect.vary_every_segments``) on the twin: the dialog
opens between passes with the arm at rest and nothing streamed, Continue goes on, the stop key while it
is open stops the job (the dialog closes, the dataset is resumable), and its Stop button ends a resumed
run the same way."""

from __future__ import annotations

import asyncio

import numpy as np
import pytest
from helpers_collect_kill import write_profile
from helpers_tui import (
    WATCHDOG_ERROR,
    WATCHDOG_RETRIES,
    make_session,
    running_app,
    wait_for,
    wait_job,
    widget_text,
)
from textual.widgets import Input, Select

from app.config import load_profile
from app.dataset import check_dataset, open_dataset
from app.ui.screens.vary import VaryDialog

pytestmark = pytest.mark.timeout(300)

EVERY = 2
SAMPLES = 400  # far more than the passes this test runs
HOLD_S = 0.5
AT_REST_MPS = 0.005


def test_vary_dialog_continue_and_stop(tmp_path):
    path = write_profile(tmp_path, collect_top=f"vary_every_segments = {EVERY}")
    asyncio.run(_vary_dialog_continue_and_stop(load_profile(path), tmp_path))


def _dialog_ready(app) -> bool:
    """The dialog is the screen, its buttons mounted and laid out (they can be read and clicked)."""
    if not isinstance(app.screen, VaryDialog):
        return False
    buttons = app.screen.query("#dialog-no")
    return bool(buttons) and buttons.first().region.width > 0


async def _dialog(pilot, app, shown: bool, timeout_s: float = 5) -> None:
    await wait_for(pilot, lambda: _dialog_ready(app) if shown else not isinstance(app.screen, VaryDialog),
                   timeout_s, f"the vary dialog shown={shown}")  # fmt: skip


async def _until_dialog(pilot, app, session, key: str | None) -> None:
    """Press ``key`` (n start, r resume, None: the job runs already) and wait for the next pause's dialog;
    a run a loaded machine stops on the control-loop watchdog is resumed, as an operator would."""
    for _ in range(WATCHDOG_RETRIES + 1):
        if key is not None:
            await pilot.press(key)
        await wait_for(pilot, lambda: isinstance(app.screen, VaryDialog) or not session.jobs.last().running,
                       90, "the vary dialog")  # fmt: skip
        if isinstance(app.screen, VaryDialog):
            await _dialog(pilot, app, True)
            return
        job = await wait_job(pilot, session, "collect", 30)
        assert job.status == "failed" and WATCHDOG_ERROR in job.error, (job.status, job.error)
        app.query_one("#collect-runs", Select).value = str(job.history[0])
        await pilot.pause(0.2)
        key = "r"
    raise AssertionError("the collection kept stopping on the control-loop watchdog")


async def _assert_paused(pilot, app, session) -> None:
    """The arm at rest, no setpoint sent while the dialog is open, the job waiting (not ended)."""
    gate = session.gate
    sent = gate.commands_sent
    await pilot.pause(HOLD_S)
    assert gate.commands_sent == sent and not gate.streaming
    speed = np.linalg.norm(np.asarray(gate.peek_state().tcp_speed_in_base)[:3])
    assert speed < AT_REST_MPS, speed
    job = session.jobs.last()
    assert job.name == "collect" and job.running and job.progress.paused
    assert "PAUSED" in widget_text(app, "#collect-rate")


async def _vary_dialog_continue_and_stop(profile, tmp_path):
    session = make_session(profile, tmp_path)
    async with running_app(session) as (app, pilot):
        await pilot.press("2", "b")  # Teach: P0 above the twin's object
        job = await wait_job(pilot, session, "teach", 20)
        assert job.status == "done", job.error
        await pilot.press("3")
        app.query_one("#collect-family", Select).value = "planar"
        app.query_one("#collect-samples", Input).value = str(SAMPLES)
        await pilot.pause(0.2)
        await _until_dialog(pilot, app, session, "n")
        body = widget_text(app, "#dialog-body")
        assert "change the lighting or move the clutter" in body and "of about" in body
        assert "Vary the scene: pass" in widget_text(app, "#dialog-title")
        await _assert_paused(pilot, app, session)
        first = session.jobs.last().progress.samples

        sent = session.gate.commands_sent
        await pilot.press("enter")  # Continue has the focus
        await _dialog(pilot, app, False)
        await _until_dialog(pilot, app, session, None)  # the next pass ran, then the next pause
        assert session.gate.commands_sent > sent and session.jobs.last().progress.samples > first
        await _assert_paused(pilot, app, session)

        await pilot.press("space")  # STOP while the dialog is open: everything stops, the dialog closes
        job = await wait_job(pilot, session, "collect", 30)
        await _dialog(pilot, app, False)
        assert job.status == "stopped", job.error
        result = job.result.result
        assert result.stopped and not result.complete and result.pauses >= 1
        folder = job.result.dir
        assert check_dataset(folder).ok and open_dataset(folder).meta["end_time"] is None
        assert "resumable" in widget_text(app, "#collect-report")

        # resume: the run goes on with the pass it stopped before, then the next pause's Stop button
        # ends it there (resumable again)
        app.query_one("#collect-runs", Select).value = str(folder)
        await pilot.pause(0.2)
        await _until_dialog(pilot, app, session, "r")
        await pilot.click("#dialog-no")
        job = await wait_job(pilot, session, "collect", 30)
        await _dialog(pilot, app, False)
        assert job.status == "stopped" and job.result.result.pauses == 1, job.error
        assert job.result.result.samples > result.samples and check_dataset(folder).ok
        assert "resumable" in widget_text(app, "#collect-report")
