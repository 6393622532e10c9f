"""Trials pane: one trial or a batch, with or without rotation; the live stage, predicted correction
and path; a table of trials with outcome and failure reason; the success rate and its interval."""

from __future__ import annotations

import threading
import time
from typing import TYPE_CHECKING, Any

from rich.text import Text
from textual.app import ComposeResult
from textual.containers import Horizontal, Vertical
from textual.widgets import Button, DataTable, Input, Label, Static, Switch

from app.ui import forms, workflows
from app.ui.messages import JobEnded
from app.ui.screens.base import Pane
from app.ui.screens.confirm import YesNoDialog
from app.ui.screens.log_view import COLUMNS, LogViewer, trial_row
from app.ui.trials_flow import planned_models, run_trials, trial_log_path
from app.ui.widgets.fields import Field
from app.ui.widgets.plots import PathPlot

if TYPE_CHECKING:
    from app.control.trials import TrialRecord

MODELS_REFRESH_S = 2.0


def rate_text(summary: dict[str, Any]) -> str:
    """The batch's success rate; a trial the operator stopped is counted apart (it was no attempt)."""
    cancelled = summary.get("cancelled", 0)
    stopped = f"; {cancelled} stopped by the operator (not counted)" if cancelled else ""
    if not summary.get("trials"):
        return f"no finished trials in this batch{stopped}" if cancelled else "no trials in this batch yet"
    lo, hi = summary["ci95"]
    return (
        f"{summary['successes']}/{summary['trials']} succeeded: success rate {summary['success_rate']:.2f} "
        f"(95 % CI {lo:.2f} - {hi:.2f}, Wilson){stopped}"
    )


class TrialsPane(Pane):
    DEFAULT_CSS = """
    TrialsPane #trials-main { height: 1fr; }
    TrialsPane #trials-table { width: 2fr; }
    TrialsPane #trials-path { width: 1fr; }
    TrialsPane Switch { width: auto; }
    TrialsPane #trials-models { height: 2; text-wrap: nowrap; text-overflow: ellipsis; }
    TrialsPane #trials-live, TrialsPane #trials-rate { text-wrap: nowrap; text-overflow: ellipsis; }
    """

    def compose(self) -> ComposeResult:
        t = self.session.profile.trials
        with Horizontal(classes="row"):
            yield Label("", id="trials-object", classes="label")
            yield Label("batch size", classes="label")
            yield Field("10", label="batch size", kind="int", id="trials-n")
            yield Label("rotation", classes="label")
            yield Switch(value=False, id="trials-rotation")
            yield Label("yaw ± deg", classes="label")
            # the yaw range only acts with rotation: disabled while it is off
            yield Field(f"{t.yaw_range_deg or 30.0:g}", label="yaw range", kind="float", id="trials-yaw",
                        disabled=True)  # fmt: skip
            yield Label("seed", classes="label")
            yield Field(str(t.seed), label="seed", kind="int", id="trials-seed")
            yield Button("One trial (n)", id="trials-one", variant="primary")
            yield Button("Batch (m)", id="trials-batch")
            yield Button("Open log (l)", id="trials-log")
        yield Static("", id="trials-form", classes="form-msg")
        yield Static("", id="trials-models", classes="info")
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
        self._models_at = -1e9
        self.show_models()

    def on_shown(self) -> None:
        self.show_models()

    def on_switch_changed(self, event: Switch.Changed) -> None:
        if event.switch.id == "trials-rotation":
            self.query_one("#trials-yaw", Input).disabled = not event.value
            self.show_models()

    def show_models(self) -> None:
        """Which models a trial would use (path, family, when trained, validation error), before it
        starts: a missing or stale model shows here, not as the trial's failure."""
        self._models_at = time.monotonic()
        rotation = self.query_one("#trials-rotation", Switch).value
        lines = planned_models(self.session, self.operator.selected_object, rotation)
        self.show_text("#trials-models", "\n".join(lines))

    def on_button_pressed(self, event: Button.Pressed) -> None:
        if event.button.id == "trials-one":
            self.start(batch=False)
        elif event.button.id == "trials-batch":
            self.start(batch=True)
        elif event.button.id == "trials-log":
            self.open_log()

    def start(self, batch: bool) -> None:
        s = self.session
        rotation = self.query_one("#trials-rotation", Switch).value
        try:
            n = forms.count(self.field_value("#trials-n"), "batch size") if batch else 1
            yaw = (forms.number(self.field_value("#trials-yaw"), "yaw range", low=0.0, high=180.0, unit="°")
                   if rotation else 0.0)  # fmt: skip
            seed = forms.seed(self.field_value("#trials-seed"))
        except forms.FieldError as exc:
            self.refuse("#trials-form", exc)
            return
        self.show_text("#trials-form", "")
        assert n is not None
        confirm = self.ask_operator if s.is_real else None
        self._rows_shown = -1
        what = f"{n} grasp trial{'s' if n > 1 else ''} on {self.operator.selected_object}"
        self.operator.start_job(
            self, "trials", run_trials, s, self.operator.selected_object, n, yaw, seed, rotation,
            confirm=confirm, motion=True, describe=what,
        )  # fmt: skip

    def open_log(self) -> None:
        path = trial_log_path(self.session, self.operator.selected_object)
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
        self.show_text("#trials-object", f"object {self.operator.selected_object}")
        if time.monotonic() - self._models_at > MODELS_REFRESH_S:  # a training may have replaced one
            self.show_models()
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
                p0 = workflows.current_p0(s, self.operator.selected_object)
                self._p0_of, self._p0_pose = job, (None if p0 is None else p0.pose_in_base)
            self.query_one("#trials-plot", PathPlot).show_path(s.path_xyz(), self._p0_pose)
        self._show_records(job.history)

    def _show_records(self, records: list[TrialRecord]) -> None:
        if len(records) == self._rows_shown:
            return
        from app.control.trials.log import summarise

        self._rows_shown = len(records)
        table = self.query_one("#trials-table", DataTable)
        table.clear()
        for r in records:
            table.add_row(*trial_row(r))
        self.show_text("#trials-rate", rate_text(summarise(records)))

    def on_job_ended(self, message: JobEnded) -> None:
        if message.error is not None:
            self.show_text("#trials-live", Text(f"trials failed: {message.error}", style="bold red"))
            return
        outcome = message.result
        self._rows_shown = -1
        self._show_records(outcome.records)
        state = Text("STOPPED", style="bold yellow") if outcome.cancelled else Text("done", style="green")
        self.show_text("#trials-live", Text.assemble(f"batch {outcome.batch_id} ", state,
                                                      f"; log {outcome.log_path}"))  # fmt: skip
