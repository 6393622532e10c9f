"""The trial log as a table an operator reads (newest last); escape or q closes it.

One row per record of ``trials.jsonl``: batch, trial, outcome, failure and its reason, the planar
error after each stage and the duration. The Trials pane's table uses the same columns and rows.
"""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING, ClassVar

from textual.app import ComposeResult
from textual.binding import Binding, BindingType
from textual.containers import Vertical
from textual.screen import ModalScreen
from textual.widgets import DataTable, Label

from app.errors import AppError

if TYPE_CHECKING:
    from app.control.trials import TrialRecord

MAX_ROWS = 500
COLUMNS = ("#", "outcome", "failure", "reason", "coarse mm", "refine mm", "time s")
REASON_CHARS = 60


def _stage_mm(record: TrialRecord, name: str) -> str:
    for stage in record.stages:
        if stage.name == name and stage.planar_error_m is not None:
            return f"{stage.planar_error_m * 1e3:.1f}"
    return "-"


def trial_row(record: TrialRecord) -> tuple[str, ...]:
    """A trial log record as the cells of ``COLUMNS``."""
    duration = record.duration_s
    number = str(record.index + 1)
    outcome = record.outcome
    failure = str(record.failure_kind or "")
    reason = (record.failure_reason or "")[:REASON_CHARS]
    seconds = "-" if duration is None else f"{duration:.1f}"
    return number, outcome, failure, reason, _stage_mm(record, "coarse"), _stage_mm(record, "refine"), seconds


class LogViewer(ModalScreen[None]):
    DEFAULT_CSS = """
    LogViewer { align: center middle; }
    LogViewer > Vertical { width: 95%; height: 85%; border: thick $primary; background: $surface; }
    LogViewer DataTable { height: 1fr; }
    """
    BINDINGS: ClassVar[list[BindingType]] = [
        Binding("escape", "dismiss", "close"),
        Binding("q", "dismiss", "close"),
    ]

    def __init__(self, path: Path) -> None:
        super().__init__()
        self.path = Path(path)

    def compose(self) -> ComposeResult:
        with Vertical():
            yield Label(f"{self.path} (escape closes)", id="log-title")
            yield DataTable(id="log-table", cursor_type="row", zebra_stripes=True)

    def on_mount(self) -> None:
        from app.control.trials import read_trial_records

        title = self.query_one("#log-title", Label)
        table = self.query_one("#log-table", DataTable)
        table.add_columns("batch", *COLUMNS)
        try:
            records = read_trial_records(self.path)
        except AppError as exc:
            title.update(f"{exc} (escape closes)")
            return
        if len(records) > MAX_ROWS:
            title.update(f"{self.path}: the last {MAX_ROWS} of {len(records)} trials (escape closes)")
        else:
            title.update(f"{self.path}: {len(records)} trials (escape closes)")
        for record in records[-MAX_ROWS:]:
            table.add_row(record.batch_id, *trial_row(record))
        table.move_cursor(row=table.row_count - 1)
        table.focus()

    async def action_dismiss(self, result: None = None) -> None:
        self.dismiss(None)
