"""The operator UI's forms and screen on the twin: bad values are refused with the rule and the fix
(nothing starts), a typed sample count survives a change of family, letters in a number field say why
they are refused, Trials names its models and disables what does nothing, teach errors stay in the
pane, the twin-only button shows once the twin is connected, hidden logs wrap to the pane, and at
160x50 and 120x40 no status line wraps."""

from __future__ import annotations

import asyncio
import logging
import shutil
from pathlib import Path

import pytest
from helpers_tui import make_session, running_app, wait_for, widget_text, wrapped_lines
from textual.widgets import Button, Input, RichLog, Select, Switch

from app.control.collection.trajectories import family_config
from app.ui.app import PANES
from app.ui.keys import PANE_FUNCTION_KEYS

pytestmark = pytest.mark.timeout(300)

SHIPPED_MODELS = Path(__file__).resolve().parents[1] / "models"


async def _refused(pilot, app, session, key: str, selector: str, expected: str) -> None:
    jobs = len(session.jobs.finished)
    app.pane(app.active_pane_id).show_text(selector, "")
    await pilot.press(key)
    await wait_for(pilot, lambda: expected in widget_text(app, selector), 3, f"the refusal {expected!r}")
    await pilot.pause(0.2)
    assert session.jobs.current() is None and len(session.jobs.finished) == jobs, "a refused form started"


def test_forms_refuse_bad_values_and_say_what_runs(sim_profile, tmp_path):
    for family in ("cone", "planar"):  # the shipped cube models, in this test's model store
        shutil.copytree(SHIPPED_MODELS / "cube" / family, tmp_path / "models" / "cube" / family)
    asyncio.run(_forms(sim_profile, tmp_path))


async def _forms(sim_profile, tmp_path):
    session = make_session(sim_profile, tmp_path)
    async with running_app(session) as (app, pilot):
        # Collect: samples 0 and -5 refused alike; the family default follows the family until typed over
        await pilot.press("f3")
        samples = app.query_one("#collect-samples", Input)
        for bad in ("0", "-5"):
            samples.value = bad
            rule = f"samples {bad} is refused: samples must be a whole number of at least 1"
            await _refused(pilot, app, session, "n", "#collect-form", rule)
        samples.value = ""
        family = app.query_one("#collect-family", Select)
        family.value = "planar"
        await pilot.pause(0.1)
        family.value = "cone"
        cone_default = str(family_config(sim_profile.collect, "cone").samples)
        await wait_for(pilot, lambda: samples.value == cone_default, 3, "the cone default")
        samples.focus()
        await pilot.press("end", *["backspace"] * 6, "1", "2", "3", "a")  # a letter: refused, and says why
        await wait_for(pilot, lambda: samples.last_refusal != "", 3, "the letter to be refused")
        assert samples.value == "123"
        assert (
            samples.last_refusal
            == "samples: 'a' refused, samples takes a whole number (digits, an optional minus sign)"
        )
        await pilot.press("escape")
        family.value = "planar"
        await pilot.pause(0.5)
        assert samples.value == "123", "a change of family overwrote the count the operator typed"

        # Trials: a negative batch refused like a sample count; yaw only with rotation; the models named
        await pilot.press("f5")
        await pilot.pause(0.2)
        app.query_one("#trials-n", Input).value = "-3"
        rule = "batch size -3 is refused: batch size must be a whole number of at least 1"
        await _refused(pilot, app, session, "m", "#trials-form", rule)
        yaw = app.query_one("#trials-yaw", Input)
        assert yaw.disabled
        models = widget_text(app, "#trials-models")
        for stage, fam in (("coarse", "cone"), ("refine", "planar")):
            assert f"{stage} {fam}: {tmp_path / 'models' / 'cube' / fam}  trained 2026-" in models
        assert "val median" in models and " mm / " in models
        app.query_one("#trials-rotation", Switch).value = True
        await wait_for(pilot, lambda: not yaw.disabled, 3, "the yaw field to be enabled")
        assert "coarse cone-rot: NO MODEL in" in widget_text(app, "#trials-models")

        # Teach: the twin-only button shows; an error stays in the pane after its toast is gone
        await pilot.press("f2")
        await pilot.pause(0.3)
        assert app.query_one("#teach-from-object", Button).display
        app.query_one("#teach-object", Input).value = "prism"  # the twin shows the cube
        await pilot.pause(0.1)
        await pilot.press("escape", "b")
        expected = "teach failed: the twin shows the cube, not 'prism'"
        await wait_for(pilot, lambda: expected in widget_text(app, "#teach-msg"), 20, "the teach error")
        app.clear_notifications()
        await pilot.pause(0.2)
        assert expected in widget_text(app, "#teach-msg")


def test_no_status_line_wraps_at_160x50_and_120x40(sim_profile, tmp_path):
    asyncio.run(_layout(sim_profile, tmp_path))


async def _layout(sim_profile, tmp_path):
    for size in ((160, 50), (120, 40)):
        session = make_session(sim_profile, tmp_path / f"{size[0]}")
        async with running_app(session, size=size) as (app, pilot):
            for i, (pane_id, _, _) in enumerate(PANES):
                await pilot.press(PANE_FUNCTION_KEYS[i])
                await pilot.pause(0.4)  # a poll fills the pane
                assert wrapped_lines(app) == [], (size, pane_id)
            # a long check report keeps to its box: the camera and path plot keep their room
            await pilot.press("f3")
            app.pane("collect").show_text("#collect-report", "\n".join(f"problem: {i}" for i in range(20)))
            await pilot.pause(0.3)
            report, camera = app.query_one("#collect-report"), app.query_one("#collect-camera")
            assert report.size.height <= 6 and camera.size.height >= size[1] // 3, (size, camera.size)

            # lines logged while the Logs pane is hidden wrap to its width once it shows
            long = "a warning long enough to need wrapping " * 8
            for _ in range(3):
                logging.getLogger("app.test").warning(long)
            await pilot.pause(0.3)
            await pilot.press("f6")
            log_widget = app.query_one("#log", RichLog)
            await wait_for(
                pilot, lambda w=log_widget: any("long enough" in s.text for s in w.lines), 5, "logs"
            )
            width = log_widget.scrollable_content_region.width
            assert all(s.cell_length <= width for s in log_widget.lines), width
            assert sum("long enough" in s.text for s in log_widget.lines) >= 6  # three lines, each wrapped
