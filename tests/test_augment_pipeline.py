"""Augmentation in the one training path (#16) and the exposure-independent input normalisation.

Each augmentation changes a batch when on and is the identity when off, draws from the generator it
is given, and runs in training only; ``input_norm = "per_image"`` makes a frame and its exposure-scaled
copy give (nearly) the same network input, the same in training, evaluation and inference, and is
saved with the model; models saved before it read back as "dataset".
"""

from __future__ import annotations

import dataclasses
import json
import math
from pathlib import Path

import cv2
import numpy as np
import pytest
import torch
import torch.nn.functional as F

from app.config import load_profile
from app.config.schema import TrainConfig
from app.dataset import load_for_training
from app.errors import ConfigError, ModelError
from app.learn.augment import Augmentation, _jpeg, augment_batch
from app.learn.evaluate import evaluate_model
from app.learn.inference import PoseCorrector, predict_stored
from app.learn.model import build_model, parse_arch
from app.learn.preprocess import (
    Normalisation,
    compute_normalisation,
    frame_to_input,
    images_to_input,
    resize_images,
)
from app.learn.store import META_FILE, load_model, read_metadata, save_model
from app.learn.synthetic import render, write_synthetic_dataset
from app.learn.train import train_model

torch.set_num_threads(1)

ON = {  # a clearly visible strength of each augmentation
    "colour": 0.3,
    "brightness": 0.3,
    "contrast": 0.3,
    "gamma": 0.5,
    "hue_deg": 20.0,
    "blur_sigma_px": 1.5,
    "noise_std": 0.05,
    "jpeg_quality": 30,
    "erase_p": 1.0,
    "shift_px": 2,
}
FINGERS = (0.0, 0.7, 0.25, 1.0, 0.75, 0.7, 1.0, 1.0)
TINY = TrainConfig(
    epochs=2, batch_size=16, lr=1e-3, input_size_px=32, seed=3, val_fraction=0.25, cpu_threads=1,
    arch="paper", calibrate_outputs=False, weights_dtype="float32",
)  # fmt: skip


def stored_images(n: int, noise_seed: int | None = None) -> np.ndarray:
    """(n, 120, 160, 3) uint8 storage images of the synthetic square: peak 235, so x 0.6 never clips."""
    return np.stack(
        [render(np.array([0.01 * i - 0.02, 0.005, 0.0]), 0.1 * i, noise_seed=noise_seed) for i in range(n)]
    )


@pytest.fixture(scope="module")
def batch() -> torch.Tensor:
    return resize_images(stored_images(6, noise_seed=1), 32)


def test_the_augmentation_knows_every_augment_key_of_train():
    keys = {f.name for f in dataclasses.fields(TrainConfig) if f.name.startswith("augment_")}
    assert keys == {f"augment_{f.name}" for f in dataclasses.fields(Augmentation)}
    assert set(ON) == {f.name for f in dataclasses.fields(Augmentation)}
    cfg = dataclasses.replace(TrainConfig(), **{f"augment_{k}": v for k, v in ON.items()})
    assert Augmentation.from_config(cfg) == Augmentation(**ON)
    assert not Augmentation.from_config(TrainConfig()).active  # all off by default


@pytest.mark.parametrize("name", sorted(ON))
def test_each_augmentation_changes_the_batch_when_on_and_is_the_identity_when_off(batch, name):
    assert Augmentation(**{name: 0})(batch, torch.Generator().manual_seed(0)) is batch
    out = Augmentation(**{name: ON[name]})(batch, torch.Generator().manual_seed(0))
    assert out.shape == batch.shape and out.dtype == batch.dtype
    assert float(out.min()) >= 0.0 and float(out.max()) <= 1.0
    # per image: a draw may land near the identity (a blur sigma under 0.4 px, a contrast near 1)
    changed = (out - batch).abs().flatten(1).amax(dim=1)
    assert int((changed > 1e-3).sum()) >= len(batch) // 2, f"{name}: images unchanged: {changed.tolist()}"


def test_the_same_seed_gives_the_same_augmentation_and_another_seed_another(batch):
    everything = Augmentation(**ON)
    a = everything(batch, torch.Generator().manual_seed(7))
    b = everything(batch, torch.Generator().manual_seed(7))
    c = everything(batch, torch.Generator().manual_seed(8))
    torch.testing.assert_close(a, b, rtol=0, atol=0)
    assert not torch.equal(a, c)
    assert float(batch.min()) >= 0.0 and not torch.equal(a, batch)  # the input is not touched


