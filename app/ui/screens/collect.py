"""Collect pane: family and size, start and stop, progress with rate and ETA, the live view and the
path so far; resume an interrupted run and see ``dataset check`` results. With
``collect.vary_every_segments`` > 0 the job pauses between passes in a "vary the scene" dialog."""

from __future__ import annotations

from typing import Any

from rich.text import Text
from textual.app import ComposeResult
from textual.containers import Horizontal
from textual.widgets import Button, Input, Label, ProgressBar, Select, Static

from app.control.collection import VaryPrompt
from app.control.collection.trajectories import FAMILIES, family_config
from app.ui import forms, workflows
from app.ui.messages import JobEnded
from app.ui.screens.base import Pane
from app.ui.screens.vary import ask_vary
from app.ui.widgets.camera_view import CameraView
from app.ui.widgets.fields import Field
from app.ui.widgets.plots import PathPlot
from app.workflows.dataset_runs import read_run_meta

DATASET_LIST_EVERY_S = 2.0


class CollectPane(Pane):
    DEFAULT_CSS = """
    CollectPane #collect-live { height: 1fr; }
    CollectPane #collect-camera { width: 1fr; border: round $primary; }
    CollectPane #collect-path { width: 1fr; }
    CollectPane #collect-bar { width: 60; height: 2; padding: 1 1 0 0; }
    CollectPane #collect-runs { width: 70; }
    CollectPane #collect-report { height: auto; max-height: 6; overflow-y: auto; }
    """

    def compose(self) -> ComposeResult:
        s = self.session
        with Horizontal(classes="row"):
            yield Label("", id="collect-object", classes="label")
            yield Label("family", classes="label")
            yield Select(
                [(f, f) for f in FAMILIES], value=FAMILIES[0], allow_blank=False, id="collect-family"
            )
            yield Label("samples", classes="label")
            samples = family_config(s.profile.collect, FAMILIES[0]).samples
            yield Field(str(samples), label="samples", kind="int", id="collect-samples")
            yield Label("seed", classes="label")
            yield Field("0", label="seed", kind="int", id="collect-seed")
            if s.profile.kind == "sim":  # the twin scales out; the real cell has one arm
                yield Label("workers", classes="label")
                yield Field("", label="workers", kind="int", id="collect-workers")
            yield Button("Start (n)", id="collect-start", variant="primary")
        yield Static("", id="collect-form", classes="form-msg")
        with Horizontal(classes="row"):
            yield ProgressBar(total=100, show_eta=False, id="collect-bar")
            yield Static("idle", id="collect-rate", classes="label")
        with Horizontal(id="collect-live"):
            yield CameraView(id="collect-camera")
            yield PathPlot(id="collect-path")
        with Horizontal(classes="row"):
            yield Select([], prompt="runs to resume or check", id="collect-runs")
            yield Button("Resume (r)", id="collect-resume")
            yield Button("Check (k)", id="collect-check")
        yield Static("", id="collect-report", classes="info")

    def on_mount(self) -> None:
        self.query_one("#collect-camera", CameraView).border_title = "wrist camera"
        self._listed_at = -1e9
        self._p0_of: Any = None
        self._p0_pose_in_base: Any = None
        self._samples_default = self.query_one("#collect-samples", Input).value  # the family's, not typed
        self.refresh_runs()

    def on_shown(self) -> None:
        self.refresh_runs()

    def on_select_changed(self, event: Select.Changed) -> None:
        if event.select.id == "collect-family" and event.value is not Select.NULL:
            field = self.query_one("#collect-samples", Input)
            if field.value.strip() not in ("", self._samples_default):
                return  # the operator typed this count: a change of family keeps it
            samples = family_config(self.session.profile.collect, str(event.value)).samples
            self._samples_default = field.value = str(samples)

    def on_button_pressed(self, event: Button.Pressed) -> None:
        actions = {"collect-start": self.start, "collect-resume": self.resume, "collect-check": self.check}
        if event.button.id in actions:
            actions[event.button.id]()

    # --- actions ------------------------------------------------------------------------------------

    def start(self) -> None:
        family = str(self.query_one("#collect-family", Select).value)
        default = family_config(self.session.profile.collect, family).samples
        try:
            samples = forms.count(
                self.field_value("#collect-samples"), "samples",
                blank_means=f"the {family} default ({default})",
            )  # fmt: skip
            seed = forms.seed(self.field_value("#collect-seed"))
            workers = self._workers()
        except forms.FieldError as exc:
            self.refuse("#collect-form", exc)
            return
        self.show_text("#collect-form", "")
        name = self.operator.selected_object
        on = f" on {workers} workers" if workers else ""
        self.operator.start_job(
            self, "collect", workflows.run_collection, self.session, name, family, samples, seed, None,
            on_vary=self.ask_vary, workers=workers, motion=True,
            describe=f"collect {family} around the P0 of {name}{on}",
        )  # fmt: skip

    def _workers(self) -> int | None:
        """The workers field: blank = this process (the session's twin), N = N Ray workers."""
        if not self.query("#collect-workers"):
            return None
        return forms.count(self.field_value("#collect-workers"), "workers", blank_means="this process")

    def resume(self) -> None:
        run = self.query_one("#collect-runs", Select).value
        if run is Select.NULL:
            self.app.notify("choose a run to resume first", severity="warning")
            return
        self.resume_run(str(run))

    def resume_run(self, run: str) -> None:
        """Resume the collection in ``run`` (also the protective-stop dialog's Resume); a run collected
        on workers resumes on the workers the field names."""
        try:
            workers = self._workers()
        except forms.FieldError as exc:
            self.refuse("#collect-form", exc)
            return
        self.operator.start_job(
            self, "collect", workflows.run_collection, self.session, "", "", None, 0, str(run),
            on_vary=self.ask_vary, workers=workers, motion=True, describe=f"resume the collection in {run}",
        )  # fmt: skip

    def check(self) -> None:
        run = self.query_one("#collect-runs", Select).value
        if run is Select.NULL:
            self.app.notify("choose a run to check first", severity="warning")
            return
        self.operator.start_job(
            self, "check", workflows.check_dataset_job, self.session, str(run), motion=False
        )

    def ask_vary(self, prompt: VaryPrompt) -> bool:
        """A pause between passes (called from the collect worker): the dialog's answer, False on STOP."""
        return ask_vary(self.app, prompt, self.session.stop_event)

    # --- display ------------------------------------------------------------------------------------

    def refresh_runs(self) -> None:
        runs = workflows.list_datasets(self.session)
        select = self.query_one("#collect-runs", Select)
        options = [(e.label, str(e.dir)) for e in reversed(runs)]
        current = select.value
        select.set_options(options)
        if current is not Select.NULL and any(v == current for _, v in options):
            select.value = current

    def poll(self) -> None:
        s = self.session
        self.show_text("#collect-object", f"object {self.operator.selected_object}")
        snap = s.snapshot()
        if snap is not None:
            self.query_one("#collect-camera", CameraView).show(snap.frame, snap.errors.get("camera", ""))
        job = s.jobs.last_of("collect")
        if job is not None:
            self._show_progress(job)
            if job.running:
                self.query_one("#collect-path", PathPlot).show_path(s.path_xyz(), self._p0_pose(job))

    def _p0_pose(self, job: Any) -> Any:
        """The P0 of the running collection (read once per run: the path is drawn around it)."""
        if self._p0_of is not job:
            self._p0_of = job
            try:
                meta = read_run_meta(job.history[0]) if job.history else {}
                p0 = workflows.current_p0(self.session, meta.get("object", self.operator.selected_object))
            except Exception:  # the path is still worth drawing, in the base frame
                p0 = None
            self._p0_pose_in_base = None if p0 is None else p0.pose_in_base
        return self._p0_pose_in_base

    def _show_progress(self, job: Any) -> None:
        p = job.progress
        bar = self.query_one("#collect-bar", ProgressBar)
        if p is None:
            self.show_text(
                "#collect-rate", f"collect: {job.status}" + (f" ({job.error})" if job.error else "")
            )
            return
        bar.update(total=p.target, progress=p.samples)
        text = progress_text(p, job)
        scale = getattr(job, "scale", None)  # a ScaleProgress while the job runs on workers
        if scale is not None and job.running:
            text.append(f"  | {scale.text}")
        self.show_text("#collect-rate", text)

    def on_job_ended(self, message: JobEnded) -> None:
        if message.error is not None:
            self.show_text("#collect-report", f"{message.name} failed: {message.error}")
        elif message.name == "check":
            r = message.result
            lines = [f"{r.dir}: {'OK' if r.ok else 'PROBLEMS'}, {r.samples} samples"]
            lines += [f"problem: {p}" for p in r.problems[:8]] + [f"note: {n}" for n in r.notes[:4]]
            lines += [f"  {k:10s} {lo:+.4f} .. {hi:+.4f}" for k, (lo, hi) in r.label_ranges.items()]
            self.show_text("#collect-report", "\n".join(lines))
        else:
            out = message.result
            r = out.result
            state = "complete" if r.complete else "stopped: resumable (choose it below and press r)"
            self.show_text(
                "#collect-report",
                f"{r.samples}/{r.target} samples in {out.dir} ({r.added} new, {r.rate_sps:.1f}/s); {state}",
            )
        self.refresh_runs()


def progress_text(p: Any, job: Any) -> Text:
    """The progress line: rate and ETA while running; how it ended once it has (no stale ETA)."""
    head = f"{p.samples}/{p.target} samples  "
    if job.running and getattr(p, "paused", False):  # a CollectProgress, or a stand-in without it
        return Text.assemble(head, ("PAUSED", "bold yellow"), ": vary the scene, then continue in the dialog")
    if job.running:
        eta = "--" if p.eta_s is None else f"{p.eta_s:.0f} s"
        return Text(f"{head}{p.rate_sps:.1f}/s  ETA {eta}  segment {p.segment_id}")
    style = {"done": "green", "stopped": "bold yellow", "failed": "bold red"}.get(job.status, "")
    return Text.assemble(head, (job.status.upper(), style), f"  ({p.rate_sps:.1f}/s)")
