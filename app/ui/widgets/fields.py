"""A form field for the operator: Enter moves on, Escape leaves, a refused character says why.

The stop keys never reach a field (the app takes them first); ``check_consume_key`` says so, so the
footer keeps showing STOP while the cursor is in a field.
"""

from __future__ import annotations

from typing import ClassVar, Literal

from textual.binding import Binding, BindingType
from textual.widgets import Input

from app.ui.keys import is_stop_key

FieldKind = Literal["int", "float", "text"]
_INPUT_TYPE: dict[FieldKind, Literal["integer", "number", "text"]] = {
    "int": "integer",
    "float": "number",
    "text": "text",
}
_WANTS = {"int": "a whole number (digits, an optional minus sign)", "float": "a number (digits, '.', '-')"}


class Field(Input):
    """An ``Input`` with a name the operator reads in messages (``label``) and a kind of value."""

    BINDINGS: ClassVar[list[BindingType]] = [
        Binding("escape", "leave", "leave field"),
        Binding("enter", "submit", "next field", show=False),
    ]

    def __init__(
        self, value: str = "", *, label: str, kind: FieldKind = "text", placeholder: str = "",
        id: str | None = None, disabled: bool = False,
    ) -> None:  # fmt: skip
        super().__init__(value, placeholder=placeholder, id=id, type=_INPUT_TYPE[kind], disabled=disabled)
        self.label = label
        self.kind: FieldKind = kind
        self.last_refusal = ""  # what the operator was last told about a refused character
        self._attempt = ""

    def check_consume_key(self, key: str, character: str | None) -> bool:
        if is_stop_key(key):
            return False
        return super().check_consume_key(key, character)

    def replace(self, text: str, start: int, end: int) -> None:
        self._attempt = text  # remembered for ``restricted``, which is not told what was refused
        super().replace(text, start, end)

    def restricted(self) -> None:
        """A character this field cannot hold: say why instead of dropping it silently."""
        self.last_refusal = (
            f"{self.label}: {self._attempt!r} refused, {self.label} takes {_WANTS.get(self.kind, 'text')}"
        )
        self.app.bell()
        self.app.notify(self.last_refusal, severity="warning", timeout=4)

    def action_leave(self) -> None:
        """Escape: the cursor leaves the field, so the pane's action keys act again."""
        self.screen.set_focus(None)

    async def action_submit(self) -> None:
        """Enter: the form hears it (``Input.Submitted``), and the cursor moves to what comes next (the
        next field, or the form's button after the last one)."""
        await super().action_submit()
        self.screen.focus_next()
