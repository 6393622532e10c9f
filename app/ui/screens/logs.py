"""Logs pane: the application log, fed by the buffer handler (the newest lines at the bottom)."""

from __future__ import annotations

import logging

from rich.text import Text
from textual.app import ComposeResult
from textual.widgets import RichLog

from app.ui.screens.base import Pane

LEVEL_STYLE = {logging.WARNING: "yellow", logging.ERROR: "bold red", logging.CRITICAL: "bold white on red"}


class LogsPane(Pane):
    def compose(self) -> ComposeResult:
        yield RichLog(id="log", max_lines=5000, wrap=True, highlight=False)

    def add_lines(self, lines: list[tuple[int, str]]) -> None:
        log_widget = self.query_one("#log", RichLog)
        for level, line in lines:
            log_widget.write(Text(line, style=LEVEL_STYLE.get(level, "")))
