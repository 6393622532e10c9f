"""TUI on the twin: the header names the cell and its links; jog moves the arm and the pose on screen;
the gripper opens and closes; Teach saves P0 from the current pose into the P0 file (tmp data root)."""

from __future__ import annotations

import asyncio
import json
import logging

import numpy as np
import pytest
from helpers_tui import make_session, motion_job, running_app, screen_text, wait_job, widget_text
from textual.widgets import Input, Select

from app.geometry import rotvec_to_matrix, yaw_of
from app.ui.commands import PANE_OF_ACTION, palette_entries

pytestmark = pytest.mark.timeout(180)


def test_cell_and_teach_panes(sim_profile, tmp_path, caplog):
    caplog.set_level(logging.INFO)  # what `python -m app` sets; the Logs pane shows INFO and above
    asyncio.run(_cell_and_teach(sim_profile, tmp_path))


async def _cell_and_teach(sim_profile, tmp_path):
    session = make_session(sim_profile, tmp_path)
    async with running_app(session) as (app, pilot):
        _check_header(app, sim_profile)
        await _jog(app, pilot, session)
        await _gripper(app, pilot, session)
        await _doctor(app, pilot, session)
        await _teach(app, pilot, session, sim_profile, tmp_path)
        await _palette_jog(app, pilot, session)
        await pilot.press("6")  # the Logs pane shows the application log
        await pilot.pause(0.3)
        assert f"P0 of {sim_profile.scene.object} saved to" in screen_text(app)


def _check_header(app, profile) -> None:
    header = widget_text(app, "#status")
    assert "TWIN" in header and "REAL" not in header
    assert f"profile {profile.name}" in header
    for device in ("arm", "gripper", "camera"):
        assert f"{device} ● connected" in header
    assert "mode RUNNING" in header and "safety NORMAL" in header
    assert "job idle" in header
    text = screen_text(app)
    assert "STOP" in text and "space" in text  # the stop key is in the footer on every pane
    assert "jog" in text and "free drive" in text  # the Cell pane's keys, while the Cell pane shows


async def _jog(app, pilot, session) -> None:
    step_m, step_rad = session.jog_step

    def tcp_pose() -> np.ndarray:
        return np.array(session.cell.arm.read_state().tcp_pose_in_base)

    job, start = await motion_job(pilot, session, ("x",), "jog x+", 30, before=tcp_pose)
    assert job.status == "done" and job.result.arrived, job.error
    moved = tcp_pose()
    assert moved[0] - start[0] == pytest.approx(step_m, abs=3e-4)
    assert np.allclose(moved[1:3], start[1:3], atol=3e-4)
    job, start = await motion_job(pilot, session, ("t",), "jog yaw+", 30, before=tcp_pose)
    assert job.status == "done", job.error
    await pilot.pause(0.3)
    pose = tcp_pose()
    assert np.allclose(pose[:3], start[:3], atol=3e-4)
    dyaw = yaw_of(rotvec_to_matrix(pose[3:])) - yaw_of(rotvec_to_matrix(start[3:]))
    assert np.degrees(dyaw) == pytest.approx(np.degrees(step_rad), abs=0.2)
    await pilot.pause(0.3)
    assert f"x {pose[0] * 1e3:+9.2f} mm" in widget_text(app, "#cell-pose")  # the new pose, on screen
    assert "jog yaw+: arrived" in widget_text(app, "#cell-last")


async def _gripper(app, pilot, session) -> None:
    open_mm = session.profile.gripper.open_width_mm
    await pilot.press("c")
    job = await wait_job(pilot, session, "gripper close", 20)
    assert job.status == "done" and job.result.width_mm < 5.0, job.error
    await pilot.press("o")
    job = await wait_job(pilot, session, "gripper open", 20)
    assert job.status == "done" and job.result.width_mm == pytest.approx(open_mm, abs=2.0)
    await pilot.pause(0.3)
    assert f"gripper width {open_mm:.0f}" in widget_text(app, "#cell-gripper")


async def _doctor(app, pilot, session) -> None:
    """The doctor's checks (python -m app doctor) on the UI's open cell: every device answers."""
    await pilot.press("d")
    job = await wait_job(pilot, session, "doctor", 30)
    assert job.status == "done", job.error
    report = job.result
    assert [d.device for d in report.devices] == ["arm", "gripper", "camera"]
    by_name = {d.device: d for d in report.devices}
    assert by_name["arm"].ok and by_name["gripper"].ok, report.to_dict()
    shown = widget_text(app, "#cell-last")
    assert shown.startswith("doctor:") and "arm (" in shown and "camera (" in shown


async def _teach(app, pilot, session, profile, tmp_path) -> None:
    pose = np.array(session.cell.arm.read_state().tcp_pose_in_base)
    await pilot.press("2")
    await pilot.pause(0.2)
    assert "save P0" in screen_text(app) and "jog" not in widget_text(app, "Footer")
    await pilot.press("p")
    job = await wait_job(pilot, session, "teach", 10)
    assert job.status == "done", job.error
    p0_file = tmp_path / "data" / "objects" / profile.scene.object / "p0.json"
    saved = json.loads(p0_file.read_text())
    assert np.allclose(saved["pose_in_base"][:3], pose[:3], atol=5e-4)
    assert saved["method"] == "current-pose"
    assert saved["grasp_depth_m"] == pytest.approx(profile.teach.grasp_depth_m)
    await pilot.pause(0.3)
    shown = widget_text(app, "#teach-p0")
    assert f"P0 of {profile.scene.object} (current-pose)" in shown
    assert f"x {saved['pose_in_base'][0] * 1e3:+9.2f} mm" in shown
    assert "s ago" in shown
    # an object taught elsewhere (another session, the CLI) shows up in the picker; picking it names it
    other = tmp_path / "data" / "objects" / "bolt" / "p0.json"
    other.parent.mkdir(parents=True)
    other.write_text(json.dumps({**saved, "object": "bolt"}))
    await pilot.pause(1.5)  # the pane re-reads the objects once a second
    pick = app.query_one("#teach-pick", Select)
    pick.value = "bolt"  # Select refuses a value that is not one of its options
    await pilot.pause(0.3)
    assert app.query_one("#teach-object", Input).value == "bolt" and app.selected_object == "bolt"
    assert "P0 of bolt (current-pose)" in widget_text(app, "#teach-p0")


async def _palette_jog(app, pilot, session) -> None:
    """From the Teach pane, the palette's "Jog z+" shows the Cell pane and jogs."""
    assert app.active_pane_id == "teach"
    command = next(c for c in app.get_system_commands(app.screen) if c.title == "Jog z+")
    z_before = session.cell.arm.read_state().tcp_pose_in_base[2]
    await command.callback()
    job = await wait_job(pilot, session, "jog z+", 30)
    assert app.active_pane_id == "cell"
    if job.status == "done":  # (a loaded machine may stop it on the watchdog: the key path is tested above)
        z = session.cell.arm.read_state().tcp_pose_in_base[2]
        assert z - z_before == pytest.approx(session.jog_step[0], abs=3e-4)


def test_every_action_is_in_the_command_palette():
    actions = {action.split("(")[0] for _, _, action in palette_entries("sim")}
    assert set(PANE_OF_ACTION) <= actions
    assert {"stop", "quit", "show"} <= actions
    from app.ui.app import OperatorApp

    for action in actions:
        assert callable(getattr(OperatorApp, f"action_{action}", None)), action
