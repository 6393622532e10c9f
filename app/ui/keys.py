"""The operator UI's key plan: which keys stop, which switch panes, and which a text field may take.

The stop keys are read by the app before any widget or dialog sees the key (``OperatorApp.on_event``),
so no focus can swallow them. Pane keys F1-F6 are never typed into a field, so they switch panes from
any focus; the digits 1-6 do the same whenever no text field has the cursor (in a field a digit is
typed, because number fields need digits).
"""

from __future__ import annotations

from textual.widget import Widget
from textual.widgets import Input

# space: the biggest key on the keyboard; ctrl+c: the reflex of a terminal user who wants things to stop
STOP_KEYS = ("space", "ctrl+c")
STOP_KEYS_TEXT = "space or ctrl+c"
PANE_FUNCTION_KEYS = ("f1", "f2", "f3", "f4", "f5", "f6")


def is_stop_key(key: str) -> bool:
    return key in STOP_KEYS


def is_text_field(widget: Widget | None) -> bool:
    """A widget that takes printable keys as text (an action key pressed there would be typed)."""
    return isinstance(widget, Input)
