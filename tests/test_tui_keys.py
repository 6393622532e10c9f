"""The operator's keys on the twin, whatever has focus: the stop keys halt a running motion from every
focusable widget of every pane and from the dialogs; F1-F6 (and 1-6 outside a text field) switch panes
from any focus and never type into a field; Enter moves on, Escape leaves a field; the footer shows STOP.
"""

from __future__ import annotations

import asyncio
import dataclasses

import pytest
from helpers_tui import WATCHDOG_ERROR, make_session, running_app, wait_for, wait_job
from textual.widgets import Input
from textual.widgets._footer import FooterKey

from app.ui.app import PANES
from app.ui.keys import PANE_FUNCTION_KEYS, is_text_field
from app.ui.screens.confirm import ConfirmMotion
from app.ui.screens.log_view import LogViewer

pytestmark = [pytest.mark.timeout(600), pytest.mark.slow]

JOG_SPEED_MPS = 0.025  # 50 mm take 2 s: time to focus a widget and press the key mid-motion


def _focus_chain(app) -> list:
    """The widgets Tab can reach on the main screen now (the tabs and the shown pane's widgets)."""
    return [w for w in app.main_screen.focus_chain if not w.disabled]


def _footer(app) -> str:
    """The footer's keys as shown ("space STOP", ...); empty while it is rebuilt after a focus change."""
    return "  ".join(f"{k.key_display or k.key} {k.description}" for k in app.query(FooterKey))


async def _footer_shows(pilot, text: str, where: str) -> None:
    await wait_for(pilot, lambda: text in _footer(pilot.app), 3, f"the footer to show {text!r} with {where}")


async def _start_slow_jog(app, pilot, session, direction: int) -> None:
    """A 50 mm jog started as the Cell pane would (whatever pane shows), streaming before it returns."""
    while True:
        sent, done = session.gate.commands_sent, len(session.jobs.finished)

        def streaming_or_ended(sent=sent, done=done) -> bool:
            streaming = session.jobs.current() is not None and session.gate.commands_sent > sent + 25
            return streaming or len(session.jobs.finished) > done

        app.start_job(app.pane("cell"), "jog y", session.jog, "y", direction, motion=True)
        await wait_for(pilot, streaming_or_ended, 10, "the jog to stream")
        if len(session.jobs.finished) == done:
            return
        job = await wait_job(pilot, session, "jog", 10)  # a loaded machine tripped the watchdog: again
        assert WATCHDOG_ERROR in job.error, job.error


async def _stop_and_check(app, pilot, session, key: str, where: str) -> None:
    halts = session.gate.halts
    await pilot.press(key)
    # the test's key settle is short (helpers_tui.KEY_SETTLE_S): on a loaded machine the key may still be
    # on its way to the app when press() returns
    await wait_for(pilot, lambda: session.gate.halts > halts, 3, f"{key} to halt the arm with {where}")
    sent_at_stop = session.gate.commands_sent
    assert session.gate.halts == halts + 1, f"{key} halted the arm more than once with {where}"
    assert session.stop_event.is_set()
    job = await wait_job(pilot, session, "jog", 20)
    assert job.status == "stopped" and job.result.cancelled, (where, job.status, job.error)
    assert session.gate.commands_sent == sent_at_stop, f"a setpoint reached the arm after the stop ({where})"


def test_stop_keys_halt_motion_from_every_focus_and_dialog(sim_profile, tmp_path):
    asyncio.run(_stop_from_every_focus(sim_profile, tmp_path))


async def _stop_from_every_focus(sim_profile, tmp_path):
    session = make_session(sim_profile, tmp_path)
    async with running_app(session) as (app, pilot):
        await pilot.press("right_square_bracket", "right_square_bracket")  # the 50 mm jog step
        session.jog_motion_cfg = dataclasses.replace(session.jog_motion_cfg, max_speed_mps=JOG_SPEED_MPS)
        direction, stopped = 1, []
        for i, (pane_id, _, _) in enumerate(PANES):
            await pilot.press(PANE_FUNCTION_KEYS[i])
            await wait_for(pilot, lambda p=pane_id: app.active_pane_id == p, 3, f"the {pane_id} pane")
            await pilot.pause(0.2)
            widgets = _focus_chain(app)
            assert len(widgets) >= 2 or pane_id in ("cell", "logs"), (pane_id, widgets)
            for widget in widgets:
                await _start_slow_jog(app, pilot, session, direction)
                direction = -direction
                widget.focus()
                await pilot.pause(0.05)
                assert app.focused is widget
                where = f"{widget!r} focused on the {pane_id} pane"
                await _footer_shows(pilot, "space STOP", where)
                before = widget.value if isinstance(widget, Input) else None
                # ctrl+c, the second stop key, from every text field; space from everything
                key = "ctrl+c" if is_text_field(widget) and len(stopped) % 2 else "space"
                await _stop_and_check(app, pilot, session, key, where)
                if before is not None:
                    assert widget.value == before, f"the stop key was typed into {where}"
                stopped.append((pane_id, widget.id, key))
        assert {p for p, _, _ in stopped} == {p for p, _, _ in PANES}
        assert any(k == "ctrl+c" for _, _, k in stopped)
        # every text field of every pane was among them
        fields = {w.id for w in app.query(Input) if not w.disabled}
        assert fields <= {wid for _, wid, _ in stopped}, fields - {wid for _, wid, _ in stopped}

        # a dialog on top: the REAL-cell motion confirmation, and the trial log viewer with its table focused
        for dialog in (ConfirmMotion("real", "192.0.2.1", "a test"), LogViewer(tmp_path / "none.jsonl")):
            await _start_slow_jog(app, pilot, session, direction)
            direction = -direction
            app.push_screen(dialog)
            await pilot.pause(0.2)
            assert app.screen is dialog
            await _stop_and_check(app, pilot, session, "space", f"the {type(dialog).__name__} dialog open")
            assert app.screen is dialog  # the stop key stopped, and did not answer the dialog
            dialog.dismiss(False if isinstance(dialog, ConfirmMotion) else None)
            await pilot.pause(0.2)


