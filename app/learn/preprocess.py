"""The ONE place that turns images into network input and network output into labels.

Training, evaluation and inference all call these functions, so they can never drift apart:
raw camera frame --``app.dataset.imageproc.to_storage``--> storage image (160x120 uint8 RGB)
--area resize to S x S (aspect squashed, nothing cropped)--> float [0, 1]
--per-channel (x - mean) / std with statistics of the training set--> network tensor, where the
optional tool mask (image rectangles fixed to the camera: the gripper fingers) is set to 0, the mean.
With ``input_norm = "per_image"`` (``[train]``, saved with the model) each image is first standardised
by its own mean and std, taken over all three channels and the pixels outside the tool mask: an
exposure gain (or offset) drops out, while the balance between the channels, the object's colour
against the table's, is kept (per-channel statistics would also remove white balance, but would blow a
nearly flat channel, the red of a blue table, up to unit spread). The training set's per-channel
statistics are then those of the standardised images.
Translations are learned as ``(t - t_mean_m) / t_scale_m`` with one isotropic scale (the RMS spread of
the training labels), so the network's error geometry stays Euclidean.
"""

from __future__ import annotations

import functools
from collections.abc import Iterable
from dataclasses import dataclass
from typing import Any, cast

import numpy as np
import torch
import torch.nn.functional as F

from app.dataset.imageproc import STORAGE_SIZE, to_storage
from app.errors import ModelError
from app.learn.rotations import decode_rotation

_CHUNK = 256  # images resized per step: bounds the float32 working memory
INPUT_NORMS = ("dataset", "per_image")  # [train] input_norm
MIN_IMAGE_STD = 1.0 / 255.0  # per_image: a flatter image is not stretched beyond one grey level per unit


@dataclass(frozen=True)
class Normalisation:
    """Input and label statistics of the training set; saved with the model."""

    input_size_px: int
    storage_size_px: tuple[int, int]  # (width, height) of the stored images
    image_mean: tuple[float, float, float]  # per RGB channel, on the 0-1 scale
    image_std: tuple[float, float, float]
    t_mean_m: tuple[float, float, float]
    t_scale_m: float
    tool_mask: tuple[float, ...] = ()  # x0, y0, x1, y1 image fractions per rectangle ([train] tool_mask)
    # output calibration, fitted after training (calibration.py): t = t_gain * t_decoded + t_offset_m per
    # axis, yaw = yaw_gain * decoded yaw (the yaw head); identity for models made before it existed
    t_gain: tuple[float, float, float] = (1.0, 1.0, 1.0)
    t_offset_m: tuple[float, float, float] = (0.0, 0.0, 0.0)
    yaw_gain: float = 1.0
    input_norm: str = "dataset"  # [train] input_norm; models made before it existed: "dataset"

    def __post_init__(self) -> None:
        if self.input_norm not in INPUT_NORMS:
            raise ModelError(
                f"input normalisation {self.input_norm!r} is unknown (this software knows "
                f"{', '.join(INPUT_NORMS)}): the model was made by a newer version, or its model.json was "
                f"edited; retrain it"
            )

    def to_dict(self) -> dict[str, Any]:
        return {
            "input_norm": self.input_norm,
            "t_gain": list(self.t_gain),
            "t_offset_m": list(self.t_offset_m),
            "yaw_gain": self.yaw_gain,
            "tool_mask": list(self.tool_mask),
            "input_size_px": self.input_size_px,
            "storage_size_px": list(self.storage_size_px),
            "image_mean": list(self.image_mean),
            "image_std": list(self.image_std),
            "t_mean_m": list(self.t_mean_m),
            "t_scale_m": self.t_scale_m,
        }

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> Normalisation:
        return cls(
            input_size_px=int(data["input_size_px"]),
            storage_size_px=(int(data["storage_size_px"][0]), int(data["storage_size_px"][1])),
            image_mean=_floats3(data["image_mean"]),
            image_std=_floats3(data["image_std"]),
            t_mean_m=_floats3(data["t_mean_m"]),
            t_scale_m=float(data["t_scale_m"]),
            tool_mask=tuple(float(v) for v in data.get("tool_mask", ())),  # models made before: none
            t_gain=_floats3(data.get("t_gain", (1.0, 1.0, 1.0))),  # before: uncalibrated
            t_offset_m=_floats3(data.get("t_offset_m", (0.0, 0.0, 0.0))),
            yaw_gain=float(data.get("yaw_gain", 1.0)),
            input_norm=str(data.get("input_norm", "dataset")),  # models made before: the dataset's
        )


def _floats3(values: Iterable[Any]) -> tuple[float, float, float]:
    """An (x, y, z) or (R, G, B) vector as floats: 3 long as computed here and as ``to_dict`` stores it
    (a hand-edited length is not checked here, as before)."""
    return cast("tuple[float, float, float]", tuple(float(v) for v in values))


