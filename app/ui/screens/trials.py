"""Trials pane: one trial or a batch, with or without rotation; the live stage, predicted correction
and path; a table of trials with outcome and failure reason; the success rate and its interval."""

from __future__ import annotations

import threading
from typing import Any

from textual.app import ComposeResult
from textual.containers import Horizontal, Vertical
from textual.widgets import Button, DataTable, Input, Label, Static, Switch

from app.ui import workflows
from app.ui.messages import JobEnded
from app.ui.screens.base import Pane, float_or, int_or
from app.ui.screens.confirm import YesNoDialog
from app.ui.screens.log_view import LogViewer
from app.ui.trials_flow import run_trials, trial_log_path
from app.ui.widgets.plots import PathPlot

COLUMNS = ("#", "outcome", "failure", "reason", "coarse mm", "refine mm", "time s")


def _stage_mm(record: dict[str, Any], name: str) -> str:
    for stage in record.get("stages", []):
        if stage.get("name") == name and stage.get("planar_error_m") is not None:
            return f"{stage['planar_error_m'] * 1e3:.1f}"
    return "-"


def rate_text(summary: dict[str, Any]) -> str:
    if not summary.get("trials"):
        return "no trials in this batch yet"
    lo, hi = summary["ci95"]
    return (
        f"{summary['successes']}/{summary['trials']} succeeded: success rate {summary['success_rate']:.2f} "
        f"(95 % CI {lo:.2f} - {hi:.2f}, Wilson)"
    )


class TrialsPane(Pane):
    DEFAULT_CSS = """
    TrialsPane #trials-main { height: 1fr; }
    TrialsPane #trials-table { width: 2fr; }
    TrialsPane #trials-path { width: 1fr; }
    TrialsPane Switch { width: auto; }
    """

    def compose(self) -> ComposeResult:
        t = self.session.profile.trials
        with Horizontal(classes="row"):
            yield Label("", id="trials-object", classes="label")
            yield Label("batch size", classes="label")
            yield Input("10", id="trials-n", type="integer")
            yield Label("rotation", classes="label")
            yield Switch(value=False, id="trials-rotation")
            yield Label("yaw ± deg", classes="label")
            yield Input(f"{t.yaw_range_deg or 30.0:g}", id="trials-yaw", type="number")
            yield Label("seed", classes="label")
            yield Input(str(t.seed), id="trials-seed", type="integer")
            yield Button("One trial (n)", id="trials-one", variant="primary")
            yield Button("Batch (m)", id="trials-batch")
            yield Button("Open log (l)", id="trials-log")
        yield Static("idle", id="trials-live", classes="info")
        yield Static(rate_text({}), id="trials-rate", classes="info")
        with Horizontal(id="trials-main"):
            yield DataTable(id="trials-table", cursor_type="row")
            with Vertical(id="trials-path"):
                yield PathPlot(id="trials-plot")

    def on_mount(self) -> None:
        self.query_one("#trials-table", DataTable).add_columns(*COLUMNS)
        self._rows_shown = -1
        self._p0_of: Any = None
        self._p0_pose: Any = None

    def on_button_pressed(self, event: Button.Pressed) -> None:
        if event.button.id == "trials-one":
            self.start(batch=False)
        elif event.button.id == "trials-batch":
            self.start(batch=True)
        elif event.button.id == "trials-log":
            self.open_log()

    def start(self, batch: bool) -> None:
        s = self.session
        n = max(1, int_or(self.query_one("#trials-n", Input).value, 1)) if batch else 1
        rotation = self.query_one("#trials-rotation", Switch).value
        yaw = float_or(self.query_one("#trials-yaw", Input).value, 30.0)
        seed = int_or(self.query_one("#trials-seed", Input).value, 0)
        confirm = self.ask_operator if s.is_real else None
        self._rows_shown = -1
        what = f"{n} grasp trial{'s' if n > 1 else ''} on {self.app.selected_object}"
        self.app.start_job(
            self, "trials", run_trials, s, self.app.selected_object, n, yaw, seed, rotation,
            confirm=confirm, motion=True, describe=what,
        )  # fmt: skip

    def open_log(self) -> None:
        path = trial_log_path(self.session, self.app.selected_object)
        self.app.push_screen(LogViewer(path))

    def ask_operator(self, verdict: Any) -> bool:
        """The real cell's grasp verdict, confirmed by the operator (called from the trial worker)."""
        answered = threading.Event()
        answer: list[bool] = []

        def done(ok: bool | None) -> None:
            answer.append(bool(ok))
            answered.set()

        auto = "success" if verdict.success else f"failure ({verdict.reason})"
        dialog = YesNoDialog(
            "Grasp verdict", f"The {verdict.verifier} check says: {auto}.\nIs the object held?"
        )
        self.app.call_from_thread(self.app.push_screen, dialog, done)
        while not answered.wait(0.2):
            if self.session.stop_event.is_set():
                return False
        return answer[0]

    def poll(self) -> None:
        s = self.session
        self.show_text("#trials-object", f"object {self.app.selected_object}")
        job = s.jobs.last_of("trials")
        if job is None:
            return
        live = job.progress
        if live is not None and job.running:
            corr = ", ".join(f"{v * 1e3:+.1f}" for v in live.t_xyz_m) if live.t_xyz_m else "-"
            yaw = "" if live.yaw_deg is None else f"  yaw {live.yaw_deg:+.1f}°"
            self.show_text(
                "#trials-live",
                f"trial {live.trial + 1}/{live.n}  stage {live.stage} ({live.stage_state or 'starting'})  "
                f"predicted correction [{corr}] mm{yaw}  predictions {live.predictions}",
            )
            if self._p0_of is not job:
                p0 = workflows.current_p0(s, self.app.selected_object)
                self._p0_of, self._p0_pose = job, (None if p0 is None else p0.pose_in_base)
            self.query_one("#trials-plot", PathPlot).show_path(s.path_xyz(), self._p0_pose)
        self._show_records(job.history)

    def _show_records(self, records: list[dict[str, Any]]) -> None:
        if len(records) == self._rows_shown:
            return
        from app.control.trial_log import summarise

        self._rows_shown = len(records)
        table = self.query_one("#trials-table", DataTable)
        table.clear()
        for r in records:
            reason = (r.get("failure_reason") or "")[:60]
            duration = r.get("duration_s")
            seconds = "-" if duration is None else f"{duration:.1f}"
            table.add_row(
                str(r.get("index", 0) + 1), r.get("outcome", "?"), r.get("failure_kind") or "", reason,
                _stage_mm(r, "coarse"), _stage_mm(r, "refine"), seconds,
            )  # fmt: skip
        self.show_text("#trials-rate", rate_text(summarise(records)))

    def on_job_ended(self, message: JobEnded) -> None:
        live = self.query_one("#trials-live", Static)
        if message.error is not None:
            live.update(f"trials failed: {message.error}")
            return
        outcome = message.result
        self._rows_shown = -1
        self._show_records(outcome.records)
        state = "stopped" if outcome.cancelled else "finished"
        live.update(f"batch {outcome.batch_id} {state}; log {outcome.log_path}")