def test_the_older_augmentations_draw_as_before(batch):
    """colour + noise + shift alone reproduce the draws they made before the new ones existed."""
    gen = torch.Generator().manual_seed(5)
    x, b = batch.clone(), batch.shape[0]

    def uniform(*shape, lo, hi):
        return lo + (hi - lo) * torch.rand(*shape, generator=gen)

    mean = x.mean(dim=(1, 2, 3), keepdim=True)
    contrast, gain = uniform(b, 1, 1, 1, lo=0.8, hi=1.2), uniform(b, 3, 1, 1, lo=0.8, hi=1.2)
    x = ((x - mean) * contrast + mean) * gain + uniform(b, 1, 1, 1, lo=-0.1, hi=0.1)
    x = x + torch.randn(x.shape, generator=gen) * 0.03
    padded = F.pad(x, (1,) * 4, mode="replicate")
    offsets = torch.randint(0, 3, (b, 2), generator=gen)
    x = torch.stack([padded[i, :, dy : dy + 32, dx : dx + 32] for i, (dy, dx) in enumerate(offsets.tolist())])
    expected = x.clamp(0.0, 1.0)
    got = augment_batch(batch, torch.Generator().manual_seed(5), colour=0.2, noise_std=0.03, shift_px=1)
    torch.testing.assert_close(got, expected, rtol=0, atol=1e-6)


def test_what_each_photometric_augmentation_keeps(batch):
    x = 0.3 + 0.4 * batch  # mid-range: no clipping
    gen = torch.Generator().manual_seed(2)
    luma = torch.tensor([0.299, 0.587, 0.114]).view(1, 3, 1, 1)
    hue = Augmentation(hue_deg=30.0)(x, gen)
    torch.testing.assert_close((hue * luma).sum(1), (x * luma).sum(1), rtol=0, atol=1e-5)  # luma kept
    bright = Augmentation(brightness=0.2)(x, gen)
    ratio = (bright / x).flatten(1)
    assert float((ratio.amax(1) - ratio.amin(1)).max()) < 1e-5  # one gain per image
    contrast = Augmentation(contrast=0.2)(x, gen)
    torch.testing.assert_close(contrast.mean(dim=(1, 2, 3)), x.mean(dim=(1, 2, 3)), rtol=0, atol=1e-5)
    blur = Augmentation(blur_sigma_px=2.0)(x, gen)
    assert float(blur.diff(dim=-1).abs().mean()) < float(x.diff(dim=-1).abs().mean())  # smoother
    erased = Augmentation(erase_p=1.0)(batch, gen)
    share = ((erased != batch).any(dim=1).flatten(1).float().mean(dim=1)).tolist()
    assert all(0.01 < s <= 0.25 for s in share), share  # one rectangle of 2-20 % per image


def test_the_jpeg_proxy_is_close_to_libjpeg(batch):
    u8 = (batch * 255).round().to(torch.uint8)
    x = u8.float() / 255
    decoded = []
    for image in u8.permute(0, 2, 3, 1).numpy():
        ok, buf = cv2.imencode(".jpg", cv2.cvtColor(image, cv2.COLOR_RGB2BGR), [cv2.IMWRITE_JPEG_QUALITY, 50])
        assert ok
        decoded.append(cv2.cvtColor(cv2.imdecode(buf, cv2.IMREAD_COLOR), cv2.COLOR_BGR2RGB))
    libjpeg = torch.from_numpy(np.stack(decoded)).permute(0, 3, 1, 2).float() / 255
    proxy = Augmentation(jpeg_quality=50)(x, torch.Generator().manual_seed(0))  # quality in [50, 100]
    exact = Augmentation(jpeg_quality=100)(x, torch.Generator().manual_seed(0))
    at_50 = _jpeg(x, torch.full((len(x),), 50))
    assert float((at_50 - libjpeg).abs().mean()) * 255 < 2.0  # measured 1.1 grey levels at 32 px
    assert float((libjpeg - x).abs().mean()) * 255 > 2.0  # while the codec itself moves them more
    assert float((exact - x).abs().mean()) * 255 < 1.5  # quality 100: little more than 8-bit rounding
    assert not torch.equal(proxy, x)


# ---- the exposure-independent input ---------------------------------------------------------------


def norms(images: np.ndarray, tool_mask=()) -> dict[str, Normalisation]:
    resized = resize_images(images, 32)
    t = np.zeros((len(images), 3))
    return {k: compute_normalisation(resized, t, (160, 120), tool_mask, k) for k in ("dataset", "per_image")}


