"""The TUI's dry-run switch (issue #17 item 4): ``tui --twin`` and the ``w`` key put a real profile on its
twin, the Collect pane then runs the CLI's dry run (dry_run.json, the plot, the summary in the log), the
stop key stops it, and nothing opens a socket to the robot or the gripper. The real cell's addresses are
a loopback address where the test listens with plain TCP sockets on the UR ports and the gripper's port:
every connection is recorded. ``w`` back to the real cell connects there (the listeners see it), so an
empty record means the dry run did not try, not that the listeners were deaf."""

from __future__ import annotations

import asyncio
import contextlib
import json
import logging
import select
import socket
import threading
import time
from pathlib import Path

import cv2
import numpy as np
import pytest
from helpers_tui import make_session, running_app, wait_for, wait_job, widget_text
from textual.widgets import Input, Select
from textual.widgets._footer import FooterKey
from ur_fixtures import UR_PORTS, free_loopback_host, ports_free

from app.cli import build_parser, main
from app.config import load_profile
from app.control.p0 import make_p0, pregrasp_pose_above
from app.ui import dry_run
from app.ui.commands import palette_entries
from app.workflows import dry_run_jobs
from app.workflows.dry_run_jobs import DryRun
from app.workflows.p0_store import p0_path, save_p0

pytestmark = [pytest.mark.slow, pytest.mark.timeout(300)]

PREFERRED_HOST = "127.0.0.77"
CUBE_ON_TABLE = np.array([-0.45, -0.1, 0.025, 0.0, 0.0, 0.0])  # the twin's cube at its default place
JOB_TIMEOUT_S = 240.0


class Listeners:
    """Plain TCP sockets on ``ports`` of ``host``: each accepts and records every connection, and never
    answers (a UR probe or a Modbus request then times out, as with a dead controller)."""

    def __init__(self, host: str, ports: tuple[int, ...]) -> None:
        self.host = host
        self.socks = []
        for port in ports:
            sock = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
            sock.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
            sock.bind((host, port))
            sock.listen(8)
            self.socks.append(sock)
        self.ports = tuple(s.getsockname()[1] for s in self.socks)
        self.accepted: list[int] = []  # the port of each connection, in order
        self._held: list[socket.socket] = []
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, name="test-listeners", daemon=True)
        self._thread.start()

    def _run(self) -> None:
        while not self._stop.is_set():
            ready, _, _ = select.select(self.socks, [], [], 0.05)
            for sock in ready:
                conn, _ = sock.accept()
                self._held.append(conn)
                self.accepted.append(sock.getsockname()[1])

    def close(self) -> None:
        self._stop.set()
        self._thread.join(2.0)
        for sock in [*self._held, *self.socks]:
            sock.close()


def _host() -> str:
    return PREFERRED_HOST if ports_free(PREFERRED_HOST) else free_loopback_host()


@pytest.fixture
def ears():
    """Listeners on the UR ports and a gripper port of a free loopback address."""
    listeners = Listeners(_host(), (*UR_PORTS, 0))
    yield listeners
    listeners.close()


def real_profile(tmp_path: Path, ears: Listeners):
    """A real profile whose arm and gripper are at the listeners; the camera reads an image folder (only
    ever opened when the test goes back to the real cell)."""
    frames = tmp_path / "frames"
    frames.mkdir(exist_ok=True)
    cv2.imwrite(str(frames / "000.png"), np.full((480, 640, 3), 90, dtype=np.uint8))
    path = tmp_path / "real_dry.toml"
    path.write_text(f"""
name = "real-dry"
kind = "real"
[arm]
host = "{ears.host}"
connect_timeout_s = 0.5
tcp_offset_m = [0.0, 0.0, 0.2]
servo_process = false
[gripper]
host = "{ears.host}"
port = {ears.ports[-1]}
timeout_s = 0.5
open_width_mm = 100.0
[camera]
source = "file"
device = "{frames}"
width_px = 640
height_px = 480
fps = 10.0
[motion]
max_speed_mps = 0.1
max_accel_mps2 = 0.5
max_jerk_mps3 = 5.0
max_rot_speed_radps = 0.5
[safety]
workspace_min_m = [-0.7, -0.7, 0.05]
workspace_max_m = [0.7, 0.7, 0.7]
min_tcp_height_m = 0.05
""")
    return load_profile(path)


