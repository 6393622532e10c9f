"""Training on a small procedurally drawn dataset: it learns, is reproducible, resumes, and inference
sees exactly what training saw."""

from __future__ import annotations

import dataclasses
import json

import numpy as np
import pytest
import torch

from app.config.schema import TrainConfig
from app.dataset import load_for_training
from app.errors import ModelError
from app.learn.averaging import WeightAverage
from app.learn.calibration import uncalibrated
from app.learn.checkpoint import CHECKPOINT_FILE
from app.learn.inference import PoseCorrector, predict_stored
from app.learn.metrics import label_spread, rotation_errors_rad
from app.learn.preprocess import outputs_to_pose
from app.learn.rotations import yaw_of_quats
from app.learn.store import CURVE_FILE, load_model, read_metadata
from app.learn.synthetic import synthetic_frame, synthetic_labels, write_synthetic_dataset
from app.learn.train import train_model
from app.learn.trainset import prepare, split_by_segment

SEGMENTS, FRAMES, DATA_SEED = 48, 8, 5
FRAME_SIZE = (320, 240)  # camera frames; the writer stores them at 160x120
FAST = TrainConfig(
    epochs=14, batch_size=16, lr=1e-3, input_size_px=32, seed=1, val_fraction=0.25, cpu_threads=1,
    early_stop_patience_epochs=100, lr_patience_epochs=4, arch="paper",  # baseline: margins measured on it
)  # fmt: skip


@pytest.fixture(scope="module")
def data(tmp_path_factory):
    folder = tmp_path_factory.mktemp("learn") / "ds"
    write_synthetic_dataset(folder, SEGMENTS, FRAMES, seed=DATA_SEED, frame_size=FRAME_SIZE)
    return load_for_training([folder])


@pytest.fixture(scope="module")
def trained(data, tmp_path_factory):
    seen = []
    result = train_model(
        data, FAST, tmp_path_factory.mktemp("model") / "cube" / "synthetic", callback=seen.append
    )
    return result, seen


def test_training_lowers_validation_loss_and_beats_the_label_spread(data, trained):
    result, seen = trained
    assert [s.epoch for s in seen] == list(range(1, FAST.epochs + 1))  # one callback per epoch
    first, best = seen[0].val_loss, result.best_val_loss
    assert best < 0.5 * first, f"val loss {first:.3e} -> best {best:.3e}"
    val_idx = prepare(data, 32, "quat", FAST.val_fraction, FAST.seed, "cpu").val_idx
    spread_m = label_spread(data.t_xyz_m[val_idx])
    t_err_m = result.val_metrics["translation_error_m"]["mean"]
    assert t_err_m < 0.6 * spread_m, (
        f"val translation error {t_err_m * 1e3:.1f} mm vs spread {spread_m * 1e3:.1f} mm"
    )
    identity_err = np.abs(yaw_of_quats(data.q_wxyz[val_idx])).mean()  # predicting "no rotation"
    assert result.val_metrics["rotation_error_rad"]["mean"] < 0.8 * identity_err


def test_the_model_folder_records_what_made_it(data, trained):
    result, _ = trained
    meta = read_metadata(result.model_dir)
    assert meta["datasets"]["content_hash"] == data.content_hash
    assert meta["datasets"]["train_samples"] + meta["datasets"]["val_samples"] == len(data)
    assert meta["training"]["config"] == json.loads(json.dumps(dataclasses.asdict(FAST)))
    assert meta["training"]["best_epoch"] == result.best_epoch
    assert meta["eval"]["validation"]["samples"] == meta["datasets"]["val_samples"]
    assert (meta["object"], meta["family"]) == ("cube", "synthetic")
    assert (result.model_dir / CURVE_FILE).read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert not (result.model_dir / CHECKPOINT_FILE).exists()  # a completed run leaves no checkpoint


