"""Train pane: pick datasets, start and stop, live train/val loss curves, the evaluation table when
done and where the model was stored."""

from __future__ import annotations

import os

from textual.app import ComposeResult
from textual.containers import Horizontal, Vertical
from textual.widgets import Button, DataTable, Input, Label, SelectionList, Static

from app.ui import workflows
from app.ui.messages import JobEnded
from app.ui.screens.base import Pane, int_or
from app.ui.widgets.plots import LossPlot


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
                        yield Input(value, id=wid, type="integer", placeholder="profile")
                yield Button("Train (n)", id="train-start", variant="primary")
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
        for entry in workflows.list_datasets(self.session):
            listing.add_option(
                (f"{entry.object}/{entry.family}/{entry.run_id} ({entry.samples})", str(entry.dir))
            )
        for value in chosen:
            try:
                listing.select(value)
            except Exception:  # the run disappeared from disk since the last listing
                continue

    def on_button_pressed(self, event: Button.Pressed) -> None:
        if event.button.id == "train-start":
            self.start()

    def start(self) -> None:
        dirs = list(self.query_one("#train-datasets", SelectionList).selected)
        overrides = {}
        for wid, field in (
            ("train-epochs", "epochs"),
            ("train-size", "input_size_px"),
            ("train-threads", "cpu_threads"),
        ):
            value = int_or(self.query_one(f"#{wid}", Input).value, -1)
            if value >= 0:
                overrides[field] = value
        self._shown_epochs = -1
        self.app.start_job(self, "train", workflows.train_job, self.session, dirs, motion=False, **overrides)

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
                f"epoch {h.epoch}/{h.epochs}  train loss {h.train_loss:.3e}  val loss {h.val_loss:.3e}\n"
                f"val: t {h.val_translation_error_m * 1e3:.2f} mm  r {h.val_rotation_error_rad:.4f} rad  "
                f"accuracy {h.val_accuracy:.2f}  lr {h.lr:.1e}  best val {h.best_val_loss:.3e}",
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