def test_pane_keys_switch_from_any_focus_and_never_type(sim_profile, tmp_path):
    asyncio.run(_pane_keys(sim_profile, tmp_path))


async def _pane_keys(sim_profile, tmp_path):
    session = make_session(sim_profile, tmp_path)
    async with running_app(session) as (app, pilot):
        app.animation_level = "none"  # the tabs' underline slides otherwise, and every key waits for it
        for i, (pane_id, _, _) in enumerate(PANES):
            await pilot.press(PANE_FUNCTION_KEYS[i])
            await wait_for(pilot, lambda p=pane_id: app.active_pane_id == p, 3, f"the {pane_id} pane")
            digit_tried: set[type] = set()  # digits: once per kind of widget and pane (each switch costs)
            for widget in _focus_chain(app):
                target = (i + 1) % len(PANES)
                values = {w.id: w.value for w in app.query(Input)}
                widget.focus()
                await pilot.pause(0.05)
                await pilot.press(PANE_FUNCTION_KEYS[target])
                where = f"F{target + 1} with {widget!r} focused on {pane_id}"
                await wait_for(pilot, lambda t=target: app.active_pane_id == PANES[t][0], 3, where)
                await pilot.pause(0.15)  # a focus left in the old pane would pull the tabs back by now
                assert app.active_pane_id == PANES[target][0], where
                assert app.focused is None, f"{where}: the cursor stayed in {app.focused!r}"
                assert {w.id: w.value for w in app.query(Input)} == values, f"{where} typed into a field"
                if not is_text_field(widget) and type(widget) not in digit_tried:  # unless in a field
                    digit_tried.add(type(widget))
                    await pilot.press(PANE_FUNCTION_KEYS[i])
                    await wait_for(pilot, lambda p=pane_id: app.active_pane_id == p, 3, f"back to {pane_id}")
                    widget.focus()
                    await pilot.pause(0.05)
                    await pilot.press(str(target + 1))
                    what = f"{target + 1} from {widget!r}"
                    await wait_for(pilot, lambda t=target: app.active_pane_id == PANES[t][0], 3, what)
                    await pilot.pause(0.15)
                    assert app.active_pane_id == PANES[target][0], what
                    assert {w.id: w.value for w in app.query(Input)} == values
                await pilot.press(PANE_FUNCTION_KEYS[i])
                await wait_for(pilot, lambda p=pane_id: app.active_pane_id == p, 3, f"back to {pane_id}")
        # the command palette's "Show Train" from a text field of another pane
        await pilot.press("f5")
        app.query_one("#trials-n", Input).focus()
        await pilot.pause(0.1)
        await pilot.press("ctrl+p")
        await pilot.pause(0.3)
        halts = session.gate.halts
        await pilot.press(*"Show Train")  # the space stops motion even here, and the search matches anyway
        await pilot.pause(0.3)
        assert session.gate.halts == halts + 1
        await pilot.press("enter")
        await wait_for(pilot, lambda: app.active_pane_id == "train", 5, "the palette to show Train")
        await pilot.pause(0.3)  # and it stays
        assert app.active_pane_id == "train" and app.query_one("#trials-n", Input).value == "10"


def test_enter_moves_on_escape_leaves_and_action_keys_act(sim_profile, tmp_path):
    asyncio.run(_keyboard_flow(sim_profile, tmp_path))


async def _keyboard_flow(sim_profile, tmp_path):
    session = make_session(sim_profile, tmp_path)
    async with running_app(session) as (app, pilot):
        await pilot.press("f3")
        samples, seed = app.query_one("#collect-samples", Input), app.query_one("#collect-seed", Input)
        samples.focus()
        await pilot.pause(0.05)
        await _footer_shows(pilot, "leave field", "a field focused")
        assert "n start" not in _footer(app)  # n would be typed here: not shown
        await pilot.press("enter")
        await wait_for(pilot, lambda: app.focused is seed, 3, "Enter to move to the next field")
        await pilot.press("enter")  # the twin's last field: the number of Ray workers
        await wait_for(pilot, lambda: app.focused.id == "collect-workers", 3, "Enter to reach the workers")
        await pilot.press("enter")
        await wait_for(pilot, lambda: app.focused.id == "collect-start", 3, "Enter to reach the button")
        seed.focus()
        await pilot.pause(0.05)
        await pilot.press("n")  # in a field an action key is text (refused here: seed takes digits)
        await wait_for(pilot, lambda: "'n' refused" in seed.last_refusal, 3, "the refusal")
        assert session.jobs.last() is None and "whole number" in seed.last_refusal
        await pilot.press("escape")
        await wait_for(pilot, lambda: app.focused is None, 3, "Escape to leave the field")
        await _footer_shows(pilot, "n start", "no focus")  # the pane's keys act again, and say so
        await pilot.press("f4", "n")  # Train with nothing ticked: refused, the reason stays in the pane
        await wait_for(pilot, lambda: "no dataset is ticked" in str(app.query_one("#train-msg").render()), 3,
                       "the Train pane's refusal")  # fmt: skip
        assert session.jobs.last() is None
