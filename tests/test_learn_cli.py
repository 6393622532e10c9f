"""``python -m app train`` / ``eval``: JSON last line on stdout, the model store layout, clear errors."""

from __future__ import annotations

import json

import pytest

from app.cli import main
from app.learn.store import META_FILE, WEIGHTS_FILE
from app.learn.synthetic import write_synthetic_dataset


@pytest.fixture(scope="module")
def dataset_dirs(tmp_path_factory):
    root = tmp_path_factory.mktemp("cli")
    train = write_synthetic_dataset(root / "train", segments=8, frames_per_segment=6, seed=11)
    held_out = write_synthetic_dataset(root / "held_out", segments=3, frames_per_segment=6, seed=12)
    return train, held_out


def run_json(capsys, argv):
    code = main(argv)
    out = capsys.readouterr().out.strip().splitlines()
    return code, json.loads(out[-1])


def test_train_then_eval_then_table(tmp_path, capsys, dataset_dirs):
    train_dir, held_out = dataset_dirs
    models = tmp_path / "models"
    code, result = run_json(capsys, [
        "train", "--dataset", str(train_dir), "--epochs", "2", "--input-size", "32", "--batch-size", "16",
        "--threads", "1", "--seed", "3", "--rotation-loss-weight", "0.03", "--models-root", str(models),
        "--json",
    ])  # fmt: skip
    model_dir = models / "cube" / "synthetic"  # object and family come from the dataset's meta
    assert code == 0 and result["ok"] and result["model_dir"] == str(model_dir)
    assert (
        result["epochs_run"] == 2 and result["input_size_px"] == 32 and result["arch"] == "paper+rot6d"
    )  # the default
    assert (model_dir / WEIGHTS_FILE).is_file() and (model_dir / META_FILE).is_file()
    trained = json.loads((model_dir / META_FILE).read_text())
    assert trained["training"]["config"]["rotation_loss_weight"] == 0.03
    assert trained["weights_dtype"] == "float16"  # the [train] default

    code, report = run_json(
        capsys, ["eval", "--model", str(model_dir), "--dataset", str(held_out), "--record", "--json"]
    )
    assert code == 0 and report["samples"] == 18 and not report["includes_training_data"]
    assert 0.0 <= report["accuracy"] <= 1.0 and report["translation_error_m"]["p90"] > 0
    meta = json.loads((model_dir / META_FILE).read_text())
    assert meta["evaluations"][-1]["content_hash"] == report["content_hash"]

    code, table = run_json(capsys, ["eval", "--table", "--models-root", str(models), "--json"])
    cell = table["cells"]["cube"]["synthetic"]
    assert (table["objects"], table["families"]) == (["cube"], ["synthetic"])
    assert cell["source"] == "evaluation"
    assert cell["translation_error_m"] == pytest.approx(report["translation_error_m"]["mean"])

    assert main(["eval", "--table", "--models-root", str(models)]) == 0
    text = capsys.readouterr().out
    assert "synthetic (m / rad)" in text and text.splitlines()[2].startswith("cube")


def test_train_takes_the_family_train_table_of_the_family_it_trains(tmp_path, capsys, dataset_dirs):
    profile = tmp_path / "p.toml"
    profile.write_text('extends = "sim"\n[family_train.planar]\ninput_size_px = 32\nema_decay = 0.5\n')
    out = tmp_path / "models"
    code, result = run_json(capsys, [
        "train", "--dataset", str(dataset_dirs[0]), "--epochs", "1", "--batch-size", "16", "--threads", "1",
        "--object", "cube", "--family", "planar", "--models-root", str(out), "--profile", str(profile),
        "--json",
    ])  # fmt: skip
    assert code == 0 and result["input_size_px"] == 32  # [train]'s is 64
    config = json.loads((out / "cube" / "planar" / META_FILE).read_text())["training"]["config"]
    assert config["ema_decay"] == 0.5


def test_errors_are_clear_json(tmp_path, capsys, dataset_dirs):
    train_dir, _ = dataset_dirs
    code, result = run_json(
        capsys, ["eval", "--model", str(tmp_path / "nope"), "--dataset", str(train_dir), "--json"]
    )
    assert code == 2 and result["error_type"] == "ModelError"
    assert "model.json is missing" in result["error"] and "python -m app train" in result["error"]
    code, result = run_json(capsys, ["train", "--dataset", str(train_dir), "--arch", "paper+wings", "--json"])
    assert code == 2 and result["error_type"] == "ConfigError" and "coordconv" in result["error"]
    code, result = run_json(capsys, ["eval", "--table", "--models-root", str(tmp_path / "empty"), "--json"])
    assert code == 2 and "no models under" in result["error"]
