"""TUI on a REAL profile pointed at the protocol emulators (UR over ur_rtde, RG6 over Modbus TCP, the
camera from an image folder): the header says REAL and shows each link; the first motion asks for
confirmation before anything is sent; cancelling sends nothing; confirming moves the (emulated) arm.
An unreachable cell shows its links offline and still asks before any motion attempt."""

from __future__ import annotations

import asyncio

import cv2
import numpy as np
import pytest
from helpers_tui import WATCHDOG_ERROR, make_session, running_app, wait_for, wait_job, widget_text
from rg6_fixtures import EmulatorProcess
from ur_fixtures import emulator_lifetime

from app.config import load_profile
from app.ui.screens.confirm import ConfirmMotion

pytestmark = pytest.mark.timeout(240)


@pytest.fixture(scope="module")
def ur_emulator():
    yield from emulator_lifetime()


@pytest.fixture(scope="module")
def rg6_emulator():
    emulator = EmulatorProcess("--time-scale", "4")
    yield emulator
    emulator.stop()


def _real_profile(tmp_path, arm_host: str, gripper_port: int, arm_timeout_s: float = 3.0):
    frames = tmp_path / "frames"
    frames.mkdir(exist_ok=True)
    for i in range(3):
        image = np.full((120, 160, 3), 40 * i, dtype=np.uint8)
        cv2.imwrite(str(frames / f"{i:03d}.png"), image)
    path = tmp_path / "real_emulated.toml"
    path.write_text(f"""
name = "real-emulated"
kind = "real"
[arm]
host = "{arm_host}"
connect_timeout_s = {arm_timeout_s}
[gripper]
host = "127.0.0.1"
port = {gripper_port}
timeout_s = 5.0
[camera]
source = "file"
device = "{frames}"
width_px = 160
height_px = 120
fps = 10.0
""")
    return load_profile(path)


def test_real_profile_confirms_the_first_motion(ur_emulator, rg6_emulator, tmp_path):
    profile = _real_profile(tmp_path, ur_emulator.host, rg6_emulator.port)
    asyncio.run(_confirm_first_motion(profile, tmp_path))


async def _confirm_first_motion(profile, tmp_path):
    session = make_session(profile, tmp_path)
    async with running_app(session) as (app, pilot):
        header = widget_text(app, "#status")
        assert "REAL ROBOT" in header and "TWIN" not in header
        assert f"arm at {profile.arm.host}" in header
        for device in ("arm", "gripper", "camera"):
            assert f"{device} ● connected" in header
        gate = session.gate
        start = np.array(session.cell.arm.read_state().tcp_pose_in_base)

        await pilot.press("x")
        await dialog_shown(pilot, app, True)
        assert "REAL ROBOT" in widget_text(app, "#dialog-title")
        assert gate.commands_sent == 0 and session.jobs.current() is None
        await pilot.press("n")  # cancel: nothing is sent, the next motion asks again
        await dialog_shown(pilot, app, False)
        await pilot.pause(0.3)
        assert gate.commands_sent == 0 and session.jobs.last() is None
        assert not session.motion_confirmed

        await pilot.press("x")
        await dialog_shown(pilot, app, True)
        await pilot.press("y")
        job = await wait_job(pilot, session, "jog", 60)
        assert gate.commands_sent > 0 and session.motion_confirmed  # confirmed: motion went out
        await dialog_shown(pilot, app, False)
        if job.status == "failed":
            # A loaded VM can stall the loop past the real arm's 50 ms watchdog (the emulator is one more
            # process on the same 2 cores); the driver then stopped the arm, which is the right outcome.
            assert WATCHDOG_ERROR in job.error, job.error
            return
        assert job.status == "done", job.error
        await pilot.pause(0.2)
        assert tcp_pose(session)[0] - start[0] == pytest.approx(session.jog_step[0], abs=1e-3)
        # confirmed once per launch: the next motion asks nothing
        await pilot.press("X")
        await dialog_shown(pilot, app, False)
        await wait_job(pilot, session, "jog x-", 60)


async def dialog_shown(pilot, app, shown: bool) -> None:
    """The confirmation dialog is (or is no longer) the active screen; a dialog opens or closes within a
    frame or two, so allow it a moment on a loaded machine."""
    await wait_for(pilot, lambda: isinstance(app.screen, ConfirmMotion) == shown, 5, f"dialog shown={shown}")


def tcp_pose(session) -> np.ndarray:
    return np.array(session.cell.arm.read_state().tcp_pose_in_base)


def test_unreachable_real_cell_is_offline_and_still_asks(tmp_path):
    # nothing listens on these loopback addresses: every link fails fast
    profile = _real_profile(tmp_path, "127.0.0.254", 9, arm_timeout_s=0.3)
    asyncio.run(_unreachable(profile, tmp_path))


async def _unreachable(profile, tmp_path):
    session = make_session(profile, tmp_path)
    async with running_app(session) as (app, pilot):
        await wait_for(pilot, lambda: "offline" in widget_text(app, "#status"), 10, "the links to show")
        header = widget_text(app, "#status")
        assert "arm ● offline" in header and "gripper ● offline" in header
        assert "camera ● connected" in header  # the image folder is there
        await pilot.press("x")
        await dialog_shown(pilot, app, True)  # asked before any motion attempt
        assert session.gate.commands_sent == 0 and session.jobs.last() is None
        await pilot.press("y")
        job = await wait_job(pilot, session, "jog", 30)
        assert job.status == "failed" and "arm is not connected" in job.error
        assert session.gate.commands_sent == 0