def save_real_p0(data_root: Path) -> Path:
    """A P0 "taught on the real cell": 16 cm above the cube's place."""
    pose = pregrasp_pose_above(CUBE_ON_TABLE, 0.16)
    return save_p0(data_root, make_p0("cube", pose, 0.12, 100.0, profile_name="real-dry"))


@contextlib.contextmanager
def spied_dry_run_cells(monkeypatch):
    """Every cell a dry run opens (its recorded twin), for the test to read its guard."""
    cells: list = []
    opened = dry_run_jobs.recorded_cell

    @contextlib.contextmanager
    def recorded(*args, **kwargs):
        with opened(*args, **kwargs) as (cell, rec):
            cells.append(cell)
            yield cell, rec

    monkeypatch.setattr(dry_run_jobs, "recorded_cell", recorded)
    yield cells


async def start_collect(app, pilot, family: str, samples: int) -> None:
    """The Collect pane's form filled and its start key pressed, as an operator would."""
    await pilot.press("f3")
    await wait_for(pilot, lambda: app.active_pane_id == "collect", 5, "the Collect pane")
    app.query_one("#collect-family", Select).value = family
    await pilot.pause(0.1)
    app.query_one("#collect-samples", Input).value = str(samples)
    app.main_screen.set_focus(None)
    await pilot.press("n")


def test_tui_twin_flag_starts_the_session_on_the_twin(tmp_path, ears, monkeypatch):
    profile = real_profile(tmp_path, ears)
    assert build_parser().parse_args(["tui", "--twin"]).twin
    seen = []
    monkeypatch.setattr("app.ui.app.OperatorApp.run", lambda app: seen.append(app.session) or 0)
    code = main(["tui", "--profile", str(profile.source_path), "--twin", "--data-root", str(tmp_path / "d")])
    assert code == 0 and len(seen) == 1
    session = seen[0]
    assert session.dry_run and session.profile.kind == "sim" and session.real_profile.kind == "real"
    assert session.profile.camera.source == "twin" and session.profile.arm.tcp_offset_m == (0.0, 0.0, 0.2)
    assert dry_run.mode_title(session).startswith("DRY RUN on the twin of real-dry")
    assert ears.accepted == []


def test_dry_run_collect_writes_its_report_and_never_reaches_the_cell(tmp_path, ears, caplog):
    caplog.set_level(logging.INFO)
    profile = real_profile(tmp_path, ears)
    asyncio.run(_dry_collect(profile, tmp_path, ears, caplog))


async def _dry_collect(profile, tmp_path, ears, caplog):
    session = make_session(profile, tmp_path)
    real_p0 = save_real_p0(session.data_root)
    before = real_p0.read_bytes()
    dry_run.start_in_dry_run(session, "cube")  # what `tui --twin --object cube` does
    async with running_app(session) as (app, pilot):
        header = widget_text(app, "#status")
        assert "DRY RUN on the twin of real-dry" in header and "nothing connects to the robot" in header
        assert "REAL ROBOT" not in header and "REAL ROBOT" not in app.sub_title
        assert session.cell.kind == "sim" and session.twin.object_name == "cube"
        assert session.profile.scene.object_xy_m == pytest.approx((-0.45, -0.1))  # under the real P0

        # Teach: `p` on the Teach pane is the teach dry run (its P0 lies in the dry run's folder)
        await pilot.press("f2")
        await wait_for(pilot, lambda: app.active_pane_id == "teach", 5, "the Teach pane")
        app.query_one("#teach-object", Input).value = "cube"
        app.main_screen.set_focus(None)
        await pilot.press("p")
        job = await wait_job(pilot, session, "teach", JOB_TIMEOUT_S)
        assert job.status == "done" and isinstance(job.result, DryRun), job.error
        taught = job.result.report
        assert taught["command"] == "teach" and "dry_runs" in taught["result"]["p0_file"]
        assert "DRY RUN" in widget_text(app, "#teach-msg") and real_p0.read_bytes() == before

        await start_collect(app, pilot, "cone", 6)
        job = await wait_job(pilot, session, "collect", JOB_TIMEOUT_S)
        assert job.status == "done", job.error
        assert isinstance(job.result, DryRun)
        report_path = Path(job.result.report["files"]["report"])
        report = json.loads(report_path.read_text())
        assert report_path.parent.parent == session.data_root / "dry_runs"
        assert report["command"] == "collect" and report["profile"] == "real-dry"
        assert report["result"]["samples"] == 6 and report["setpoints"] > 0
        assert "real cell's P0" in report["p0"]["source"]
        assert Path(report["files"]["plot"]).stat().st_size > 1000
        await wait_for(pilot, lambda: "dry_run.json" in widget_text(app, "#collect-report"), 5, "the outcome")
        assert "DRY RUN" in widget_text(app, "#collect-report")
        logged = "\n".join(caplog.messages)
        assert "dry run of `collect` for cube on the twin of profile real-dry" in logged
        assert f"written: {report_path}" in logged and report["files"]["plot"] in logged
        assert real_p0.read_bytes() == before and not (session.data_root / "datasets").exists()
        assert ears.accepted == [], "the dry run connected to the real cell's address"

        # `w` leaves dry-run mode: the real cell connects, at the listeners (they hear it)
        await pilot.press("w")
        await wait_for(pilot, lambda: not session.dry_run and session.connected, 30, "the real cell")
        await wait_for(pilot, lambda: "REAL ROBOT" in widget_text(app, "#status"), 5, "the REAL header")
        assert "DRY RUN" not in widget_text(app, "#status") and session.is_real
        assert session.needs_confirmation()  # the real cell's first motion asks again
        assert UR_PORTS[0] in ears.accepted  # the RTDE probe reached the address the dry run never did


