"""The collection's pause between passes: "vary the scene", asked from the collect worker.

The worker thread blocks in :func:`ask_vary` while the dialog runs in the UI thread: the dialog's answer
comes back through a ``threading.Event``, and the wait also ends as soon as the session's stop event is
set (the stop keys act on every dialog, ``OperatorApp.on_event``), so a STOP never leaves the worker
waiting; the dialog then closes itself.
"""

from __future__ import annotations

import logging
import threading
from typing import Any, ClassVar

from textual.app import App, ComposeResult
from textual.binding import Binding, BindingType
from textual.containers import Horizontal, Vertical
from textual.screen import ModalScreen
from textual.widgets import Button, Label, Static

from app.control.collection import VaryPrompt
from app.ui.keys import STOP_KEYS_TEXT

log = logging.getLogger(__name__)

STOP_POLL_S = 0.1  # the dialog and the waiting worker look at the stop event this often


class VaryDialog(ModalScreen[bool]):
    """Vary the scene: [Continue] (enter: it has the focus, or c) goes on with the next pass, [Stop] (s or
    escape) ends the collection there, resumable. The stop keys stop everything, as on every pane; the
    dialog then closes itself. Laid out as the REAL-cell confirmation (``YesNoDialog``)."""

    DEFAULT_CSS = """
    VaryDialog { align: center middle; }
    VaryDialog > Vertical {
        width: 84; height: auto; padding: 1 2; border: thick $warning; background: $surface;
    }
    VaryDialog #dialog-title { text-style: bold; margin-bottom: 1; }
    VaryDialog Horizontal { height: auto; margin-top: 1; }
    VaryDialog Button { margin-right: 2; }
    """
    AUTO_FOCUS = "#dialog-yes"  # Enter goes on, as in the CLI's prompt
    BINDINGS: ClassVar[list[BindingType]] = [
        Binding("c", "answer(True)", "continue"),
        Binding("s", "answer(False)", "stop here"),
        Binding("escape", "answer(False)", "stop here", show=False),
    ]

    def __init__(self, prompt: VaryPrompt, stop_event: threading.Event) -> None:
        super().__init__()
        self.prompt = prompt
        self.stop_event = stop_event

    def compose(self) -> ComposeResult:
        p = self.prompt
        with Vertical():
            yield Label(f"Vary the scene: {p.pass_text} next", id="dialog-title")
            yield Static(
                f"{p.text}\n\nThe arm is at rest and the {p.samples} samples so far are on disk. Step out "
                "of the workspace before you continue.\nStop ends the collection here (resume it later); "
                f"STOP ({STOP_KEYS_TEXT}) halts everything.",
                id="dialog-body",
            )
            with Horizontal():
                yield Button("Continue (enter)", variant="primary", id="dialog-yes")
                yield Button("Stop (s)", variant="error", id="dialog-no")

    def on_mount(self) -> None:
        self.set_interval(STOP_POLL_S, self._close_on_stop)

    def on_button_pressed(self, event: Button.Pressed) -> None:
        self.dismiss(event.button.id == "dialog-yes")

    def action_answer(self, answer: bool) -> None:
        self.dismiss(answer)

    def _close_on_stop(self) -> None:
        if self.stop_event.is_set() and self.is_current:
            self.dismiss(False)


def ask_vary(app: App[Any], prompt: VaryPrompt, stop_event: threading.Event) -> bool:
    """Show :class:`VaryDialog` and wait for the answer (call it from a worker thread, never the UI's).

    True: go on. False: the operator stopped, the stop event was set, or the app is closing.
    """
    answered = threading.Event()
    answer: list[bool] = []

    def done(ok: bool | None) -> None:
        answer.append(bool(ok))
        answered.set()

    try:
        app.call_from_thread(app.push_screen, VaryDialog(prompt, stop_event), done)
    except RuntimeError as exc:  # the app is not running any more: nobody can answer
        log.warning("cannot ask to vary the scene (%s): stopping the collection", exc)
        return False
    while not answered.wait(STOP_POLL_S):
        if stop_event.is_set():
            return False
    return answer[0] and not stop_event.is_set()
