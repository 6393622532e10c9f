"""Train pane: pick datasets, start and stop, live train/val loss curves, the evaluation table when
done and where the model was stored."""

from __future__ import annotations

import os

from textual.app import ComposeResult
from textual.containers import Horizontal, Vertical
from textual.widgets import Button, DataTable, Label, SelectionList, Static

from app.ui import forms, workflows
from app.ui.messages import JobEnded
from app.ui.screens.base import Pane
from app.ui.widgets.fields import Field
from app.ui.widgets.plots import LossPlot

TICKED, UNTICKED = "[x] ", "[ ] "  # ticked and unticked differ in their text, not only in colour


def default_threads() -> int:
    """One core stays free for the twin's physics and the UI while training on the CPU."""
    return max(1, (os.cpu_count() or 2) - 1)


class TrainPane(Pane):
    DEFAULT_CSS = """
    TrainPane #train-top { height: 12; }
    TrainPane #train-datasets { width: 1fr; height: 100%; }
    TrainPane #train-form { width: 40; height: auto; }
    TrainPane #train-form Input { width: 14; }
    TrainPane #train-bottom { height: 1fr; }
    TrainPane #train-plot { width: 1fr; }
    TrainPane #train-side { width: 64; }
    TrainPane #train-table { height: auto; max-height: 12; }
    """

    def compose(self) -> ComposeResult:
        cfg = self.session.profile.train
        threads = cfg.cpu_threads or default_threads()
        with Horizontal(id="train-top"):
            yield SelectionList[str](id="train-datasets")
            with Vertical(id="train-form"):
                # blank = the profile's value for the datasets' family ([train] + [family_train.<family>])
                for label, wid, value in (
                    ("epochs", "train-epochs", ""),
                    ("input px", "train-size", ""),
                    ("threads", "train-threads", str(threads)),
                ):
                    with Horizontal(classes="row"):
                        yield Label(label, classes="label")
                        yield Field(value, label=label, kind="int", id=wid, placeholder="profile")
                yield Button("Train (n)", id="train-start", variant="primary")
        yield Static("", id="train-msg", classes="form-msg")
        with Horizontal(id="train-bottom"):
            yield LossPlot(id="train-plot")
            with Vertical(id="train-side"):
                yield Static("no training yet", id="train-status", classes="info")
                yield DataTable(id="train-table", show_cursor=False)
                yield Static("", id="train-model", classes="info")
                yield Static("", id="train-store", classes="info")

    def on_mount(self) -> None:
        self.query_one("#train-datasets", SelectionList).border_title = "datasets (enter to select)"
        table = self.query_one("#train-table", DataTable)
        table.add_columns("validation", "mean", "median", "p90")
        self._shown_epochs = -1
        self.refresh_datasets()

    def on_shown(self) -> None:
        self.refresh_datasets()

    def refresh_datasets(self) -> None:
        listing = self.query_one("#train-datasets", SelectionList)
        chosen = set(listing.selected)
        listing.clear_options()
        self._labels = {}
        for entry in workflows.list_datasets(self.session):
            self._labels[str(entry.dir)] = f"{entry.object}/{entry.family}/{entry.run_id} ({entry.samples})"
            listing.add_option((UNTICKED + self._labels[str(entry.dir)], str(entry.dir)))
        for value in chosen:
            try:
                listing.select(value)
            except Exception:  # the run disappeared from disk since the last listing
                continue
        self.mark_ticked()

    def on_selection_list_selected_changed(self, event: SelectionList.SelectedChanged) -> None:
        self.mark_ticked()

    def mark_ticked(self) -> None:
        listing = self.query_one("#train-datasets", SelectionList)
        chosen = set(listing.selected)
        for index in range(listing.option_count):
            value = listing.get_option_at_index(index).value
            mark = TICKED if value in chosen else UNTICKED
            listing.replace_option_prompt_at_index(index, mark + self._labels.get(value, str(value)))

    def on_button_pressed(self, event: Button.Pressed) -> None:
        if event.button.id == "train-start":
            self.start()

    def start(self) -> None:
        dirs = list(self.query_one("#train-datasets", SelectionList).selected)
        overrides = {}
        try:
            for wid, field, what, minimum in (
                ("train-epochs", "epochs", "epochs", 1),
                ("train-size", "input_size_px", "input px", 16),
                ("train-threads", "cpu_threads", "threads", 1),
            ):
                value = forms.whole_number(self.field_value(f"#{wid}"), what, minimum=minimum,
                                           blank_means="the profile's value")  # fmt: skip
                if value is not None:
                    overrides[field] = value
            if not dirs:
                raise forms.FieldError("no dataset is ticked: tick one or more (enter on a run) first")
        except forms.FieldError as exc:
            self.refuse("#train-msg", exc)
            return
        self.show_text("#train-msg", "")
        self._shown_epochs = -1
        self.operator.start_job(
            self, "train", workflows.train_job, self.session, dirs, overrides, motion=False
        )

    def poll(self) -> None:
        job = self.session.jobs.last_of("train")
        if job is None or len(job.history) == self._shown_epochs:
            return
        history = list(job.history)
        self._shown_epochs = len(history)
        self.query_one("#train-plot", LossPlot).show_history(history)
        if history:
            h = history[-1]
            self.show_text(
                "#train-status",
                # lines of at most 62 characters: the side column is 64 wide and must not wrap
                f"epoch {h.epoch}/{h.epochs}  loss train {h.train_loss:.2e}  val {h.val_loss:.2e}\n"
                f"best val {h.best_val_loss:.2e}  lr {h.lr:.1e}  accuracy {h.val_accuracy:.2f}\n"
                f"val error {h.val_translation_error_m * 1e3:.2f} mm  {h.val_rotation_error_rad:.4f} rad",
            )

    def on_job_ended(self, message: JobEnded) -> None:
        self._shown_epochs = -1
        self.poll()
        if message.error is not None:
            self.show_text("#train-model", f"training failed: {message.error}")
            return
        r, store = message.result.result, message.result.store_table
        self.show_text("#train-store", f"model store {self.session.models_root}:\n{store}")
        table = self.query_one("#train-table", DataTable)
        table.clear()
        m = r.val_metrics
        for name, key, scale, unit in (
            ("translation", "translation_error_m", 1e3, "mm"),
            ("rotation", "rotation_error_rad", 1.0, "rad"),
        ):
            stats = m.get(key, {})
            table.add_row(
                f"{name} {unit}",
                *(f"{stats.get(k, float('nan')) * scale:.4g}" for k in ("mean", "median", "p90")),
            )
        table.add_row("accuracy", f"{m.get('accuracy', float('nan')):.3f}", "", "")
        table.add_row("samples", str(m.get("samples", "")), "", "")
        self.show_text(
            "#train-model",
            f"model stored in {r.model_dir}\n"
            f"best epoch {r.best_epoch} of {r.epochs_run} ({r.stopped_reason}), "
            f"{r.spec.name} at {r.spec.input_size_px} px on {r.device}",
        )
