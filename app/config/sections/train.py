"""[train], [family_train.<family>]: the pose-correction network's training run and its per-family
changes.

``TrainOverrides`` is made here from ``TrainConfig`` (``_overrides_of``) and its ``__module__`` is this
module, where pickle finds it by name (a profile pickles whole for the twin's servo process).
"""

from __future__ import annotations

import dataclasses
import typing
from dataclasses import dataclass, field

from app.config.fields import choice, num, rects, section, text, vec


@dataclass(frozen=True)
class TrainConfig:
    """[train]: the pose-correction network's training run (app/learn)."""

    epochs: int = num(200, 1, 100000, "upper bound; early stopping usually ends the run first")
    batch_size: int = num(64, 1, 4096)
    lr: float = num(1e-4, 1e-7, 1.0, "Adam learning rate")
    lr_decay_factor: float = num(0.5, 0.01, 1.0, "lr multiplier on a validation plateau")
    lr_patience_epochs: int = num(5, 1, 10000, "epochs without improvement before the lr is cut")
    early_stop_patience_epochs: int = num(15, 1, 100000, "epochs without improvement before stopping")
    min_delta: float = num(0.001, 0.0, 0.5, "relative val-loss improvement that counts (0.001 = 0.1 %)")
    input_size_px: int = num(64, 16, 512, "network input side, a multiple of 16 (64 or 128)")
    arch: str = text("paper+rot6d", "'paper' (the baseline) or 'paper+opt+...': coordconv, bn, rot6d, yaw")
    dropout: float = num(0.1, 0.0, 0.9, "dropout after each hidden fully connected layer")
    fc_widths: tuple[int, ...] = vec(
        (512, 256, 128), 8, 4096, "the three hidden fully connected layers' widths (the paper's 4 FC layers)"
    )
    yaw_symmetry_deg: float = num(
        0.0,
        0.0,
        180.0,
        "the object looks (in the wrist image) and grasps alike every so many degrees of yaw (90: a "
        "plain square part; both must repeat); the yaw head (arch +yaw) then learns the yaw "
        "modulo it, the nearest equivalent turn, so the ends of a +-45 deg range are not averaged; the "
        "other heads ignore it; 0 = none",
    )
    rotation_loss_weight: float = num(0.01, 0.0, 100.0, "loss = MSE(t, m) + weight * MSE(rotation)")
    ema_decay: float = num(
        0.0,
        0.0,
        0.9999,
        "score and save a moving average of the weights with this decay per step (0.999 = about the"
        " last 1,000 steps); 0 = off, the paper's recipe",
    )
    calibrate_outputs: bool = field(
        default=True,
        metadata={
            "doc": "after training, fit a gain per translation axis (with an offset on the height) and on "
            "the yaw on the validation split, applied on output (app/learn/calibration.py); false = the "
            "paper's raw outputs"
        },
    )
    augment_colour: float = num(0.0, 0.0, 0.5, "colour jitter strength (brightness/contrast/gain), 0 = off")
    augment_noise_std: float = num(0.0, 0.0, 0.2, "Gaussian pixel noise, 0-1 scale, 0 = off")
    augment_shift_px: int = num(0, 0, 16, "random image shift up to this many input pixels, 0 = off")
    # more augmentations (app/learn/augment.py), each drawn per image and off at 0
    augment_brightness: float = num(0.0, 0.0, 0.9, "exposure-like gain in [1 - this, 1 + this], 0 = off")
    augment_contrast: float = num(0.0, 0.0, 0.9, "contrast about the mean, x [1 - this, 1 + this], 0 = off")
    augment_gamma: float = num(0.0, 0.0, 1.0, "gamma x^g, g log-uniform in [1/(1 + this), 1 + this], 0 = off")
    augment_hue_deg: float = num(0.0, 0.0, 180.0, "hue: chroma rotation (YIQ) by up to +- this, 0 = off")
    augment_blur_sigma_px: float = num(0.0, 0.0, 3.0, "Gaussian blur, sigma in [0, this] input px, 0 = off")
    augment_jpeg_quality: int = num(
        0,
        0,
        100,
        "JPEG-like compression (8x8 block DCT quantisation of the input) at a quality drawn in "
        "[this, 100]: lower is stronger, 0 = off",
    )
    augment_erase_p: float = num(
        0.0, 0.0, 1.0, "random erasing: chance per image of a rectangle (2-20 % of it) of noise, 0 = off"
    )
    input_norm: str = choice(
        "dataset",
        ("dataset", "per_image"),
        "network input: 'dataset' = (x - mean) / std per channel with the training set's statistics; "
        "'per_image' = each image first standardised by its own mean and std (all channels, outside "
        "tool_mask), so the exposure drops out; saved with the model",
    )
    tool_mask: tuple[float, ...] = rects(
        "image parts that move with the camera (the gripper fingers), blanked before the network: their"
        " shading follows the tool's turn, not the object's; x0, y0, x1, y1 fractions per rectangle"
    )
    weights_dtype: str = choice(
        "float16",
        ("float16", "float32"),
        "how model.safetensors stores the weights: float16 halves the file, changing predictions by "
        "< 0.01 mm (bench/RESULTS.md); the metrics recorded are the stored model's",
    )
    seed: int = num(0, 0, 2**31 - 1)
    val_fraction: float = num(0.2, 0.05, 0.5, "share of trajectory segments held out for validation")
    device: str = choice("auto", ("auto", "cpu", "cuda"), "auto: CUDA when available")
    cpu_threads: int = num(0, 0, 256, "torch CPU threads; 0 = all cores up to 8 (fix it to reproduce)")


def _overrides_of(cls: type, name: str, doc: str) -> type:
    """A dataclass with ``cls``'s fields, each optional (None = keep the base section's value), with the
    same allowed ranges: one table may change any key of another without repeating its schema."""
    hints = typing.get_type_hints(cls)
    fields = [
        (f.name, hints[f.name] | None, field(default=None, metadata=f.metadata))
        for f in dataclasses.fields(cls)
    ]
    made = dataclasses.make_dataclass(name, fields, frozen=True, namespace={"__doc__": doc})
    made.__module__ = __name__  # found by name here, so a profile pickles (the twin's servo process)
    return made


TrainOverrides = _overrides_of(
    TrainConfig, "TrainOverrides", "[family_train.<family>]: [train] keys that differ for one family's models"
)


@dataclass(frozen=True)
class FamilyTrainConfig:
    """[family_train.planar], [.planar_rot], [.cone], [.cone_rot]: per-family changes to [train]."""

    planar: TrainOverrides = section(TrainOverrides)  # type: ignore[valid-type]
    planar_rot: TrainOverrides = section(TrainOverrides)  # type: ignore[valid-type]
    cone: TrainOverrides = section(TrainOverrides)  # type: ignore[valid-type]
    cone_rot: TrainOverrides = section(TrainOverrides)  # type: ignore[valid-type]