@functools.lru_cache(maxsize=16)  # normalise_inplace runs per frame and per batch: build each mask once
def mask_pixels(tool_mask: tuple[float, ...], input_size_px: int) -> torch.Tensor:
    """(S, S) bool, True where the tool mask covers the network input (every pixel a rectangle touches).
    Cached and shared: index with it, never write to it."""
    size = input_size_px
    mask = torch.zeros((size, size), dtype=torch.bool)
    for i in range(0, len(tool_mask) - 3, 4):
        x0, y0, x1, y1 = tool_mask[i : i + 4]
        c0, r0 = int(np.floor(x0 * size)), int(np.floor(y0 * size))
        c1, r1 = int(np.ceil(x1 * size)), int(np.ceil(y1 * size))
        mask[r0:r1, c0:c1] = True
    return mask


def resize_images(images_rgb: np.ndarray, input_size_px: int) -> torch.Tensor:
    """(N, H, W, 3) uint8 -> (N, 3, S, S) float32 in [0, 1], area-averaged (the same for N = 1)."""
    images = np.asarray(images_rgb)
    if images.ndim != 4 or images.shape[-1] != 3 or images.dtype != np.uint8:
        raise ModelError(f"images must be (N, H, W, 3) uint8 RGB, got {images.shape} {images.dtype}")
    out = torch.empty((len(images), 3, input_size_px, input_size_px), dtype=torch.float32)
    for start in range(0, len(images), _CHUNK):
        chunk = torch.from_numpy(np.ascontiguousarray(images[start : start + _CHUNK]))
        chunk = chunk.permute(0, 3, 1, 2).to(torch.float32).div_(255.0)
        out[start : start + len(chunk)] = F.interpolate(chunk, size=(input_size_px,) * 2, mode="area")
    return out


def compute_normalisation(
    resized: torch.Tensor,
    t_xyz_m: np.ndarray,
    storage_size_px: tuple[int, int],
    tool_mask: tuple[float, ...] = (),
    input_norm: str = "dataset",
) -> Normalisation:
    """Statistics of the *training* split (never the validation split), over the unmasked pixels; with
    ``input_norm = "per_image"`` those of the images each standardised by its own statistics."""
    if input_norm not in INPUT_NORMS:
        raise ModelError(f"input_norm {input_norm!r} is unknown: choose one of {', '.join(INPUT_NORMS)}")
    size = int(resized.shape[-1])
    keep = ~mask_pixels(tuple(tool_mask), size).flatten() if tool_mask else None
    if keep is not None and not bool(keep.any()):
        raise ModelError(f"train.tool_mask {list(tool_mask)} covers the whole image: mask only the fingers")
    if input_norm == "per_image":
        mean, std = _standardised_channel_stats(resized, tuple(tool_mask))
    else:
        # (N, 3, pixels); without a mask a view, not a copy of the whole training set
        flat = resized.flatten(2)
        seen = flat[:, :, keep] if keep is not None else flat
        mean = seen.mean(dim=(0, 2)).double()
        std = seen.std(dim=(0, 2)).double()
    std = std.clamp_min(1e-3)  # a flat channel must not divide by 0
    t = np.asarray(t_xyz_m, dtype=np.float64)
    t_mean = t.mean(axis=0)
    t_scale = float(np.sqrt(np.mean(np.sum((t - t_mean) ** 2, axis=1)) / 3.0))
    return Normalisation(
        input_size_px=size,
        storage_size_px=(int(storage_size_px[0]), int(storage_size_px[1])),
        image_mean=_floats3(mean),
        image_std=_floats3(std),
        t_mean_m=_floats3(t_mean),
        t_scale_m=max(t_scale, 1e-4),  # a constant-label set still gets a usable scale
        tool_mask=tuple(float(v) for v in tool_mask),
        input_norm=input_norm,
    )


def _standardised_channel_stats(
    resized: torch.Tensor, tool_mask: tuple[float, ...]
) -> tuple[torch.Tensor, torch.Tensor]:
    """Per-channel mean and (unbiased) std of the per-image standardised images, unmasked pixels only;
    chunk by chunk, so the training set is never copied whole."""
    keep = ~mask_pixels(tool_mask, int(resized.shape[-1])).flatten() if tool_mask else None
    total = torch.zeros(3, dtype=torch.float64)
    squares = torch.zeros(3, dtype=torch.float64)
    count = 0
    for start in range(0, len(resized), _CHUNK):
        z = standardise_per_image_inplace(resized[start : start + _CHUNK].clone(), tool_mask).flatten(2)
        z = (z[:, :, keep] if keep is not None else z).double()
        total += z.sum(dim=(0, 2))
        squares += (z * z).sum(dim=(0, 2))
        count += z.shape[0] * z.shape[2]
    mean = total / max(count, 1)
    var = (squares / max(count, 1) - mean * mean) * (count / max(count - 1, 1))
    return mean, var.clamp_min(0.0).sqrt()


