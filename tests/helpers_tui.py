"""Helpers of the TUI tests: run the operator app headless on a session, read what is on screen."""

from __future__ import annotations

import io
import os
import time
from collections.abc import Callable
from contextlib import asynccontextmanager
from pathlib import Path
from typing import Any

os.environ.setdefault("MUJOCO_GL", "egl")

import textual.app as textual_app
from rich.cells import cell_len
from rich.console import Console
from textual.widgets import Static

from app.ui.app import OperatorApp
from app.ui.session import Session

SCREEN = (160, 50)
CONNECT_TIMEOUT_S = 60.0
# After each simulated key Textual waits until the process looks idle, for at most 1 s. The twin's
# physics, camera and monitor threads keep this process busy, so every key would cost two full seconds.
# The tests wait for what they check explicitly (wait_for, wait_job), so a short settle is enough.
KEY_SETTLE_S = 0.05


def screen_text(app: OperatorApp) -> str:
    """The characters on the app's screen right now (what a terminal would show, without colour)."""
    width, height = app.size
    console = Console(width=width, height=height, file=io.StringIO(), force_terminal=True,
                      color_system="truecolor", record=True)  # fmt: skip
    console.print(app.screen._compositor.render_update(full=True, screen_stack=app._background_screens))
    return console.export_text()


def wrapped_lines(app) -> list[str]:
    """Text lines of the shown widgets that are wider than their widget (they would wrap)."""
    out = []
    for widget in app.main_screen.query(Static):
        if not widget.is_on_screen or widget.styles.text_wrap == "nowrap":
            continue
        width = widget.content_region.width
        for line in str(widget.render()).splitlines():
            if cell_len(line) > width:
                out.append(f"{widget.id or type(widget).__name__} ({width} wide): {line!r}")
    return out


def widget_text(app: OperatorApp, selector: str) -> str:
    """The text a widget shows, on the active screen (a dialog) or else the main one."""
    matches = app.screen.query(selector)
    return str((matches.first() if matches else app.query_one(selector)).render())


async def wait_for(pilot: Any, predicate: Callable[[], bool], timeout_s: float, what: str) -> None:
    """Let the app run until ``predicate()`` holds; fail naming ``what`` after ``timeout_s``."""
    deadline = time.monotonic() + timeout_s
    while not predicate():
        if time.monotonic() > deadline:
            raise AssertionError(f"timed out after {timeout_s:.0f} s waiting for {what}")
        await pilot.pause(0.05)


def make_session(profile: Any, tmp_path: Path) -> Session:
    return Session(
        profile, data_root=tmp_path / "data", models_root=tmp_path / "models", trials_root=tmp_path / "trials"
    )


@asynccontextmanager
async def running_app(session: Session, size: tuple[int, int] = SCREEN):
    """The app on ``session``, connected and drawn once; on exit the session is shut down."""
    app = OperatorApp(session)
    idle_wait = textual_app.wait_for_idle

    async def short_idle_wait(min_sleep: float = 0.0, max_sleep: float = 1.0) -> None:
        await idle_wait(min_sleep, min(max_sleep, KEY_SETTLE_S))

    textual_app.wait_for_idle = short_idle_wait
    try:
        async with app.run_test(size=size) as pilot:
            await wait_for(pilot, lambda: session.connected and session.snapshot() is not None,
                           CONNECT_TIMEOUT_S, "the cell to connect")  # fmt: skip
            await pilot.pause(0.3)
            yield app, pilot
    finally:
        textual_app.wait_for_idle = idle_wait
        session.shutdown()


async def wait_job(pilot: Any, session: Session, name: str, timeout_s: float) -> Any:
    """Wait until the last job named ``name`` (prefix) has ended and its worker is done; its record."""

    def ended() -> bool:
        job = session.jobs.last()
        workers_done = all(w.is_finished for w in pilot.app.workers if w.group == "jobs")
        return job is not None and job.name.startswith(name) and not job.running and workers_done

    await wait_for(pilot, ended, timeout_s, f"job {name} to end")
    await pilot.pause(0.2)  # the JobEnded message reaches its pane
    return session.jobs.last()


# On a loaded 2-core machine the UI's control loop (one Python thread beside the twin's physics, its
# camera and the UI) can miss more than the motion core's watchdog allows (25 cycles, 50 ms); the move
# then ends with this error and the arm stopped. An operator presses the key again; so do the tests.
WATCHDOG_ERROR = "control loop watchdog"
WATCHDOG_RETRIES = 4


async def motion_job(
    pilot: Any, session: Session, keys: tuple[str, ...], name: str, timeout_s: float,
    before: Callable[[], Any] | None = None,
) -> tuple[Any, Any]:  # fmt: skip
    """Press ``keys`` to start a motion job and wait for it; a watchdog stop is retried (same keys).

    Returns the job record and what ``before()`` returned just before the attempt that counted.
    """
    for _ in range(WATCHDOG_RETRIES + 1):
        seen = before() if before is not None else None
        done_before = len(session.jobs.finished)
        await pilot.press(*keys)
        await wait_for(pilot, lambda n=done_before: len(session.jobs.finished) > n, timeout_s, f"job {name}")
        job = await wait_job(pilot, session, name, timeout_s)
        if job.status != "failed" or WATCHDOG_ERROR not in job.error:
            return job, seen
    raise AssertionError(f"{name} kept stopping on the control-loop watchdog: {job.error}")