def test_w_on_a_twin_profile_only_says_so(sim_profile, tmp_path, caplog):
    caplog.set_level(logging.INFO)
    asyncio.run(_w_on_twin(sim_profile, tmp_path, caplog))


async def _w_on_twin(sim_profile, tmp_path, caplog):
    session = make_session(sim_profile, tmp_path)
    async with running_app(session) as (app, pilot):
        cell = session.cell
        await pilot.press("w")
        await wait_for(
            pilot, lambda: any("already is the twin" in m for m in caplog.messages), 5, "the log line"
        )
        await pilot.pause(0.3)
        assert session.cell is cell and session.profile is sim_profile
        assert not session.dry_run and not session.switching
        assert not [w for w in app.workers if w.name == "dry run switch"]
        header = widget_text(app, "#status")
        assert "TWIN" in header and "DRY RUN" not in header
        footer = "  ".join(f"{k.key_display or k.key} {k.description}" for k in app.query(FooterKey))
        assert "w dry run (twin)" in footer  # the key is listed like the others
        assert "dry_run" in [action for _, _, action in palette_entries("real")]


def test_stop_key_stops_a_dry_run_collection(tmp_path, ears, monkeypatch):
    profile = real_profile(tmp_path, ears)
    with spied_dry_run_cells(monkeypatch) as cells:
        asyncio.run(_stop_dry_collect(profile, tmp_path, ears, cells))


async def _stop_dry_collect(profile, tmp_path, ears, cells):
    session = make_session(profile, tmp_path)
    save_real_p0(session.data_root)
    dry_run.start_in_dry_run(session, "cube")
    async with running_app(session) as (app, pilot):
        await start_collect(app, pilot, "cone", 3000)

        def collecting() -> bool:
            job = session.jobs.current()
            return job is not None and job.progress is not None and job.progress.samples >= 3

        await wait_for(pilot, collecting, JOB_TIMEOUT_S, "the dry-run collection to collect")
        guard = cells[0].guard
        assert guard.stop_event is session.stop_event  # the dry run's latch is the stop key's
        await pilot.press("space")
        await wait_for(pilot, session.stop_event.is_set, 3, "the stop key")
        stopped_at, sent_at_stop = time.monotonic(), guard.commands_sent
        job = await wait_job(pilot, session, "collect", 60)
        assert time.monotonic() - stopped_at < 30.0  # braked, then its report and plot written
        assert job.status == "stopped", job.error
        assert guard.commands_sent == sent_at_stop, "a setpoint reached the dry run's arm after the stop"
        report = job.result.report
        assert not report["result"]["complete"] and 3 <= report["result"]["samples"] < 3000
        assert Path(report["files"]["report"]).is_file()
        assert ears.accepted == []
        assert p0_path(session.data_root, "cube").is_file()