def test_inference_on_camera_frames_equals_the_training_pipeline(data, trained):
    result, _ = trained
    loaded = load_model(result.model_dir, input_size_px=32)
    # the training pipeline: the validation tensors prepare() cached, through the trained network
    prep = prepare(data, 32, "quat", FAST.val_fraction, FAST.seed, "cpu")
    assert prep.norm == uncalibrated(loaded.norm)  # the statistics; the output calibration came after
    assert loaded.norm.t_gain != (1.0, 1.0, 1.0)  # it was fitted, and decoding below applies it
    idx = prep.val_idx[:12]
    with torch.inference_mode():
        t_norm, rot = loaded.net(prep.val_images[:12])
    t_train, q_train = outputs_to_pose(t_norm, rot, "quat", loaded.norm)
    # inference: raw 320x240 frames, one at a time
    labels = synthetic_labels(SEGMENTS, FRAMES, DATA_SEED)
    corrector = PoseCorrector(loaded)
    predictions = [corrector.predict(synthetic_frame(labels, int(i), DATA_SEED, FRAME_SIZE)) for i in idx]
    t_infer = np.stack([p.t_xyz_m for p in predictions])
    q_infer = np.stack([p.q_wxyz for p in predictions])
    np.testing.assert_allclose(t_infer, t_train, atol=1e-6)  # float32 batch-vs-single rounding only
    assert rotation_errors_rad(q_infer, q_train).max() < 1e-5
    t_batch, _ = predict_stored(loaded, data.images[idx])
    np.testing.assert_allclose(t_batch, t_train, atol=1e-6)
    assert all(p.latency_s > 0 for p in predictions)
    assert np.allclose(np.linalg.norm(q_infer, axis=1), 1.0) and (q_infer[:, 0] >= 0).all()


def test_same_seed_reproduces_the_validation_loss(data, tmp_path):
    cfg = dataclasses.replace(FAST, epochs=2)
    runs = [train_model(data, cfg, tmp_path / f"run{i}") for i in range(2)]
    losses = [[h["val_loss"] for h in r.history] for r in runs]
    assert losses[0] == losses[1]
    other = train_model(data, dataclasses.replace(cfg, seed=2), tmp_path / "other")
    assert [h["val_loss"] for h in other.history] != losses[0]


@pytest.mark.parametrize("ema_decay", [0.0, 0.9], ids=["plain", "weight-average"])
def test_resume_continues_the_same_run(data, tmp_path, ema_decay):
    cfg = dataclasses.replace(
        FAST, epochs=3, augment_colour=0.2, augment_noise_std=0.02, augment_shift_px=1, ema_decay=ema_decay
    )
    straight = train_model(data, cfg, tmp_path / "straight")
    epochs_done = []

    def stop_after_two() -> bool:
        return len(epochs_done) >= 2

    folder = tmp_path / "interrupted"
    cut = train_model(data, cfg, folder, callback=epochs_done.append, stop_requested=stop_after_two)
    assert (cut.stopped_reason, cut.epochs_run) == ("cancelled", 2)
    assert (folder / CHECKPOINT_FILE).exists()
    with pytest.raises(ModelError, match="--resume"):
        train_model(data, cfg, folder)
    with pytest.raises(ModelError, match=r"lr=0\.001.*now lr=0\.002"):
        train_model(data, dataclasses.replace(cfg, lr=2e-3), folder, resume=True)
    resumed = train_model(data, cfg, folder, resume=True)
    assert resumed.epochs_run == 3 and resumed.stopped_reason == "max_epochs"
    assert [h["val_loss"] for h in resumed.history] == [h["val_loss"] for h in straight.history]


def test_the_weight_average_is_what_is_scored_and_saved(data, tmp_path):
    cfg = dataclasses.replace(FAST, epochs=2)
    plain = train_model(data, cfg, tmp_path / "plain")
    averaged = train_model(data, dataclasses.replace(cfg, ema_decay=0.9), tmp_path / "averaged")
    # the same training steps (same seed), scored through another set of weights
    assert [h["train_loss"] for h in averaged.history] == [h["train_loss"] for h in plain.history]
    assert [h["val_loss"] for h in averaged.history] != [h["val_loss"] for h in plain.history]
    stored = load_model(tmp_path / "averaged")
    _, val_idx = split_by_segment(data.segment, cfg.val_fraction, cfg.seed)
    t, _ = predict_stored(stored, data.images[val_idx])
    recorded = averaged.val_metrics["translation_error_m"]["mean"]
    assert np.linalg.norm(t - data.t_xyz_m[val_idx], axis=1).mean() == pytest.approx(recorded, rel=1e-4)


def test_weight_average_by_hand():
    net = torch.nn.Linear(1, 1, bias=False)
    with torch.no_grad():
        net.weight.fill_(1.0)
    average = WeightAverage(net, decay=0.9)
    assert average.decay_at(0) == pytest.approx(0.1) and average.decay_at(10_000) == 0.9  # warm-up
    with torch.no_grad():
        net.weight.fill_(3.0)
    average.update(step=10_000)  # 0.9 * 1 + 0.1 * 3
    assert float(average.net.weight.detach()) == pytest.approx(1.2)
    assert float(net.weight.detach()) == 3.0  # the training net is untouched
    with pytest.raises(ValueError, match="decay"):
        WeightAverage(net, decay=1.0)
