"""Output calibration: the fit on hand-made predictions, where decoding applies it, and refitting a stored
model on its own validation split (``python -m app calibrate``)."""

from __future__ import annotations

import dataclasses
import json
import math
import shutil

import numpy as np
import pytest

from app.cli import main
from app.config.schema import TrainConfig
from app.dataset import load_for_training
from app.errors import ModelError
from app.learn.calibration import MIN_SAMPLES, fit_output_calibration
from app.learn.preprocess import Normalisation, translation_from_output
from app.learn.recalibrate import recalibrate
from app.learn.rotations import decode_rotation, yaw_of_quats
from app.learn.store import META_FILE, load_model, read_metadata
from app.learn.synthetic import write_synthetic_dataset
from app.learn.train import train_model


def yaw_quats(yaw: np.ndarray) -> np.ndarray:
    zeros = np.zeros_like(yaw)
    return np.stack([np.cos(yaw / 2), zeros, zeros, np.sin(yaw / 2)], axis=1)


def test_the_fit_recovers_a_known_shrinkage_and_leaves_flat_axes_alone():
    rng = np.random.default_rng(0)
    t_true = np.stack(
        [rng.uniform(-0.02, 0.02, 200), rng.uniform(-0.02, 0.02, 200), rng.uniform(0.04, 0.13, 200)], axis=1
    )  # a cone set: x, y around P0, heights 40-130 mm above it
    yaw_true = rng.uniform(-0.5, 0.5, 200)
    # x, y, yaw shrunk towards P0 (zero); z towards the middle of its range
    t_pred = np.stack([t_true[:, 0] / 1.1, t_true[:, 1] / 0.95, (t_true[:, 2] - 0.002) / 1.05], axis=1)
    cal = fit_output_calibration(t_pred, yaw_quats(yaw_true / 1.05), t_true, yaw_quats(yaw_true), "yaw")
    np.testing.assert_allclose(cal.t_gain, (1.1, 0.95, 1.05), atol=1e-9)
    np.testing.assert_allclose(cal.t_offset_m, (0.0, 0.0, 0.002), atol=1e-9)  # x, y through P0
    assert cal.yaw_gain == pytest.approx(1.05, abs=1e-9) and cal.skipped == {}
    # a planar set's constant height is left alone, as is the rotation of a head without a yaw angle;
    # a gain far from 1 is a broken model, not a biased one: left alone too
    planar_true = t_true * np.array([1.0, 1.0, 0.0])
    other = fit_output_calibration(
        planar_true / 2.0, yaw_quats(yaw_true), planar_true, yaw_quats(yaw_true), "quat"
    )
    assert other.t_gain == (1.0, 1.0, 1.0) and other.t_offset_m == (0.0, 0.0, 0.0)
    assert (
        "outside" in other.skipped["x"] and "0.00 mm" in other.skipped["z"] and "quat" in other.skipped["yaw"]
    )
    shifted = t_pred + np.array([0.0, 0.0, 0.08])  # heights read 80 mm off: a broken model
    far = fit_output_calibration(shifted, yaw_quats(yaw_true), t_true, yaw_quats(yaw_true), "yaw")
    assert far.t_offset_m[2] == 0.0 and "beyond" in far.skipped["z"]  # the store would refuse it
    few = fit_output_calibration(
        t_pred[:10], yaw_quats(yaw_true[:10]), t_true[:10], yaw_quats(yaw_true[:10]), "yaw"
    )
    assert few.t_gain == (1.0, 1.0, 1.0) and few.yaw_gain == 1.0 and f"< {MIN_SAMPLES}" in few.skipped["yaw"]


def test_the_yaw_fit_of_a_symmetric_head_takes_the_labels_nearest_turn():
    """A cube's head (yaw/4) that says +44 deg where the label is -46 deg is right: the fit must not read
    that as a 90 deg miss and shrink the gain."""
    rng = np.random.default_rng(1)
    yaw_true = rng.uniform(-np.pi / 4, np.pi / 4, 200)
    yaw_pred = yaw_true / 1.05
    yaw_pred[:10] = np.where(yaw_true[:10] < 0, yaw_pred[:10] + np.pi / 2, yaw_pred[:10] - np.pi / 2)
    t = np.zeros((200, 3))
    cal = fit_output_calibration(t, yaw_quats(yaw_pred), t, yaw_quats(yaw_true), "yaw/4")
    assert cal.yaw_gain == pytest.approx(1.05, abs=0.02)
    plain = fit_output_calibration(t, yaw_quats(yaw_pred), t, yaw_quats(yaw_true), "yaw")
    assert abs(plain.yaw_gain - 1.05) > 0.05 or "yaw" in plain.skipped


