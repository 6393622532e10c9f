"""Preprocessing, the segment split, augmentation and architecture parsing."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from app.dataset.imageproc import to_storage
from app.errors import ConfigError, DatasetError, ModelError
from app.learn.augment import augment_batch
from app.learn.model import ArchSpec, build_model, count_parameters, parse_arch
from app.learn.preprocess import (
    Normalisation,
    compute_normalisation,
    frame_to_input,
    images_to_input,
    mask_pixels,
    resize_images,
    translation_from_output,
    translation_to_target,
)
from app.learn.synthetic import render
from app.learn.trainset import split_by_segment


def stored_images(n: int) -> np.ndarray:
    return np.stack([render(np.array([0.01 * i - 0.02, 0.0, 0.0]), 0.1 * i) for i in range(n)])


def test_normalisation_uses_training_statistics_and_round_trips_labels():
    images = stored_images(6)
    t = np.array([[0.01, 0.0, 0.0], [-0.01, 0.02, 0.0], [0.0, -0.02, 0.01]] * 2)
    norm = compute_normalisation(resize_images(images, 64), t, (160, 120))
    x = images_to_input(images, norm)
    assert x.shape == (6, 3, 64, 64) and x.dtype == torch.float32
    np.testing.assert_allclose(x.mean(dim=(0, 2, 3)).numpy(), 0.0, atol=1e-4)
    np.testing.assert_allclose(x.std(dim=(0, 2, 3)).numpy(), 1.0, atol=1e-3)
    np.testing.assert_allclose(translation_from_output(translation_to_target(t, norm), norm), t, atol=1e-15)
    assert norm.t_scale_m == pytest.approx(np.sqrt(((t - t.mean(0)) ** 2).sum(1).mean() / 3))


def test_frame_to_input_is_to_storage_then_the_training_path():
    frame = render(np.array([0.004, -0.007, 0.003]), 0.2, size=(640, 480), noise_seed=4)
    norm = compute_normalisation(resize_images(stored_images(3), 64), np.zeros((3, 3)), (160, 120))
    expected = images_to_input(to_storage(frame, (160, 120))[None], norm)
    torch.testing.assert_close(frame_to_input(frame, norm), expected, rtol=0, atol=0)
    with pytest.raises(ModelError, match="trained on 160x120 storage images"):
        images_to_input(frame[None], norm)


FINGERS = (0.0, 0.7, 0.25, 1.0, 0.75, 0.7, 1.0, 1.0)  # the twin's finger rectangles


def test_the_tool_mask_blanks_the_fingers_so_their_pixels_cannot_change_the_input():
    images = stored_images(4)
    norm = compute_normalisation(resize_images(images, 64), np.zeros((4, 3)), (160, 120), FINGERS)
    assert Normalisation.from_dict(norm.to_dict()) == norm  # the mask is saved with the model
    mask = mask_pixels(FINGERS, 64)
    assert (
        mask.sum() == 2 * 16 * 20 and mask[63, 0] and mask[63, 63] and not mask[63, 32] and not mask[43, 0]
    )  # rows 44-63 (0.7 x 64 = 44.8, widened)
    x = images_to_input(images, norm)
    assert torch.all(x[:, :, mask] == 0.0) and torch.any(x[:, :, ~mask] != 0.0)
    lit = images.copy()
    lit[:, 84:, :40] = 255  # the left finger lit differently (the tool turned under a fixed light)
    torch.testing.assert_close(images_to_input(lit, norm), x, rtol=0, atol=0)
    seen = resize_images(images, 64)[:, :, ~mask]  # the statistics ignore the masked pixels
    np.testing.assert_allclose(norm.image_mean, seen.mean(dim=(0, 2)).numpy(), rtol=1e-5)
    without = compute_normalisation(resize_images(images, 64), np.zeros((4, 3)), (160, 120))
    assert (
        without.tool_mask == ()
        and Normalisation.from_dict({k: v for k, v in without.to_dict().items() if k != "tool_mask"})
        == without
    )  # a model saved before the mask existed loads with none
    with pytest.raises(ModelError, match="covers the whole image"):
        compute_normalisation(resize_images(images, 64), np.zeros((4, 3)), (160, 120), (0, 0, 1, 1))


def test_split_keeps_segments_whole():
    segment = np.repeat(np.arange(10), 7)
    train, val = split_by_segment(segment, 0.2, seed=3)
    assert set(segment[train]).isdisjoint(segment[val])
    assert len(train) + len(val) == len(segment) and len(val) >= 0.2 * len(segment)
    assert np.array_equal(val, split_by_segment(segment, 0.2, seed=3)[1])
    with pytest.raises(DatasetError, match="at least 2"):
        split_by_segment(np.zeros(5, dtype=int), 0.2, seed=0)


def test_augmentation_is_seeded_bounded_and_off_by_default():
    x = torch.rand(4, 3, 32, 32)
    assert augment_batch(x, torch.Generator().manual_seed(0)) is x
    a = augment_batch(x, torch.Generator().manual_seed(1), colour=0.3, noise_std=0.05, shift_px=2)
    b = augment_batch(x, torch.Generator().manual_seed(1), colour=0.3, noise_std=0.05, shift_px=2)
    torch.testing.assert_close(a, b, rtol=0, atol=0)
    assert a.shape == x.shape and float(a.min()) >= 0.0 and float(a.max()) <= 1.0
    assert not torch.equal(a, x)


def test_arch_strings():
    spec = parse_arch("paper+rot6d+coordconv", 128)
    assert (spec.name, spec.rotation, spec.coordconv, spec.batch_norm) == (
        "paper+coordconv+rot6d",
        "rot6d",
        True,
        False,
    )
    t, rot = build_model(spec).eval()(torch.zeros(2, 3, 128, 128))
    assert t.shape == (2, 3) and rot.shape == (2, 6)
    assert count_parameters(build_model(parse_arch("paper", 64))) == 2_651_207
    with pytest.raises(ConfigError, match="unknown option 'wings'"):
        parse_arch("paper+wings")
    with pytest.raises(ConfigError, match="not both"):
        parse_arch("paper+rot6d+yaw")
    with pytest.raises(ConfigError, match="multiple of 16"):
        parse_arch("paper", 100)
    # the object's yaw symmetry: the yaw head learns modulo it, the other heads ignore it
    cube = parse_arch("paper+bn+yaw", 32, yaw_symmetry_deg=90.0)
    assert cube.rotation == "yaw/4" and build_model(cube).eval()(torch.zeros(1, 3, 32, 32))[1].shape == (1, 2)
    assert ArchSpec.from_dict(cube.to_dict()) == cube
    assert parse_arch("paper+rot6d", 32, yaw_symmetry_deg=90.0).rotation == "rot6d"
    with pytest.raises(ConfigError, match=r"yaw_symmetry_deg.*does not divide 360"):
        parse_arch("paper+yaw", 32, yaw_symmetry_deg=70.0)


def test_fc_widths_set_the_hidden_layers_and_round_trip_through_the_metadata():
    spec = parse_arch("paper+yaw", 48, fc_widths=(256, 128, 64))
    widths = [m.out_features for m in build_model(spec).head if isinstance(m, torch.nn.Linear)]
    assert widths == [256, 128, 64, 5]  # the paper's four fully connected layers
    assert ArchSpec.from_dict(spec.to_dict()) == spec
    # 48 px with the default widths: the first layer alone sees 3 x 3 x 256 features
    assert count_parameters(build_model(parse_arch("paper", 48))) > 1.5 * count_parameters(build_model(spec))