def test_per_image_normalisation_removes_the_exposure_and_dataset_does_not():
    images = stored_images(6, noise_seed=2)
    darker = np.rint(images * 0.6).astype(np.uint8)  # gain 0.6: nothing clips
    assert int(images.max()) * 0.6 < 255
    change = {}
    for name, norm in norms(images).items():
        change[name] = float((images_to_input(darker, norm) - images_to_input(images, norm)).abs().mean())
    assert change["per_image"] < 0.05, change  # only the 8-bit rounding of the darker copy is left
    assert change["dataset"] > 0.3, change
    frame = render(np.array([0.004, -0.007, 0.003]), 0.2, size=(640, 480), noise_seed=4)
    dim_frame = np.rint(frame * 0.6).astype(np.uint8)
    per_image = norms(images)["per_image"]
    d_frame = (frame_to_input(dim_frame, per_image) - frame_to_input(frame, per_image)).abs().mean()
    assert float(d_frame) < 0.05  # a camera frame goes through the same path


def test_per_image_statistics_condition_the_input_and_ignore_the_tool_mask():
    images = stored_images(6, noise_seed=3)
    norm = norms(images)["per_image"]
    x = images_to_input(images, norm)
    np.testing.assert_allclose(x.mean(dim=(0, 2, 3)).numpy(), 0.0, atol=1e-4)
    np.testing.assert_allclose(x.std(dim=(0, 2, 3)).numpy(), 1.0, atol=1e-3)
    masked = norms(images, FINGERS)["per_image"]
    lit = images.copy()
    lit[:, 84:, :40] = 255  # a finger lit differently changes neither the statistics nor the input
    torch.testing.assert_close(images_to_input(lit, masked), images_to_input(images, masked), rtol=0, atol=0)
    assert norms(lit, FINGERS)["per_image"] == masked


def test_the_normalisation_is_saved_with_the_model_and_old_models_read_as_dataset(tmp_path):
    norm = norms(stored_images(4))["per_image"]
    assert Normalisation.from_dict(norm.to_dict()) == norm and norm.to_dict()["input_norm"] == "per_image"
    torch.manual_seed(0)
    net = build_model(parse_arch("paper", 32))
    save_model(tmp_path / "m", net, norm, {"object": "cube", "family": "synthetic"})
    loaded = load_model(tmp_path / "m", input_size_px=32)
    assert loaded.norm == norm and loaded.norm.input_norm == "per_image"
    images = stored_images(3)
    with torch.inference_mode():
        t_norm, _ = loaded.net(images_to_input(images, norm))
    t_m, _ = predict_stored(loaded, images)
    np.testing.assert_allclose(
        t_m, t_norm.double().numpy() * norm.t_scale_m + np.array(norm.t_mean_m), atol=1e-7
    )
    before = {k: v for k, v in norm.to_dict().items() if k != "input_norm"}  # a model made before it
    assert Normalisation.from_dict(before).input_norm == "dataset"
    with pytest.raises(ModelError, match="'grey' is unknown"):
        Normalisation.from_dict({**norm.to_dict(), "input_norm": "grey"})


def test_the_shipped_models_read_back_with_the_normalisation_they_were_made_with():
    """planar / cone, and the cube's and cylinder's rotation families: the demo's recipe (per-image input,
    #16); the other rotation families: the earlier one, saved before input_norm existed, which reads back
    as the dataset normalisation."""
    root = Path(__file__).resolve().parents[1] / "models"
    metas = sorted(root.glob(f"*/*/{META_FILE}"))
    assert metas
    for path in metas:
        stored = json.loads(path.read_text())["normalisation"]
        norm = Normalisation.from_dict(stored)
        family, name = path.parent.name, path.parent.parent.name
        if family.endswith("-rot") and name not in ("cube", "cylinder", "bottle"):
            assert "input_norm" not in stored and norm.input_norm == "dataset", path
        else:
            assert norm.input_norm == "per_image", path
        assert {k: v for k, v in norm.to_dict().items() if k in stored} == stored  # nothing else moved


# ---- augmentation in training only -------------------------------------------------------------------


@pytest.fixture(scope="module")
def data(tmp_path_factory):
    folder = tmp_path_factory.mktemp("augment_data") / "ds"
    write_synthetic_dataset(folder, segments=8, frames_per_segment=6, seed=4, frame_size=(160, 120))
    return load_for_training([folder])


@pytest.fixture(scope="module")
def trained(data, tmp_path_factory):
    """A tiny per_image run with augmentation on; the augmenter calls it made, by their settings."""
    calls: list[tuple[Augmentation, int]] = []
    original = Augmentation.__call__

    def spy(self, images, generator):
        calls.append((self, len(images)))
        return original(self, images, generator)

    cfg = dataclasses.replace(
        TINY, input_norm="per_image", augment_brightness=0.3, augment_jpeg_quality=40, augment_erase_p=0.5
    )
    mp = pytest.MonkeyPatch()
    mp.setattr(Augmentation, "__call__", spy)
    try:
        result = train_model(data, cfg, tmp_path_factory.mktemp("augment_model") / "cube" / "synthetic")
    finally:
        mp.undo()
    return result, cfg, calls


