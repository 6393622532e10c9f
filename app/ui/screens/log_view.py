"""A read-only view of a log file (the trial log), newest lines last; escape or q closes it."""

from __future__ import annotations

from pathlib import Path
from typing import ClassVar

from textual.app import ComposeResult
from textual.binding import Binding
from textual.containers import Vertical
from textual.screen import ModalScreen
from textual.widgets import Label, Log

MAX_LINES = 500


class LogViewer(ModalScreen[None]):
    DEFAULT_CSS = """
    LogViewer { align: center middle; }
    LogViewer > Vertical { width: 90%; height: 80%; border: thick $primary; background: $surface; }
    LogViewer Log { height: 1fr; }
    """
    BINDINGS: ClassVar[list[Binding]] = [
        Binding("escape", "dismiss", "close"),
        Binding("q", "dismiss", "close"),
    ]

    def __init__(self, path: Path) -> None:
        super().__init__()
        self.path = Path(path)

    def compose(self) -> ComposeResult:
        with Vertical():
            yield Label(f"{self.path} (escape closes)", id="log-title")
            yield Log(id="log-lines", highlight=False)

    def on_mount(self) -> None:
        log_widget = self.query_one("#log-lines", Log)
        if not self.path.is_file():
            log_widget.write_line(f"{self.path} does not exist yet: run a trial first")
            return
        lines = self.path.read_text(errors="replace").splitlines()
        if len(lines) > MAX_LINES:
            log_widget.write_line(f"... {len(lines) - MAX_LINES} earlier lines not shown")
        log_widget.write_lines(lines[-MAX_LINES:])

    async def action_dismiss(self, result: None = None) -> None:
        self.dismiss(None)
