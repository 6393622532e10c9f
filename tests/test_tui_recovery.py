"""A protective stop in the middle of a TUI collection on a REAL profile pointed at the protocol emulators
(UR over ur_rtde through the servo process, RG6 over Modbus TCP, camera from files): the recovery
dialog says why, refuses the unlock until UR's delay has passed, unlocks, and resumes the collection
into the same dataset, which checks clean."""

from __future__ import annotations

import asyncio
from pathlib import Path

import cv2
import numpy as np
import pytest
from helpers_tui import make_session, running_app, wait_for, wait_job, widget_text
from rg6_fixtures import EmulatorProcess
from textual.widgets import Input, Select
from ur_fixtures import emulator_lifetime

from app.config import load_profile
from app.control.p0 import P0
from app.dataset import check_dataset
from app.ui.screens.confirm import ConfirmMotion
from app.ui.screens.recovery import RecoveryDialog
from app.workflows.p0_store import save_p0

pytestmark = pytest.mark.timeout(300)
UNLOCK_DELAY_S = 1.5  # the emulator's stand-in for UR's 5 s (the dialog's own rule is tested below)
SAMPLES = 150


@pytest.fixture(scope="module")
def ur_emulator():
    yield from emulator_lifetime(unlock_delay_s=UNLOCK_DELAY_S)


@pytest.fixture(scope="module")
def rg6_emulator():
    emulator = EmulatorProcess("--time-scale", "4")
    yield emulator
    emulator.stop()


def _profile(tmp_path, arm_host: str, gripper_port: int):
    frames = tmp_path / "frames"
    frames.mkdir(exist_ok=True)
    for i in range(4):
        cv2.imwrite(str(frames / f"{i:03d}.png"), np.full((120, 160, 3), 30 * i + 20, dtype=np.uint8))
    path = tmp_path / "real_emulated.toml"
    path.write_text(f"""
name = "real-emulated"
kind = "real"
[arm]
host = "{arm_host}"
servo_process = true
servo_heartbeat_timeout_s = 2.0  # a loaded test machine can starve the UI's loop for most of a second
[gripper]
host = "127.0.0.1"
port = {gripper_port}
[camera]
source = "file"
device = "{frames}"
width_px = 160
height_px = 120
fps = 30.0
[collect]
frame_timeout_s = 5.0  # the UI's interpreter, starved on a loaded test machine, may read no frame for 1 s
[collect.planar]
side_m = 0.02
rows = 3
speed_mps = 0.02
""")
    return load_profile(path)


def _teach_here(session, ur_emulator) -> None:
    pose = ur_emulator.state()["tcp_pose"]
    name = "object"  # what the panes select on a REAL profile (OperatorApp.selected_object)
    save_p0(
        session.data_root,
        P0(name, tuple(pose), 0.1, 90.0, "2026-12-21T00:00:00Z", profile_name="real-emulated"),
    )


def test_a_protective_stop_mid_collection_unlocks_and_resumes(ur_emulator, rg6_emulator, tmp_path):
    profile = _profile(tmp_path, ur_emulator.host, rg6_emulator.port)
    asyncio.run(_stop_unlock_resume(profile, tmp_path, ur_emulator))


def _samples(session) -> int:
    job = session.jobs.last()
    return 0 if job is None or job.progress is None else job.progress.samples


async def _stop_unlock_resume(profile, tmp_path, ur_emulator):
    session = make_session(profile, tmp_path)
    _teach_here(session, ur_emulator)
    async with running_app(session) as (app, pilot):
        await pilot.press("3")
        app.query_one("#collect-family", Select).value = "planar"
        app.query_one("#collect-samples", Input).value = str(SAMPLES)
        await pilot.pause(0.2)
        await pilot.press("n")
        await wait_for(pilot, lambda: isinstance(app.screen, ConfirmMotion), 5, "the REAL-cell confirmation")
        await pilot.press("y")
        await wait_for(pilot, lambda: _samples(session) >= 20, 60, "20 samples")

        ur_emulator.protective_stop()
        job = await wait_job(pilot, session, "collect", 30)
        assert job.status == "failed" and "protective" in job.error.lower(), job.error
        folder = Path(job.history[0])
        await wait_for(pilot, lambda: isinstance(app.screen, RecoveryDialog), 10, "the recovery dialog")
        assert "PROTECTIVE STOP" in widget_text(app, "#dialog-title")
        assert "protective" in widget_text(app, "#dialog-body").lower()
        assert str(folder) in widget_text(app, "#dialog-body")  # what Resume will do

        await pilot.press("u")  # too early: the dialog refuses and says when
        await wait_for(pilot, lambda: "not unlocked" in widget_text(app, "#recovery-status"), 10, "refusal")
        assert "try again in" in widget_text(app, "#recovery-status")
        await pilot.pause(UNLOCK_DELAY_S + 0.5)  # the dialog's own wait is UR's 5 s: shorten it here
        app.screen.stop = app.screen.stop.__class__(**{**app.screen.stop.__dict__, "seen_at_s": 0.0})
        await pilot.press("u")
        await wait_for(pilot, lambda: "unlocked:" in widget_text(app, "#recovery-status"), 30, "the unlock")
        assert session.gate.peek_state().motion_allowed

        await pilot.press("r")
        await wait_for(pilot, lambda: not isinstance(app.screen, RecoveryDialog), 5, "the dialog to close")
        job = await wait_job(pilot, session, "collect", 120)
        assert job.status == "done", job.error
        assert job.result.dir == folder  # resumed into the same dataset
        report = check_dataset(folder)
        assert report.ok and report.samples == SAMPLES, report.problems


def test_the_dialog_keeps_urs_unlock_delay():
    from app.errors import HardwareError
    from app.ui import recovery

    stop = recovery.SafetyStop("PROTECTIVE_STOP", "why", seen_at_s=100.0, job="collect", resume_dir="")
    assert stop.unlock_in_s(now_s=101.0) == pytest.approx(4.0)
    assert stop.unlock_in_s(now_s=106.0) == 0.0
    assert "nothing to resume" in stop.resume_text
    with pytest.raises(HardwareError, match="5 s after a protective stop"):
        recovery.unlock(None, recovery.SafetyStop("PROTECTIVE_STOP", "", 1e12, "jog", ""))  # type: ignore[arg-type]
