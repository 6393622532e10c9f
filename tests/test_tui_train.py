"""TUI training: pick two small datasets, train 2 epochs, see the loss values and the curve data appear,
the evaluation table when done, and find the model in the store where the pane says it is."""

from __future__ import annotations

import asyncio
import json

import pytest
from helpers_tui import make_session, running_app, wait_job, widget_text, wrapped_lines
from textual.widgets import DataTable, Input, SelectionList

from app.learn.synthetic import write_synthetic_dataset

pytestmark = pytest.mark.timeout(240)


def test_train_two_epochs_and_store_the_model(sim_profile, tmp_path):
    runs = tmp_path / "data" / "datasets" / "cube" / "synthetic"
    for seed in (1, 2):
        write_synthetic_dataset(runs / f"run{seed}", segments=6, frames_per_segment=8, seed=seed)
    asyncio.run(_train(sim_profile, tmp_path))


async def _train(sim_profile, tmp_path):
    session = make_session(sim_profile, tmp_path)
    async with running_app(session) as (app, pilot):
        await pilot.press("4")
        listing = app.query_one("#train-datasets", SelectionList)
        app.query_one("#pane-train").refresh_datasets()
        await pilot.pause(0.2)
        assert listing.option_count == 2
        prompts = [str(listing.get_option_at_index(i).prompt) for i in range(2)]
        assert all(p.startswith("[ ] ") for p in prompts), prompts
        listing.select(listing.get_option_at_index(0).value)
        await pilot.pause(0.1)
        prompts = [str(listing.get_option_at_index(i).prompt) for i in range(2)]
        # ticked and unticked differ in their text, not only in colour
        assert prompts[0].startswith("[x] ") and prompts[1].startswith("[ ] "), prompts
        listing.select_all()
        app.query_one("#train-epochs", Input).value = "2"
        app.query_one("#train-threads", Input).value = "1"
        app.query_one("#train-size", Input).value = "32"  # the smallest network input: a fast test
        await pilot.pause(0.2)
        await pilot.press("n")
        job = await wait_job(pilot, session, "train", 180)
        assert job.status == "done", job.error
        assert len(job.history) == 2  # one entry per epoch: what the curve is drawn from
        await pilot.pause(0.5)
        status = widget_text(app, "#train-status")
        last = job.history[-1]
        assert "epoch 2/2" in status
        assert [line for line in wrapped_lines(app) if line.startswith("train-status")] == []  # no wrap
        assert f"loss train {last.train_loss:.2e}" in status and f"val {last.val_loss:.2e}" in status
        table = app.query_one("#train-table", DataTable)
        assert table.row_count >= 3
        assert str(table.get_row_at(0)[0]).startswith("translation")
        model_dir = tmp_path / "models" / "cube" / "synthetic"
        assert f"model stored in {model_dir}" in widget_text(app, "#train-model")
        meta = json.loads((model_dir / "model.json").read_text())
        assert meta["training"]["epochs_run"] == 2
        assert (model_dir / "model.safetensors").is_file()
        assert sorted(meta["datasets"]["paths"]) == sorted(listing.selected)