def test_decoding_applies_the_calibration_and_old_models_decode_as_before():
    old = {
        "input_size_px": 32, "storage_size_px": [160, 120], "image_mean": [0.5] * 3, "image_std": [0.2] * 3,
        "t_mean_m": [0.0, 0.0, 0.01], "t_scale_m": 0.01,
    }  # fmt: skip
    norm = Normalisation.from_dict(old)  # a model saved before the calibration existed
    assert (norm.t_gain, norm.t_offset_m, norm.yaw_gain) == ((1.0, 1.0, 1.0), (0.0, 0.0, 0.0), 1.0)
    cal = dataclasses.replace(norm, t_gain=(1.1, 1.0, 0.9), t_offset_m=(0.001, 0.0, 0.0), yaw_gain=1.5)
    assert Normalisation.from_dict(cal.to_dict()) == cal
    np.testing.assert_allclose(
        translation_from_output(np.array([[1.0, 2.0, 3.0]]), norm), [[0.01, 0.02, 0.04]]
    )
    np.testing.assert_allclose(
        translation_from_output(np.array([[1.0, 2.0, 3.0]]), cal), [[0.01 * 1.1 + 0.001, 0.02, 0.04 * 0.9]]
    )
    head = np.array([[math.sin(0.2), math.cos(0.2)]])
    assert yaw_of_quats(decode_rotation(head, "yaw", yaw_gain=1.5))[0] == pytest.approx(0.3)


@pytest.fixture(scope="module")
def trained_pair(tmp_path_factory):
    """The same run (same seed) twice: calibrated by training, and not (as models made before it)."""
    root = tmp_path_factory.mktemp("calib")
    folder = write_synthetic_dataset(root / "ds", segments=32, frames_per_segment=8, seed=7)
    data = load_for_training([folder])
    cfg = TrainConfig(
        epochs=3, batch_size=16, lr=1e-3, input_size_px=32, seed=1, val_fraction=0.25, cpu_threads=1,
        arch="paper+yaw", weights_dtype="float32",
    )  # fmt: skip
    by_training = train_model(data, cfg, root / "models" / "cube" / "calibrated").model_dir
    before = train_model(data, dataclasses.replace(cfg, calibrate_outputs=False), root / "m" / "cube" / "raw")
    return folder, by_training, before.model_dir


def test_recalibrate_fits_what_training_fits_and_keeps_the_weights(trained_pair, tmp_path):
    _, by_training, raw = trained_pair
    meta_raw = read_metadata(raw)
    assert "calibration" not in meta_raw and meta_raw["normalisation"].get("t_gain", [1.0] * 3) == [1.0] * 3
    model = tmp_path / "cube" / "raw"
    shutil.copytree(raw, model)
    meta = json.loads((model / META_FILE).read_text())
    meta["evaluations"] = [{"note": "made before the calibration"}]
    meta["normalisation"]["yaw_gain"] = 40.0  # a broken calibration: loading refuses it, calibrate mends it
    (model / META_FILE).write_text(json.dumps(meta))
    with pytest.raises(ModelError, match="not one a fit makes"):
        load_model(model)
    code = main(["calibrate", "--model", str(model), "--json"])
    assert code == 0
    refit, trained = load_model(model), load_model(by_training)  # the sha256 of the weights still matches
    np.testing.assert_allclose(refit.norm.t_gain, trained.norm.t_gain, rtol=1e-5)
    np.testing.assert_allclose(refit.norm.t_offset_m, trained.norm.t_offset_m, atol=1e-8)
    assert refit.norm.yaw_gain == pytest.approx(trained.norm.yaw_gain, rel=1e-5)
    skipped = [m.metadata["calibration"]["fit"]["skipped"] for m in (refit, trained)]
    assert skipped[0].keys() == skipped[1].keys()  # the same axes left alone, for the same reasons
    assert refit.metadata["evaluations_uncalibrated"] == [{"note": "made before the calibration"}]
    assert "evaluations" not in refit.metadata
    for meta in (refit.metadata, trained.metadata):
        before, after = meta["calibration"]["validation_before"], meta["eval"]["validation"]
        assert after["translation_error_m"]["mean"] <= before["translation_error_m"]["mean"]


def test_recalibrate_refuses_a_model_whose_datasets_are_gone(trained_pair, tmp_path):
    _, _, raw = trained_pair
    model = tmp_path / "m"
    shutil.copytree(raw, model)
    meta = json.loads((model / META_FILE).read_text())
    meta["datasets"]["paths"] = [str(tmp_path / "deleted")]
    (model / META_FILE).write_text(json.dumps(meta))
    with pytest.raises(ModelError, match=r"deleted is missing.*restore the datasets or retrain"):
        recalibrate(model)
    assert main(["calibrate"]) == 2  # neither --model nor --object/--family: a clear usage error
