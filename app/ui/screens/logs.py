"""Logs pane: the application log, fed by the buffer handler (the newest lines at the bottom)."""

from __future__ import annotations

import logging
from collections import deque

from rich.text import Text
from textual.app import ComposeResult
from textual.widgets import RichLog

from app.ui.screens.base import Pane

LEVEL_STYLE = {logging.WARNING: "yellow", logging.ERROR: "bold red", logging.CRITICAL: "bold white on red"}


MAX_PENDING = 5000


class LogsPane(Pane):
    """Lines that arrive while the pane is hidden wait, and are written once it is on screen: a hidden
    log does not know its width, and would wrap them to some other one."""

    def compose(self) -> ComposeResult:
        yield RichLog(id="log", max_lines=MAX_PENDING, wrap=True, highlight=False)

    def on_mount(self) -> None:
        self._pending: deque[tuple[int, str]] = deque(maxlen=MAX_PENDING)

    def add_lines(self, lines: list[tuple[int, str]]) -> None:
        """Called on every poll (also with no new lines, so waiting ones follow once it is shown)."""
        self._pending.extend(lines)
        log_widget = self.query_one("#log", RichLog)
        if not self._pending or not log_widget.is_on_screen or log_widget.size.width == 0:
            return
        while self._pending:
            level, line = self._pending.popleft()
            log_widget.write(Text(line, style=LEVEL_STYLE.get(level, "")))