def test_training_augments_every_batch_with_its_settings(trained):
    result, cfg, calls = trained
    train_samples = result.samples["train_samples"]
    batches = math.ceil(train_samples / cfg.batch_size)
    assert len(calls) == cfg.epochs * batches
    assert {aug for aug, _ in calls} == {Augmentation.from_config(cfg)}
    assert sum(n for _, n in calls) == cfg.epochs * train_samples  # validation never went through it
    meta = read_metadata(result.model_dir)
    assert meta["normalisation"]["input_norm"] == "per_image"
    assert meta["training"]["config"]["augment_jpeg_quality"] == 40


def test_a_seeded_run_with_every_augmentation_on_is_reproducible(data, tmp_path):
    cfg = dataclasses.replace(TINY, epochs=1, **{f"augment_{k}": v for k, v in ON.items()})
    runs = [train_model(data, cfg, tmp_path / f"run{i}") for i in range(2)]
    assert runs[0].history[0]["train_loss"] == runs[1].history[0]["train_loss"]
    assert runs[0].history[0]["val_loss"] == runs[1].history[0]["val_loss"]


def test_evaluation_and_inference_never_augment_and_see_through_the_exposure(trained, data, monkeypatch):
    result, _, _ = trained

    def refuse(self, images, generator):
        raise AssertionError("evaluation and inference must not augment")

    monkeypatch.setattr(Augmentation, "__call__", refuse)
    loaded = load_model(result.model_dir)
    assert loaded.norm.input_norm == "per_image"
    first = predict_stored(loaded, data.images[:8])
    again = predict_stored(loaded, data.images[:8])
    for a, b in zip(first, again, strict=True):
        np.testing.assert_array_equal(a, b)  # identical inputs, identical outputs: nothing random
    report = evaluate_model(loaded, data)
    assert report["samples"] == len(data.images)
    corrector = PoseCorrector(loaded, warmup=1)
    frame = data.images[3]
    p1, p2 = corrector.predict(frame), corrector.predict(frame)
    np.testing.assert_array_equal(p1.t_xyz_m, p2.t_xyz_m)
    np.testing.assert_allclose(p1.t_xyz_m, first[0][3], atol=1e-6)  # the frame path is the batch path
    dim = corrector.predict(np.rint(frame * 0.6).astype(np.uint8))
    # at 0.6x the exposure the model sees (nearly) the same input, so answers (nearly) the same
    assert float(np.abs(dim.t_xyz_m - p1.t_xyz_m).max()) < 5e-5  # measured 1e-7 m


# ---- configuration --------------------------------------------------------------------------------------

BAD = [
    ("augment_brightness", 1.5),
    ("augment_brightness", -0.1),
    ("augment_contrast", 0.95),
    ("augment_gamma", 1.5),
    ("augment_hue_deg", 200.0),
    ("augment_blur_sigma_px", 4.0),
    ("augment_jpeg_quality", 101),
    ("augment_jpeg_quality", 50.5),
    ("augment_erase_p", 1.5),
    ("augment_erase_p", "often"),
    ("input_norm", "grey"),
    ("input_norm", 1),
]


@pytest.mark.parametrize(("key", "bad"), BAD, ids=[f"{k}={v!r}" for k, v in BAD])
def test_a_bad_new_train_key_is_refused_by_name(key, bad):
    profile = load_profile("sim")
    with pytest.raises(ConfigError, match=rf"train\.{key}\b"):
        profile.with_overrides({"train": {key: bad}}, "test")


def test_the_new_train_keys_take_good_values_in_train_and_per_family():
    profile = load_profile("sim")
    good = {
        "augment_brightness": 0.4, "augment_contrast": 0.3, "augment_gamma": 0.2, "augment_hue_deg": 10.0,
        "augment_blur_sigma_px": 0.8, "augment_jpeg_quality": 60, "augment_erase_p": 0.25,
        "input_norm": "per_image",
    }  # fmt: skip
    over = profile.with_overrides({"train": good}, "test")
    assert {k: getattr(over.train, k) for k in good} == good
    family = profile.with_overrides({"family_train.cone": {"input_norm": "per_image"}}, "test")
    assert family.family_train.cone.input_norm == "per_image"
    with pytest.raises(ConfigError, match=r"family_train\.cone\.augment_gamma"):
        profile.with_overrides({"family_train.cone": {"augment_gamma": 3.0}}, "test")