def standardise_per_image_inplace(resized: torch.Tensor, tool_mask: tuple[float, ...] = ()) -> torch.Tensor:
    """Each image (N, 3, S, S) minus its own mean, over its own std (at least ``MIN_IMAGE_STD``): both over
    all three channels and the pixels outside ``tool_mask``. A gain or an offset on an image leaves it
    unchanged (up to clipping and 8-bit rounding)."""
    flat = resized.flatten(1) if not tool_mask else None
    if flat is None:
        keep = ~mask_pixels(tool_mask, int(resized.shape[-1])).to(resized.device)
        flat = resized[:, :, keep].flatten(1)  # (N, 3 * unmasked pixels), a copy
    mean = flat.mean(dim=1, keepdim=True)
    std = (flat - mean).square_().mean(dim=1).sqrt_()  # two passes: 10x faster than torch.std_mean here
    shape = (-1, 1, 1, 1)
    return resized.sub_(mean.view(shape)).div_(std.clamp_min_(MIN_IMAGE_STD).view(shape))


def normalise_inplace(resized: torch.Tensor, norm: Normalisation) -> torch.Tensor:
    """Resized [0, 1] images -> the network input, in place: every path to the network goes through here."""
    if norm.input_norm == "per_image":
        standardise_per_image_inplace(resized, norm.tool_mask)
    mean = torch.tensor(norm.image_mean, dtype=resized.dtype, device=resized.device).view(1, 3, 1, 1)
    std = torch.tensor(norm.image_std, dtype=resized.dtype, device=resized.device).view(1, 3, 1, 1)
    resized.sub_(mean).div_(std)
    if norm.tool_mask:
        resized[:, :, mask_pixels(norm.tool_mask, int(resized.shape[-1])).to(resized.device)] = 0.0
    return resized


def images_to_input(images_rgb: np.ndarray, norm: Normalisation) -> torch.Tensor:
    """Stored (storage-size) images -> normalised network tensor (N, 3, S, S)."""
    images = np.asarray(images_rgb)
    width, height = norm.storage_size_px
    if images.ndim == 4 and images.shape[1:3] != (height, width):
        raise ModelError(
            f"images are {images.shape[2]}x{images.shape[1]} but the model was trained on "
            f"{width}x{height} storage images; pass stored images or use frame_to_input for camera frames"
        )
    return normalise_inplace(resize_images(images, norm.input_size_px), norm)


def frame_to_input(frame_rgb: np.ndarray, norm: Normalisation) -> torch.Tensor:
    """A raw camera frame (H, W, 3) uint8 -> (1, 3, S, S): to_storage first, exactly as the writer does."""
    stored = to_storage(frame_rgb, size=norm.storage_size_px)
    return images_to_input(stored[None], norm)


def translation_to_target(t_xyz_m: np.ndarray, norm: Normalisation) -> np.ndarray:
    return (np.asarray(t_xyz_m, dtype=np.float64) - np.array(norm.t_mean_m)) / norm.t_scale_m


def translation_from_output(t_norm: np.ndarray, norm: Normalisation) -> np.ndarray:
    """The network's translation output in metres, with the output calibration applied."""
    t_m = np.asarray(t_norm, dtype=np.float64) * norm.t_scale_m + np.array(norm.t_mean_m)
    return t_m * np.array(norm.t_gain) + np.array(norm.t_offset_m)


__all__ = [
    "INPUT_NORMS",
    "STORAGE_SIZE",
    "Normalisation",
    "compute_normalisation",
    "frame_to_input",
    "images_to_input",
    "mask_pixels",
    "normalise_inplace",
    "outputs_to_pose",
    "resize_images",
    "standardise_per_image_inplace",
    "translation_from_output",
    "translation_to_target",
]


def outputs_to_pose(
    t_norm: torch.Tensor, rotation_head: torch.Tensor, representation: str, norm: Normalisation
) -> tuple[np.ndarray, np.ndarray]:
    """Network outputs -> (t_xyz_m (N, 3), q_wxyz (N, 4) canonical unit), the output calibration applied:
    training, evaluation and inference share it."""
    t_m = translation_from_output(t_norm.detach().to("cpu", torch.float64).numpy(), norm)
    q = decode_rotation(
        rotation_head.detach().to("cpu", torch.float64).numpy(), representation, norm.yaw_gain
    )
    return t_m, q
