"""Modal dialogs: the REAL-cell motion confirmation and the operator's yes/no on a grasp verdict."""

from __future__ import annotations

from typing import ClassVar

from textual.app import ComposeResult
from textual.binding import Binding, BindingType
from textual.containers import Horizontal, Vertical
from textual.screen import ModalScreen
from textual.widgets import Button, Label, Static

from app.ui.keys import STOP_KEYS_TEXT


class YesNoDialog(ModalScreen[bool]):
    """A question with two answers; y / n (or escape) answer from the keyboard."""

    DEFAULT_CSS = """
    YesNoDialog { align: center middle; }
    YesNoDialog > Vertical {
        width: 84; height: auto; padding: 1 2; border: thick $error; background: $surface;
    }
    YesNoDialog #dialog-title { text-style: bold; margin-bottom: 1; }
    YesNoDialog Horizontal { height: auto; margin-top: 1; }
    YesNoDialog Button { margin-right: 2; }
    """
    BINDINGS: ClassVar[list[BindingType]] = [
        Binding("y", "answer(True)", "yes"),
        Binding("n", "answer(False)", "no"),
        Binding("escape", "answer(False)", "cancel"),
    ]

    def __init__(self, title: str, body: str, yes: str = "Yes (y)", no: str = "No (n)") -> None:
        super().__init__()
        self._title, self._body, self._yes, self._no = title, body, yes, no

    def compose(self) -> ComposeResult:
        with Vertical():
            yield Label(self._title, id="dialog-title")
            yield Static(self._body, id="dialog-body")
            with Horizontal():
                yield Button(self._yes, variant="error", id="dialog-yes")
                yield Button(self._no, variant="primary", id="dialog-no")

    def on_mount(self) -> None:
        self.query_one("#dialog-no", Button).focus()  # the safe answer has the focus

    def on_button_pressed(self, event: Button.Pressed) -> None:
        self.dismiss(event.button.id == "dialog-yes")

    def action_answer(self, answer: bool) -> None:
        self.dismiss(answer)


class ConfirmMotion(YesNoDialog):
    """Asked once per launch on a REAL profile, before the first command that moves anything."""

    def __init__(self, profile_name: str, arm_host: str, what: str) -> None:
        super().__init__(
            "REAL ROBOT: confirm the first motion",
            f"Profile {profile_name!r} drives the real UR5e at {arm_host} and the RG6.\n"
            f"About to: {what}.\n\n"
            "Keep the workspace clear and the emergency stop within reach. "
            f"STOP: {STOP_KEYS_TEXT}, on every pane. Motion stays enabled until the UI is closed.",
            yes="Move the robot (y)",
            no="Cancel (n)",
        )
